"""The paper's experiment end to end through `cosim run`: the behaviour Sect. V claims, on the real run."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cosim import cdr_log
from cosim.cli import main
from cosim.foxglove_scene import SCENE_TOPICS
from cosim.mcap_log import read_run
from cosim.run_data import TOPICS
from cosim.scenario import load_scenario

pytestmark = pytest.mark.cosim
COSIM = [sys.executable, "-m", "cosim.cli"]


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["run", "paper", "--out", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_free_motion_has_no_false_alarm(paper_run):
    _, s = paper_run
    assert s["false_alarms"] == 0
    assert s["free_motion_residual_max"] < 0.02  # quantised encoders, the chosen observer


def test_no_false_alarm_at_rest_without_contact(tmp_path):
    """Free motion to q_d and rest there, encoders toggling: the residual never reaches 0.02."""
    assert main(["run", "free", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["t_first_contact"] is None and s["t_detect"] is None and s["false_alarms"] == 0
    assert s["free_motion_residual_max"] < 0.02


def test_detection_within_tens_of_ms_and_link_2_isolated(paper_run):
    _, s = paper_run
    assert 0.75 < s["t_first_contact"] < 0.85  # the paper's t_c = 0.795 s
    assert 0.0 < s["detection_delay"] < 0.05
    assert s["isolated_link"] == 2 == s["true_link"]


def test_switch_and_hybrid_phase(paper_run):
    _, s = paper_run
    assert s["t_switch"] is not None and s["t_switch"] < 6.0
    h = s["hybrid"]
    assert h["window"][1] - h["window"][0] > 30.0  # three periods of s_d after settling
    assert abs(h["f_mean"] - 0.1) < 0.005
    assert h["f_rms_error"] < 0.02
    assert h["s_rms_error"] < 0.05
    assert h["contact_lost_fraction"] == 0.0
    assert h["contact_angle_excursion_deg"] > 3.0  # the contact point slides along the contour


def test_contact_estimate_matches_plant(paper_run):
    _, s = paper_run
    ce = s["contact_estimate"]
    assert ce["samples"] > 100
    assert ce["distance_error"] < 0.05  # m
    assert ce["force_error"] < 0.1  # N


def test_run_outputs_and_log_contract(paper_run):
    out, _s = paper_run
    paper = [f"fig{k}_{n}.png" for k, n in zip(range(2, 10), ["stroboscopic", "residuals", "joint_velocities",
                                                              "force_norm", "s", "normal_force", "contact_angle",
                                                              "torques"], strict=True)]
    assert sorted(p.name for p in (out / "figures").glob("*.png")) == sorted([*paper, "reaction_force.png"])
    assert "| collision detected" in (out / "report.md").read_text()
    with (out / "run.mcap").open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        cdr_channels = [c for c in summary.channels.values() if c.message_encoding == "cdr"]  # the default
        assert {c.topic for c in cdr_channels} == {t.name for t in TOPICS}
        assert {c.topic for c in summary.channels.values()} - {c.topic for c in cdr_channels} == set(SCENE_TOPICS)
        schemas = {c.topic: summary.schemas[c.schema_id] for c in cdr_channels}
        counts = summary.statistics.channel_message_counts
        assert {counts[c.id] for c in cdr_channels} == {40001}  # every 1 ms step of 40 s logged
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["scenario"]["name"] == "paper" and meta["versions"]["casadi"] == "3.8.2"
    for layout in cdr_log.layouts(2):
        schema = schemas[layout.topic.name]
        assert (schema.encoding, schema.name, schema.data.decode()) == ("ros2msg", cdr_log.schema_name(layout.topic),
                                                                        layout.schema)


def test_report_rebuilds_from_log_alone(paper_run, tmp_path):
    out, s = paper_run
    assert main(["report", str(out / "run.mcap"), "--out", str(tmp_path)]) == 0
    again = json.loads((tmp_path / "summary.json").read_text())
    for key in ("t_first_contact", "t_detect", "t_switch", "false_alarms", "isolated_link", "hybrid",
                "contact_estimate"):
        _assert_close(again[key], s[key], key)


def _assert_close(a, b, where):
    """Equal up to the log's 10 significant digits (run_data.NUMBER_FORMAT)."""
    if isinstance(b, dict):
        assert a.keys() == b.keys(), where
        for k in b:
            _assert_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_close(x, y, f"{where}[{i}]")
    elif isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-8, abs=1e-12), where
    else:
        assert a == b, where


def test_collision_on_link_1_isolates_link_1(tmp_path):
    assert main(["run", "link1", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["isolated_link"] == 1 == s["true_link"] and s["false_alarms"] == 0
    data, _ = read_run(tmp_path / "run.mcap")
    r = data["residual.r"]
    assert np.abs(r[:, 0]).max() > 0.05 and np.abs(r[:, 1]).max() < 0.25 * 0.02  # eq. (8): r_2 ~ 0
    assert s["contact_estimate"]["samples"] == 0  # link 1: d and F are not identifiable, never guessed
    est = data["estimate.distance"][data["estimate.link"] == 1]
    assert est.size and np.all(np.isnan(est))


def _payloads(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as fh:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]


def test_same_run_twice_gives_identical_payloads(tmp_path):
    for name in ("a", "b"):
        assert main(["run", "paper", "--stop-time", "5", "--out", str(tmp_path / name)]) == 0
    a, b = _payloads(tmp_path / "a" / "run.mcap"), _payloads(tmp_path / "b" / "run.mcap")
    assert sum(topic in {t.name for t in TOPICS} for topic, _, _ in a) == 5 * 5001
    assert len(a) == 5 * 5001 + 3 * 251 + 6  # the 3D topics: 50 Hz, bodies at 1 Hz
    assert a == b


def _start(out: Path) -> subprocess.Popen:
    """``paper`` run long enough (400 s simulated, seconds of wall time) that a signal lands while it runs."""
    return subprocess.Popen([*COSIM, "run", "paper", "--stop-time", "400", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _wait_for_log(out: Path, size: int = 400_000, timeout: float = 60.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if (out / "run.mcap").exists() and (out / "run.mcap").stat().st_size > size:
            return
        time.sleep(0.02)
    raise AssertionError("the run did not start logging")


def test_sigkill_leaves_a_readable_log(tmp_path):
    proc = _start(tmp_path)
    _wait_for_log(tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    data, meta = read_run(tmp_path / "run.mcap")
    assert data.rows >= 1000 and np.all(np.diff(data["t"]) > 0)  # at least one flushed block
    assert meta["scenario"]["name"] == "paper"
    assert not (tmp_path / "summary.json").exists()  # nothing that looks complete


def test_ctrl_c_finishes_the_file(tmp_path):
    proc = _start(tmp_path)
    _wait_for_log(tmp_path)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert b"Traceback" not in err
    with (tmp_path / "run.mcap").open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None  # footer and summary written
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta["run"]["status"] == "interrupted"
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "interrupted"


@pytest.mark.parametrize("edit,key", [
    ("[controller]\nbogus = 1\n", "controller.bogus"),
    ("sample_time = 1e-3", "controller.sample_time"),
    ("K = [50.0, 50.0]", "controller.K"),
    ("threshold = 0.02", "controller.threshold"),
])
def test_bad_scenario_names_key_and_file(tmp_path, edit, key):
    text = (Path(load_scenario("paper").source)).read_text()
    bad = {"sample_time = 1e-3": ("sample_time = 1e-3", "sample_time = -1e-3"),
           "K = [50.0, 50.0]": ("K = [50.0, 50.0]", 'K = ["fifty", 50.0]'),
           "threshold = 0.02": ("threshold = 0.02", "threshold = 0.0")}
    if edit in bad:
        text = text.replace(*bad[edit])
    else:
        text = text.replace("[controller]\n", edit, 1)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = subprocess.run([*COSIM, "run", str(path), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert str(path) in proc.stderr and key in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "run.mcap").exists()


def test_plant_lacking_an_input_is_named(tmp_path):
    from cosim.master import default_plant

    src = default_plant()
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'name="tau[2]"', b'name="torque[2]"')
            zout.writestr(item, data)
    proc = subprocess.run([*COSIM, "run", "paper", "--plant", str(broken), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "tau[2]" in proc.stderr and "Traceback" not in proc.stderr


def test_fmi2_plant_gives_the_same_run(tmp_path):
    from cosim.master import default_plant

    for name, plant in (("v3", default_plant("3.0")), ("v2", default_plant("2.0"))):
        assert main(["run", "paper", "--stop-time", "2", "--plant", str(plant), "--out", str(tmp_path / name)]) == 0
    a, _ = read_run(tmp_path / "v3" / "run.mcap")
    b, _ = read_run(tmp_path / "v2" / "run.mcap")
    np.testing.assert_array_equal(a["command.tau"], b["command.tau"])


def test_help_shows_examples():
    proc = subprocess.run([*COSIM, "run", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "cosim run paper" in proc.stdout


def test_contact_estimate_over_the_hybrid_phase(paper_run):
    """Sect. III judged where the normal force is ~0.35 N (10x the wait before the switch): distance
    and normal force within 5 % of the plant's truth once the residual's noise is averaged over 50 ms."""
    _, s = paper_run
    ch = s["contact_estimate_hybrid"]
    assert ch["samples"] > 20000 and ch["force_true"] > 0.3
    assert ch["distance_rel_error_averaged"] < 0.05 and ch["force_rel_error_averaged"] < 0.05
    assert ch["distance_rel_error"] < 0.1 and ch["force_rel_error"] < 0.1  # per sample: noise of r only


def test_a_controller_error_mid_run_names_the_status_and_the_library_text():
    """A reading the controller refuses (here: exact encoders and v_max = 1 mrad/s, which the arm's
    first motion exceeds) stops the run with one message: the status once, and the library's text."""
    from codegen.robot_file import read_toml
    from cosim.master import SimulationError, simulate
    from cosim.scenario import from_mapping, scenario_path

    data = read_toml(scenario_path("paper"))
    data["plant"]["encoder_resolution"] = [0.0, 0.0]
    data["controller"]["v_max"] = 1e-3
    with pytest.raises(SimulationError) as err:
        simulate(from_mapping(data), stop_time=1.0)
    message = str(err.value)
    assert message.count("controller:") == 1 and "ERR_INPUT: t or q_meas is" in message, message
