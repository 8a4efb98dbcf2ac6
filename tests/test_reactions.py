"""The reactions to a detected collision in co-simulation: each strategy against a bound derived here.

Every run is the paper's arm (Sect. V) with one obstacle, the real plant FMU and the compiled
controller library. The bounds come from the physics of the contact (a spring of stiffness
``K_c`` against the arm's effective mass along the contact normal, from Pinocchio's mass
matrix) and from the computed-torque error dynamics, never from a run of the strategy itself;
each test also runs a strategy that must break its bound (``none`` keeps pushing), so the bound
can fail.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import pinocchio_model

from codegen.binding import Controller, ControllerError
from codegen.robot_file import read_toml
from cosim.cli import main
from cosim.master import simulate
from cosim.reaction_measures import clearance, reaction_summary
from cosim.scenario import ScenarioError, from_mapping, scenario_path
from cosim.summary import joint_positions

#: The link-1 case of cosim/campaigns/reactions.toml: a damped circle near the base.
LINK1_OBSTACLE = {"center": [0.085, -0.05], "radius": 0.03, "stiffness": 300.0, "damping": 1.0}


def _scenario(reaction: str, stop_time: float, obstacle: dict | None = None, omega: float | None = None, **tables):
    data = read_toml(scenario_path("paper"))
    data["stop_time"] = stop_time
    if obstacle is not None:
        data["plant"]["obstacles"] = [obstacle]
    c = data["controller"]
    c["reaction"] = reaction
    if omega is not None:
        c["free_motion"]["omega"] = omega
    c.update(tables)
    return from_mapping(data)


def _run(scenario):
    data, _ = simulate(scenario)
    return data, reaction_summary(data, scenario)


def _effective_mass(robot, q, link: int, point, center) -> float:
    """Mass (kg) the contact normal sees: 1 / (n^T J M^-1 J^T n) at the contact point ``point`` (m) on
    ``link``, the normal n pointing from the obstacle's ``center`` to it (Pinocchio's mass matrix)."""
    model, pdata = pinocchio_model(robot)
    M = pin.crba(model, pdata, np.asarray(q, float))
    M = np.triu(M) + np.triu(M, 1).T
    joints = joint_positions(robot, q)[0]
    J = np.zeros((2, robot.n))
    for i in range(link):  # planar revolute joint i moves the point along z x (p - joint_i)
        rel = point - joints[i]
        J[:, i] = [-rel[1], rel[0]]
    n = (point - np.asarray(center, float)) / np.linalg.norm(point - np.asarray(center, float))
    return float(1.0 / (n @ J @ np.linalg.solve(M, J.T) @ n))


def _contact_end_after(data, t0: float) -> float:
    """First time at or after ``t0`` (s) from which the plant reports no contact to the end (inf: never)."""
    t, active = data["t"], data["contact.active"].astype(bool)
    last = np.flatnonzero(active)
    if last.size and last[-1] + 1 >= t.size:
        return math.inf
    return max(t0, float(t[last[-1] + 1])) if last.size else t0


def test_stop_comes_to_rest_with_the_force_bounded_by_detection_plus_the_stopping_transient():
    """``stop`` holds q_d := q_hat(t_detect) by computed torque with gravity compensated: from the
    detection on, the controller's spring is centred where the arm is (to an encoder count) and its
    damper only takes energy out, so the obstacle's spring can store at most the arm's kinetic energy
    at the detection, T = dq^T M dq / 2 (Pinocchio's M): the penetration grows by at most
    sqrt(2 T / K_c), the spring force by sqrt(2 T K_c), and the normal speed stays under
    sqrt(2 T / m) (m: the effective mass along the normal), so
    F <= F(t_detect) + sqrt(2 T K_c) + D_c sqrt(2 T / m).
    The stopping transient is real (the force rises after the detection) and the arm then rests out
    of contact, while ``none`` is still pressing on the obstacle at the end."""
    sc = _scenario("stop", 3.0, LINK1_OBSTACLE, 6.5)
    data, m = _run(sc)
    k = int(np.flatnonzero(data["command.mode"] >= 1)[0])
    model, pdata = pinocchio_model(sc.robot)
    M = pin.crba(model, pdata, data["state.q"][k])
    dq = data["state.dq"][k]
    T = 0.5 * dq @ (np.triu(M) + np.triu(M, 1).T) @ dq
    point = np.array([data["contact.x"][k], data["contact.y"][k]])
    mass = _effective_mass(sc.robot, data["state.q"][k], int(data["contact.link"][k]), point,
                           LINK1_OBSTACLE["center"])
    K_c, D_c = LINK1_OBSTACLE["stiffness"], LINK1_OBSTACLE["damping"]
    bound = m["force_at_detection"] + math.sqrt(2 * T * K_c) + D_c * math.sqrt(2 * T / mass)
    assert m["force_at_detection"] < m["peak_force_after_detection"] <= bound, (m, bound)
    assert m["time_to_rest"] is not None and np.linalg.norm(data["state.dq"][-1]) < sc.controller.v_threshold
    assert not data["contact.active"][-1]
    pushing, _ = _run(_scenario("none", 3.0, LINK1_OBSTACLE, 6.5))
    assert pushing["contact.active"][-1] and pushing["contact.force"][-1] > 0.1


@pytest.mark.parametrize("reaction, K_R", [("reflex", 1.0), ("admittance", 5.0)])
def test_reflex_and_admittance_end_the_contact_within_the_time_derived_from_K_R(reaction, K_R):
    """Along the contact normal the arm is a mass m (Pinocchio, at the detection) on the obstacle's
    spring K_c. ``reflex`` (tau = g + K_R r, r ~ tau_c) takes away the computed torque's push and adds
    K_R times the contact torque: the restoring stiffness is (1 + K_R) K_c, and a mass on a spring
    leaves it within half a period, pi sqrt(m / ((1 + K_R) K_c)), from any state. ``admittance`` moves
    its reference away at K_R r and computed torque tracks it, pulling out of the obstacle: at worst
    (K_R -> 0, the reference held) the contact's own half period pi sqrt(m / K_c). The residual
    reaches the contact torque with a lag of about one time constant 1/K of eq. (7), added to both.
    ``none`` keeps pressing and must not end the contact in that time."""
    obstacle = dict(read_toml(scenario_path("paper"))["plant"]["obstacles"][0])
    sc = _scenario(reaction, 2.0, None, **{reaction: {"K_R": [K_R, K_R]}})
    data, m = _run(sc)
    k = int(np.flatnonzero(data["command.mode"] >= 1)[0])
    link = int(data["contact.link"][k])
    point = np.array([data["contact.x"][k], data["contact.y"][k]])
    mass = _effective_mass(sc.robot, data["state.q"][k], link, point, obstacle["center"])
    stiffness = obstacle["stiffness"] * ((1.0 + K_R) if reaction == "reflex" else 1.0)
    allowed = math.pi * math.sqrt(mass / stiffness) + 1.0 / min(sc.controller.K)
    assert _contact_end_after(data, m["t_detect"]) - m["t_detect"] <= allowed, (mass, allowed)
    none, _ = _run(_scenario("none", 2.0))
    assert _contact_end_after(none, m["t_detect"]) - m["t_detect"] > allowed


def test_retract_moves_back_along_the_path_by_the_commanded_time():
    """``retract`` with time T ends, once computed torque has settled, where the arm was T before the
    detection (the plant's true position then), within two encoder counts; the clearance to the
    obstacle is then that position's, so the arm has moved away by their difference."""
    T = 0.25
    sc = _scenario("retract", 5.0, retract={"time": T})
    data, m = _run(sc)
    t = data["t"]
    k_back = int(np.argmin(np.abs(t - (m["t_detect"] - T))))
    target = data["state.q"][k_back]
    quantum = np.asarray(read_toml(scenario_path("paper"))["plant"]["encoder_resolution"])
    assert np.all(np.abs(data["state.q"][-1] - target) <= 2 * quantum), (data["state.q"][-1], target)
    gaps = clearance(sc.robot, np.vstack([data["state.q"][-1], target]), sc.obstacles, np.array([t[-1]] * 2))
    assert gaps[0] == pytest.approx(gaps[1], abs=2e-3) and m["moved_away"] > 0.02


@pytest.mark.parametrize("after, reaches", [("resume", True), ("hold", False)])
def test_after_the_release_resume_reaches_the_target_and_hold_stays(after, reaches):
    """An obstacle that vanishes at 1.5 s (``t_end``): ``stop`` then ``resume`` reaches the task target
    q_d = (pi/2, 0) within five encoder counts by the end; ``hold`` stays where the contact ended."""
    obstacle = dict(read_toml(scenario_path("paper"))["plant"]["obstacles"][0], t_end=1.5, damping=0.5)
    sc = _scenario("stop", 8.0, obstacle, after_release=after)
    data, m = _run(sc)
    assert m["t_release"] is not None
    error = np.abs(data["state.q"][-1] - np.array(sc.controller.q_d))
    quantum = np.asarray(read_toml(scenario_path("paper"))["plant"]["encoder_resolution"])
    assert np.all(error <= 5 * quantum) == reaches, error


def test_a_contact_below_the_collision_level_starts_no_reaction():
    """A feather-light obstacle (K_c = 0.5 N/m) touches link 2 but the residual stays under the
    collision threshold: no reaction starts, and ``stop`` commands exactly what ``none`` does."""
    obstacle = dict(read_toml(scenario_path("paper"))["plant"]["obstacles"][0], stiffness=0.5)
    light, _ = _run(_scenario("stop", 3.0, obstacle))
    plain, _ = _run(_scenario("none", 3.0, obstacle))
    assert light["contact.active"].any() and np.all(light["command.mode"] == 0)
    assert np.array_equal(light["command.tau"], plain["command.tau"])


def test_explicit_hybrid_is_the_paper_default_bit_for_bit():
    """``controller.reaction = "hybrid"`` is what the paper's scenario runs without the key."""
    data = read_toml(scenario_path("paper"))
    default, _ = simulate(from_mapping(data), stop_time=4.0)
    data["controller"]["reaction"] = "hybrid"
    explicit, _ = simulate(from_mapping(data), stop_time=4.0)
    assert np.any(default["command.mode"] == 2)
    assert np.array_equal(default["command.tau"], explicit["command.tau"])


def _with_controller_keys(text: str, edit: dict) -> str:
    """The scenario TOML ``text`` with ``edit``'s values under [controller] and its tables after it."""
    values = "".join(f"{k} = {json.dumps(v)}\n" for k, v in edit.items() if not isinstance(v, dict))
    tables = "".join(f"\n[controller.{k}]\n" + "".join(f"{a} = {json.dumps(b)}\n" for a, b in v.items())
                     for k, v in edit.items() if isinstance(v, dict))
    return text.replace("[controller]\n", "[controller]\n" + values, 1) + tables


@pytest.mark.parametrize("edit, key", [
    ({"reaction": "reflex", "reflex": {"K_R": [-1.0, 1.0]}}, "controller.reflex.K_R[0]"),
    ({"reaction": "retract", "retract": {"time": 0.0}}, "controller.retract.time"),
    ({"reaction": "retract"}, "controller.retract"),
    ({"reaction": "admittance", "admittance": {"K_R": [1.0]}}, "controller.admittance.K_R"),
    ({"reaction": "stop", "release": {"threshold": 0.5}}, "controller.release.threshold"),
    ({"reaction": "sideways"}, "controller.reaction"),
])
def test_bad_reaction_parameters_name_the_key_and_exit_2(tmp_path, capsys, edit, key):
    data = read_toml(scenario_path("paper"))
    data["controller"].update(edit)
    with pytest.raises(ScenarioError) as err:
        from_mapping(data, "bad.toml")
    assert key in str(err.value) and "bad.toml" in str(err.value)
    path = tmp_path / "bad.toml"
    path.write_text(_with_controller_keys(scenario_path("paper").read_text(), edit))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert key in capsys.readouterr().err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("field, value, text", [
    ("K_R", [-0.5, 0.0], "reaction.K_R must be >= 0"),
    ("retract_time", 0.0, "reaction.retract_time must be > 0"),
    ("release_threshold", 1.0, "reaction.release_threshold must be > 0 and <= the lowest threshold"),
])
def test_the_library_refuses_bad_reaction_parameters(field, value, text):
    """The C layer checks the same rules for users without scenarios (ERR_PARAM, naming the field)."""
    import dataclasses

    config = _scenario("none", 1.0).controller
    reaction = dataclasses.replace(config.reaction, **{"strategy": "retract", "retract_time": 0.2, field: value})
    with pytest.raises(ControllerError) as err:
        Controller(dataclasses.replace(config, reaction=reaction))
    assert err.value.status == 2 and text in str(err.value)


@pytest.mark.parametrize("strategy", ["stop", "reflex", "admittance", "retract"])
def test_every_strategy_on_the_seven_joint_arm_commands_its_generated_law(strategy):
    """The reaction layer is robot-independent: on the 7-joint Panda (no plant here) the encoder
    readings speed up smoothly along a ramp that the torque holding q_d = q0 does not explain, so the
    residual crosses the threshold after ~0.1 s; from then on the torque is the strategy's generated
    law evaluated on the state's own values (``stop``: computed torque to the estimate at the
    detection; ``reflex``: g(q) + K_R r; ``admittance``: computed torque to the reference moved by
    K_R r) - equal to the last bit - and ``retract`` tracks the recorded path back, run backwards."""
    from codegen.binding import ControllerConfig, GeneratedFunction, ReactionConfig
    from codegen.robot_file import load_robot

    robot = load_robot("panda")
    n = robot.n
    q0 = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8])
    K_R = [0.5] * n
    config = ControllerConfig(
        theta=robot.vector(), Ts=1e-3, K=[20.0] * n, threshold=2.0, q_d=list(q0), Kp=[25.0] * n,
        Kd=[10.0] * n, v_threshold=0.015, dwell=0.175, f_d=0.0, s_amplitude=0.0, s_frequency=0.0,
        gains=[1.0] * 4, observer_omega=120.0, contact_model="tip", enable_hybrid=False, robot="panda",
        reaction=ReactionConfig(strategy=strategy, K_R=tuple(K_R), retract_time=0.05))
    ctl = Controller(config)
    ramp, T0 = np.linspace(0.0, 1.0, n), 0.2  # rad/s per joint, s

    def path(t):  # rad: from rest at q0 towards speed ``ramp`` with time constant T0
        return q0 + ramp * (t - T0 * (1.0 - math.exp(-t / T0)))

    detected = None
    for k in range(1500):
        q = path(k * 1e-3)
        out = ctl.step(k * 1e-3, q)
        if out.mode == 1 and detected is None:
            detected = k
        if detected is not None and k == detected + 20:
            break
    assert detected is not None and detected > 50 and out.mode == 1
    tau, r, v = np.array(out.tau[:]), np.array(out.r[:]), np.array(out.dq_est[:])
    theta, gains = np.array(robot.vector()), (np.array(config.Kp), np.array(config.Kd))
    computed_torque = GeneratedFunction("panda_computed_torque", robot="panda")
    q_ref = np.array(ctl.state.reaction.q_ref[:])
    if strategy == "stop":
        expected = computed_torque(q, v, q_ref, np.zeros(n), np.zeros(n), *gains, theta)[0]
    elif strategy == "reflex":
        expected = GeneratedFunction("panda_reflex_torque", robot="panda")(q, r, np.array(K_R), theta)[0]
    elif strategy == "admittance":
        expected = computed_torque(q, v, q_ref, np.array(K_R) * r, np.zeros(n), *gains, theta)[0]
    else:  # 20 samples into a 50-sample retraction: tracking the path 20 ms back, run backwards
        t_back = (detected - 20) * 1e-3
        speed = ramp * (1.0 - math.exp(-t_back / T0))
        back = computed_torque(q, v, path(t_back), -speed, np.zeros(n), *gains, theta)[0]
        held = computed_torque(q, v, path(detected * 1e-3), np.zeros(n), np.zeros(n), *gains, theta)[0]
        assert np.linalg.norm(tau - back) < 0.2 * np.linalg.norm(held - back), (tau, back, held)
        return
    assert np.array_equal(tau, expected), (tau, expected)


def test_clearance_is_the_distance_from_the_links_to_the_circle():
    """The paper's arm hanging straight down (q = 0: links along -y from the base, 0.5302 m in all)
    and a circle of radius 0.1 m centred at (0.3, -0.3): the nearest point of the arm is (0, -0.3) on
    link 2, so the clearance is 0.3 - 0.1 m; centred on the arm at (0, -0.3) it is -0.1 m (the whole
    radius inside); an obstacle gone (``t_end`` passed) leaves no clearance to measure (inf)."""
    robot = _scenario("none", 1.0).robot
    q = np.zeros((3, 2))
    t = np.array([0.0, 0.0, 2.0])
    far = {"center": [0.3, -0.3], "radius": 0.1}
    on = {"center": [0.0, -0.3], "radius": 0.1, "t_end": 1.0}
    assert clearance(robot, q[:1], [far], t[:1])[0] == pytest.approx(0.2, abs=1e-12)
    gaps = clearance(robot, q[1:], [on], t[1:])
    assert gaps[0] == pytest.approx(-0.1, abs=1e-12) and gaps[1] == math.inf


def test_the_bundled_reactions_campaign_runs_every_strategy_at_every_speed():
    """``cosim/campaigns/reactions.toml`` expands to every strategy x approach speed x case (90 runs),
    each a valid scenario with its strategy's parameters."""
    from cosim.campaign import expand, load_campaign
    from cosim.reaction_config import REACTIONS

    campaign = load_campaign(Path(__file__).resolve().parent.parent / "cosim" / "campaigns" / "reactions.toml")
    specs = expand(campaign)
    assert len(specs) == 90 and {s.case for s in specs} == {"link1", "link2", "none"}
    assert {s.params["controller.reaction"] for s in specs} == set(REACTIONS)
    assert len({s.params["controller.free_motion.omega"] for s in specs}) == 5


def test_reaction_statistics_group_by_the_link_struck_first_and_take_medians(tmp_path):
    """Synthetic measures: the curves hold each strategy's runs per link struck first, sorted by impact
    speed; the table the medians; runs without contact or detection are left out; the figure and the
    section are written."""
    from cosim.campaign.reactions import plot_reactions, reaction_markdown, reaction_stats

    def measures(strategy, link, speed, force, detect=0.5):
        keys = ("impact_speed", "peak_force", "contact_time_after_detection", "impulse", "max_penetration",
                "moved_away", "time_to_rest")
        return {"strategy": strategy, "first_link": link, "t_detect": detect, "peak_force_after_detection": force,
                **dict.fromkeys(keys, 1.0), "impact_speed": speed}

    runs = {"a": measures("stop", 2, 0.4, 2.0), "b": measures("stop", 2, 0.2, 1.0), "c": measures("stop", 1, 0.3, 5.0),
            "d": measures("reflex", 2, 0.2, 3.0), "e": measures("reflex", 0, None, None), "f": measures("stop", 2, 0.1,
                                                                                                       9.0, None)}
    rows = [{"run_id": k, "status": "ok", "controller.reaction": v["strategy"]} for k, v in runs.items()]
    stats = reaction_stats(rows, runs)
    assert stats["strategies"] == ["stop", "reflex"] and stats["links"] == [1, 2]
    assert stats["curves"]["stop|2"]["impact_speed"] == [0.2, 0.4]
    assert stats["curves"]["stop|2"]["peak_force_after_detection"] == [1.0, 2.0]
    assert stats["table"]["stop"]["runs"] == 3 and stats["table"]["stop"]["peak_force_after_detection"] == 2.0
    assert stats["table"]["reflex"]["runs"] == 1
    figure = plot_reactions(stats, tmp_path / "reactions.png")
    assert figure.stat().st_size > 0 and "| `stop` | 3 |" in "\n".join(reaction_markdown(stats, figure))
    assert reaction_stats([{"run_id": "a", "status": "ok"}], runs) is None


@pytest.mark.slow
@pytest.mark.cosim
@pytest.mark.parametrize(("strategy", "table"), [("stop", {}), ("reflex", {"reflex": {"K_R": [1.0] * 7}}),
                                                 ("retract", {"retract": {"time": 0.25}})])
def test_strategies_end_the_contact_of_the_seven_joint_arm_on_the_mujoco_plant(strategy, table):
    """``panda_contact`` (link 4 strikes a sphere, MuJoCo plant) with a reaction instead of the hybrid
    law: detected and isolated as in the bundled run, and the contact is over within 0.3 s of the
    detection (the computed torque of ``none`` presses on for the rest of the run), the arm ending
    farther from the sphere than at the detection."""
    data = read_toml(scenario_path("panda_contact"))
    data["stop_time"] = 3.0
    data["controller"] |= {"reaction": strategy, **table}
    pressing = dict(data, controller=data["controller"] | {"reaction": "none"})
    runs = {name: _run(from_mapping(d, str(scenario_path("panda_contact")))) for name, d in
            (("reaction", data), ("none", pressing))}
    for run_data, m in runs.values():
        assert m["first_link"] == 4 and run_data["command.detected_link"][-1] == 4
    reacted, pressed = runs["reaction"][1], runs["none"][1]
    assert reacted["contact_time_after_detection"] < 0.3 < pressed["contact_time_after_detection"]
    assert reacted["moved_away"] > 0.005
