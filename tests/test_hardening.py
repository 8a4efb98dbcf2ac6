"""Inputs at the edges and numerical faults through the command line.

Each bad input gets exit code 2 (usage or input) or 1 (runtime), exactly one line on
stderr, no traceback (unless ``--debug``), and never leaves a file that looks complete:
a run that could not start writes nothing, a run that failed closes its log and says
``"status": "failed"`` in ``summary.json``. The cases here are the ones ``tests/test_cosim.py``
does not already cover (unknown scenario keys, wrong types, negative sample time, zero
threshold, a plant lacking ``tau[2]``, SIGKILL, Ctrl-C). The list is in README.md,
"Troubleshooting".
"""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.master import default_plant
from cosim.mcap_log import read_run
from cosim.run_folder import LOCK_NAME
from cosim.scenario import SCENARIOS_DIR

pytestmark = pytest.mark.cosim
COSIM = [sys.executable, "-m", "cosim.cli"]
PAPER = (SCENARIOS_DIR / "paper.toml").read_text()


def cosim(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([*COSIM, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600)


def one_line_error(proc, code: int, *needles: str) -> str:
    """Assert exit ``code`` and a single ``cosim: error:`` line holding every needle; return it."""
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == code, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("cosim: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def scenario(tmp_path: Path, old: str, new: str, name: str = "edited.toml") -> Path:
    assert old in PAPER, old
    path = tmp_path / name
    path.write_text(PAPER.replace(old, new, 1))
    return path


# ---- 3. numerical faults --------------------------------------------------------------------

def test_diverging_run_stops_with_time_and_a_closed_log(tmp_path):
    """Contact stiffness 1e9 N/m with a 0.1 ms step: RK4 blows up at first contact (at the default
    1 ms step the first reading past it is already beyond 1e6 rad, refused by the controller).

    The readings of the arm flung off the obstacle would already be refused by the controller
    as faster than v_max; a v_max no reading reaches lets the plant's own failure show.
    """
    path = scenario(tmp_path, "stiffness = 50.0 ", "stiffness = 1e9 ")
    path.write_text(path.read_text().replace("v_max = 50.0 ", "v_max = 1e6 ", 1)
                    .replace("integration_step = 1e-3 ", "integration_step = 1e-4 ", 1))
    out = tmp_path / "run"
    proc = cosim("run", path, "--out", out)
    line = one_line_error(proc, 1, "simulation failed at t = 0.8", "not finite")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and 0.7 < summary["time"] < 1.0
    assert f"t = {summary['time']:.4f} s" in line
    data, meta = read_run(out / "run.mcap")  # closed, readable, and no NaN in what it holds
    assert meta["run"]["status"] == "failed"
    assert data.rows == summary["rows_logged"] > 700
    for column in ("state.q_meas", "state.q", "command.tau", "residual.r"):
        assert np.isfinite(data[column][:data.rows]).all(), column
    assert not (out / "report.md").exists()


# ---- 4. plant FMUs that cannot be the plant -------------------------------------------------

def _rewrite_fmu(src: Path, dst: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = edit(item.filename, zin.read(item))
            if data is not None:
                zout.writestr(item, data)
    return dst


def _fmi1(path: Path) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", '<?xml version="1.0"?><fmiModelDescription fmiVersion="1.0" '
                    'modelName="Old" modelIdentifier="Old" guid="{0}" numberOfContinuousStates="0" '
                    'numberOfEventIndicators="0"><ModelVariables/><Implementation><CoSimulation_StandAlone>'
                    '<Capabilities/></CoSimulation_StandAlone></Implementation></fmiModelDescription>')
    return path


def _model_exchange_only(path: Path) -> Path:
    def edit(name, data):
        if name == "modelDescription.xml":
            start = data.index(b"<CoSimulation")
            close = data.find(b"</CoSimulation>", start)  # the element has children (its SourceFiles)
            end = close + len(b"</CoSimulation>") if close >= 0 else data.index(b"/>", start) + 2
            data = data[:start] + b'<ModelExchange modelIdentifier="arm2r_plant" />' + data[end:]
        return data
    return _rewrite_fmu(default_plant("2.0"), path, edit)


def _windows_only(path: Path) -> Path:
    _rewrite_fmu(default_plant("2.0"), path, lambda name, data: None if name.startswith("binaries/") else data)
    with zipfile.ZipFile(path, "a") as zf:
        zf.writestr("binaries/win64/arm2r_plant.dll", b"MZ")
    return path


def _not_a_zip(path: Path) -> Path:
    path.write_text("this is not an FMU\n")
    return path


def _no_model_description(path: Path) -> Path:
    return _rewrite_fmu(default_plant(), path, lambda name, data: None if name == "modelDescription.xml" else data)


def _broken_xml(path: Path) -> Path:
    return _rewrite_fmu(default_plant(), path,
                        lambda name, data: data[:200] if name == "modelDescription.xml" else data)


@pytest.mark.parametrize(("make", "needle"), [
    (_fmi1, "is FMI 1.0: only FMI 2.0 and 3.0 are supported"),
    (_model_exchange_only, "Model Exchange only"),
    (_not_a_zip, "not a zip archive"),
    (_no_model_description, "has no modelDescription.xml"),
    (_broken_xml, "modelDescription.xml is not valid"),
    (_windows_only, "has no binary for"),
])
def test_plant_that_cannot_be_loaded_is_rejected_before_any_output(tmp_path, make, needle):
    plant = make(tmp_path / "Plant.fmu")
    out = tmp_path / "run"
    one_line_error(cosim("run", "paper", "--plant", plant, "--out", out), 2, str(plant), needle)
    assert not out.exists()


def test_missing_plant_file_is_a_usage_error(tmp_path):
    one_line_error(cosim("run", "paper", "--plant", tmp_path / "none.fmu", "--out", tmp_path / "o"), 2, "no such file")


def test_debug_shows_the_traceback(tmp_path):
    proc = cosim("--debug", "run", "paper", "--plant", _not_a_zip(tmp_path / "x.fmu"), "--out", tmp_path / "o")
    assert proc.returncode == 2 and "Traceback" in proc.stderr and "not a zip archive" in proc.stderr


# ---- 4. scenario values at the edges --------------------------------------------------------

@pytest.mark.parametrize(("old", "new", "needle"), [
    ("f_d = 0.1 ", "f_d = inf ", "controller.hybrid.f_d must be finite, got inf"),
    ("q_start = [0.0, 0.0] ", "q_start = [nan, 0.0] ", "plant.q_start[0] must be finite, got nan"),
    ("sample_time = 1e-3 ", "sample_time = 1.0 ", "controller.sample_time is invalid"),  # s, not ms
    ("stop_time = 40.0 ", 'stop_time = "40 s" ', "stop_time is invalid: '40 s' is not of type 'number'"),
    ("integration_step = 1e-3 ", "integration_step = 0.1 ", "plant.integration_step is invalid"),
    ("stiffness = 50.0 ", "stiffness = 0.0 ", "stiffness is invalid"),
    ("v_threshold = 0.015 ", "v_threshold = 0 ", "controller.switch.v_threshold is invalid"),
    ("dwell = 0.175 ", "dwell = -0.1 ", "controller.switch.dwell is invalid"),
    ("q_d = [1.5707963267948966, 0.0]", "q_d = [1e7, 0.0]", "controller.free_motion.q_d[0] is invalid"),
    ("[controller]\n", "[controller]\nsample_time_ms = 1\n", "controller.sample_time_ms is not a known key"),
    ("name = ", "name = = ", "not valid TOML"),
])
def test_bad_scenario_value_is_rejected_before_any_output(tmp_path, old, new, needle):
    path = scenario(tmp_path, old, new)
    out = tmp_path / "run"
    one_line_error(cosim("run", path, "--out", out), 2, str(path), needle)
    assert not out.exists()


@pytest.mark.parametrize("stop", ["-1", "0", "nan", "inf", "1e-9"])
def test_bad_stop_time_override_is_rejected(tmp_path, stop):
    one_line_error(cosim("run", "paper", "--stop-time", stop, "--out", tmp_path / "o"), 2, "stop_time override")
    assert not (tmp_path / "o").exists()


def test_unknown_scenario_name(tmp_path):
    one_line_error(cosim("run", "no-such-scenario", "--out", tmp_path / "o"), 2, "neither a file nor a bundled")


@pytest.mark.parametrize(("old", "new", "needle"), [
    ("repeats = 16 ", "repeats = 16\nbogus = 1\n", "bogus is not a known key"),
    ("stop_time = 2.0 ", "stop_time = -2.0 ", "stop_time is invalid"),
    ("repeats = 16 ", 'repeats = "many" ', "repeats is invalid"),
])
def test_malformed_campaign_file_is_rejected(tmp_path, old, new, needle):
    text = (SCENARIOS_DIR.parent / "campaigns" / "example.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    one_line_error(cosim("campaign", path, "--out", tmp_path / "c"), 2, str(path.name), needle)
    assert not (tmp_path / "c").exists()


# ---- 4. output folders that cannot be written -----------------------------------------------

@pytest.mark.parametrize("where", ["under_a_file", "dev_full", "proc"])
def test_unwritable_output_folder_fails_before_simulating(tmp_path, where):
    (tmp_path / "file").write_text("x")
    out = {"under_a_file": tmp_path / "file" / "run", "dev_full": Path("/dev/full"),
           "proc": Path("/proc/sensorless-run")}[where]
    one_line_error(cosim("run", "paper", "--out", out), 2, "is not writable")


@contextlib.contextmanager
def tmpfs(path: Path, size: str):
    """A tiny file system at ``path`` (needs root and mount rights; the test skips otherwise)."""
    path.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_full_disk_fails_before_simulating(tmp_path):
    """The log of the 40 s paper run needs ~10 MB: refused with the numbers before anything is written."""
    with tmpfs(tmp_path / "disk", "128k") as disk:
        (disk / "filler").write_bytes(b"\0" * 100_000)
        one_line_error(cosim("run", "paper", "--out", disk / "run"), 2, "need 9.9 MiB of disk for run.mcap",
                       f"KiB free on {disk / 'run'}")
        assert sorted(p.name for p in (disk / "run").iterdir()) == [LOCK_NAME]  # no probe, no log left behind


def test_disk_filling_up_during_the_run(tmp_path):
    """Another process fills the disk once the run has started (its log needs ~10 MB of the 16 MB)."""
    with tmpfs(tmp_path / "disk", "16m") as disk:
        out = disk / "run"
        proc = subprocess.Popen([*COSIM, "run", "paper", "--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while not (out / "run.mcap").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        with contextlib.suppress(OSError):  # fill what is left but 300 kB
            (disk / "filler").write_bytes(b"\0" * (shutil.disk_usage(disk).free - 300_000))
        stdout, stderr = proc.communicate(timeout=300)
        line = one_line_error(subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr), 1,
                              "No space left")
        assert "run.mcap failed at t = " in line or "writing the figures" in line
        assert not (out / "report.md").exists()
        if (out / "summary.json").exists():
            assert json.loads((out / "summary.json").read_text())["status"] == "failed"
        data, _ = read_run(out / "run.mcap")  # what reached the disk is readable
        assert data.rows > 0 and np.isfinite(data["state.q"][:data.rows]).all()


# ---- 4. a read-only generated/ ----------------------------------------------------------------

def _generate(out: Path, *robots: str) -> subprocess.CompletedProcess:
    args = [a for r in robots for a in ("--robot", r)]
    return subprocess.run([sys.executable, "-m", "codegen.generate", *args, "--out", str(out)], capture_output=True,
                          text=True, timeout=600)


def test_generate_into_a_path_that_is_not_a_folder(tmp_path):
    (tmp_path / "file").write_text("x")
    proc = _generate(tmp_path / "file" / "generated")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"error: cannot write {tmp_path / 'file' / 'generated'}: Not a directory"


def test_read_only_generated(tmp_path):
    """In sync: nothing to write, exit 0. Stale: exit 1 naming the first file, nothing half-written."""
    root = Path(__file__).resolve().parent.parent
    with tmpfs(tmp_path / "generated", "8m") as gen:
        for src in (root / "generated").glob("arm2r_*"):
            (gen / src.name).write_bytes(src.read_bytes())
        stale = gen / "arm2r_laws.c"
        subprocess.run(["mount", "-o", "remount,ro", str(gen)], check=True)
        proc = _generate(gen, "arm2r")
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr
        subprocess.run(["mount", "-o", "remount,rw", str(gen)], check=True)
        stale.write_text("/* stale */\n")
        subprocess.run(["mount", "-o", "remount,ro", str(gen)], check=True)
        proc = _generate(gen, "arm2r")
        assert proc.returncode == 1 and "Traceback" not in proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0] == f"error: cannot write {stale}: Read-only file system"
        assert not any(p.suffix == ".tmp" for p in gen.iterdir())


@pytest.mark.parametrize(("old", "new"), [("g0 = 9.81", "g0 = nan"), ("m = 0.193", "m = -0.193"),
                                          ("g0 = 9.81", "g0 = 9.81\nbogus = 1")])
def test_bad_robot_file_is_a_usage_error(tmp_path, old, new):
    text = (Path(__file__).resolve().parent.parent / "codegen" / "robots" / "arm2r.toml").read_text()
    assert old in text
    bad = tmp_path / "bad_robot.toml"
    bad.write_text(text.replace(old, new, 1))
    proc = subprocess.run([sys.executable, "-m", "codegen.generate", "--robot", str(bad), "--out",
                           str(tmp_path / "gen")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and str(bad) in proc.stderr
    assert not (tmp_path / "gen").exists()


# ---- 4. logs that cannot be reported --------------------------------------------------------

@pytest.mark.parametrize(("content", "needle"), [
    (b"junk\n", "not a readable run log"),
    (b"", "no scenario metadata"),
])
def test_report_of_a_file_that_is_no_run_log(tmp_path, content, needle):
    log = tmp_path / "run.mcap"
    log.write_bytes(content)
    one_line_error(cosim("report", log, "--out", tmp_path / "rep"), 2, needle)
    assert not (tmp_path / "rep").exists()


def test_report_of_a_log_cut_before_its_first_block(tmp_path):
    out = tmp_path / "run"
    assert cosim("run", "paper", "--stop-time", "0.5", "--out", out).returncode == 0
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((out / "run.mcap").read_bytes()[:3000])  # header, schemas, metadata; no chunk
    one_line_error(cosim("report", cut, "--out", tmp_path / "rep"), 2, "holds no complete block of rows")
    assert not (tmp_path / "rep").exists()
