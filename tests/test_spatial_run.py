"""A spatial arm's run: scenario keys (engine, 3-D obstacles, contact point), the sphere placement, the
summary and figures of a spatial run, and -- where the MuJoCo plant FMU is built -- co-simulations.

The scenario checks go through ``cosim run`` (exit 2, one line naming the key and the file). The
summary and figures are checked on rows made from the derived kinematics with a known contact;
the placement of :mod:`cosim.strike` against an independent computation of the point's motion
(Pinocchio's frame placement). The co-simulations need ``make fmu ROBOT=<robot> ENGINE=mujoco`` and
skip, naming it, without.
"""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import pinocchio_model

from codegen.binding import structs
from codegen.build import library_path
from cosim.cli import main
from cosim.engines import plant_fmu
from cosim.figures import write_figures
from cosim.run_data import RunData
from cosim.scenario import SCENARIOS_DIR, from_mapping
from cosim.spatial_kinematics import chain_points, link_point
from cosim.strike import sphere_on_path
from cosim.summary import summarize

PANDA_CONTACT = SCENARIOS_DIR / "panda_contact.toml"
BASE = tomllib.loads(PANDA_CONTACT.read_text())
ROBOT = BASE["robot"]


@pytest.fixture(scope="module")
def scenario():
    if not library_path(ROBOT).exists():
        pytest.fail(f"{library_path(ROBOT)} not built (make codegen)")
    return from_mapping(BASE, str(PANDA_CONTACT))


def _write(tmp_path, data: dict) -> str:
    def toml(value):
        if isinstance(value, dict):
            return None
        return repr(value).replace("True", "true").replace("False", "false").replace("'", '"')

    lines = []

    def table(prefix, node):
        scalars = {k: v for k, v in node.items() if not isinstance(v, dict) and not (isinstance(v, list) and v and
                                                                                      isinstance(v[0], dict))}
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{k} = {toml(v)}" for k, v in scalars.items())
        for k, v in node.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{prefix}.{k}]]")
                    lines.extend(f"{a} = {toml(b)}" for a, b in item.items())

    table("", data)
    path = tmp_path / "s.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _edited(edit) -> dict:
    data = copy.deepcopy(BASE)
    edit(data)
    return data


@pytest.mark.parametrize(("edit", "key"), [
    (lambda d: d["plant"].update(engine="bullet"), "plant.engine"),
    (lambda d: d["plant"].pop("engine"), "plant.engine"),  # the default, native, models planar arms only
    (lambda d: d["plant"]["obstacles"][0].update(center=[0.3, 0.2]), "plant.obstacles[0].center"),
    (lambda d: d["controller"]["contact_point"].update(link=8), "controller.contact_point.link"),
    (lambda d: d["controller"].update(contact_model="tip"), "controller.contact_point"),
    (lambda d: d["controller"]["contact_point"].update(offset=[0.1, 0.2]), "controller.contact_point.offset"),
], ids=["unknown-engine", "native-engine-spatial-robot", "planar-centre", "link-beyond-chain", "point-without-model",
        "2d-offset"])
def test_bad_spatial_scenario_keys_exit_2_naming_key_and_file(tmp_path, capsys, scenario, edit, key):
    data = _edited(edit)
    data["robot"] = str(SCENARIOS_DIR.parent.parent / "codegen" / "robots" / f"{ROBOT}.toml")
    path = _write(tmp_path, data)
    assert main(["run", path, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and path in err[0], err
    assert not (tmp_path / "out").exists()


def test_planar_scenario_with_a_3d_centre_is_refused(tmp_path, capsys):
    paper = tomllib.loads((SCENARIOS_DIR / "paper.toml").read_text())
    paper["plant"]["obstacles"][0]["center"] = [0.4, 0.0, 0.1]
    paper["robot"] = str(SCENARIOS_DIR.parent.parent / "codegen" / "robots" / "arm2r.toml")
    path = _write(tmp_path, paper)
    assert main(["run", path, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "plant.obstacles[0].center" in err and "give 2" in err


def test_missing_mujoco_plant_names_its_make_target(tmp_path, capsys, monkeypatch):
    """The engine key picks the MuJoCo FMU of the scenario's robot; absent, the error says how to build it."""
    monkeypatch.setattr("cosim.plant.mujoco_build.ROOT", tmp_path)  # a checkout where it is not built
    paper = tomllib.loads((SCENARIOS_DIR / "paper.toml").read_text())
    paper["plant"]["engine"] = "mujoco"
    paper["robot"] = str(SCENARIOS_DIR.parent.parent / "codegen" / "robots" / "arm2r.toml")
    scenario = from_mapping(paper, "x.toml")
    assert scenario.engine == "mujoco"
    fmu = plant_fmu("arm2r", "mujoco")
    assert fmu.name == "arm2r_mujoco.fmu" and fmu != plant_fmu("arm2r") and not fmu.exists()
    path = _write(tmp_path, paper)
    assert main(["run", path, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "make fmu ROBOT=arm2r ENGINE=mujoco" in err, err


@pytest.mark.parametrize("link", [2, 4, 6])
def test_sphere_on_path_is_struck_by_the_chosen_point(scenario, link):
    """The sphere's surface passes through the link's surface point at the strike pose (Pinocchio's
    placement of the link frame, not ours), and the point moves into the sphere just after it."""
    robot = scenario.robot
    q_start, q_d = np.array(BASE["plant"]["q_start"]), np.array(BASE["controller"]["free_motion"]["q_d"])
    mid = 0.5 * np.array(structs(ROBOT).sizes.contact_point).reshape(robot.n, 3)[link - 1]
    radius, link_radius, fraction = 0.02, 0.04, 0.6
    try:
        strike = sphere_on_path(robot, q_start, q_d, link, mid, radius, fraction, link_radius)
    except ValueError as exc:
        assert link == 6 and "another link" in str(exc)  # the wrist stub sits between links 4/5 and 7
        return
    model, data = pinocchio_model(robot)
    frame = model.getFrameId(robot.link_names[link - 1])
    gaps = []
    for s in (fraction, fraction + 0.01):
        pin.framesForwardKinematics(model, data, q_start + s * (q_d - q_start))
        placement = data.oMf[frame]
        gaps.append(np.linalg.norm(placement.translation + placement.rotation @ strike.offset - strike.center) - radius)
    assert abs(gaps[0]) < 1e-9 and gaps[1] < -1e-4
    assert strike.clearance > 0


def _synthetic_run(scenario, link: int, offset) -> RunData:
    """Rows of a strike on ``link`` at ``offset``: the arm on its joint-space path, stopped by the contact."""
    n, Ts = scenario.robot.n, 1e-3
    t = np.arange(3001) * Ts
    data = RunData.allocate(t.size, n)
    data["t"][:] = t
    q_start, q_d = np.array(BASE["plant"]["q_start"]), np.array(scenario.controller.q_d)
    w = BASE["controller"]["free_motion"]["omega"]
    profile = np.minimum(1 - (1 + w * t) * np.exp(-w * t), 0.6)
    q = q_start + profile[:, None] * (q_d - q_start)
    data["state.q"][:] = data["state.q_meas"][:] = q
    contact = profile >= 0.6
    force = np.where(contact, 4.0, 0.0)
    data["contact.active"][:], data["contact.link"][:], data["contact.force"][:] = contact, contact * link, force
    point = link_point(scenario.robot, q, link, offset)
    data["contact.x"][:], data["contact.y"][:], data["contact.z"][:] = point.T
    r = np.zeros((t.size, n))
    r[:, :link] = force[:, None] * np.linspace(0.2, 0.1, link)
    data["residual.r"][:], data["residual.threshold"][:] = r, scenario.controller.threshold
    detected = np.cumsum(np.abs(r).max(axis=1) > scenario.controller.threshold) > 0
    data["command.mode"][:], data["command.detected_link"][:] = detected, detected * link
    data["estimate.link"][:], data["estimate.identifiable"][:] = detected * link, detected
    for name in ("distance", "force_normal", "force_tangential"):
        data[f"estimate.{name}"][:] = np.nan
    for axis, component in zip("xyz", (0.0, 3.0, -3.0), strict=True):  # ||F|| = 4.24 N against the true 4 N
        data[f"estimate.force_{axis}"][:] = np.where(detected, component, np.nan)
    return data


def test_spatial_summary_and_figures(scenario, tmp_path):
    """Summary figures from rows with a known strike: isolation, delay, ||F|| vs the normal force; the figures
    a spatial run has (no contour angle), Fig. 2 drawn from the derived chain."""
    offset = BASE["controller"]["contact_point"]["offset"]
    data = _synthetic_run(scenario, 4, offset)
    summary = summarize(data, scenario.robot, scenario.controller.v_threshold, 1.0, 50.0)
    assert summary["isolated_link"] == summary["true_link"] == 4
    assert summary["detection_delay"] == pytest.approx(0.0, abs=1.5e-3)
    estimate = summary["contact_estimate"]
    assert estimate["force_true"] == 4.0 and estimate["force_estimated"] == pytest.approx(np.hypot(3.0, 3.0))
    assert estimate["distance_error"] is None
    names = sorted(p.name for p in write_figures(data, summary, scenario.robot, scenario.obstacles, tmp_path))
    assert "fig8_contact_angle.png" not in names and {"fig2_stroboscopic.png", "fig7_normal_force.png"} <= set(names)
    ends = chain_points(scenario.robot, data["state.q"][[0, -1]])[:, -1]  # the tip moved between start and strike
    assert np.linalg.norm(ends[1] - ends[0]) > 0.05


# --- co-simulations against the MuJoCo plant ------------------------------------------------------

def _mujoco_fmu(robot: str):
    fmu = plant_fmu(robot, "mujoco")
    if not fmu.exists():
        pytest.fail(f"{fmu} not built: make fmu ROBOT={robot} ENGINE=mujoco")
    return fmu


#: Struck link -> (change of q_d from q_start or None for the scenario's own, strike fraction of the path,
#: sphere radius m, controller keys). Link 3 (the elbow offset) is struck by a sweep of joint 1, which
#: gives its own joint a moment arm; it needs a faster approach and a lower threshold to see r_3.
STRIKES = {
    2: (None, 0.85, 0.03, {}),
    3: ([-0.8, 0, 0, 0, 0, 0, 0], 0.7, 0.02, {"threshold": 0.2, "free_motion.omega": 4.0}),
    4: (None, 0.85, 0.03, {}),
}
#: The last link: its capsule is coaxial with its joint, so a frictionless contact's normal meets that axis.
LAST = (None, 0.85, 0.03, {})
LINK_RADIUS = 0.04  # m: the MuJoCo plant's link capsules (cosim.plant.mjcf)


def _strike_scenario(link: int):
    """panda_contact with the sphere placed on ``link`` by :func:`cosim.strike.sphere_on_path`, detection only
    (no hybrid switch, no release)."""
    change, fraction, radius, keys = STRIKES.get(link, LAST)
    data = copy.deepcopy(BASE)
    robot = from_mapping(BASE, str(PANDA_CONTACT)).robot
    q_start = np.array(data["plant"]["q_start"])
    if change is not None:
        data["controller"]["free_motion"]["q_d"] = (q_start + np.array(change)).tolist()
    middle = 0.5 * np.array(structs(ROBOT).sizes.contact_point).reshape(robot.n, 3)[link - 1]
    strike = sphere_on_path(robot, q_start, data["controller"]["free_motion"]["q_d"], link, middle, radius, fraction,
                            LINK_RADIUS)
    data["plant"]["obstacles"][0].update(center=strike.center.tolist(), radius=radius)
    data["controller"]["contact_point"] = {"link": link, "offset": strike.offset.tolist()}
    data["controller"]["switch"]["enabled"] = False
    # detection only: no release either (a strike that settles would otherwise be released and re-detected)
    data["controller"]["release"] = {"threshold": 1e-9}
    for key, value in keys.items():
        node = data["controller"]
        *path, last = key.split(".")
        for part in path:
            node = node[part]
        node[last] = value
    return from_mapping(data, str(PANDA_CONTACT))


@pytest.mark.cosim
@pytest.mark.parametrize("link", sorted(STRIKES))
def test_contact_on_three_links_is_detected_and_isolated(scenario, link):
    """The plant (MuJoCo, unknown to the controller) reports link ``link`` struck first; the compiled controller
    detects it within 0.1 s without a false alarm and eq. (8) names the same link; r beyond it stays at noise."""
    from cosim.master import simulate

    _mujoco_fmu(ROBOT)
    sc = _strike_scenario(link)
    data, _ = simulate(sc, stop_time=2.5)
    summary = summarize(data, sc.robot, sc.controller.v_threshold, None, min(sc.controller.K))
    active = data["contact.active"].astype(bool)
    assert active.any() and data["contact.link"][active][0] == link  # the chosen link is struck first
    assert summary["false_alarms"] == 0
    assert 0 <= summary["detection_delay"] < 0.1
    assert summary["isolated_link"] == link
    distal = np.abs(data["residual.r"][active][:, link:])
    assert distal.size == 0 or distal.max() < sc.controller.threshold


@pytest.mark.cosim
def test_contact_through_the_last_joint_axis_is_attributed_to_the_link_before(scenario):
    """Eq. (8)'s limit, measured: the plant's own J_c^T F has no component on the last joint (the normal of a
    frictionless contact on its coaxial capsule passes through the joint axis), so the residual cannot name
    the last link: it names the most distal joint on which the true contact torque exceeds the threshold (with
    the sphere across the flange from the struck point, joint 4: joint 6 gets only 0.13 N m)."""
    from cosim.master import simulate

    _mujoco_fmu(ROBOT)
    n = scenario.robot.n
    sc = _strike_scenario(n)
    data, _ = simulate(sc, stop_time=2.5)
    active = data["contact.active"].astype(bool)
    assert data["contact.link"][active][0] == n
    tau_c = np.abs(data["contact.tau_contact"][active])
    assert tau_c[:, n - 1].max() < 1e-9 * tau_c.max()
    summary = summarize(data, sc.robot, sc.controller.v_threshold, None, min(sc.controller.K))
    seen = [i + 1 for i in range(n) if tau_c[:, i].max() > sc.controller.threshold]
    assert summary["isolated_link"] == max(seen) < n


@pytest.mark.cosim
def test_paper_through_the_mujoco_plant_matches_the_native_run():
    """plant.engine = "mujoco" runs the paper's experiment against MuJoCo: detection within 10 ms of the native
    plant's, link 2 isolated, and the hybrid phase holds mean f within 10 % of f_d."""
    from cosim.master import simulate

    _mujoco_fmu("arm2r")
    paper = tomllib.loads((SCENARIOS_DIR / "paper.toml").read_text())
    paper["robot"] = str(SCENARIOS_DIR.parent.parent / "codegen" / "robots" / "arm2r.toml")
    runs = {}
    for engine in ("native", "mujoco"):
        paper["plant"]["engine"] = engine
        sc = from_mapping(paper, str(SCENARIOS_DIR / "paper.toml"))
        data, info = simulate(sc, stop_time=12.0)
        assert info.plant == str(plant_fmu("arm2r", engine))
        runs[engine] = summarize(data, sc.robot, sc.controller.v_threshold, None, min(sc.controller.K))
    native, mujoco = runs["native"], runs["mujoco"]
    assert abs(mujoco["t_detect"] - native["t_detect"]) <= 0.010
    assert mujoco["isolated_link"] == mujoco["true_link"] == 2
    hybrid = mujoco["hybrid"]
    assert hybrid is not None and abs(hybrid["f_mean"] - hybrid["f_d"]) <= 0.1 * hybrid["f_d"]
    assert hybrid["contact_lost_fraction"] == 0.0


def test_campaign_on_panda_contact_keys_the_mujoco_plant(tmp_path):
    """A campaign based on panda_contact (or on any scenario with plant.engine) checks and keys that engine's FMU."""
    from cosim.campaign.campaign_file import load_campaign
    from cosim.campaign.keys import campaign_key

    path = tmp_path / "c.toml"
    path.write_text(f'name = "c"\nbase = "{PANDA_CONTACT}"\nstop_time = 1.0\nrepeats = 1\n[cases.none]\n')
    key = campaign_key(load_campaign(path))
    assert key["builds"]["plant_fmu"] == str(plant_fmu(ROBOT, "mujoco"))


@pytest.mark.cosim
def test_spatial_log_has_3d_frames_at_pinocchios_placements(scenario, tmp_path):
    """A spatial run's log carries the Foxglove 3D topics; every logged world -> link<k> transform is the link
    frame Pinocchio places at the logged joint angles, and the true contact arrow is the plant's force."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap.reader import make_reader

    from cosim.foxglove_scene import ARROW_M_PER_N
    from cosim.mcap_log import read_run
    from cosim.run import run_scenario

    _mujoco_fmu(ROBOT)
    run_scenario(scenario, tmp_path / "run", stop_time=1.5)
    data, _ = read_run(tmp_path / "run" / "run.mcap")
    model, pdata = pinocchio_model(scenario.robot)
    checked, arrows = 0, 0
    with (tmp_path / "run" / "run.mcap").open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/tf/true", "/scene/contact"]):
            row = round(message.log_time * 1e-9 / scenario.sample_time)
            if channel.topic == "/scene/contact":
                scene = SceneUpdate()
                scene.ParseFromString(message.data)
                for arrow in scene.entities[0].arrows:
                    arrows += 1
                    length = arrow.shaft_length + arrow.head_length
                    assert length == pytest.approx(ARROW_M_PER_N * data["contact.force"][row], rel=1e-9)
                continue
            tf = FrameTransforms()
            tf.ParseFromString(message.data)
            pin.framesForwardKinematics(model, pdata, data["state.q"][row])
            for k, transform in enumerate(tf.transforms, start=1):
                placement = pdata.oMf[model.getFrameId(scenario.robot.link_names[k - 1])]
                t, r = transform.translation, transform.rotation
                np.testing.assert_allclose([t.x, t.y, t.z], placement.translation, atol=1e-9)
                quat = pin.Quaternion(placement.rotation)
                assert abs(abs(quat.x * r.x + quat.y * r.y + quat.z * r.z + quat.w * r.w) - 1) < 1e-9
            checked += 1
    assert checked == 76 and arrows > 0  # 50 Hz over 1.5 s, and the contact began at 1.12 s
