"""The paper scenario in plain C (``tests/c/closed_loop.c``) under memory checkers.

The driver loads the controller library and the plant FMU's binary with ``dlopen``, runs
the paper's 40 s closed loop and the FMU's error and state paths, and frees everything, so a
checker sees every allocation without the noise of a Python interpreter:

- always: the driver against the normal builds, checked against the Python run's events;
- under ``make sanitize`` (``SENSORLESS_SANITIZE=1``): built with ASan/UBSan against the
  sanitized builds, LeakSanitizer on: zero errors, zero leaks;
- under ``make valgrind`` (``SENSORLESS_VALGRIND=1``): valgrind memcheck with
  ``--leak-check=full``: zero errors, no definitely/indirectly/possibly lost block.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from codegen.build import GENERATED, SANITIZE, build_controller, library_path, robot_define, sanitized
from codegen.robot_file import DEFAULT_ROBOT
from cosim.plant.build import FMI_HEADERS, build_fmu, fmu_path
from cosim.plant.generate import model_identifier
from cosim.scenario import load_scenario

pytestmark = [pytest.mark.compiler, pytest.mark.cosim]

ROOT = Path(__file__).resolve().parent.parent
DRIVER = ROOT / "tests" / "c" / "closed_loop.c"
SANITIZED = sanitized()


def _plant_binary(tmp: Path) -> Path:
    fmu = build_fmu("3.0")
    unzip = Path(extract(str(fmu), str(tmp / "fmu")))
    return next((unzip / "binaries").glob(f"*/{model_identifier()}.so"))


def _write_params(path: Path, fmu: Path) -> None:
    paper = load_scenario("paper")
    vrs = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    lines = "".join(f"{vrs[name]} {float(value)!r}\n" for name, value in paper.plant_parameters.items())
    path.write_bytes(bytes(paper.controller.to_struct()) + lines.encode())


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    """(command prefix, environment) of the built driver with its three arguments."""
    tmp = tmp_path_factory.mktemp("closed_loop")
    build_controller()
    exe = tmp / "closed_loop"
    include = ROOT / "build" / ("sanitize/plant" if SANITIZED else "plant") / DEFAULT_ROBOT / "include"
    flags = [*SANITIZE] if SANITIZED else []
    cc = os.environ.get("CC", "cc")
    subprocess.run([cc, "-std=c99", "-D_POSIX_C_SOURCE=200809L", robot_define(DEFAULT_ROBOT),
                    "-Wall", "-Wextra", "-Werror", "-g", "-O1", *flags,
                    f"-I{ROOT / 'codegen' / 'c'}", f"-I{GENERATED}", f"-I{include}", "-isystem", str(FMI_HEADERS),
                    str(DRIVER), "-o", str(exe), "-ldl"], check=True)
    params = tmp / "paper.params"
    _write_params(params, fmu_path("3.0"))
    env = dict(os.environ)
    env.pop("LD_PRELOAD", None)  # the driver links its own sanitizer runtime
    env["ASAN_OPTIONS"] = "detect_leaks=1:abort_on_error=0:exitcode=86"
    return [str(exe), str(library_path()), str(_plant_binary(tmp)), str(params)], env


def _events(stdout: str) -> dict[str, float]:
    return {k: float(v) for k, v in (item.split("=") for item in stdout.split())}


def test_closed_loop_paper_scenario_in_c(driver):
    """40 s of the paper: detection of link 2 at ~0.81 s, switch at ~3.1 s, as the Python run."""
    cmd, env = driver
    proc = subprocess.run([*cmd, "40"], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "LeakSanitizer" not in proc.stderr and "runtime error" not in proc.stderr, proc.stderr
    ev = _events(proc.stdout)
    assert 0.79 < ev["t_detect"] < 0.85 and ev["link"] == 2
    assert 2.5 < ev["t_switch"] < 4.0 and ev["mode"] == 2
    assert ev["fmu_errors"] == 6  # the deliberate wrong calls, each logged once


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("SENSORLESS_VALGRIND") != "1", reason="run by `make valgrind`")
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
@pytest.mark.skipif(SANITIZED, reason="valgrind runs the normal builds")
def test_closed_loop_under_valgrind_has_no_error_and_no_leak(driver):
    cmd, env = driver
    stop = os.environ.get("SENSORLESS_VALGRIND_STOP_TIME", "40")
    proc = subprocess.run(["valgrind", "--error-exitcode=99", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect,possible",
                           "--show-leak-kinds=definite,indirect,possible", "--track-origins=yes", *cmd, stop],
                          capture_output=True, text=True, env=env, timeout=1800)
    sys.stderr.write(proc.stderr[-2000:])
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "ERROR SUMMARY: 0 errors" in proc.stderr
    assert "definitely lost: 0" in proc.stderr or "All heap blocks were freed" in proc.stderr
    if stop == "40":
        assert _events(proc.stdout)["link"] == 2
