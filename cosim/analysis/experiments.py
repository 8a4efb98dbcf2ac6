"""Simulations of the compiled controller library that the analysis checks its predictions against.

Two experiments. :func:`library_sinusoid_response` identifies the residual filter the
library *actually* runs: the arm rests at ``q_d`` under the library's computed torque, a
known sinusoidal torque ``d_k = A sin(w k Ts)`` (held over each sample, like the command)
is added at the joints as a contact torque, the rigid model is integrated by RK4 with no
quantisation, and the complex gain of ``r`` against ``d`` is fitted by least squares.
:func:`free_motion_run` is the scenario's free motion with the obstacles removed, with and
without encoder quantisation, through the co-simulation master and the plant FMU
(``cosim.master.simulate``) when they are available, otherwise through the same loop
in Python (controller library + RK4 of the CasADi model + rounding to the encoder
resolution, as the FMU does); the returned ``source`` says which.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from codegen.binding import Controller

from ..defaults import DEFAULTS
from ..scenario import from_mapping
from .linearize import plant_step_function

__all__ = ["free_motion_run", "free_motion_scenario", "library_sinusoid_response", "python_loop"]


def _substeps(scenario) -> int:
    step = scenario.plant_parameters.get("integration_step", DEFAULTS["plant.integration_step"])
    return max(1, round(scenario.controller.Ts / step))


def python_loop(scenario, steps: int, q0, disturbance=None, resolution=None, config=None, dq0=None) -> dict:
    """Controller library + RK4 plant, ``steps`` samples from ``q0`` (rad), ``dq0`` (rad/s, default rest).

    Parameters
    ----------
    disturbance : callable(k) -> array, optional
        Contact torque (N m) held over sample k.
    resolution : sequence of float, optional
        Encoder resolution per joint (rad); 0 or None is an ideal sensor.

    Returns
    -------
    dict of ndarray
        ``t`` (s), ``r`` (N m), ``dq_est`` (rad/s), ``q``, ``dq`` (true), ``tau`` (N m).
    """
    c = config or scenario.controller
    ctl = Controller(c)
    step = plant_step_function(scenario.robot, c.Ts, _substeps(scenario))
    theta = np.asarray(scenario.robot.vector())
    n = scenario.robot.n
    res = np.zeros(n) if resolution is None else np.asarray(resolution, dtype=float)
    q = np.asarray(q0, dtype=float).copy()
    v = np.zeros(n) if dq0 is None else np.asarray(dq0, dtype=float).copy()
    out = {k: np.zeros((steps + 1, n)) for k in ("r", "dq_est", "q", "dq", "tau")}
    out["t"] = np.arange(steps + 1) * c.Ts
    for k in range(steps + 1):
        q_meas = np.where(res > 0, np.round(q / np.where(res > 0, res, 1)) * res, q)
        o = ctl.step(k * c.Ts, q_meas)
        out["r"][k], out["dq_est"][k], out["tau"][k] = o.r[:n], o.dq_est[:n], o.tau[:n]
        out["q"][k], out["dq"][k] = q, v
        if k == steps:
            break
        tau = np.asarray(o.tau[:n]) + (disturbance(k) if disturbance else 0.0)
        qn, vn = step(q, v, tau, theta)
        q, v = np.asarray(qn).ravel(), np.asarray(vn).ravel()
    return out


def library_sinusoid_response(scenario, w: float, amplitude: float = 0.01, joint: int = 0,
                              settle: float = 1.5, periods: int = 20) -> complex:
    """Complex gain ``r_joint / tau_c,joint`` of the compiled library at ``w`` rad/s.

    The arm rests at ``q_d``; hybrid switching is disabled so only the residual is
    exercised. ``amplitude`` (N m) is kept below the threshold-independent linear range.
    The fit uses ``periods`` whole periods (at least 1 s) after ``settle`` s.
    """
    c = dataclasses.replace(scenario.controller, enable_hybrid=False)
    Ts = c.Ts
    window = max(periods * 2 * math.pi / w, 1.0)
    steps = round((settle + window) / Ts)
    n = scenario.robot.n
    e = np.zeros(n)
    e[joint] = 1.0
    run = python_loop(scenario, steps, c.q_d, disturbance=lambda k: amplitude * math.sin(w * k * Ts) * e, config=c)
    k = np.arange(steps + 1)
    sel = k * Ts >= settle
    t = k[sel] * Ts
    # d held over [t_k, t_k+1) is sin(w t_k): fit r_k = a sin(w t_k) + b cos(w t_k) + c0
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, run["r"][sel, joint], rcond=None)
    return complex(coef[0], coef[1]) / amplitude


def free_motion_scenario(scenario, quantised: bool = True):
    """The scenario without obstacles (and with ideal encoders unless ``quantised``)."""
    data = copy.deepcopy(scenario.raw)
    data["plant"]["obstacles"] = []
    if not quantised:
        data["plant"]["encoder_resolution"] = [0.0] * scenario.robot.n
    return from_mapping(data, scenario.source)


def free_motion_run(scenario, stop_time: float, quantised: bool = True, use_master: bool = True) -> dict:
    """Free motion of the scenario (no obstacle) for ``stop_time`` s.

    Returns
    -------
    dict
        ``t`` (s), ``r`` (N m, samples x n), ``dq_est``, ``q``, ``dq`` and ``source``
        (``"master+FMU"`` or ``"python loop"``).
    """
    sc = free_motion_scenario(scenario, quantised)
    if use_master:
        try:
            from ..master import simulate

            data, _ = simulate(sc, stop_time=stop_time)
            return {"t": np.asarray(data["t"]), "r": np.asarray(data["residual.r"]),
                    "dq_est": np.asarray(data["command.dq_est"]), "q": np.asarray(data["state.q"]),
                    "dq": np.asarray(data["state.dq"]), "source": "master+FMU"}
        except (ImportError, FileNotFoundError, AttributeError, OSError):
            pass
    res = [sc.plant_parameters.get(f"encoder_resolution[{i}]", 0.0) for i in range(1, sc.robot.n + 1)]
    q0 = [sc.plant_parameters.get(f"q_start[{i}]", 0.0) for i in range(1, sc.robot.n + 1)]
    out = python_loop(sc, round(stop_time / sc.controller.Ts), q0, resolution=res)
    out["source"] = "python loop"
    return out
