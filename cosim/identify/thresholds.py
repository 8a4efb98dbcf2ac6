"""The dynamic threshold's coefficients, fitted from the residual the identified model leaves.

On the validation run of the identification (a trajectory the estimate never saw), the
controller's own residual is replayed offline: the generated velocity observer and eq. (5)
of :mod:`symbolic.laws`, with the identified robot and its friction as the known torque,
fed with the recorded encoder readings and commanded torques, exactly as the C step would
compute them. What remains in r is what the model cannot explain (parameter error, the
smoothing of friction, quantisation through the observer). Per joint, the coefficients of

.. math:: \\theta_i(t) = \\theta_{0,i} + a_i |\\hat v_i| + b_i |\\tau_i - g_i(q)|

are the smallest (in the mean of the added bound, a linear program) with
``a_i, b_i >= 0`` such that ``theta_i(t) >= margin |r_i(t)|`` at every sample: the bound
covers the worst validation residual ``margin`` times (default 1.5, ``identify.margin``).
``theta_0`` stays the scenario's fixed threshold, the floor set by encoder noise at rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from codegen.binding import ControllerConfig
from symbolic.functions import build
from symbolic.parameters import ArmParameters

from .experiment import Record

__all__ = ["DynamicThreshold", "fit_threshold", "replay_residual"]


@dataclass(frozen=True)
class DynamicThreshold:
    """``a`` (N m s/rad) and ``b`` (-) per joint, over ``theta0`` (N m), with the ``margin`` they cover."""

    theta0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    margin: float
    peak_residual: np.ndarray  # N m, per joint, largest |r_i| on the validation run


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


def fit_threshold(robot: ArmParameters, config: ControllerConfig, record: Record, margin: float,
                  skip: float = 0.5) -> DynamicThreshold:
    """Coefficients of the dynamic threshold from ``record`` (the first ``skip`` s, the observer's start, left out)."""
    r, v = replay_residual(robot, config, record)
    Ts = record.t[1] - record.t[0]
    keep = slice(round(skip / Ts), None)
    # |tau - g| at the torque the residual used (the one held over the last sample)
    tau_prev = np.vstack([record.tau[:1], record.tau[:-1]])
    g = _gravity(robot, record.q_meas)
    theta0 = np.asarray(config.thresholds if config.thresholds is not None else [config.threshold] * robot.n)
    a, b = np.zeros(robot.n), np.zeros(robot.n)
    for i in range(robot.n):
        need = margin * np.abs(r[keep, i]) - theta0[i]
        X = np.column_stack([np.abs(v[keep, i]), np.abs(tau_prev[keep, i] - g[keep, i])])
        hard = need > 0
        if not np.any(hard):
            continue
        res = scipy.optimize.linprog(X.mean(axis=0), A_ub=-X[hard], b_ub=-need[hard], bounds=[(0, None)] * 2,
                                     method="highs")
        a[i], b[i] = res.x if res.success else (0.0, np.max(need[hard] / X[hard, 1].clip(1e-9)))
    return DynamicThreshold(theta0, a, b, margin, np.max(np.abs(r[keep]), axis=0))


def _gravity(robot: ArmParameters, q: np.ndarray) -> np.ndarray:
    """g(q) of ``robot`` at each row of q, N m."""
    fn = next(f for f in build(robot)["dynamics"] if f.name().endswith("_gravity"))
    return np.array(fn.map(len(q))(q.T)).T
