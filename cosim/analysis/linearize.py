"""The whole free-motion sampled loop, linearised from the generated CasADi functions.

A check of the hand-derived per-joint model of :mod:`cosim.analysis.filters` that makes no
simplification: one control sample is composed from the very CasADi functions the C
library is generated from (``<robot>_velocity_observer``, ``<robot>_residual_step``,
``<robot>_computed_torque``) and the plant's ``<robot>_plant_ddq`` integrated by RK4 over
the sample with the torque held (as the FMU does); the map is differentiated by CasADi at
a rest point of the computed-torque loop (``q = q_d``, ``v = 0``, ``tau = g(q_d)``). The
result is a discrete :class:`control.StateSpace` with inputs the contact torque ``tau_c``
(held over the sample, N m) and the encoder errors ``n`` (rad) of each joint, outputs the
residuals ``r`` (N m, eq. 5) and the velocity estimates (rad/s). Coupling through M,
gravity stiffness and the computed-torque feedback are all in it.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import control as ct
import numpy as np

from symbolic.friction import friction_vector
from symbolic.functions import build

from ..defaults import DEFAULTS

__all__ = ["linearize_free_motion", "plant_step_function", "rest_state", "sample_map"]

N_STATE_BLOCKS = ("q", "v", "q_hat", "v_hat", "integral", "r", "tau")


@functools.lru_cache(maxsize=8)
def _functions(robot):
    groups = build(robot)
    return {f.name(): f for g in groups.values() for f in g}, robot.name


def _fn(robot, name):
    fns, prefix = _functions(robot)
    return fns[f"{prefix}_{name}"]


def plant_step_function(robot, Ts: float, substeps: int) -> ca.Function:
    """``(q, v, tau, theta) -> (q+, v+)``: RK4 of the rigid model over ``Ts`` s, torque held."""
    n = robot.n
    q, v, tau, th = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("tau", n), ca.SX.sym("theta", len(robot.vector()))
    ddq = _fn(robot, "plant_ddq")
    h = Ts / substeps
    x = ca.vertcat(q, v)

    still = friction_vector([0.0] * n, [0.0] * n, 1.0)  # the rigid model: no friction, no payload

    def f(x):
        return ca.vertcat(x[n:], ddq(x[:n], x[n:], tau, th, still, 0.0))

    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("plant_step", [q, v, tau, th], [x[:n], x[n:]], ["q", "v", "tau", "theta"], ["q_next", "v_next"])


def sample_map(scenario, substeps: int | None = None) -> ca.Function:
    """One control sample of the free-motion loop as a CasADi function ``(X, w) -> (X+, y)``.

    ``X = [q, v, q_hat, v_hat, integral, r, tau]`` (each of size n, after the controller
    ran at sample k), ``w = [tau_c, n]`` (contact torque held over the sample, N m;
    encoder error at k + 1, rad), ``y = [r, v_hat]`` at k + 1. The library's order: velocity
    estimate with the previous torque and residual, then eq. (5), then computed torque.
    """
    c = scenario.controller
    robot = scenario.robot
    n = robot.n
    Ts = c.Ts
    if substeps is None:
        step = scenario.plant_parameters.get("integration_step", DEFAULTS["plant.integration_step"])
        substeps = max(1, round(Ts / step))
    X = ca.SX.sym("X", 7 * n)
    w = ca.SX.sym("w", 2 * n)
    q, v, q_hat, v_hat, integ, r, tau = (X[i * n:(i + 1) * n] for i in range(7))
    d, noise = w[:n], w[n:]
    th_plant = ca.DM(robot.vector())
    th = ca.DM(c.theta)
    q1, v1 = plant_step_function(robot, Ts, substeps)(q, v, tau + d, th_plant)
    y = q1 + noise
    if c.estimator == "observer":
        qh1, vh1 = _fn(robot, "velocity_observer")(y, q_hat, v_hat, tau, r, c.observer_omega, Ts, th)
    else:
        beta = 1.0 if c.estimator == "difference" else 1.0 - math.exp(-c.observer_omega * Ts)
        vh1 = v_hat + beta * ((y - q_hat) / Ts - v_hat)
        qh1 = y
    integ1, r1 = _fn(robot, "residual_step")(y, vh1, tau, r, integ, ca.DM(c.K), Ts, th)
    zero = ca.DM.zeros(n)
    tau1 = _fn(robot, "computed_torque")(y, vh1, ca.DM(c.q_d), zero, zero, ca.DM(c.Kp), ca.DM(c.Kd), th)
    X1 = ca.vertcat(q1, v1, qh1, vh1, integ1, r1, tau1)
    return ca.Function("sample", [X, w], [X1, ca.vertcat(r1, vh1)], ["X", "w"], ["X_next", "y"])


def rest_state(scenario, q=None) -> np.ndarray:
    """Rest point ``q = q_hat = q_d``, ``v = 0``, ``r = 0``, ``tau = g(q)`` (the library's start)."""
    c = scenario.controller
    n = scenario.robot.n
    q = np.asarray(c.q_d if q is None else q, dtype=float)
    zero = np.zeros(n)
    tau = np.asarray(_fn(scenario.robot, "computed_torque")(q, zero, q, zero, zero, c.Kp, c.Kd, c.theta)).ravel()
    return np.concatenate([q, zero, q, zero, zero, zero, tau])


def linearize_free_motion(scenario, q=None) -> ct.StateSpace:
    """Discrete linearisation of :func:`sample_map` at :func:`rest_state`.

    Returns
    -------
    StateSpace
        ``dt = Ts``; inputs ``tau_c[i]`` (N m), ``n[i]`` (rad); outputs ``r[i]`` (N m),
        ``v_hat[i]`` (rad/s). The output equation reads the new state, so an input at
        sample k shows at k + 1, as in the library.
    """
    F = sample_map(scenario)
    n = scenario.robot.n
    X0 = rest_state(scenario, q)
    Xs, ws = ca.SX.sym("X", 7 * n), ca.SX.sym("w", 2 * n)
    X1, _ = F(Xs, ws)
    jac = ca.Function("sample_jacobian", [Xs, ws], [ca.jacobian(X1, Xs), ca.jacobian(X1, ws), X1])
    A, B, X1_0 = (np.asarray(m) for m in jac(X0, np.zeros(2 * n)))
    drift = float(np.max(np.abs(X1_0.ravel() - X0)))
    if drift > 1e-9:
        raise RuntimeError(f"linearisation point is not at rest (one sample moves the state by {drift:g})")
    C = np.zeros((2 * n, 7 * n))
    C[:n, 5 * n:6 * n] = np.eye(n)  # r
    C[n:, 3 * n:4 * n] = np.eye(n)  # v_hat
    idx = [f"[{i + 1}]" for i in range(n)]
    return ct.ss(A, B, C, np.zeros((2 * n, 2 * n)), scenario.controller.Ts,
                 inputs=[f"tau_c{i}" for i in idx] + [f"n{i}" for i in idx],
                 outputs=[f"r{i}" for i in idx] + [f"v_hat{i}" for i in idx], name="free_motion_linear")
