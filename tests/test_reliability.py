"""Results that must never be lost, mixed or mislabelled, and inputs refused before a run starts.

Each test is one way to lose or mix results found by an adversarial pass over the command
line: a report that turns a failed run into an "ok" one, a folder holding parts of two
runs, two processes writing into one folder, a resumed campaign that pairs old results
with a changed robot or build, and inputs that failed mid-run (or hung) instead of being
refused up front with one line naming the file and the key. The list is in README.md,
"Troubleshooting".
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import http.server
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from codegen.robot_file import DEFAULT_ROBOT, ROBOTS_DIR
from cosim.campaign.keys import KEY_FILE
from cosim.campaign.table import TABLE, columns_for
from cosim.mcap_log import RunLogWriter, read_run
from cosim.run_data import RunData
from cosim.run_folder import LOCK_NAME
from cosim.scenario import SCENARIOS_DIR, from_mapping

pytestmark = pytest.mark.cosim
COSIM = [sys.executable, "-m", "cosim.cli"]
PAPER = (SCENARIOS_DIR / "paper.toml").read_text()
ROBOT = (ROBOTS_DIR / "arm2r.toml").read_text()


def cosim(*args, cwd=None, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([*COSIM, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout)


def one_line_error(proc, code: int, *needles: str) -> str:
    """Assert exit ``code`` and a single ``cosim: error:`` line holding every needle; return it."""
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == code, proc.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("cosim: error: "), proc.stderr[-2000:]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def edited(tmp_path: Path, *edits: tuple[str, str], name: str = "edited.toml", text: str = PAPER) -> Path:
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> Path:
    """A finished 1.2 s paper run (contact at 0.79 s)."""
    out = tmp_path_factory.mktemp("good") / "run"
    proc = cosim("run", "paper", "--stop-time", 1.2, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory) -> Path:
    """A run that diverges at first contact (stiffness 1e9 N/m with the 0.1 ms step)."""
    tmp = tmp_path_factory.mktemp("failed")
    # v_max no reading reaches: the plant's own divergence, not the controller's glitch check, ends it
    path = edited(tmp, ("stiffness = 50.0 ", "stiffness = 1e9 "), ("v_max = 50.0 ", "v_max = 1e6 "),
                  ("integration_step = 1e-3 ", "integration_step = 1e-4 "))
    out = tmp / "run"
    assert cosim("run", path, "--stop-time", 1.2, "--out", out).returncode == 1
    return out


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


# ---- a report keeps how the run ended ---------------------------------------------------------

def test_report_of_a_failed_run_stays_failed(failed_run):
    before = _summary(failed_run)
    assert before["status"] == "failed" and "not finite" in before["error"]
    proc = cosim("report", failed_run / "run.mcap")
    assert proc.returncode == 0, proc.stderr
    assert "did not finish (failed" in proc.stdout
    after = _summary(failed_run)
    assert after["status"] == "failed" and after["error"] == before["error"]
    assert after["time"] == pytest.approx(before["time"])
    assert after["simulated_time_s"] == pytest.approx(before["time"], abs=2e-3)
    assert "**This run did not finish: failed" in (failed_run / "report.md").read_text()


def test_report_of_a_killed_log_says_truncated(tmp_path):
    """A log cut short (what SIGKILL leaves): no end record, so the report says ``truncated``."""
    out = tmp_path / "run"
    assert cosim("run", "paper", "--stop-time", 4, "--out", out).returncode == 0
    log = (out / "run.mcap").read_bytes()
    (out / "run.mcap").write_bytes(log[: len(log) * 3 // 5])
    proc = cosim("report", out / "run.mcap")
    assert proc.returncode == 0, proc.stderr
    summary = _summary(out)
    assert summary["status"] == "truncated" and "killed" in summary["error"]
    assert 0.5 < summary["simulated_time_s"] < 3.9
    assert "did not finish (truncated" in proc.stdout


# ---- one run per folder -----------------------------------------------------------------------

def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != LOCK_NAME}


def test_a_new_run_into_a_used_folder_is_refused(good_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(good_run, out)
    before = _tree(out)
    diverging = edited(tmp_path, ("stiffness = 50.0 ", "stiffness = 1e9 "))
    one_line_error(cosim("run", diverging, "--stop-time", 1.2, "--out", out), 2, str(out), "holds files",
                   "--overwrite")
    assert _tree(out) == before  # the earlier run is untouched


def test_overwrite_replaces_every_file_of_the_earlier_run(good_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(good_run, out)
    (out / "figures" / "from-the-earlier-run.png").write_bytes(b"x")
    diverging = edited(tmp_path, ("stiffness = 50.0 ", "stiffness = 1e9 "))
    assert cosim("run", diverging, "--stop-time", 1.2, "--out", out, "--overwrite").returncode == 1
    assert sorted(_tree(out)) == ["run.mcap", "summary.json"]  # the failed run's files, nothing older
    assert _summary(out)["status"] == "failed"


def test_report_into_another_runs_folder_is_refused(good_run, failed_run, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(good_run, other)
    before = _tree(other)
    one_line_error(cosim("report", failed_run / "run.mcap", "--out", other), 2, str(other), "another run")
    assert _tree(other) == before


def test_report_into_an_empty_folder_names_what_it_wrote(good_run, tmp_path):
    out = tmp_path / "empty"
    proc = cosim("report", good_run / "run.mcap", "--out", out)
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert first == f"wrote {out}/summary.json, report.md, figures/ from {good_run / 'run.mcap'}"
    assert sorted(p.name for p in out.iterdir() if p.name != LOCK_NAME) == ["figures", "report.md", "summary.json"]


@contextlib.contextmanager
def holding_lock(folder: Path):
    """Hold the folder's lock as another cosim process would."""
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / LOCK_NAME).open("w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fh.write("4242\n")
        fh.flush()
        yield


def test_a_second_process_on_a_locked_folder_is_refused(tmp_path):
    out = tmp_path / "run"
    with holding_lock(out):
        one_line_error(cosim("run", "paper", "--stop-time", 0.5, "--out", out), 2, "in use by another cosim process",
                       "pid 4242")
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]


def test_two_runs_on_one_folder_leave_one_whole_run(tmp_path):
    out = tmp_path / "run"
    procs = [subprocess.Popen([*COSIM, "run", "paper", "--stop-time", "1.2", "--out", str(out)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert sorted(p.returncode for p in procs) == [0, 2], errors
    summary = _summary(out)
    data, meta = read_run(out / "run.mcap")
    assert summary["status"] == "ok" and meta["run"]["status"] == "ok"
    assert summary["simulated_time_s"] == pytest.approx(data["t"][-1], abs=1e-9)


# ---- campaigns: resume only what is the same campaign -------------------------------------------

CAMPAIGN = """
name = "tiny"
base = "base.toml"
stop_time = 0.3
seed = 3
repeats = 2

[cases.none]
"""


@pytest.fixture
def tiny(tmp_path) -> Path:
    """A two-run campaign whose base scenario names a robot file of its own."""
    (tmp_path / "robot.toml").write_text(ROBOT)
    edited(tmp_path, ('robot = "arm2r"', f'robot = "{tmp_path / "robot.toml"}"'), name="base.toml")
    path = tmp_path / "tiny.toml"
    path.write_text(CAMPAIGN)
    return path


def test_a_base_scenario_names_its_robot_file_relative_to_itself(tmp_path):
    """As for `cosim run`, a relative robot file of a campaign's base scenario is found beside that scenario."""
    from cosim.campaign import expand, load_campaign
    from cosim.campaign.keys import campaign_key

    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "robot.toml").write_text(ROBOT)
    edited(sub, ('robot = "arm2r"', 'robot = "robot.toml"'), name="base.toml")
    path = tmp_path / "tiny.toml"
    path.write_text(CAMPAIGN.replace('base = "base.toml"', 'base = "sub/base.toml"'))
    campaign = load_campaign(path)
    assert campaign_key(campaign)["builds"]["robot_file"] == str(sub / "robot.toml")
    assert [s.scenario["robot"] for s in expand(campaign)] == [str(sub / "robot.toml")] * 2


@pytest.mark.slow
def test_resume_refuses_a_changed_robot_file_or_stop_time(tiny, tmp_path):
    out = tmp_path / "out"
    proc = cosim("campaign", tiny, "--workers", 1, "--out", out)
    assert proc.returncode == 0, proc.stderr
    key = json.loads((out / KEY_FILE).read_text())
    assert key["builds"]["robot_file"] == str(tmp_path / "robot.toml")
    table = (out / TABLE).read_text()

    robot = tmp_path / "robot.toml"
    robot.write_text(ROBOT.replace("m = 0.073", "m = 0.080"))
    one_line_error(cosim("campaign", tiny, "--resume", "--out", out), 2, "--resume refused",
                   "builds.robot_sha256")
    robot.write_text(ROBOT)

    tiny.write_text(CAMPAIGN.replace("stop_time = 0.3", "stop_time = 0.4"))
    one_line_error(cosim("campaign", tiny, "--resume", "--out", out), 2, "--resume refused",
                   "base.stop_time: 0.3 -> 0.4")
    tiny.write_text(CAMPAIGN)
    assert (out / TABLE).read_text() == table  # refused before anything was written

    with holding_lock(out):
        one_line_error(cosim("campaign", tiny, "--resume", "--out", out), 2, "campaign folder", "in use")
    proc = cosim("campaign", tiny, "--resume", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "0 new runs" in proc.stdout and "2 resumed" in proc.stdout


def test_run_ids_cover_the_robot_file(tiny, tmp_path):
    from cosim.campaign import expand, load_campaign

    ids = [s.run_id for s in expand(load_campaign(tiny))]
    (tmp_path / "robot.toml").write_text(ROBOT.replace("m = 0.073", "m = 0.080"))
    assert not set(ids) & {s.run_id for s in expand(load_campaign(tiny))}


def test_a_corrupt_row_of_runs_csv_is_named(tiny, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    header = columns_for(["seed"])
    good = ",".join(["0123456789abcdef", "none", "ok", ""] + ["1"] + [""] * (len(header) - 5))
    (out / TABLE).write_text("\n".join([",".join(header), good, "0123,none,ok,,{not json", good]) + "\n")
    one_line_error(cosim("campaign", tiny, "--resume", "--out", out, timeout=120), 2, str(out / TABLE), "line 3")


def test_a_table_of_other_runs_is_not_resumed(tiny, tmp_path):
    """A table without its key file (deleted, or from an older version) is checked by run id."""
    out = tmp_path / "out"
    out.mkdir()
    header = columns_for(["seed"])
    row = ",".join(["0123456789abcdef", "none", "ok", "", "1"] + [""] * (len(header) - 5))
    (out / TABLE).write_text("\n".join([",".join(header), row]) + "\n")
    one_line_error(cosim("campaign", tiny, "--resume", "--out", out, timeout=120), 2, str(out / TABLE),
                   "holds 1 runs that are not runs of this campaign")


# ---- inputs refused up front ---------------------------------------------------------------------

@pytest.mark.parametrize("override", [True, False])
def test_a_run_too_long_for_memory_is_refused_with_the_numbers(tmp_path, override):
    path = SCENARIOS_DIR / "paper.toml" if override else edited(tmp_path, ("stop_time = 40.0 ", "stop_time = 1e9 "))
    args = ("--stop-time", "1e9") if override else ()
    out = tmp_path / "run"
    line = one_line_error(cosim("run", path, *args, "--out", out), 2, str(path), "stop_time", "1e+12 rows",
                          "of memory")
    assert "PiB" in line and "available" in line
    assert not out.exists()


def test_a_campaign_checks_the_plant_of_its_own_robot(tmp_path, monkeypatch):
    """The builds checked before a local cluster starts are those of the campaign's robot, not the default's."""
    from cosim.campaign import cli as campaign_cli
    from cosim.plant import build as plant_build

    fmus = tmp_path / "build" / "fmus"
    fmus.mkdir(parents=True)
    (fmus / f"{DEFAULT_ROBOT}_plant.fmu").write_bytes(b"")  # only the default robot's plant is there
    monkeypatch.setattr(plant_build, "ROOT", tmp_path)
    monkeypatch.setattr(campaign_cli, "dask_client", lambda *a: pytest.fail("a cluster was started"))
    path = tmp_path / "arm3r.toml"
    path.write_text(CAMPAIGN.replace("base.toml", "arm3r_contact"))
    args = argparse.Namespace(campaign=str(path), out=str(tmp_path / "out"), workers=1, scheduler=None,
                              resume=False, debug=True)
    with pytest.raises(FileNotFoundError, match=r"arm3r_plant\.fmu not built: run `make fmu ROBOT=arm3r`"):
        campaign_cli.run_campaign_command(args)


@pytest.mark.parametrize("fmi_version", ["3.0", "2.0"])
def test_a_missing_bundled_plant_names_the_make_target_of_its_robot(tmp_path, monkeypatch, fmi_version):
    from cosim import master
    from cosim.plant import build as plant_build
    from cosim.run import check_plant

    monkeypatch.setattr(plant_build, "ROOT", tmp_path)
    with pytest.raises(FileNotFoundError, match=r"arm3r_plant\.fmu does not exist: run `make fmu ROBOT=arm3r`"):
        check_plant(master.default_plant(fmi_version, robot="arm3r"))
    with pytest.raises(FileNotFoundError, match=r"elsewhere_plant\.fmu does not exist$"):
        check_plant(tmp_path / "elsewhere_plant.fmu")


def test_a_campaign_too_long_for_memory_is_refused(tiny, tmp_path):
    tiny.write_text(CAMPAIGN.replace("stop_time = 0.3", "stop_time = 1e8"))
    one_line_error(cosim("campaign", tiny, "--out", tmp_path / "out", timeout=120), 2, str(tiny),
                   "1e+11 rows per run", "of memory")
    assert not (tmp_path / "out").exists()


def test_a_huge_campaign_is_refused_at_once(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text(CAMPAIGN.replace("base.toml", "paper").replace("repeats = 2", "repeats = 1000000000"))
    start = time.perf_counter()
    one_line_error(cosim("campaign", path, "--out", tmp_path / "out", timeout=60), 2, str(path),
                   "repeats gives 1,000,000,000 runs", "more than the 100,000")
    assert time.perf_counter() - start < 30
    assert not (tmp_path / "out").exists()


def test_a_large_campaign_says_it_is_expanding(tmp_path):
    """1008 runs take a few seconds to expand and check: a line says so before anything else."""
    out = tmp_path / "out"
    out.mkdir()
    (out / TABLE).write_text("run_id\n")
    proc = cosim("campaign", SCENARIOS_DIR.parent / "campaigns" / "example.toml", "--out", out, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 2, proc.stderr
    assert lines[0] == "cosim: expanding and checking the 1,008 runs of example ..."
    assert lines[1].startswith("cosim: error: ") and "pass --resume" in lines[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_scheduler_address_that_is_no_dask_scheduler_fails_in_time(tiny, tmp_path):
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        address = f"tcp://127.0.0.1:{server.server_address[1]}"
        start = time.perf_counter()
        proc = cosim("campaign", tiny, "--scheduler", address, "--connect-timeout", 2, "--out", tmp_path / "o",
                     timeout=60)
        one_line_error(proc, 2, f"no Dask scheduler answered at {address} within 2 s")
        assert time.perf_counter() - start < 30
    finally:
        server.shutdown()
        server.server_close()
    closed = f"tcp://127.0.0.1:{_free_port()}"
    one_line_error(cosim("campaign", tiny, "--scheduler", closed, "--connect-timeout", 2, "--out", tmp_path / "o",
                         timeout=60), 2, f"no Dask scheduler answered at {closed}")


@pytest.mark.slow
def test_more_workers_than_cores_are_capped_without_tracebacks(tiny, tmp_path):
    cores = len(os.sched_getaffinity(0))
    proc = cosim("campaign", tiny, "--workers", 100, "--out", tmp_path / "out", timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"--workers 100 is more than the {cores} cores: using {cores}" in proc.stderr
    assert "Traceback" not in proc.stderr and "ERROR" not in proc.stderr
    assert f"on {cores} workers" in proc.stdout


@pytest.mark.slow
def test_a_failing_campaign_run_is_recorded_without_tracebacks(tiny, tmp_path):
    """A run that diverges is a row with its error; Dask's log of it (with a traceback) only with --debug."""
    tiny.write_text(CAMPAIGN + "\n[cases.diverge]\nobstacles = [{ center = [0.4, 0.0], radius = 0.2, "
                    "stiffness = 1e9 }]\n")
    tiny.write_text(tiny.read_text().replace("stop_time = 0.3", "stop_time = 1.0"))
    quiet = cosim("campaign", tiny, "--workers", 2, "--out", tmp_path / "quiet", timeout=240)
    assert quiet.returncode == 0, quiet.stderr[-3000:]
    assert "2 failed" in quiet.stdout
    assert "Traceback" not in quiet.stderr and "ERROR" not in quiet.stderr, quiet.stderr[-3000:]
    loud = cosim("--debug", "campaign", tiny, "--workers", 2, "--out", tmp_path / "loud", timeout=240)
    # Dask's own "Compute Failed" line comes from the worker processes and may be lost when the
    # cluster shuts down first (seen under load): only the exit code is certain here.
    assert loud.returncode == 0 and "2 failed" in loud.stdout


@pytest.mark.parametrize("name", ["../../x", "/tmp/abs", ".hidden", "a/b", ""])
def test_a_scenario_name_is_an_identifier(tmp_path, name):
    path = edited(tmp_path, ('name = "paper"', f'name = "{name}"'))
    work = tmp_path / "work"
    work.mkdir()
    one_line_error(cosim("run", path, "--stop-time", 0.2, cwd=work), 2, str(path), "name is invalid")
    assert list(work.iterdir()) == [] and not list(tmp_path.glob("x-*"))


def _array(n: int) -> str:
    return "[" + ", ".join(["0.0"] * n) + "]"


@pytest.mark.parametrize(("edit", "needle"), [
    (("q_start = [0.0, 0.0] ", "q_start = [1e7, 0.0] "), "plant.q_start[0] is invalid: 10000000.0 is greater than"),
    (("integration_step = 1e-3 ", "integration_step = 1e-12 "), "plant.integration_step is invalid: 1e-12 is less"),
    (("encoder_resolution = [7.669903939428206e-4, 1.5339807878856412e-3]", "encoder_resolution = [1e300, 1e300]"),
     "plant.encoder_resolution[0] is invalid"),
    (("radius = 0.2 ", "radius = 1e300 "), "plant.obstacles[0].radius is invalid"),
    (("q_start = [0.0, 0.0] ", f"q_start = {_array(2_000_000)} "), "plant.q_start has 2000000 values but the robot"),
])
def test_implausible_values_are_refused_before_any_output(tmp_path, edit, needle):
    path = edited(tmp_path, edit)
    out = tmp_path / "run"
    line = one_line_error(cosim("run", path, "--out", out), 2, str(path), needle)
    assert len(line) < 1000
    assert not out.exists()


def test_a_folder_given_as_the_scenario(tmp_path):
    one_line_error(cosim("run", tmp_path, "--out", tmp_path / "o"), 2, str(tmp_path), "is a folder")


def test_a_latin1_scenario_names_the_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(PAPER.replace("Sect. V: 2R arm", "Sect. V: bras 2R à deux").encode("latin-1"))
    one_line_error(cosim("run", path, "--out", tmp_path / "o"), 2, str(path), "not UTF-8")


def test_bad_scenario_json_inside_a_log_names_the_log(tmp_path):
    data = RunData.allocate(1500, 2)
    data["t"][:] = np.arange(1500) * 1e-3
    log = tmp_path / "run.mcap"
    writer = RunLogWriter(log, {"scenario": {"name": "paper", "source": "paper.toml", "json": "{not json"}}, 2)
    writer.write(data, 1500)
    writer.close()
    one_line_error(cosim("report", log), 2, str(log), "not valid JSON")


def test_a_robot_with_another_joint_count_names_the_files(tmp_path):
    three = ROBOT.replace('name = "arm2r"', 'name = "arm3r"') + ROBOT[ROBOT.index("[[links]]", ROBOT.index(
        "[[links]]") + 1):]
    (tmp_path / "arm3r.toml").write_text(three)
    path = edited(tmp_path, ('robot = "arm2r"', f'robot = "{tmp_path / "arm3r.toml"}"'))
    one_line_error(cosim("run", path, "--out", tmp_path / "o"), 2, str(path), "plant.q_start has 2 values",
                   f"{tmp_path / 'arm3r.toml'} has 3 joints")


@pytest.mark.parametrize(("center", "radius", "reason"), [
    ([0.0, 0.0], 1.0, "contains the robot's base"),
    ([0.05, 0.05], 0.1, "contains the robot's base"),
    ([0.0, -0.3], 0.1, "contains link 2 at the start pose"),
    ([0.02, -0.1], 0.03, "contains link 1 at the start pose"),
])
def test_an_obstacle_on_the_base_or_the_start_pose_is_refused(tmp_path, center, radius, reason):
    path = edited(tmp_path, ("center = [0.4, 0.0] ", f"center = {center} "), ("radius = 0.2 ", f"radius = {radius} "))
    one_line_error(cosim("run", path, "--out", tmp_path / "o"), 2, str(path), "plant.obstacles[0]", reason)
    assert not (tmp_path / "o").exists()


def test_an_obstacle_near_but_off_the_start_pose_is_accepted():
    """Link 2 hangs from (0, -0.1492) to (0, -0.5302) m: an obstacle 1 mm off it is allowed."""
    import tomllib

    data = tomllib.loads(PAPER)
    data["plant"]["obstacles"] = [{"center": [0.101, -0.3], "radius": 0.1, "stiffness": 50.0}]
    assert from_mapping(data).obstacles[0]["radius"] == 0.1
    data["plant"]["obstacles"][0]["center"] = [0.099, -0.3]
    with pytest.raises(ValueError, match="contains link 2 at the start pose"):
        from_mapping(data)


# ---- one source for defaults and for schema errors ---------------------------------------------

def test_a_left_out_key_takes_the_default_of_the_one_table():
    """The README's default observer bandwidth (120 rad/s) is what a run and the analysis use."""
    import inspect
    import tomllib

    from cosim.analysis.filters import implemented_residual
    from cosim.defaults import DEFAULTS

    data = tomllib.loads(PAPER)
    del data["controller"]["observer_omega"]
    assert from_mapping(data).controller.observer_omega == DEFAULTS["controller.observer_omega"] == 120.0
    assert inspect.signature(implemented_residual).parameters["omega"].default == 120.0


def test_campaign_and_scenario_errors_name_keys_alike(tmp_path):
    from cosim.campaign import parse_campaign

    with pytest.raises(ValueError) as err:
        parse_campaign({"name": "c", "base": "paper", "repeats": 1, "cases": {"x": {"obstacles": [
            {"center": [0.4, 0.0], "radius": 0.2, "stiffness": 50.0, "bogus": 1}]}}})
    assert "cases.x.obstacles[0].bogus is not a known key" in str(err.value)
