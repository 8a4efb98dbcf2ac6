"""cosim identify and the robust detector: errors that name their cause, the identified plant, the thresholds.

References: the plant's own truth (its robot file, friction and payload, folded into base
parameters by :func:`symbolic.regressor.pi_of`), the generated laws, and co-simulations.
The identifications themselves take ~20-40 s each and are marked slow.
"""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pytest

from codegen.binding import Controller, ControllerError
from codegen.robot_file import load_robot, read_toml
from cosim.cli import main
from cosim.identify.estimate import ConsistencyError, physical_set
from cosim.identify.excitation import ExcitationError, Limits, random_excitation
from cosim.identify.experiment import Record
from cosim.identify.procedure import RegressorError, _check_limits, identify
from cosim.master import simulate
from cosim.scenario import ScenarioError, from_mapping, scenario_path
from symbolic.functions import build
from symbolic.regressor import base_parameters, pi_of, regressor

PAPER = read_toml(scenario_path("paper"))
#: a plant off from the controller's model: the controller's masses and inertias 10 % too large, and the
#: plant has joint friction and a payload at the tip
ROUGH_PLANT = {"friction_viscous": [0.008, 0.005], "friction_coulomb": [0.015, 0.01], "payload": 0.012}


def _rough(**controller) -> dict:
    raw = copy.deepcopy(PAPER)
    raw["plant"].update(ROUGH_PLANT)
    raw["controller"].update({"mass_scale": 1.1, "inertia_scale": 1.1} | controller)
    return raw


def test_a_robot_file_with_a_negative_mass_is_refused_naming_the_field(tmp_path):
    bad = tmp_path / "identified.toml"
    bad.write_text('name = "arm2r"\n[[links]]\nm = -0.1\nl = 0.1492\nI = 0.0015\nh = 0.1\n'
                   '[[links]]\nm = 0.07\nl = 0.381\nI = 2e-4\nh = 0.08\n')
    with pytest.raises(ScenarioError, match=r"controller\.robot.*links\[1\]\.m must be > 0"):
        from_mapping(_rough(robot=str(bad)), "s.toml")


def test_identified_parameters_without_a_physical_robot_are_refused():
    robot = load_robot("arm2r")
    base = base_parameters(regressor(robot, 0.01), robot.n)
    beta = base.of(pi_of(robot))
    beta[list(base.names).index("J_2")] = -1e-4  # an inertia about joint 2 below zero: no mass can give it
    with pytest.raises(ConsistencyError, match="no physically consistent robot"):
        physical_set(base, beta, pi_of(robot), [k.l for k in robot.links])


def test_the_physical_set_reproduces_the_base_parameters_it_is_given():
    robot = load_robot("arm2r")
    base = base_parameters(regressor(robot, 0.01), robot.n)
    truth = pi_of(robot, [0.01, 0.005], [0.02, 0.01], 0.0146)
    pi = physical_set(base, base.of(truth), pi_of(robot.scaled(0.9, 0.9)), [k.l for k in robot.links])
    assert np.max(np.abs(base.of(pi) - base.of(truth)) / np.abs(base.of(truth))) < 1e-6


def test_an_excitation_that_cannot_keep_the_torque_limit_exits_2_naming_it(tmp_path, capsys):
    raw = _rough()
    raw["plant"]["q_start"] = [1.2, 0.0]  # the arm held out: gravity alone needs ~0.3 N m on joint 1
    raw["plant"]["obstacles"] = []
    raw["identify"] = {"torque_limit": 0.1}
    path = tmp_path / "held.toml"
    path.write_text(_toml(raw))
    assert main(["identify", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "torque limits" in err and "identify.torque_limit" in err
    assert not (tmp_path / "out").exists()


def test_an_excitation_run_that_leaves_the_joint_window_is_refused():
    t = np.arange(100) * 1e-3
    q = np.column_stack([np.linspace(0, 0.6, 100), np.zeros(100)])
    record = Record(t, q, np.zeros_like(q), q, np.zeros_like(q))
    with pytest.raises(ExcitationError, match=r"left joint 1's position limits \[-0\.5, 0\.5\]"):
        _check_limits(record, Limits(np.full(2, -0.5), np.full(2, 0.5), 2.0, 10.0))


@pytest.mark.cosim
def test_too_short_an_excitation_is_a_singular_regressor():
    raw = _rough()
    raw["identify"] = {"duration": 1.3, "validation_duration": 1.3}
    scenario = from_mapping(raw, "short.toml")
    robot = scenario.robot
    limits = Limits(np.full(2, -1.5), np.full(2, 1.5), 2.0, 10.0)
    excitation = random_excitation(regressor(robot, 0.01), pi_of(robot), limits, 5, 2 * np.pi * 0.1, seed=0)
    with pytest.raises(RegressorError, match=r"singular regressor.*identify\.duration = 1\.3 s is too short"):
        identify(scenario, excitation)


def test_the_dynamic_threshold_law_never_falls_below_theta0():
    robot = load_robot("arm3r")
    groups = build(robot)
    law = next(f for f in groups["laws"] if f.name() == "arm3r_threshold")
    gravity = next(f for f in groups["dynamics"] if f.name().endswith("_gravity"))
    rng = np.random.default_rng(4)
    theta0 = np.array([0.02, 0.03, 0.01])
    for _ in range(200):
        q, v, tau = rng.uniform(-3, 3, 3), rng.uniform(-0.3, 0.3, 3) * rng.choice([1, 20], 3), rng.uniform(-5, 5, 3)
        a, b = rng.uniform(0, 0.1, 3), rng.uniform(0, 1, 3)
        stick, v_w = rng.uniform(0, 0.05, 3), rng.uniform(0.01, 1, 3)
        thr = np.array(law(q, v, tau, robot.vector(), theta0, a, b, stick, v_w)).ravel()
        assert np.all(thr >= theta0)
        g = np.array(gravity(q)).ravel()
        standstill = stick * np.maximum(0.0, 1.0 - np.abs(v) / v_w)
        assert thr == pytest.approx(theta0 + standstill + a * np.abs(v) + b * np.abs(tau - g), rel=1e-12)


def test_the_standstill_term_is_its_full_height_at_rest_half_at_half_its_width_and_nothing_beyond():
    robot = load_robot("arm2r")
    law = next(f for f in build(robot)["laws"] if f.name() == "arm2r_threshold")
    theta0, stick, v_w, zero = np.array([0.02, 0.03]), np.array([0.01, 0.004]), np.array([0.1, 0.05]), np.zeros(2)
    for v, expected in (([0.0, 0.0], [0.03, 0.034]), ([-0.05, 0.025], [0.025, 0.032]), ([0.1, -0.2], [0.02, 0.03])):
        thr = np.array(law([0.3, -0.2], v, zero, robot.vector(), theta0, zero, zero, stick, v_w)).ravel()
        assert thr == pytest.approx(expected, abs=1e-15)


@pytest.mark.cosim
def test_the_step_reports_dynamic_thresholds_never_below_theta0_and_the_contact_level():
    raw = _rough(threshold_mode="dynamic", threshold_velocity=[0.01, 0.005], threshold_torque=[0.5, 0.2],
                 threshold_stick=[0.01, 0.01], threshold_stick_velocity=[0.1, 0.1], contact_fraction=0.5)
    raw["stop_time"] = 2.0
    data, _ = simulate(from_mapping(raw, "dyn.toml"))
    thr = data["residual.threshold"]
    assert np.all(thr >= 0.02) and np.max(thr) > 0.03  # it grows with the motion and never falls below theta_0
    out = Controller(from_mapping(raw, "dyn.toml").controller)
    out.step(0.0, [0.0, 0.0])
    assert list(out.output.threshold) == pytest.approx([0.03, 0.03], abs=1e-15)  # at rest: theta_0 + D


def test_a_standstill_term_without_a_positive_width_is_refused():
    config = from_mapping(_rough(), "f.toml").controller
    config.threshold_stick, config.threshold_stick_velocity = [0.01, 0.01], [0.1, 0.0]
    with pytest.raises(ControllerError, match="threshold_stick_velocity"):
        Controller(config)


def test_a_controller_friction_without_smoothing_velocity_is_refused():
    config = from_mapping(_rough(), "f.toml").controller
    config.friction = [0.01, 0.01, 0.02, 0.02, 0.0]
    with pytest.raises(ControllerError, match="friction needs v_s > 0"):
        Controller(config)


@pytest.mark.slow
@pytest.mark.cosim
def test_identification_of_a_mismatched_plant_with_friction_and_payload():
    ident = identify(from_mapping(_rough(), "rough.toml"))
    truth = ident.base.of(ident.truth)
    error = np.abs(ident.fit.beta - truth) / np.abs(truth)
    inertial = [i for i, name in enumerate(ident.base.names) if name[0] in "mJ"]
    friction = [i for i, name in enumerate(ident.base.names) if name[0] in "bc"]
    # quantised encoders (pi/4096, pi/2048 rad): the inertial base parameters within 2 %, friction within 10 %
    assert np.max(error[inertial]) < 0.02
    assert np.max(error[friction]) < 0.10
    # masses alone are not determined by joint torques (m_1 never acts, m_2 only with link 1): the full set
    # reproduces the base parameters and stays physical; the payload shows in link 2's first moment
    assert np.all(ident.identified[:2] > 0)
    assert np.abs(ident.base.of(ident.identified)[inertial] - ident.fit.beta[inertial]).max() < 1e-6 * np.abs(
        ident.fit.beta[inertial]).max()
    rms = np.sqrt(np.mean(ident.validation_samples.tau.reshape(-1, 2) ** 2, axis=0))
    assert np.all(ident.validation_error < 0.05 * rms)  # a trajectory the fit never saw


@pytest.mark.slow
@pytest.mark.cosim
def test_a_rough_plant_false_alarms_with_the_nominal_model_not_with_the_identified_one(tmp_path):
    ident_dir = tmp_path / "id"
    assert main(["identify", _write(tmp_path / "rough.toml", _rough()), "--out", str(ident_dir)]) == 0
    runs = {}
    for name, controller in (("nominal", {}), ("identified", {"robot": str(ident_dir / "identified.toml"),
                                                              "mass_scale": 1.0, "inertia_scale": 1.0})):
        raw = _rough(**controller)
        raw["stop_time"] = 3.0
        data, _ = simulate(from_mapping(raw, f"{name}.toml"))
        runs[name] = data
    from cosim.summary import summarize

    robot = load_robot("arm2r")
    nominal, identified = (summarize(runs[k], robot, 0.015) for k in ("nominal", "identified"))
    assert nominal["false_alarms"] > 0
    assert identified["false_alarms"] == 0
    assert identified["t_detect"] is not None and identified["detection_delay"] < 0.1
    assert identified["isolated_link"] == 2


def _write(path, raw) -> str:
    path.write_text(_toml(raw))
    return str(path)


def _toml(raw: dict) -> str:
    """A scenario mapping as TOML (tables of scalars, lists and one array of obstacle tables)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines, tables = [], []

    def walk(prefix, table):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) and not (
            isinstance(v, list) and v and isinstance(v[0], dict))}
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{k} = {value(v)}" for k, v in scalars.items())
        for k, v in table.items():
            if isinstance(v, list) and v and isinstance(v[0], dict):
                tables.append((f"{prefix}.{k}" if prefix else k, v))
            elif isinstance(v, dict):
                walk(f"{prefix}.{k}" if prefix else k, v)

    walk("", raw)
    for name, items in tables:
        for item in items:
            lines.append(f"[[{name}]]")
            lines.extend(f"{k} = {value(v)}" for k, v in item.items())
    return "\n".join(lines) + "\n"


def test_the_casadi_friction_law_is_the_plants():
    fn = next(f for f in build(load_robot("arm2r"))["laws"] if f.name() == "arm2r_friction")
    assert float(fn([0.5, -0.02], [0.01, 0.005, 0.02, 0.01, 0.01])[0]) == pytest.approx(
        0.01 * 0.5 + 0.02 * np.tanh(50.0), rel=1e-14)
    assert isinstance(fn, ca.Function)
