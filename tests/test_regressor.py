"""The regressor of symbolic.regressor against the symbolic loaded, frictional plant, and its base parameters."""

import casadi as ca
import numpy as np
import pytest

from codegen.robot_file import load_robot
from symbolic.friction import friction_torque, friction_vector
from symbolic.payload import LoadedPlanarArm
from symbolic.regressor import base_parameters, momentum_regressor, pi_of, random_states, regressor, stack

V_S = 0.01  # rad/s


def _plant_torque(robot, viscous, coulomb, payload):
    """tau = M ddq + c + g + tau_f of the loaded plant model (the FMU's), as a function of (q, dq, ddq)."""
    arm = LoadedPlanarArm(robot.n)
    ddq = ca.SX.sym("ddq", robot.n)
    tau = ca.mtimes(arm.M, ddq) + arm.c + arm.g + friction_torque(arm.dq, friction_vector(viscous, coulomb, V_S))
    tau = arm.bind(tau, theta=ca.DM(robot.vector()))
    return ca.Function("tau", [arm.q, arm.dq, ddq], [ca.substitute(tau, arm.payload, payload)])


@pytest.mark.parametrize("name", ["arm2r", "arm3r"])
def test_regressor_reproduces_the_loaded_plant_torque(name):
    robot = load_robot(name)
    rng = np.random.default_rng(1)
    viscous, coulomb, payload = rng.uniform(0, 0.01, robot.n), rng.uniform(0, 0.02, robot.n), 0.3 * robot.links[-1].m
    tau = _plant_torque(robot, viscous, coulomb, payload)
    Y = regressor(robot, V_S)
    pi = pi_of(robot, viscous, coulomb, payload)
    for state in random_states(robot.n, 20, rng):
        expected = np.array(tau(*state)).ravel()
        got = np.array(Y(*state)) @ pi
        assert np.max(np.abs(got - expected)) < 1e-12 * max(1.0, np.max(np.abs(expected)))


def test_base_parameters_of_the_two_link_arm_are_the_known_four_plus_friction():
    robot = load_robot("arm2r")
    base = base_parameters(regressor(robot, V_S), robot.n)
    assert len(base.columns) == 4 + 2 * robot.n  # m_1 never acts; m_2 only through link 1's first moment and inertia
    l1 = robot.links[0].l
    m, s, J = pi_of(robot).reshape(5, 2)[:3]
    expected = {s[1], s[0] + l1 * m[1], J[1], J[0] + l1**2 * m[1]}  # the closed form of a planar 2R arm
    assert {round(v, 12) for v in base.of(pi_of(robot))[:4]} == {round(v, 12) for v in expected}


@pytest.mark.parametrize("name", ["arm2r", "arm3r"])
def test_base_parameters_from_noise_free_data_equal_the_truth(name):
    robot = load_robot(name)
    rng = np.random.default_rng(2)
    Y = regressor(robot, V_S)
    base = base_parameters(Y, robot.n)
    truth = pi_of(robot, rng.uniform(0, 0.01, robot.n), rng.uniform(0, 0.02, robot.n), 0.2 * robot.links[-1].m)
    W = stack(Y, random_states(robot.n, 300, rng))
    estimate, *_ = np.linalg.lstsq(base.reduce(W), W @ truth, rcond=None)
    assert np.max(np.abs(estimate - base.of(truth)) / np.abs(base.of(truth)).clip(1e-3)) < 1e-8


def test_momentum_regressor_gives_eq3_and_eq4_with_friction():
    robot = load_robot("arm3r")
    rng = np.random.default_rng(3)
    viscous, coulomb, payload = rng.uniform(0, 0.01, 3), rng.uniform(0, 0.02, 3), 0.05
    arm = LoadedPlanarArm(3)
    exprs = [arm.p, arm.alpha + friction_torque(arm.dq, friction_vector(viscous, coulomb, V_S))]
    exprs = [ca.substitute(arm.bind(e, theta=ca.DM(robot.vector())), arm.payload, payload) for e in exprs]
    reference = ca.Function("ref", [arm.q, arm.dq], exprs)
    Y = momentum_regressor(robot, V_S)
    pi = pi_of(robot, viscous, coulomb, payload)
    for q, dq, _ in random_states(3, 20, rng):
        for got, expected in zip(Y(q, dq), reference(q, dq), strict=True):
            expected = np.array(expected).ravel()
            assert np.max(np.abs(np.array(got) @ pi - expected)) < 1e-12 * max(1.0, np.max(np.abs(expected)))
