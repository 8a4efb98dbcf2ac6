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

*Dynamic threshold.* Per joint, the floor ``theta_0,i >= theta_0`` and the velocity
coefficient ``a_i >= 0`` of

.. math:: \\theta_i(t) = \\theta_{0,i} + a_i |\\hat v_i|

are the smallest (in the mean of the bound, a linear program) such that
``theta_i(t) >= margin |r_i(t)|`` at every sample: the bound covers the worst validation
residual ``margin`` times (default 1.5, ``identify.margin``). The floor covers what the model
leaves at low speed (the faded Coulomb term, quantisation through the observer), the
velocity term what grows with speed (viscous and inertial errors). The law's torque term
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

import numpy as np
import scipy.optimize

from codegen.binding import ControllerConfig
from symbolic.friction import JointFriction
from symbolic.functions import build
from symbolic.parameters import ArmParameters

from .estimate import EDGE, filtered_velocity
from .experiment import Record

__all__ = ["NOISE_VELOCITIES", "DynamicThreshold", "bound", "compensation_velocity", "fit_threshold", "replay_residual",
           "velocity_noise"]

#: The compensation's smoothing velocity v_c in RMS noises of the velocity estimate (at 3, pure
#: noise moves ``tanh(v_hat / v_c)`` by 0.32 RMS: the compensated term no longer flips sign).
NOISE_VELOCITIES = 3.0


@dataclass(frozen=True)
class DynamicThreshold:
    """Per joint: the fitted floor ``floor`` (N m, >= ``theta0``) and ``a`` (N m s/rad), with the ``margin`` they cover.

    ``theta0`` is the scenario's threshold (N m), the lowest floor allowed; ``peak_residual``
    the largest |r_i| on the validation run (N m).
    """

    theta0: np.ndarray
    floor: np.ndarray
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
    """Floors and velocity coefficients of the dynamic threshold from ``record`` (the first ``skip`` s left out)."""
    r, v = replay_residual(robot, config, record)
    keep = slice(round(skip / (record.t[1] - record.t[0])), None)
    theta0 = np.asarray(config.thresholds if config.thresholds is not None else [config.threshold] * robot.n)
    floor, a = bound(r[keep], v[keep], theta0, margin)
    return DynamicThreshold(theta0, floor, a, margin, np.max(np.abs(r[keep]), axis=0))


def bound(r: np.ndarray, v: np.ndarray, theta0: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Per joint the floor (N m, >= ``theta0``) and ``a`` (N m s/rad) of the least mean bound over ``margin |r|``.

    ``r`` (N m) and ``v`` (rad/s) are samples x n; the linear program minimises the mean of
    ``floor_i + a_i |v_i|`` over the samples subject to it covering ``margin |r_i|`` at each.
    """
    extra, a = np.zeros(r.shape[1]), np.zeros(r.shape[1])
    for i in range(r.shape[1]):
        need = margin * np.abs(r[:, i]) - theta0[i]
        hard = need > 0
        if not np.any(hard):
            continue
        X = np.column_stack([np.ones(len(need)), np.abs(v[:, i])])
        res = scipy.optimize.linprog(X.mean(axis=0), A_ub=-X[hard], b_ub=-need[hard], bounds=[(0, None)] * 2,
                                     method="highs")
        extra[i], a[i] = res.x if res.success else (np.max(need), 0.0)
    return theta0 + extra, a
