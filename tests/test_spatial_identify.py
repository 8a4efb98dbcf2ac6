"""cosim identify on the 7-joint Panda (a URDF arm on the MuJoCo plant), and the plant's friction names.

References: Pinocchio's recursive Newton-Euler algorithm (``pin.rnea``, an independent
rigid-body library), the symbolic model the regressor is derived from, the plant's truth (its
URDF, friction and payload), and MuJoCo's own model of the FMU's variables. The co-simulated
identification takes about a minute and is marked slow.
"""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from codegen.robot_file import load_robot, read_toml
from cosim.cli import main
from cosim.identify.report import spatial_urdf
from cosim.identify.spatial import spatial_physical_set
from cosim.plant.mujoco_variables import variables
from cosim.scenario import ScenarioError, from_mapping, scenario_path
from symbolic.parameters import ParameterError
from symbolic.regressor import base_parameters, random_states, regressor, stack
from symbolic.spatial import SpatialArm
from symbolic.spatial_regressor import pseudo_inertia, spatial_pi_names, spatial_pi_of, spatial_robot_of
from tests.test_identify import _toml

ROUGH = read_toml(scenario_path("panda_rough"))
V_S = 0.01  # rad/s, the Coulomb smoothing of the model


@pytest.fixture(scope="module")
def panda():
    robot = load_robot("panda")
    Y = regressor(robot, V_S)
    return robot, Y, base_parameters(Y, robot.n, names=spatial_pi_names(robot.n))


def _perturbed(robot, rng):
    """The Panda with every link's mass, COM and inertia moved by up to 10 % (still physical), and friction."""
    links = tuple(type(k)(k.name, k.joint, k.mass * rng.uniform(0.9, 1.1),
                          tuple(np.array(k.com) * rng.uniform(0.9, 1.1)),
                          tuple(np.array(k.inertia) * rng.uniform(0.9, 1.1))) for k in robot.links)
    return type(robot)(**{**robot.__dict__, "links": links})


def _pinocchio(robot, payload: float, tip):
    """Pinocchio's model of ``robot``'s URDF with its link inertials replaced by ``robot``'s values and the payload."""
    model = pin.buildModelFromXML(robot.urdf)
    for k, link in enumerate(robot.links):
        j = model.getJointId(link.joint)
        xx, xy, xz, yy, yz, zz = link.inertia
        inertia = pin.Inertia(link.mass, np.array(link.com), np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]))
        if k == robot.n - 1:
            inertia = inertia + pin.Inertia(payload, np.asarray(tip), np.zeros((3, 3)))
        model.inertias[j] = inertia
    return model, model.createData()


def test_the_spatial_regressor_is_the_symbolic_torque_and_pinocchios_rnea(panda):
    """Y(q, dq, ddq) pi = M ddq + c + g + tau_f of the SpatialArm (theta of a perturbed arm) and, with a payload
    at the flange, = pin.rnea + tau_f, to 1e-10 of the torque, at random states: for a pi other than the one Y
    was derived at."""
    robot, Y, _ = panda
    rng = np.random.default_rng(3)
    plant = _perturbed(robot, rng)
    b, c, payload = rng.uniform(0, 0.5, 7), rng.uniform(0, 0.5, 7), 0.4
    arm = SpatialArm(robot)
    tip = np.array(arm.tip_offset()).ravel()
    model, data = _pinocchio(plant, payload, tip)
    ddq = ca.SX.sym("ddq", 7)
    symbolic = ca.Function("tau", [arm.q, arm.dq, ddq],
                           [arm.bind(ca.mtimes(arm.M, ddq) + arm.c + arm.g, theta=ca.DM(plant.vector()))])
    for q, dq, a in random_states(7, 5, rng):
        friction = b * dq + c * np.tanh(dq / V_S)
        Ya = np.array(Y(q, dq, a))
        ref = pin.rnea(model, data, q, dq, a) + friction
        scale = np.max(np.abs(ref))
        assert np.max(np.abs(Ya @ spatial_pi_of(plant, b, c, payload, tip) - ref)) < 1e-10 * scale
        own = np.array(symbolic(q, dq, a)).ravel() + friction
        assert np.max(np.abs(Ya @ spatial_pi_of(plant, b, c) - own)) < 1e-10 * scale


def test_the_panda_has_57_base_parameters_recovered_from_noise_free_data_to_1e_8(panda):
    """43 inertial combinations and the 14 friction coefficients; least squares on noise-free torques of other
    random states gives them to 1e-8 (relative)."""
    robot, Y, base = panda
    assert len(base.columns) == 57
    assert sum(1 for name in base.names if name.startswith(("b_", "c_"))) == 14
    rng = np.random.default_rng(7)
    pi = spatial_pi_of(_perturbed(robot, rng), rng.uniform(0, 0.5, 7), rng.uniform(0, 0.5, 7))
    W = stack(Y, random_states(7, 60, rng))
    beta, *_ = np.linalg.lstsq(base.reduce(W), W @ pi, rcond=None)
    truth = base.of(pi)
    assert np.max(np.abs(beta - truth) / np.maximum(np.abs(truth), 1e-3)) < 1e-8


def test_the_physical_set_is_consistent_and_reproduces_the_base_parameters(panda):
    """From base parameters of another (perturbed) Panda, the full set has every pseudo-inertia positive definite
    (so mass > 0, inertia about the COM positive definite, triangle inequality) and the same base projection."""
    robot, _, base = panda
    rng = np.random.default_rng(11)
    target = spatial_pi_of(_perturbed(robot, rng), np.full(7, 0.1), np.full(7, 0.2))
    prior = spatial_pi_of(robot)
    pi = spatial_physical_set(base, base.of(target), prior, robot.n)
    np.testing.assert_allclose(base.of(pi), base.of(target), rtol=1e-6, atol=1e-9)
    for k in range(robot.n):
        assert np.linalg.eigvalsh(pseudo_inertia(pi[10 * k:10 * (k + 1)]))[0] > 0
        link = spatial_robot_of(pi, robot, V_S).links[k]
        moments = np.linalg.eigvalsh(np.array(pseudo_inertia(pi[10 * k:10 * k + 10])[:3, :3]))
        assert link.mass > 0 and moments[0] > 0


def test_an_identified_urdf_with_a_negative_mass_is_refused_naming_field_and_file(tmp_path, capsys):
    """identified.urdf with link 3's mass < 0: load_robot names the field and the URDF; a scenario naming it
    through controller.robot exits 2."""
    robot = load_robot("panda")
    links = list(robot.links)
    links[2] = type(links[2])(**{**links[2].__dict__, "mass": -0.5})
    (tmp_path / "identified.urdf").write_text(spatial_urdf(type(robot)(**{**robot.__dict__, "links": tuple(links)})))
    (tmp_path / "identified.toml").write_text('name = "panda"\nurdf = "identified.urdf"\nroot = "panda_link0"\n'
                                              'tip = "panda_link8"\n')
    with pytest.raises(ParameterError, match=r"identified\.urdf: link panda_link3\.inertial\.mass must be >= 0"):
        load_robot(tmp_path / "identified.toml")
    raw = copy.deepcopy(ROUGH)
    raw["controller"]["robot"] = str(tmp_path / "identified.toml")
    with pytest.raises(ScenarioError, match=r"controller\.robot.*panda_link3\.inertial\.mass"):
        from_mapping(raw, "s.toml")
    path = tmp_path / "s.toml"
    path.write_text(_toml(raw))
    assert main(["run", str(path), "--out", str(tmp_path / "run")]) == 2
    assert "panda_link3.inertial.mass" in capsys.readouterr().err


def test_the_identified_urdf_round_trips_through_the_robot_file_loader(tmp_path):
    robot = load_robot("panda")
    pi = spatial_pi_of(robot, np.full(7, 0.1), np.full(7, 0.2))
    ident = spatial_robot_of(pi, robot, V_S)
    (tmp_path / "identified.urdf").write_text(spatial_urdf(ident))
    (tmp_path / "identified.toml").write_text(
        'name = "panda"\nurdf = "identified.urdf"\nroot = "panda_link0"\ntip = "panda_link8"\n'
        "[friction]\nviscous = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]\ncoulomb = [0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2]\n"
        "velocity = 0.01\n")
    back = load_robot(tmp_path / "identified.toml")
    np.testing.assert_allclose(spatial_pi_of(back, back.friction.viscous, back.friction.coulomb), pi, rtol=1e-12,
                               atol=1e-15)


def test_the_mujoco_plant_takes_the_native_friction_names():
    """One naming contract: the scenario's friction reaches the MuJoCo FMU as friction_viscous[i] /
    friction_coulomb[i], which are its variables (no damping[i] / frictionloss[i] any more)."""
    sc = from_mapping(ROUGH, "panda_rough.toml")
    names = {v.name for v in variables("panda")}
    for i in range(1, 8):
        assert sc.plant_parameters[f"friction_viscous[{i}]"] == ROUGH["plant"]["friction_viscous"][i - 1]
        assert sc.plant_parameters[f"friction_coulomb[{i}]"] == ROUGH["plant"]["friction_coulomb"][i - 1]
        assert {f"friction_viscous[{i}]", f"friction_coulomb[{i}]"} <= names
        assert f"damping[{i}]" not in names and f"frictionloss[{i}]" not in names


def test_the_clearance_thickness_is_the_capsule_radius_the_plant_collides_with():
    """The reaction measures' link thickness is the MuJoCo FMU's link_radius parameter, which is the radius of
    the capsules MuJoCo compiles from the FMU's MJCF; 0 (segments) on the native plant."""
    from cosim.plant.mjcf import compile_model
    from cosim.reaction_measures import link_thickness

    sc = from_mapping(ROUGH, "panda_rough.toml")
    model = compile_model("panda")
    capsules = [model.geom_size[model.geom(f"{name}_capsule").id][0] for name in sc.robot.link_names]
    assert link_thickness(sc) == pytest.approx(0.04) and np.allclose(capsules, link_thickness(sc), rtol=0, atol=0)
    assert link_thickness(from_mapping(read_toml(scenario_path("paper")), "paper.toml")) == 0.0


#: Measured with panda_rough's plant and a two-harmonic excitation optimised for 4 iterations: condition
#: number 432, 16 base parameters with a std under 1 % (largest error 0.36 %), friction within 4.7 %, the
#: validation torque within 0.038 N m on every joint.
WELL_DETERMINED, ERROR, FRICTION, TORQUE = 12, 0.01, 0.08, 0.06


@pytest.mark.slow
def test_a_cosimulated_mujoco_excitation_recovers_what_the_data_determine():
    """cosim identify on panda_rough (MuJoCo plant, 10 % mismatch, friction, payload) with a cheaper excitation
    (two harmonics, four optimiser iterations; ~2 min on a fresh cache): the base parameters whose least-squares
    std is under 1 % of their size are within ERROR of the truth, every friction coefficient within FRICTION,
    the validation torque within TORQUE N m on every joint and 3 % of its RMS on joints 2-6 (joints 1 and 7
    carry little torque, and joint 7's is mostly MuJoCo's dry friction at reversals, which the smooth model
    misses). An unoptimised excitation is refused as singular (condition number 3.7e4, measured)."""
    from cosim.identify.procedure import identify

    raw = copy.deepcopy(ROUGH)
    raw["identify"].update(iterations=4, harmonics=2)
    ident = identify(from_mapping(raw, "panda_rough.toml"))
    truth = ident.base.of(ident.truth)
    error = np.abs(ident.fit.beta - truth) / np.abs(truth)
    friction = np.array([name.startswith(("b_", "c_")) for name in ident.base.names])
    well = (ident.fit.std < 0.01 * np.abs(truth)) & ~friction
    names = np.array(ident.base.names)
    assert np.count_nonzero(well) >= WELL_DETERMINED
    assert np.max(error[well]) < ERROR, dict(zip(names[well], error[well], strict=True))
    assert np.max(error[friction]) < FRICTION, dict(zip(names[friction], error[friction], strict=True))
    rms = np.sqrt(np.mean(ident.validation_samples.tau.reshape(-1, 7) ** 2, axis=0))
    assert np.all(ident.validation_error < TORQUE), ident.validation_error
    assert np.all(ident.validation_error[1:6] < 0.03 * rms[1:6]), ident.validation_error / rms
