"""The identification experiment: the scenario's plant FMU tracking an excitation, encoders and torque logged.

The obstacle-free plant (its mass, friction and payload as the scenario sets them) is driven
sample by sample like the co-simulation master does, by the computed-torque law of
:mod:`symbolic.laws` evaluated with the model the controller has before identification,
the excitation's position, velocity and acceleration as reference, and the joint velocity
from a filtered difference of the encoder readings. What the identification may use is
what a real controller has: the encoder readings and the torque it commanded (the
scenario's torque noise is added on the way to the plant, unseen). The plant's true state
is logged beside them only to measure the estimates against (identify.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from symbolic.functions import build

from ..master import default_plant, required_inputs, required_outputs
from ..plant.fmu import PlantFMU
from ..scenario import MAX_OBSTACLES, Scenario
from .excitation import FourierExcitation

__all__ = ["Record", "run_excitation"]

#: Bandwidth (rad/s) of the tracking loop and of the low-pass of its velocity estimate: stiff enough
#: that Coulomb friction of 0.02 N m does not stall the light distal joint of the paper's arm.
TRACKING_OMEGA, VELOCITY_OMEGA = 25.0, 60.0


@dataclass(frozen=True)
class Record:
    """One experiment: ``t`` (s, k), ``q_meas`` (rad, k x n), ``tau`` commanded (N m, k x n); truth ``q``, ``dq``."""

    t: np.ndarray
    q_meas: np.ndarray
    tau: np.ndarray
    q: np.ndarray
    dq: np.ndarray


def _computed_torque(scenario: Scenario) -> ca.Function:
    laws = build(scenario.robot)["laws"]
    return next(f for f in laws if f.name().endswith("_computed_torque"))


def run_excitation(scenario: Scenario, excitation: FourierExcitation, duration: float, seed: int = 0) -> Record:
    """Track ``excitation`` for ``duration`` s on the obstacle-free plant of ``scenario`` (``seed``: torque noise)."""
    n, Ts = scenario.robot.n, scenario.sample_time
    steps = round(duration / Ts)
    t = np.arange(steps) * Ts
    q_r, dq_r, ddq_r = excitation.at(t)
    law = _computed_torque(scenario)
    theta = np.asarray(scenario.controller.theta)
    kp, kd = np.full(n, TRACKING_OMEGA**2), np.full(n, 2 * TRACKING_OMEGA)
    params = dict(scenario.plant_parameters)
    params.update({f"obstacle[{k}].radius": 0.0 for k in range(1, MAX_OBSTACLES + 1)})
    params.update({f"q_start[{i + 1}]": q_r[0, i] for i in range(n)} | {f"dq_start[{i + 1}]": dq_r[0, i]
                                                                         for i in range(n)})
    noise = np.random.default_rng(seed).normal(0.0, scenario.torque_noise, (steps, n)) \
        if scenario.torque_noise > 0 else np.zeros((steps, n))
    q_meas, tau, truth = np.zeros((steps, n)), np.zeros((steps, n)), np.zeros((steps, 2 * n))
    beta = 1 - np.exp(-VELOCITY_OMEGA * Ts)
    truth_names = [f"q[{i}]" for i in range(1, n + 1)] + [f"dq[{i}]" for i in range(1, n + 1)]
    with PlantFMU(default_plant(robot=scenario.robot.name, engine=scenario.engine)) as plant:
        plant.setup(params, start_time=0.0)
        plant.select(list(required_inputs(n)), [*required_outputs(n), *truth_names])
        y = plant.read()
        v, last = dq_r[0].copy(), y[:n].copy()
        for k in range(steps):
            q_meas[k], truth[k] = y[:n], y[n:]
            if k:
                v += beta * ((y[:n] - last) / Ts - v)
                last = y[:n].copy()
            tau[k] = np.array(law(y[:n], v, q_r[k], dq_r[k], ddq_r[k], kp, kd, theta)).ravel()
            plant.step(t[k], Ts, tau[k] + noise[k])
            y = plant.read()
    return Record(t, q_meas, tau, truth[:, :n], truth[:, n:])
