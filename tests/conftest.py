"""Shared fixtures: the paper's robot, its symbolic functions, and a reference rigid plant.

The reference plant integrates the *symbolic* model (CasADi, not the generated C) with a
fixed-step RK4, so tests of the compiled controller compare against an independent
implementation of the plant.
"""

from __future__ import annotations

import numpy as np
import pytest

from codegen.binding import ControllerConfig
from codegen.robot_file import load_robot
from symbolic.functions import build


def generic_config(robot: str, q_d) -> ControllerConfig:
    """A controller for any robot with its own model: the paper's gains and bandwidths, contact
    estimate at the link tip (every robot has that model), hybrid switch enabled."""
    n = len(q_d)
    return ControllerConfig(theta=load_robot(robot).vector(), Ts=1e-3, K=[50.0] * n, threshold=0.05, q_d=list(q_d),
                            Kp=[9.0] * n, Kd=[6.0] * n, v_threshold=0.015, dwell=0.2, f_d=0.1, s_amplitude=0.1,
                            s_frequency=0.1, gains=[2.0, 1.0, 0.1, 0.1], observer_omega=120.0, contact_model="tip",
                            robot=robot)


@pytest.fixture(scope="session")
def robot():
    return load_robot("arm2r")


@pytest.fixture(scope="session")
def functions(robot):
    """Every named CasADi function of the paper's arm, by name."""
    return {f.name(): f for group in build(robot).values() for f in group}


class RigidPlant:
    """RK4 of M ddq + c + g = tau + tau_ext(t, q) with the symbolic model; ``h`` s substeps."""

    def __init__(self, functions, theta, q0, h=2.5e-4):
        self.ddq = functions["arm2r_plant_ddq"]
        self.theta = theta
        self.x = np.concatenate([np.asarray(q0, float), np.zeros(2)])
        self.h = h

    def _f(self, x, tau):
        a = np.array(self.ddq(x[:2], x[2:], tau, self.theta, [0, 0, 0, 0, 1], 0)).ravel()  # no friction, payload
        return np.concatenate([x[2:], a])

    def step(self, tau, Ts):
        x, h = self.x, self.h
        for _ in range(round(Ts / h)):
            k1 = self._f(x, tau)
            k2 = self._f(x + h / 2 * k1, tau)
            k3 = self._f(x + h / 2 * k2, tau)
            k4 = self._f(x + h * k3, tau)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x


@pytest.fixture
def rigid_plant(functions, robot):
    def make(q0):
        return RigidPlant(functions, robot.vector(), q0)

    return make
