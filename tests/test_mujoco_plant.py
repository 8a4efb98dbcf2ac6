"""The MuJoCo plant FMU against independent references: the native plant, Pinocchio, physics.

- The paper's arm: a free swing through the MuJoCo FMU equals one through the native plant FMU
  (the generated CasADi model) to 1e-5 rad, and the compiled MJCF's masses, centres of mass and
  inertias are the robot file's (read back with MuJoCo's Python bindings, no armature, no damping).
- The 7-joint panda: free motion from a random pose under tau = 0 equals scipy's ``solve_ivp``
  over Pinocchio's ``aba`` from the same URDF (1e-4 rad over 1 s); under tau = g(q) (Pinocchio's
  RNEA at rest) the arm holds still; a sphere against each of three links gives that link as
  ``contact.link`` and ``tau_contact = J_c^T F`` with Pinocchio's Jacobian of the contact point.
- A contact on the paper's arm: the static force is K_c times the depth (the solref mapping).
"""

from __future__ import annotations

import itertools
import zipfile

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import pinocchio_model
from scipy.integrate import solve_ivp

from codegen.robot_file import load_robot
from cosim.master import simulate
from cosim.plant import mujoco_build
from cosim.plant.build import build_fmu
from cosim.plant.fmu import PlantFMU
from cosim.plant.mjcf import LINK_RADIUS, compile_model, mjcf
from cosim.scenario import load_scenario
from cosim.summary import summarize

pytestmark = [pytest.mark.compiler]


@pytest.fixture(scope="session")
def mujoco_fmus():
    """MuJoCo FMUs (FMI 3.0 and 2.0) of arm2r and panda, built once (skipped when unchanged)."""
    return {(robot, version): mujoco_build.build_fmu(version, robot=robot)
            for robot in ("arm2r", "panda") for version in ("3.0", "2.0")}


def trajectory(path, parameters: dict, n: int, steps: int, h: float = 1e-3, tau=None) -> np.ndarray:
    """q after every step of ``h`` s (rows), from ``parameters``, under constant ``tau`` (default 0)."""
    tau = np.zeros(n) if tau is None else np.asarray(tau, float)
    with PlantFMU(path) as plant:
        plant.setup(parameters)
        plant.select([f"tau[{i}]" for i in range(1, n + 1)], [f"q[{i}]" for i in range(1, n + 1)])
        out = np.empty((steps, n))
        for k in range(steps):
            plant.step(k * h, h, tau)
            out[k] = plant.read()
    return out


def starts(q0, dq0=None) -> dict:
    dq0 = np.zeros(len(q0)) if dq0 is None else dq0
    return ({f"q_start[{i}]": float(v) for i, v in enumerate(q0, 1)}
            | {f"dq_start[{i}]": float(v) for i, v in enumerate(dq0, 1)})


# ---- the paper's arm ----------------------------------------------------------------------------

@pytest.mark.parametrize(("robot", "version", "q0"), [("arm2r", "3.0", (-0.5, 0.3)), ("arm2r", "2.0", (-0.5, 0.3)),
                                                     ("arm3r", "3.0", (-0.5, 0.3, 0.2))])
def test_free_swing_equals_the_native_plant(mujoco_fmus, robot, version, q0):
    """2 s from rest at q0, tau = 0 (the paper's arm: q0 = (-0.5, 0.3)): both plants to 1e-5 rad."""
    fmu = mujoco_fmus.get((robot, version)) or mujoco_build.build_fmu(version, robot=robot)
    n = len(q0)
    ours = trajectory(fmu, starts(q0), n, 2000)
    native = trajectory(build_fmu("3.0", robot=robot), starts(q0), n, 2000)
    assert np.ptp(native[:, 1]) > 0.5  # it does swing
    assert np.max(np.abs(ours - native)) < 1e-5


def test_arm2r_mjcf_has_the_robot_files_inertials():
    params, m = load_robot("arm2r"), compile_model("arm2r")
    for k, link in enumerate(params.links, 1):
        body = m.body(f"link{k}")
        assert body.mass[0] == link.m
        np.testing.assert_array_equal(body.ipos, [0.0, -link.h, 0.0])
        assert body.inertia[2] == link.I  # about z, the only axis planar motion turns about
    assert np.all(m.dof_armature == 0) and np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)
    np.testing.assert_array_equal(m.opt.gravity, [0.0, -params.g0, 0.0])
    assert not m.jnt_limited.any()


def test_panda_mjcf_keeps_the_urdf_inertias_and_joint_order():
    params, m = load_robot("panda"), compile_model("panda")
    assert [m.joint(i).name for i in range(m.njnt)] == [link.joint for link in params.links]
    for link in params.links:
        body = m.body(link.name)
        assert body.mass[0] == pytest.approx(link.mass, rel=1e-12)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, body.iquat)
        R = R.reshape(3, 3)
        full = R @ np.diag(body.inertia) @ R.T  # MuJoCo keeps the principal axes: the same tensor
        ixx, ixy, ixz, iyy, iyz, izz = link.inertia
        np.testing.assert_allclose(full, [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], atol=1e-12)
        np.testing.assert_allclose(body.ipos, link.com, atol=1e-12)
    assert np.all(m.dof_armature == 0) and np.all(m.dof_damping == 0)


def test_the_fmu_carries_the_mjcf_and_mujoco(mujoco_fmus):
    with zipfile.ZipFile(mujoco_fmus["panda", "3.0"]) as zf:
        names = set(zf.namelist())
        assert zf.read("resources/panda.xml").decode() == mjcf("panda")
    assert {"binaries/x86_64-linux/panda_mujoco.so", "binaries/x86_64-linux/libmujoco.so.4.1.0"} <= names


def test_arm2r_static_contact_force_is_stiffness_times_depth(mujoco_fmus):
    """Link 2 held 5.5 cm deep in the paper's circle (K_c 50 N/m): MuJoCo's force is K_c times the depth
    to 0.5 %, as the native plant's, at the same point on the link. The bound: mujoco.c's contact_solref
    gives K_c depth R / (A + R) with R / A = (1 - d) w / (d A) ~ 1 / (1e-4 * 20) here (A, the true
    inverse mass at link 2's outer part, is ~20 times invweight0), i.e. 0.2 % low."""
    q = (1.2, 0.0)
    circle = {"obstacle[1].center_x": 0.4, "obstacle[1].center_y": 0.0, "obstacle[1].radius": 0.2,
              "obstacle[1].stiffness": 50.0}
    names = ["contact.force", "contact.link", "contact.x", "contact.y", "tau_contact[1]", "tau_contact[2]"]
    got = {}
    for engine, path in (("mujoco", mujoco_fmus["arm2r", "3.0"]), ("native", build_fmu("3.0", robot="arm2r"))):
        with PlantFMU(path) as plant:
            plant.setup(starts(q) | circle)
            got[engine] = dict(zip(names, plant.get(names), strict=True))
    u = np.array([np.sin(q[0]), -np.cos(q[0])])  # link 2 continues link 1: the ray from the base
    depth = 0.2 - abs(u[0] * 0.0 - u[1] * 0.4) + LINK_RADIUS["planar"]  # circle's centre (0.4, 0) off the ray
    assert got["mujoco"]["contact.link"] == got["native"]["contact.link"] == 2
    assert got["mujoco"]["contact.force"] == pytest.approx(50.0 * depth, rel=5e-3)
    for name in names[2:]:
        assert got["mujoco"][name] == pytest.approx(got["native"][name], rel=2e-3, abs=2e-4)


# ---- the 7-joint arm against Pinocchio ------------------------------------------------------------

PANDA_Q0 = np.random.default_rng(7).uniform(-1.0, 1.0, 7)


def test_panda_free_motion_matches_pinocchio_aba(mujoco_fmus):
    model, data = pinocchio_model(load_robot("panda"))
    zero = np.zeros(7)

    def f(_, x):
        return np.concatenate([x[7:], pin.aba(model, data, x[:7], x[7:], zero)])

    ref = solve_ivp(f, (0.0, 1.0), np.concatenate([PANDA_Q0, zero]), rtol=1e-11, atol=1e-12,
                    t_eval=np.arange(1, 1001) * 1e-3)
    ours = trajectory(mujoco_fmus["panda", "3.0"], starts(PANDA_Q0), 7, 1000)
    assert np.max(np.abs(ours[-1] - PANDA_Q0)) > 0.3  # it falls
    assert np.max(np.abs(ours - ref.y[:7].T)) < 1e-4


def test_panda_holds_still_under_gravity_torque(mujoco_fmus):
    model, data = pinocchio_model(load_robot("panda"))
    g = pin.computeGeneralizedGravity(model, data, PANDA_Q0).copy()
    ours = trajectory(mujoco_fmus["panda", "2.0"], starts(PANDA_Q0), 7, 1000, tau=g)
    assert np.max(np.abs(g)) > 5  # a real load
    assert np.max(np.abs(ours - PANDA_Q0)) < 1e-8


def _segments(model, data, q, params):
    """World endpoints of each link's capsule axis: its joint and the next joint (or the tip)."""
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    frames = [link.name for link in params.links] + [params.tip]
    points = [data.oMf[model.getFrameId(name)].translation.copy() for name in frames]
    return list(itertools.pairwise(points))


def _distance(p, a, b):
    t = np.clip(np.dot(p - a, b - a) / max(np.dot(b - a, b - a), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t * (b - a)))


@pytest.mark.parametrize("link", [2, 4, 7])
def test_panda_contact_is_isolated_and_its_torque_is_the_pinocchio_jacobian(mujoco_fmus, link):
    """A sphere pressed 5 mm into link ``link``'s capsule, clear of the others: contact.link is that link
    and tau_contact is J_c^T n F with Pinocchio's Jacobian of the reported contact point, n from the
    sphere's centre to it. Both sides are exact rigid-body kinematics of one point and one force (no
    friction), so they agree to rounding (1e-9 relative). Held against gravity (tau = g(q)), the force is
    K_c depth to 1 %: the share A / (A + R) of mujoco.c's contact_solref is d A / w, seen up to 0.7 %
    (link 2, near the shoulder, whose true inverse mass A at the point is ~70 times invweight0 w)."""
    params = load_robot("panda")
    model, data = pinocchio_model(params)
    segments = _segments(model, data, PANDA_Q0, params)
    a, b = segments[link - 1]
    mid, axis = (a + b) / 2, (b - a) / np.linalg.norm(b - a)
    radius, depth, stiffness = 0.05, 0.005, 2000.0
    centre = None
    for angle in np.linspace(0, 2 * np.pi, 24, endpoint=False):  # a side of the link clear of the others
        side = np.cross(axis, [np.cos(angle), np.sin(angle), 0.3])
        c = mid + side / np.linalg.norm(side) * (radius + LINK_RADIUS["spatial"] - depth)
        if all(_distance(c, *s) > radius + LINK_RADIUS["spatial"] + 0.01 for j, s in enumerate(segments, 1)
               if j != link) and np.linalg.norm(c) > radius + 0.01:
            centre = c
            break
    assert centre is not None, f"no clear side of link {link}"
    obstacle = {"obstacle[1].center_x": centre[0], "obstacle[1].center_y": centre[1],
                "obstacle[1].center_z": centre[2], "obstacle[1].radius": radius,
                "obstacle[1].stiffness": stiffness}
    names = ["contact.link", "contact.force", "contact.x", "contact.y", "contact.z",
             *(f"tau_contact[{i}]" for i in range(1, 8))]
    g = pin.computeGeneralizedGravity(model, data, PANDA_Q0)
    with PlantFMU(mujoco_fmus["panda", "3.0"]) as plant:  # held against gravity: nothing else loads the contact
        plant.setup(starts(PANDA_Q0) | obstacle | {f"tau[{i}]": float(g[i - 1]) for i in range(1, 8)})
        got = dict(zip(names, plant.get(names), strict=True))
    assert got["contact.link"] == link
    assert got["contact.force"] == pytest.approx(stiffness * depth, rel=1e-2)
    point = np.array([got["contact.x"], got["contact.y"], got["contact.z"]])
    normal = (point - centre) / np.linalg.norm(point - centre)
    joint = model.frames[model.getFrameId(params.links[link - 1].name)].parentJoint
    pin.computeJointJacobians(model, data, PANDA_Q0)
    J = pin.getJointJacobian(model, data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    J_point = J[:3] - pin.skew(point - data.oMi[joint].translation) @ J[3:]  # the point on link's body
    expected = J_point.T @ (got["contact.force"] * normal)
    tau = np.array([got[f"tau_contact[{i}]"] for i in range(1, 8)])
    np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))


# ---- the friction and payload parameters (plant.friction_viscous, plant.friction_coulomb, plant.payload) --

def test_joint_damping_is_viscous_friction(mujoco_fmus):
    """friction_viscous[i] b_i (MuJoCo's joint damping): the swing equals Pinocchio's forward dynamics under
    tau = -b dq (solve_ivp)."""
    b = np.array([0.004, 0.002])  # N m s/rad
    model, data = pinocchio_model(load_robot("arm2r"))

    def f(_, x):
        return np.concatenate([x[2:], pin.aba(model, data, x[:2], x[2:], -b * x[2:])])

    q0 = np.array([-0.5, 0.3])
    ref = solve_ivp(f, (0.0, 2.0), np.concatenate([q0, [0.0, 0.0]]), rtol=1e-11, atol=1e-12,
                    t_eval=np.arange(1, 2001) * 1e-3)
    ours = trajectory(mujoco_fmus["arm2r", "3.0"], starts(q0) | {"friction_viscous[1]": b[0],
                                                                 "friction_viscous[2]": b[1]}, 2, 2000)
    free = trajectory(mujoco_fmus["arm2r", "3.0"], starts(q0), 2, 2000)
    assert np.max(np.abs(ours - free)) > 1e-2  # the damping matters
    assert np.max(np.abs(ours - ref.y[:2].T)) < 1e-5


def test_frictionloss_holds_the_arm_below_its_breakaway_torque(mujoco_fmus):
    """friction_coulomb[i] (Coulomb, N m; MuJoCo's frictionloss) above the gravity torque at q0: the arm stays
    (MuJoCo's friction is a soft constraint, so it creeps: less than 1 mrad in 1 s); without it the arm falls."""
    q0 = (0.6, 0.4)
    model, data = pinocchio_model(load_robot("arm2r"))
    g = pin.computeGeneralizedGravity(model, data, np.array(q0))
    held = trajectory(mujoco_fmus["arm2r", "2.0"], starts(q0) | {f"friction_coulomb[{i}]": 1.5 * abs(g[i - 1])
                                                                  for i in (1, 2)}, 2, 1000)
    free = trajectory(mujoco_fmus["arm2r", "2.0"], starts(q0), 2, 1000)
    assert np.max(np.abs(held - q0)) < 1e-3 < 0.1 < np.max(np.abs(free - q0))


def test_payload_is_a_point_mass_at_the_tip(mujoco_fmus):
    """payload p kg at the tip equals the native plant with link 2's m, h, I of the combined body."""
    p, link = 0.05, load_robot("arm2r").links[1]
    m2 = link.m + p
    h2 = (link.m * link.h + p * link.l) / m2
    I2 = link.I + link.m * (link.h - h2) ** 2 + p * (link.l - h2) ** 2
    q0 = starts((-0.5, 0.3))
    ours = trajectory(mujoco_fmus["arm2r", "3.0"], q0 | {"payload": p}, 2, 2000)
    native = trajectory(build_fmu("3.0", robot="arm2r"), q0 | {"m[2]": m2, "h[2]": h2, "I[2]": I2}, 2, 2000)
    unloaded = trajectory(mujoco_fmus["arm2r", "3.0"], q0, 2, 2000)
    assert np.max(np.abs(ours - unloaded)) > 1e-2
    assert np.max(np.abs(ours - native)) < 1e-5


# ---- the paper's experiment through the MuJoCo plant -------------------------------------------------

@pytest.mark.slow
@pytest.mark.cosim
def test_paper_run_through_mujoco_detects_isolates_and_holds_as_the_native_run(mujoco_fmus):
    """The paper's scenario through the master unchanged (what `cosim run paper --plant <arm2r MuJoCo FMU>`
    runs, without its files): detection within 10 ms of the native run's, link 2 isolated, the hybrid
    phase's mean force within 10 % of f_d (12 s of the 40: the switch is at ~3.1 s)."""
    scenario = load_scenario("paper")
    summaries = {}
    for engine, plant in (("native", None), ("mujoco", mujoco_fmus["arm2r", "3.0"])):
        data, _ = simulate(scenario, plant_path=plant, stop_time=12.0)
        summaries[engine] = summarize(data, scenario.robot, scenario.controller.v_threshold)
    native, ours = summaries["native"], summaries["mujoco"]
    assert abs(ours["t_detect"] - native["t_detect"]) < 0.01
    assert ours["isolated_link"] == ours["true_link"] == 2
    assert ours["hybrid"]["f_mean"] == pytest.approx(0.1, rel=0.1)


@pytest.mark.parametrize("shape", ["capsule", "box"])
def test_capsule_and_box_obstacles_push_the_link_as_a_spring(mujoco_fmus, shape):
    """The arm straight along +x (q = (pi/2, 0)); from above, a capsule's side (axis along z) or a box's
    edge (turned 45 degrees about z) presses 4 mm into link 2 at x = 0.4 m: one contact, force K_c depth
    to 0.5 % (as the sphere's), tau_contact the planar moments -x_c F and -(x_c - l_1) F."""
    depth, stiffness, link1 = 0.004, 100.0, load_robot("arm2r").links[0].l
    reach = 0.05 if shape == "capsule" else 0.05 * np.sqrt(2)  # centre to the lowest point
    obstacle = {"obstacle[1].shape": 1 if shape == "capsule" else 2, "obstacle[1].center_x": 0.4,
                "obstacle[1].center_y": reach + LINK_RADIUS["planar"] - depth, "obstacle[1].stiffness": stiffness}
    if shape == "capsule":
        obstacle |= {"obstacle[1].radius": 0.05, "obstacle[1].half_size_z": 0.1}
    else:
        obstacle |= {"obstacle[1].half_size_x": 0.05, "obstacle[1].half_size_y": 0.05,
                     "obstacle[1].half_size_z": 0.1, "obstacle[1].rotation_z": np.pi / 4}
    names = ["contact.link", "contact.force", "contact.x", "tau_contact[1]", "tau_contact[2]"]
    with PlantFMU(mujoco_fmus["arm2r", "3.0"]) as plant:
        plant.setup(starts((np.pi / 2, 0.0)) | obstacle)
        link, force, x, tau1, tau2 = plant.get(names)
    assert link == 2 and x == pytest.approx(0.4, abs=1e-6)
    assert force == pytest.approx(stiffness * depth, rel=5e-3)
    assert (tau1, tau2) == pytest.approx((-0.4 * force, -(0.4 - link1) * force), rel=1e-9)
