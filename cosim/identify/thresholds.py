"""The friction compensation's smoothing and the dynamic threshold, both set from the identification's data.

On the validation run of the identification (a trajectory the estimate never saw), the
controller's own residual is replayed offline: the generated velocity observer and eq. (5)
of :mod:`symbolic.laws`, with the identified robot and its friction as the known torque,
fed with the recorded encoder readings and commanded torques, exactly as the C step would
compute them. Two settings come out of it.

*Compensation smoothing.* The controller compensates Coulomb friction as
``c_i tanh(v_hat_i / v_c)`` at its velocity estimate. Near a velocity reversal, and while an
obstacle holds the arm, the estimate's quantisation noise is far larger than the plant's
own smoothing v_s (0.01 rad/s): with ``v_c = v_s`` the compensated term flips between
``+c_i`` and ``-c_i`` every few samples, and the residual of a joint that merely creeps
reads up to ``2 c_i`` (measured on the robust campaign: link-1 hits isolated as link 2, the
model's and the plant's friction on joint 2 differing by 0.04 N m while v_hat_2 changed sign
76-99 times in 100 ms). :func:`compensation_velocity` widens the smoothing to
:data:`NOISE_VELOCITIES` times the velocity estimate's RMS noise (v_hat against the
zero-phase filtered encoders), so the compensation fades out where the sign of the
velocity is not known, and the error there is bounded by ``c_i``.

*Dynamic threshold.* Per joint, the floor ``theta_0,i >= theta_0``, the standstill term
``D_i >= 0`` and the velocity coefficient ``a_i >= 0`` of

.. math:: \\theta_i(t) = \\theta_{0,i} + D_i \\max(0, 1 - |\\hat v_i| / v_{w,i}) + a_i |\\hat v_i|

are the smallest (in the mean of the bound, a linear program) such that
``theta_i(t) >= margin |r_i(t)|`` at every sample: the bound covers the worst validation
residual ``margin`` times (default 1.5, ``identify.margin``). The floor covers what the model
leaves at any speed (quantisation through the observer), the standstill term what it leaves
only near ``v_hat_i = 0`` (the faded Coulomb compensation, stick and slip at a reversal), the
velocity term what grows with speed (viscous and inertial errors). Without the standstill
term the floor had to cover the reversals, and so stayed high while the joint moved (the
robust campaign's median delay 32 ms). Its width ``v_w,i`` is the one of
:data:`STICK_WIDTHS` (in units of the compensation's smoothing v_c, where ``tanh`` has
turned over) whose program has the least mean. Its height is at least the identified
Coulomb coefficient, ``D_i >= c_i``: at rest the compensation has faded to nothing while the
plant's friction may be anywhere in ``[-c_i, c_i]``, which the model cannot explain whether or
not the validation run happened to dwell there (it rarely does: its joints keep moving). In the
robust campaign joint 2 creeps through whole runs; with ``D_2`` fitted to 0-0.0026 N m its
residual sat at -0.011 N m before contact, and rose over theta_2 in three link-1 hits. The
law's torque term
``b_i |tau_i - g_i(q)|`` is not fitted (``b = 0``): while an obstacle holds the arm the
controller pushes against it, ``tau - g`` grows with the contact torque itself, and the
bound rises with the very torque it should detect (measured: with the fitted ``b_1`` of up
to 7.7, 15 link-1 hits with true contact torques of 0.07-0.19 N m, 3.4-9.4 times theta_0,
were missed because theta_1 rose to 0.05-0.58 N m). A slower arm only lowers ``|v_hat|``,
so the velocity term cannot hide a contact.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize

from codegen.binding import ControllerConfig
from symbolic.friction import JointFriction
from symbolic.functions import build
from symbolic.laws import threshold_basis
from symbolic.parameters import ArmParameters

from .estimate import EDGE, filtered_velocity
from .experiment import Record

__all__ = ["NOISE_VELOCITIES", "STICK_WIDTHS", "DynamicThreshold", "basis", "bound", "compensation_velocity",
           "fit_threshold",
           "replay_residual", "stick_shape",
           "velocity_noise"]

#: The compensation's smoothing velocity v_c in RMS noises of the velocity estimate (at 3, pure
#: noise moves ``tanh(v_hat / v_c)`` by 0.32 RMS: the compensated term no longer flips sign).
NOISE_VELOCITIES = 3.0
#: Candidate widths v_w of the standstill term, in compensation smoothing velocities v_c (at 2 v_c the
#: compensated Coulomb term has 96 % of its full value).
STICK_WIDTHS = (1.0, 2.0, 4.0, 8.0)


@dataclass(frozen=True)
class DynamicThreshold:
    """Per joint: the fitted floor ``floor`` (N m, >= ``theta0``), ``stick`` D (N m) over ``stick_velocity``
    v_w (rad/s) and ``a`` (N m s/rad), with the ``margin`` they cover.

    ``theta0`` is the scenario's threshold (N m), the lowest floor allowed; ``peak_residual``
    the largest |r_i| on the validation run (N m).
    """

    theta0: np.ndarray
    floor: np.ndarray
    stick: np.ndarray
    stick_velocity: np.ndarray
    a: np.ndarray
    margin: float
    peak_residual: np.ndarray


def replay_residual(robot: ArmParameters, config: ControllerConfig, record: Record):
    """(r, v_hat) along ``record`` (each samples x n) as the controller with ``robot`` would compute them."""
    fns = {f.name()[len(robot.name) + 1:]: f for f in build(robot)["laws"]}
    theta, friction = np.asarray(robot.vector()), np.asarray(robot.friction.vector())
    n, steps = robot.n, len(record.t)
    Ts = record.t[1] - record.t[0]
    q_hat, v_hat, integral, r = record.q_meas[0].copy(), np.zeros(n), np.zeros(n), np.zeros(n)
    out_r, out_v = np.zeros((steps, n)), np.zeros((steps, n))
    for k in range(1, steps):
        known = record.tau[k - 1] - np.array(fns["friction"](v_hat, friction)).ravel()
        q_hat, v_hat = (np.array(x).ravel() for x in fns["velocity_observer"](
            record.q_meas[k], q_hat, v_hat, known, r, config.observer_omega, Ts, theta))
        integral, r = (np.array(x).ravel() for x in fns["residual_step"](
            record.q_meas[k], v_hat, known, r, integral, config.K, Ts, theta))
        out_r[k], out_v[k] = r, v_hat
    return out_r, out_v


def velocity_noise(record: Record, v_hat: np.ndarray, cutoff: float) -> np.ndarray:
    """RMS (rad/s, per joint) of ``v_hat`` about the zero-phase filtered encoder velocity (``cutoff`` Hz)."""
    Ts = record.t[1] - record.t[0]
    inner = slice(round(EDGE / Ts), len(record.t) - round(EDGE / Ts))
    return np.sqrt(np.mean((v_hat[inner] - filtered_velocity(record, cutoff)[inner]) ** 2, axis=0))


def compensation_velocity(robot: ArmParameters, config: ControllerConfig, record: Record,
                          cutoff: float) -> tuple[ArmParameters, np.ndarray]:
    """``robot`` with its Coulomb smoothing widened to v_c, and the velocity estimate's noise (rad/s) it is set from.

    v_c is :data:`NOISE_VELOCITIES` times the noisiest joint's RMS noise, never below the
    robot's own smoothing velocity.
    """
    _, v_hat = replay_residual(robot, config, record)
    noise = velocity_noise(record, v_hat, cutoff)
    f = robot.friction
    v_c = max(f.velocity, NOISE_VELOCITIES * float(np.max(noise)))
    return dataclasses.replace(robot, friction=JointFriction(f.viscous, f.coulomb, v_c)), noise


def fit_threshold(robot: ArmParameters, config: ControllerConfig, record: Record, margin: float,
                  skip: float = 0.5) -> DynamicThreshold:
    """The dynamic threshold's coefficients from ``record`` (the first ``skip`` s left out).

    The standstill widths are tried at :data:`STICK_WIDTHS` times the robot's compensation
    smoothing velocity v_c (``robot.friction.velocity``, rad/s).
    """
    r, v = replay_residual(robot, config, record)
    keep = slice(round(skip / (record.t[1] - record.t[0])), None)
    theta0 = np.asarray(config.joint_thresholds(robot.n))
    widths = [w * robot.friction.velocity for w in STICK_WIDTHS] if robot.friction.velocity > 0 else ()
    coulomb = np.asarray(robot.friction.coulomb) if widths else np.zeros(robot.n)
    floor, stick, v_w, a = bound(r[keep], v[keep], theta0, margin, widths, coulomb)
    return DynamicThreshold(theta0, floor, stick, v_w, a, margin, np.max(np.abs(r[keep]), axis=0))


def _basis_function() -> ca.Function:
    """The generated law's terms of one joint (:func:`symbolic.laws.threshold_basis`) as a function of (v, v_w)."""
    v, v_w = ca.SX.sym("v"), ca.SX.sym("stick_velocity")
    return ca.Function("threshold_basis", [v, v_w], [threshold_basis(v, v_w)])


_BASIS = _basis_function()


def basis(v: np.ndarray, v_w) -> np.ndarray:
    """Columns ``[1, max(0, 1 - |v|/v_w), |v|]`` (shape ``v.shape + (3,)``) of the threshold law at speeds ``v``.

    ``v`` in rad/s, ``v_w`` (rad/s, > 0) a scalar or broadcast against ``v``.
    """
    v = np.asarray(v, float)
    flat_v, flat_w = (np.broadcast_to(x, v.shape).reshape(1, -1) for x in (v, np.asarray(v_w, float)))
    columns = np.asarray(_BASIS.map(flat_v.shape[1])(flat_v, flat_w))  # 1 x (3 samples), row by row
    return columns.reshape((*v.shape, 3))


def stick_shape(v: np.ndarray, v_w) -> np.ndarray:
    """``max(0, 1 - |v| / v_w)``: the standstill term's shape (1 at rest, 0 from ``|v| = v_w`` on)."""
    return basis(v, v_w)[..., 1]


def _least_bound(need: np.ndarray, v: np.ndarray, v_w: float | None, d_min: float) -> tuple[np.ndarray, float]:
    """(extra floor, D, a) of the least mean bound over ``need`` (N m) at speeds ``v``, and that mean.

    D is at least ``d_min`` (N m); without a width ``v_w`` (rad/s) it is held at 0.
    """
    X = basis(v, v_w or 1.0)
    limits = [(0, None), (d_min, None) if v_w else (0, 0), (0, None)]
    hard = need > 0
    if not np.any(hard):  # nothing to cover: the least bound is at the lower limits
        x = np.array([lo for lo, _ in limits], float)
        return x, float(X.mean(axis=0) @ x)
    res = scipy.optimize.linprog(X.mean(axis=0), A_ub=-X[hard], b_ub=-need[hard], bounds=limits, method="highs")
    if not res.success:
        return np.array([np.max(need), d_min if v_w else 0.0, 0.0]), np.inf
    return res.x, float(res.fun)


def bound(r: np.ndarray, v: np.ndarray, theta0: np.ndarray, margin: float, widths=(), stick_min=None):
    """Per joint the floor, D, v_w and a of the least mean bound over ``margin |r|``.

    ``r`` (N m) and ``v`` (rad/s) are samples x n; for each width v_w in ``widths`` (rad/s) the
    linear program minimises the mean of ``floor_i + D_i max(0, 1 - |v_i|/v_w) + a_i |v_i|``
    over the samples subject to it covering ``margin |r_i|`` at each (floor >= ``theta0``,
    D >= ``stick_min`` (N m per joint, default 0), a >= 0), and the width of the least mean is
    kept; with no ``widths``, D = 0 (v_w reported as 1 rad/s).

    Returns
    -------
    (floor N m, D N m, v_w rad/s, a N m s/rad), each of length n.
    """
    n = r.shape[1]
    floor, stick, a = np.array(theta0, float), np.zeros(n), np.zeros(n)
    v_w = np.full(n, float(widths[0]) if widths else 1.0)
    d_min = np.zeros(n) if stick_min is None else np.asarray(stick_min, float)
    for i in range(n):
        need = margin * np.abs(r[:, i]) - theta0[i]
        fits = [(*_least_bound(need, v[:, i], w, d_min[i]), w or 1.0) for w in (widths or [None])]
        x, _, v_w[i] = min(fits, key=lambda f: f[1])
        floor[i], stick[i], a[i] = theta0[i] + x[0], x[1], x[2]
    return floor, stick, v_w, a
