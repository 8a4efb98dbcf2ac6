"""The plant's fused RK4 substep (``<robot>_rk4``, one generated function per substep, used by the native
plant FMU whenever at most one obstacle is present) against the per-stage substep it replaced and against an
independent integration.

* Against the per-stage path (each RK4 stage its own calls of the generated dynamics and contact, which the
  FMU still takes with two or more obstacles present): a second obstacle out of reach sends the same run
  down that path; every output agrees to 1e-12 over a run through free motion, the impact and the contact.
* Against scipy: one 1 ms step from a state pushed into the obstacle, ``solve_ivp`` (DOP853, rtol 1e-13) of
  the symbolic forward dynamics (CasADi from :mod:`symbolic`, not the generated C) with the contact torque
  recomputed by hand in numpy (tests/test_plant_fmu.py), to 1e-12 at a 1e-5 s substep (at 1e-3 s RK4's own
  error there is ~1e-9 rad: that step is checked against RK4 written out over the same right-hand side).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_plant_fmu import hand_contact

from codegen.robot_file import load_robot
from cosim.plant.build import build_all, fmu_path
from cosim.plant.fmu import PlantFMU
from cosim.scenario import load_scenario
from symbolic import PlanarArm
from symbolic.functions import build

pytestmark = pytest.mark.compiler

PAPER = load_scenario("paper").plant_parameters
THETA = np.array(load_robot("arm2r").vector())
STATE = ["q[1]", "q[2]", "dq[1]", "dq[2]"]
OUTPUTS = ["q_meas[1]", "q_meas[2]", *STATE, "tau_contact[1]", "tau_contact[2]", "contact.force", "energy"]
OUT_OF_REACH = {"obstacle[2].center_x": 10.0, "obstacle[2].center_y": 10.0, "obstacle[2].radius": 0.1,
                "obstacle[2].stiffness": 50.0}


@pytest.fixture(scope="module")
def fmu():
    build_all(robots=["arm2r"])
    return fmu_path("3.0", robot="arm2r")


def _run(path, parameters, torques, h=1e-3):
    with PlantFMU(path) as plant:
        plant.setup(parameters)
        plant.select(["tau[1]", "tau[2]"], OUTPUTS)
        rows = [plant.read()]
        for k, tau in enumerate(torques):
            plant.step(k * h, h, tau)
            rows.append(plant.read())
    return np.array(rows)


def test_fused_substep_equals_the_per_stage_substep_through_the_impact(fmu):
    """Constant torques that swing link 2 into the paper's circle (contact from about 0.5 s), 1.5 s."""
    torques = [(1.2, 0.25)] * 1500
    fused = _run(fmu, PAPER, torques)
    staged = _run(fmu, PAPER | OUT_OF_REACH, torques)
    assert fused[:, OUTPUTS.index("contact.force")].max() > 0.05  # it really pressed into the obstacle
    np.testing.assert_allclose(fused, staged, rtol=0, atol=1e-12)


def test_fused_substep_of_one_obstacle_against_solve_ivp(fmu):
    q0, dq0 = np.array([math.pi / 2, 0.5]), np.array([0.3, -0.2])
    obstacle = (0.4, 0.0, 0.2, 50.0, 0.7)
    tau = np.array([0.4, -0.1])
    params = PAPER | {"q_start[1]": q0[0], "q_start[2]": q0[1], "dq_start[1]": dq0[0], "dq_start[2]": dq0[1],
                      "obstacle[1].damping": obstacle[4], "encoder_resolution[1]": 0.0,
                      "encoder_resolution[2]": 0.0}
    arm = PlanarArm(2)
    ddq = ca.Function("ddq", [arm.q, arm.dq, arm.tau, arm.theta], [arm.forward_dynamics()])

    def rhs(_t, x):
        tau_c = sum(c[1] for c in hand_contact(x[:2], x[2:], obstacle))
        return np.concatenate([x[2:], np.array(ddq(x[:2], x[2:], tau + tau_c, THETA)).ravel()])

    assert sum(c[0] for c in hand_contact(q0, dq0, obstacle)) > 0.1  # in contact from the start
    x0 = np.array([*q0, *dq0])
    ref = solve_ivp(rhs, (0.0, 1e-3), x0, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    fine = _run(fmu, params | {"integration_step": 1e-5}, [tuple(tau)])[-1, 2:6]  # 100 fused substeps
    np.testing.assert_allclose(fine, ref, rtol=0, atol=1e-12)
    # at the default 1e-3 s substep (ddq ~ 1e3 rad/s^2 here, RK4's error ~ 1e-9 rad): one classical RK4
    # step of the same independent right-hand side, to rounding
    h = 1e-3
    k1 = rhs(0, x0)
    k2 = rhs(0, x0 + 0.5 * h * k1)
    k3 = rhs(0, x0 + 0.5 * h * k2)
    k4 = rhs(0, x0 + h * k3)
    coarse = _run(fmu, params, [tuple(tau)])[-1, 2:6]
    np.testing.assert_allclose(coarse, x0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=0, atol=1e-12)


def test_the_generated_rk4_is_classical_rk4_of_the_generated_dynamics_and_contact():
    """One substep of <robot>_rk4 against RK4 written out here over <robot>_plant_ddq and <robot>_contact."""
    model = {f.name().removeprefix("arm3r_"): f for f in build(load_robot("arm3r"))["model"]}
    theta = load_robot("arm3r").vector()
    friction, payload, obstacle, h = [0.02, 0.01, 0.03, 0.01, 0.0, 0.02, 0.05], 0.1, [0.3, -0.4, 0.15, 80.0, 0.5], 1e-3
    tau, x = np.array([0.5, -0.2, 0.1]), np.array([0.4, 0.6, -0.3, 0.2, -1.0, 0.5])

    def rate(s):
        tc = np.array(model["contact"](s[:3], s[3:], theta, obstacle)[0]).ravel()
        a = np.array(model["plant_ddq"](s[:3], s[3:], tau + tc, theta, friction, payload)).ravel()
        return np.concatenate([s[3:], a])

    k1 = rate(x)
    k2 = rate(x + 0.5 * h * k1)
    k3 = rate(x + 0.5 * h * k2)
    k4 = rate(x + h * k3)
    expected = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    got = np.array(model["rk4"](x, tau, theta, friction, payload, obstacle, h)).ravel()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)
    assert np.abs(np.array(model["contact"](x[:3], x[3:], theta, obstacle)[1])).max() > 0  # in contact
