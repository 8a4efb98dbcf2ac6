"""The controller cross-compiled for Cortex-M4F: footprint, no heap or stdio, and QEMU matching the host.

Tests marked ``embedded`` need ``gcc-arm-none-eabi``, ``libnewlib-arm-none-eabi`` and
``qemu-system-arm``; without them they skip naming the missing package, except under
``CI=true`` where they fail. The target replays a recorded 6 s closed-loop run (free motion,
collision at 0.813 s, hybrid switch at 3.103 s) and its outputs are compared with the host
library's at every one of the 6000 samples.
"""

from __future__ import annotations

import ctypes
import functools
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen import binding, cross
from codegen.build import GENERATED, build_controller, library_path
from codegen.embedded import recording, target
from codegen.generate import generate, render_all
from codegen.robot_file import load_robot

#: Stated worst-case stack of sensorless_step, bytes (static analysis and measured on target).
STACK_BOUND = {"single": 1024, "double": 2048}
#: Stated flash of the whole library (the linker keeps less: -ffunction-sections), bytes.
TEXT_BOUND = {"single": 20 * 1024, "double": 32 * 1024}
#: Stated instructions per sensorless_step, worst sample (double is soft-float on the FPv4-SP).
INSTRUCTION_BOUND = {"single": 4000, "double": 100_000}
#: Target vs host, N m: double relative to the signal's peak; single absolute (measured 2.6e-5).
DOUBLE_RELATIVE = 1e-9
SINGLE_ABSOLUTE = 1e-4
PACKAGES = {"arm-none-eabi-gcc": "gcc-arm-none-eabi", "qemu-system-arm": "qemu-system-arm"}
FORBIDDEN = {"malloc", "free", "calloc", "realloc", "printf", "sprintf", "snprintf", "puts", "fopen",
             "fwrite", "fputs", "putchar", "_impure_ptr", "__sF", "stdout", "stderr", "_write", "_sbrk"}
embedded = pytest.mark.embedded


def _missing_packages() -> list[str]:
    """Debian packages to install; newlib (librdimon for semihosting) counts as missing without gcc."""
    missing = [pkg for exe, pkg in PACKAGES.items() if shutil.which(exe) is None]
    if "gcc-arm-none-eabi" in missing or not _has_rdimon():
        missing.append("libnewlib-arm-none-eabi")
    return missing


def _has_rdimon() -> bool:
    """gcc prints the bare name when it finds no such library."""
    proc = subprocess.run(["arm-none-eabi-gcc", "-print-file-name=librdimon.a"], capture_output=True, text=True)
    return Path(proc.stdout.strip()).is_absolute()


@pytest.fixture(scope="session")
def toolchain() -> None:
    missing = _missing_packages()
    if missing:
        message = f"embedded toolchain missing: apt-get install {' '.join(missing)}"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)


@functools.cache
def _recording() -> recording.Recording:
    if not library_path().exists():  # `make test-embedded` only generates
        build_controller()
    return recording.record(6.0)


@functools.cache
def _library(precision: str) -> tuple[Path, dict]:
    lib = cross.build_library("cortex-m4f", precision)
    return lib, cross.size_report("cortex-m4f", precision)


@functools.cache
def _run(precision: str) -> target.TargetRun:
    return target.run(target.build_program(_recording(), precision))


def _external_symbols(lib: Path) -> set[str]:
    """Symbols the archive needs from elsewhere: undefined minus those it defines itself."""
    proc = subprocess.run(["arm-none-eabi-nm", "-g", str(lib)], capture_output=True, text=True, check=True)
    undefined, defined = set(), set()
    for fields in (line.split() for line in proc.stdout.splitlines()):
        if len(fields) == 2 and fields[0] == "U":
            undefined.add(fields[1])
        elif len(fields) == 3:
            defined.add(fields[2])
    return undefined - defined


def test_float_source_makes_literals_and_math_float():
    text = "/* CasADi 3.8.2 */ a0=2.; a1=5.0000000000000000e-01; a2=sin(a1); a3=casadi_fabs(a2); " \
           "a4=1.0000000000000000e-300; x[2]=fmax(a0,a1);"
    assert cross.float_source(text) == (
        "/* CasADi 3.8.2 */ a0=2.f; a1=5.0000000000000000e-01f; a2=sinf(a1); a3=casadi_fabs(a2); "
        f"a4={cross.FLT_MIN_LITERAL}; x[2]=fmaxf(a0,a1);")
    assert np.float32(float(cross.FLT_MIN_LITERAL[:-1])) == np.finfo(np.float32).tiny


def test_generate_writes_only_its_own_files(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("hand-written\n")
    written = generate(load_robot(), tmp_path)
    assert sorted(p.name for p in written) == sorted(render_all(load_robot()))
    assert readme.read_text() == "hand-written\n"
    assert (GENERATED / "README.md").exists()


def _recording_q_meas():
    from cosim.master import simulate
    from cosim.scenario import load_scenario

    data, _ = simulate(load_scenario("paper"), stop_time=5.999)
    return data["state.q_meas"]


@pytest.mark.compiler
def test_recording_has_free_collision_and_hybrid_phases():
    rec = _recording()
    assert rec.counts.shape == (6000, 2)
    np.testing.assert_allclose(rec.counts * np.array(rec.quantum), _recording_q_meas(), rtol=0, atol=1e-12)
    first = {m: rec.t[np.argmax(rec.mode == m)] for m in (binding.Mode.COLLISION, binding.Mode.HYBRID)}
    assert first[binding.Mode.COLLISION] == pytest.approx(0.814, abs=0.05)
    assert first[binding.Mode.HYBRID] == pytest.approx(3.116, abs=0.1)


def test_cross_cli_rejects_unknown_target():
    assert cross.main(["--target", "avr"]) == 2
    assert cross.main(["--precision", "half"]) == 2


@embedded
def test_single_build_leaves_generated_untouched(toolchain, capsys):
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in GENERATED.iterdir()}
    assert cross.main(["--target", "cortex-m4f", "--precision", "single"]) == 0
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in GENERATED.iterdir()} == before
    assert "worst-case stack of sensorless_step" in capsys.readouterr().out
    laws = (cross.build_dir("cortex-m4f", "single") / "generated" / "arm2r_laws.c").read_text()
    assert "sinf(" in laws and " sin(" not in laws and "=2.;" not in laws


#: Soft-float helpers the single build may use: sensorless_step keeps the time t in double
#: (a float t could not resolve 1 ms after ~2000 s): compare, subtract, scale, convert.
TIME_HELPERS = {"__aeabi_d2f", "__aeabi_f2d", "__aeabi_dcmple", "__aeabi_dcmpgt", "__aeabi_dcmplt",
                "__aeabi_dcmpge", "__aeabi_dcmpun", "__aeabi_dsub", "__aeabi_dmul", "__aeabi_dadd"}


@embedded
@pytest.mark.parametrize("precision", ["single", "double"])
def test_library_has_no_heap_stdio_or_globals(toolchain, precision):
    lib, report = _library(precision)
    external = _external_symbols(lib)
    assert not external & FORBIDDEN
    assert not any("printf" in s or "alloc" in s for s in external)
    assert report["data"] == 0 and report["bss"] == 0  # all state in the caller's structs
    assert 0 < report["text"] <= TEXT_BOUND[precision]
    if precision == "single":  # really single: no double libm call; soft double only for the time t
        assert not [s for s in external if s in {"sin", "cos", "sqrt", "exp", "fmax", "fabs"}]
        assert {s for s in external if s.startswith("__aeabi_d")} <= TIME_HELPERS
        assert {"sinf", "cosf", "sqrtf"} <= external


@embedded
@pytest.mark.parametrize("precision", ["single", "double"])
def test_stack_of_step_is_bounded(toolchain, precision):
    _, report = _library(precision)
    static = report["stack_step_bytes"]
    measured = _run(precision).stack_bytes
    assert report["stack_path"][0] == "sensorless_step" and len(report["stack_path"]) >= 2
    # Measured covers libm and soft-float too (not in the static sum), on the same worst path.
    assert static <= measured <= STACK_BOUND[precision]


@embedded
def test_target_double_matches_host(toolchain):
    rec, run = _recording(), _run("double")
    for host, tgt in ((rec.tau, run.tau), (rec.r, run.r), (rec.f, run.f)):
        assert np.abs(tgt - host).max() <= DOUBLE_RELATIVE * np.abs(host).max()
    assert (run.mode == rec.mode).all() and (run.status == 0).all()
    st = binding.structs()
    params, state, output = (ctypes.sizeof(s) for s in (st.Params, st.State, st.Output))
    assert run.struct_sizes == (params, state, output)  # ARM EABI layout equals the host binding's


@embedded
def test_target_single_matches_host(toolchain):
    rec, run = _recording(), _run("single")
    assert np.abs(run.tau - rec.tau).max() <= SINGLE_ABSOLUTE
    assert np.abs(run.r - rec.r).max() <= SINGLE_ABSOLUTE
    # Same mode at every sample: detection and switch on the very same samples as the host.
    assert (run.mode == rec.mode).all() and (run.status == 0).all()


@embedded
@pytest.mark.parametrize("precision", ["single", "double"])
def test_instructions_per_step(toolchain, precision):
    run = _run(precision)
    # SysTick at the board's 25 MHz, one instruction per virtual ns (-icount shift=0).
    assert run.instructions_per_tick == pytest.approx(40.0, rel=1e-3)
    assert 0 < run.instructions.mean() <= run.instructions.max() <= INSTRUCTION_BOUND[precision]
