"""The plant FMU's joint friction and payload against closed forms: a held payload, and the energy it dissipates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from codegen.robot_file import load_robot
from cosim.plant.build import build_all, fmu_path
from cosim.plant.fmu import PlantFMU

pytestmark = pytest.mark.compiler

ROBOT = load_robot("arm2r")
L1, L2 = ROBOT.links[0].l, ROBOT.links[1].l
G0 = ROBOT.g0
STATE = ["q[1]", "q[2]", "dq[1]", "dq[2]", "energy"]


@pytest.fixture(scope="module")
def fmu():
    build_all()
    return fmu_path("3.0")


def _run(path, parameters, duration, tau, h=1e-3):
    with PlantFMU(path) as plant:
        plant.setup({"obstacle[1].radius": 0.0} | parameters)
        plant.select(["tau[1]", "tau[2]"], STATE)
        rows = [plant.read()]
        for k in range(round(duration / h)):
            plant.step(k * h, h, tau(rows[-1]))
            rows.append(plant.read())
    return np.array(rows)


def _gravity_of_links(q):
    """Link gravity torques (N m) of the arm at q, by hand: sum of m g0 x_c over the links beyond each joint."""
    x1 = ROBOT.links[0].h * math.sin(q[0])
    j2 = L1 * math.sin(q[0])
    x2 = j2 + ROBOT.links[1].h * math.sin(q[0] + q[1])
    m1, m2 = ROBOT.links[0].m, ROBOT.links[1].m
    return np.array([G0 * (m1 * x1 + m2 * x2), G0 * m2 * (x2 - j2)])


def test_a_payload_at_the_tip_weighs_p_g0_times_its_lever(fmu):
    q0, payload = (math.pi / 2, 0.0), 0.05  # arm horizontal: the tip is L1 + L2 from joint 1, L2 from joint 2
    hold = _gravity_of_links(q0) + payload * G0 * np.array([L1 + L2, L2])
    params = {"q_start[1]": q0[0], "q_start[2]": q0[1], "payload": payload}
    y = _run(fmu, params, 0.5, lambda _row: hold)
    assert np.max(np.abs(y[:, 2:4])) < 1e-9
    y = _run(fmu, params, 0.5, lambda _row: _gravity_of_links(q0))  # without the payload's share it falls
    assert np.min(y[:, 2]) < -0.1


def test_friction_dissipates_exactly_its_power(fmu):
    b, c, v_s = (0.004, 0.01), (0.02, 0.01), 0.01
    params = {"q_start[1]": 2.0, "q_start[2]": 0.5, "payload": 0.02, "friction_velocity": v_s,
              "friction_viscous[1]": b[0], "friction_viscous[2]": b[1],
              "friction_coulomb[1]": c[0], "friction_coulomb[2]": c[1]}
    y = _run(fmu, params, 3.0, lambda _row: (0.0, 0.0), h=1e-4)
    dq = y[:, 2:4]
    power = sum(b[i] * dq[:, i] ** 2 + c[i] * dq[:, i] * np.tanh(dq[:, i] / v_s) for i in range(2))
    lost = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * 1e-4)])  # trapezoid, J
    assert lost[-1] > 0.05  # friction matters here
    assert np.max(np.abs(y[:, 4] - y[0, 4] + lost)) < 1e-3 * lost[-1]
