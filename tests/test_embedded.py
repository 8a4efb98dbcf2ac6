"""The controller cross-compiled for every embedded target: footprint, no heap or stdio, and QEMU matching the host.

Each target of :data:`codegen.targets.TARGETS` (Cortex-M4F, Cortex-M7, RV32IMAFC) is checked in
single and double precision by the same tests. Tests marked ``embedded`` need the target's
cross compiler, C library and QEMU (the Debian packages of its description); without them
they skip naming the missing packages, except under ``CI=true`` where they fail. The target
replays a recorded 6 s closed-loop run (free motion, collision at 0.814 s, hybrid switch at
3.116 s) and its outputs are compared with the host library's at every one of the 6000 samples.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

from codegen import binding, cross
from codegen.build import GENERATED, BuildError, build_controller, library_path
from codegen.embedded import target
from codegen.generate import generate, render_all
from codegen.robot_file import DEFAULT_ROBOT, ROBOTS_DIR, load_robot
from codegen.targets import TARGETS
from cosim import recording
from cosim.scenario import load_scenario


@dataclass(frozen=True)
class Budget:
    """What we state for one (target, precision): flash of the whole library (the linker keeps
    less, -ffunction-sections), worst-case stack of sensorless_step (static and measured), and
    instructions of the worst step, in bytes and instructions."""

    text: int
    stack: int
    instructions: int


#: Stated budgets; double on a single-precision FPU is soft-float. The library holds the fused step
#: (<robot>_step) beside the laws it falls back to (hold torque, the switch step, the other contact
#: model), and the fused step's shared work array is on the stack: 4-9 kB of code and ~400 B of stack
#: more than the four-function step, for 15-18 % fewer instructions per step. The reactions to a
#: collision (sensorless_reaction.c and their laws) brought ~4 kB of code and ~7 % more instructions,
#: the friction and threshold laws of robust detection ~2-5 kB more, the fused step of the tip contact
#: model (<robot>_step_tip) ~5 kB more (32-62 kB in all; the M4F's soft double 53.5 kB of its 56).
#: Bundled scenarios replayed on the targets: the paper's (hybrid law) and a reaction's.
REPLAYS = ("paper", "retract")
BUDGETS = {
    ("cortex-m4f", "single"): Budget(32 * 1024, 1536, 4_500),
    ("cortex-m4f", "double"): Budget(56 * 1024, 2560, 100_000),
    ("cortex-m7", "single"): Budget(32 * 1024, 1536, 3_500),
    ("cortex-m7", "double"): Budget(32 * 1024, 2560, 4_000),
    ("rv32imafc", "single"): Budget(32 * 1024, 1536, 7_000),
    ("rv32imafc", "double"): Budget(64 * 1024, 2560, 250_000),
}
#: Target vs host, N m: double relative to the signal's peak; single absolute (measured 4.7e-5).
DOUBLE_RELATIVE = 1e-9
SINGLE_ABSOLUTE = 1e-4
FORBIDDEN = {"malloc", "free", "calloc", "realloc", "printf", "sprintf", "snprintf", "puts", "fopen",
             "fwrite", "fputs", "putchar", "_impure_ptr", "__sF", "stdout", "stderr", "_write", "_sbrk"}
#: libgcc's soft-float double helpers, by architecture (ARM run-time ABI names, generic GCC names).
SOFT_DOUBLE = {"arm": re.compile(r"__aeabi_(d\w+|f2d|u?i2d|u?l2d)"), "riscv": re.compile(r"__\w+df\d?")}
#: The double multiply, which any double law needs: present exactly when double is soft.
SOFT_DMUL = {"arm": "__aeabi_dmul", "riscv": "__muldf3"}
#: Soft-float helpers the single build may use on a single-precision FPU: sensorless_step keeps
#: the time t in double (a float t could not resolve 1 ms after ~2000 s): compare, subtract,
#: scale, convert.
TIME_HELPERS = {
    "arm": {"__aeabi_d2f", "__aeabi_f2d", "__aeabi_dcmple", "__aeabi_dcmpgt", "__aeabi_dcmplt",
            "__aeabi_dcmpge", "__aeabi_dcmpun", "__aeabi_dsub", "__aeabi_dmul", "__aeabi_dadd"},
    "riscv": {"__truncdfsf2", "__extendsfdf2", "__ledf2", "__gtdf2", "__ltdf2", "__gedf2", "__unorddf2",
              "__subdf3", "__muldf3", "__adddf3"},
}
CASES = [pytest.param(t, p, id=f"{t}-{p}") for t in TARGETS for p in cross.PRECISIONS]
embedded = pytest.mark.embedded


def _toolchain(target_name: str) -> None:
    """Skip (fail under CI) unless the target's packages are installed."""
    missing = TARGETS[target_name].missing_packages()
    if missing:
        message = f"{target_name} toolchain missing: apt-get install {' '.join(missing)}"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)


@functools.cache
def _recording(scenario: str = "paper") -> recording.Recording:
    robot = load_scenario(scenario).controller.robot
    if not library_path(robot).exists():  # `make test-embedded` only generates
        build_controller(robot)
    return recording.record(6.0, scenario)


@functools.cache
def _library(target_name: str, precision: str) -> tuple[Path, dict]:
    _toolchain(target_name)
    lib = cross.build_library(target_name, precision)
    return lib, cross.size_report(target_name, precision)


@functools.cache
def _run(target_name: str, precision: str, scenario: str = "paper") -> target.TargetRun:
    _toolchain(target_name)
    return target.run(target.build_program(_recording(scenario), target_name, precision), target_name)


def _external_symbols(target_name: str, lib: Path) -> set[str]:
    """Symbols the archive needs from elsewhere: undefined minus those it defines itself."""
    proc = subprocess.run([cross.tool("nm", target_name), "-g", str(lib)], capture_output=True, text=True,
                          check=True)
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


def test_cross_cli_rejects_unknown_target_precision_and_robot(capsys):
    assert cross.main(["--target", "avr"]) == 2
    assert "target 'avr' unknown (known: cortex-m4f, cortex-m7, rv32imafc)" in capsys.readouterr().err
    assert cross.main(["--precision", "half"]) == 2
    assert cross.main(["--robot", "no_such_robot"]) == 2
    assert "no_such_robot.toml" in capsys.readouterr().err


def test_every_target_is_complete():
    """Each description names existing files and a known architecture; every pair has a budget."""
    for tgt in TARGETS.values():
        assert tgt.arch in SOFT_DOUBLE and tgt.fpu in cross.PRECISIONS
        for name in (tgt.linker_script, *tgt.startup, f"port_{tgt.arch}.c"):
            assert (target.EMBEDDED / name).is_file(), name
    assert set(BUDGETS) == {(t, p) for t in TARGETS for p in cross.PRECISIONS}


def test_missing_toolchain_names_its_packages():
    absent = dataclasses.replace(TARGETS["rv32imafc"], tool_prefix="no-such-prefix-", qemu=("no-such-qemu",))
    assert absent.missing_packages() == list(absent.packages)
    with pytest.raises(BuildError, match="no-such-prefix-gcc not found: install gcc-riscv64-unknown-elf "
                                         "picolibc-riscv64-unknown-elf"):
        with mock.patch.dict(TARGETS, {"rv32imafc": absent}):
            cross.tool("gcc", "rv32imafc")


@embedded
@pytest.mark.parametrize("target_name", TARGETS)
def test_single_build_leaves_generated_untouched(target_name, capsys):
    _toolchain(target_name)
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in GENERATED.iterdir()}
    assert cross.main(["--target", target_name, "--precision", "single", "--robot", DEFAULT_ROBOT]) == 0
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in GENERATED.iterdir()} == before
    assert "worst-case stack of sensorless_step" in capsys.readouterr().out
    laws = (cross.law_dir(target_name, "single") / cross.law_files()[0]).read_text()
    assert "sinf(" in laws and " sin(" not in laws and "=2.;" not in laws


@embedded
def test_cross_builds_a_robot_file_under_its_robot_name():
    _toolchain("cortex-m4f")
    lib = cross.build_dir("cortex-m4f", "double", "arm3r") / "libarm3r_controller.a"
    lib.unlink(missing_ok=True)
    assert cross.main(["--target", "cortex-m4f", "--robot", str(ROBOTS_DIR / "arm3r.toml")]) == 0
    assert lib.is_file()


@embedded
@pytest.mark.parametrize(("target_name", "precision"), CASES)
def test_library_has_no_heap_stdio_or_globals(target_name, precision):
    lib, report = _library(target_name, precision)
    external = _external_symbols(target_name, lib)
    assert not external & FORBIDDEN
    assert not any("printf" in s or "alloc" in s for s in external)
    assert report["data"] == 0 and report["bss"] == 0  # all state in the caller's structs
    assert 0 < report["text"] <= BUDGETS[target_name, precision].text
    if precision == "single":  # really single: no double libm call
        assert not external & {"sin", "cos", "sqrt", "exp", "fmax", "fabs"}
        assert {"sinf", "cosf"} <= external


@embedded
@pytest.mark.parametrize(("target_name", "precision"), CASES)
def test_double_is_soft_only_without_a_double_fpu(target_name, precision):
    """A double FPU does every double in hardware; a single one leaves double to libgcc."""
    tgt = TARGETS[target_name]
    lib, _ = _library(target_name, precision)
    soft = {s for s in _external_symbols(target_name, lib) if SOFT_DOUBLE[tgt.arch].fullmatch(s)}
    if tgt.fpu == "double":
        assert soft == set()
    elif precision == "double":
        assert SOFT_DMUL[tgt.arch] in soft
    else:  # soft double only for the time t
        assert soft and soft <= TIME_HELPERS[tgt.arch]


@embedded
@pytest.mark.slow
@pytest.mark.parametrize(("target_name", "precision"), CASES)
def test_stack_of_step_is_bounded(target_name, precision):
    _, report = _library(target_name, precision)
    static = report["stack_step_bytes"]
    # The paper's replay runs the hybrid law, the retract replay a reaction's (sensorless_reaction.c):
    # between them every path of the static call graph that the step can take.
    measured = max(_run(target_name, precision, s).stack_bytes for s in REPLAYS)
    assert report["stack_path"][0] == "sensorless_step" and len(report["stack_path"]) >= 2
    # Measured covers libm and soft-float too (not in the static sum); the static sum also covers
    # paths the replay does not take (a law evaluated on its own beside the fused step: the hold
    # torque), so it may exceed the measurement by a little.
    assert static <= 1.02 * measured and max(static, measured) <= BUDGETS[target_name, precision].stack


@embedded
@pytest.mark.slow
@pytest.mark.parametrize(("target_name", "precision"), CASES)
def test_reaction_replay_matches_host(target_name, precision):
    """The ``retract`` scenario on the target: the reaction's torque (the recorded path run backwards,
    then held) and the mode (detection, release) as the host library computed them."""
    rec, run = _recording("retract"), _run(target_name, precision, "retract")
    assert (rec.mode == binding.Mode.COLLISION).any() and (rec.mode[-1] == binding.Mode.FREE)
    tolerance = DOUBLE_RELATIVE * np.abs(rec.tau).max() if precision == "double" else SINGLE_ABSOLUTE
    assert np.abs(run.tau - rec.tau).max() <= tolerance
    assert (run.mode == rec.mode).all() and (run.status == 0).all()


@embedded
@pytest.mark.slow
@pytest.mark.parametrize(("target_name", "precision"), CASES)
def test_target_matches_host(target_name, precision):
    rec, run = _recording(), _run(target_name, precision)
    for host, tgt in ((rec.tau, run.tau), (rec.r, run.r), (rec.f, run.f)):
        if precision == "double":
            assert np.abs(tgt - host).max() <= DOUBLE_RELATIVE * np.abs(host).max()
        else:
            assert np.abs(tgt - host).max() <= SINGLE_ABSOLUTE
    # Same mode at every sample: detection and switch on the very same samples as the host.
    assert (run.mode == rec.mode).all() and (run.status == 0).all()
    # Every 32-bit ABI lays the structs out alike, in double as the host binding does.
    assert run.struct_sizes == _run(next(iter(TARGETS)), precision).struct_sizes
    if precision == "double":
        structs = binding.structs(rec.config.robot)
        assert run.struct_sizes == tuple(ctypes.sizeof(s) for s in (structs.Params, structs.State, structs.Output))


#: The three-joint replay (arm3r_contact: collision of link 2 at 1.17 s, hybrid switch at 3.03 s),
#: each target in the precision of its FPU, relative to each signal's peak (single measured 7.5e-5).
THREE_JOINT_RELATIVE = {"double": 1e-9, "single": 1e-3}


@embedded
@pytest.mark.slow
@pytest.mark.parametrize("target_name", TARGETS)
def test_three_joint_robot_matches_host(target_name):
    """The replay program, the recording and the cross build carry any joint count: n = 3 here."""
    precision = TARGETS[target_name].fpu
    rec, run = _recording("arm3r_contact"), _run(target_name, precision, "arm3r_contact")
    assert rec.counts.shape == (6000, 3) and set(rec.mode) == {binding.Mode.FREE, binding.Mode.COLLISION,
                                                                 binding.Mode.HYBRID}
    for host, tgt in ((rec.tau, run.tau), (rec.r, run.r), (rec.f, run.f)):
        assert tgt.shape == host.shape
        assert np.abs(tgt - host).max() <= THREE_JOINT_RELATIVE[precision] * np.abs(host).max()
    assert (run.mode == rec.mode).all() and (run.status == 0).all()


@embedded
@pytest.mark.slow
@pytest.mark.parametrize(("target_name", "precision"), CASES)
def test_instructions_per_step(target_name, precision):
    run = _run(target_name, precision)
    # The calibration loop confirms the counter counts instructions (-icount shift=0).
    assert run.instructions_per_tick == pytest.approx(TARGETS[target_name].instructions_per_tick, rel=1e-3)
    assert 0 < run.instructions.mean() <= run.instructions.max() <= BUDGETS[target_name, precision].instructions


def test_target_table_is_readable_without_the_venv():
    """``.ci/run`` reads the packages with the system python3 before any dependency is installed."""
    proc = subprocess.run([sys.executable, "-S", "-c", "from codegen.targets import debian_packages; "
                           "print(*debian_packages())"], cwd=README.parent.parent, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == list(dict.fromkeys(p for t in TARGETS.values() for p in t.packages))


README = GENERATED / "README.md"


def test_the_guides_struct_sizes_are_the_bindings():
    # the embedded guide tells the user how much memory params / state / output take in double: they are the
    # host binding's structs (which the cross-compiled targets are checked against, test above)
    found = re.search(r"`sizeof` params / state / output in double is ([\d ]+) / ([\d ]+) / ([\d ]+) B",
                      README.read_text())
    assert found, f"{README} lacks the sentence on the structs' sizes"
    structs = binding.structs(DEFAULT_ROBOT)
    sizes = tuple(ctypes.sizeof(s) for s in (structs.Params, structs.State, structs.Output))
    assert tuple(int(g.replace(" ", "")) for g in found.groups()) == sizes


#: How far (relative) a figure of the README's table may be from the measurement before it is stale.
README_TOLERANCE = 0.05
_NUMBER = re.compile(r"\d{1,3}(?: \d{3})*(?:\.\d+)?(?:e-?\d+)?")


@dataclass(frozen=True)
class Figures:
    """One (target, precision) row of the README's table: bytes, instructions, N m."""

    text: int
    data: int
    bss: int
    stack_static: int
    stack_measured: int
    instructions_mean: float
    instructions_worst: float
    mean_by_mode: tuple[float, float, float]
    difference: float


def _figures(target_name: str, precision: str) -> Figures:
    (_, report), rec, run = _library(target_name, precision), _recording(), _run(target_name, precision)
    by_mode = tuple(float(run.instructions[rec.mode == m].mean())
                    for m in (binding.Mode.FREE, binding.Mode.COLLISION, binding.Mode.HYBRID))
    difference = max(np.abs(run.tau - rec.tau).max(), np.abs(run.r - rec.r).max())
    return Figures(report["text"], report["data"], report["bss"], report["stack_step_bytes"], run.stack_bytes,
                   float(run.instructions.mean()), float(run.instructions.max()), by_mode, float(difference))


def _double_arithmetic(target_name: str, precision: str) -> str:
    if TARGETS[target_name].fpu == "double":
        return "hardware"
    return "soft, time `t` only" if precision == "single" else "soft"


def _row(target_name: str, precision: str, fig: Figures) -> str:
    """The README's table row for ``fig`` (numbers with a space every three digits)."""
    def n(value: float) -> str:
        return f"{round(value):,}".replace(",", " ")

    budget = BUDGETS[target_name, precision]
    mantissa, exponent = f"{fig.difference:.1e}".split("e")
    return " | ".join([
        f"| `{target_name}`", precision, _double_arithmetic(target_name, precision),
        f"{n(fig.text)} / {fig.data} / {fig.bss} B",
        f"{n(fig.stack_static)} / {n(fig.stack_measured)} B (≤ {n(budget.stack)})",
        f"{n(fig.instructions_mean)} / {n(fig.instructions_worst)} (≤ {n(budget.instructions)})",
        " / ".join(n(v) for v in fig.mean_by_mode), f"{mantissa}e{int(exponent)} N m |"])


def _readme_cells(target_name: str, precision: str) -> list[str] | None:
    for line in README.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[:2] == [f"`{target_name}`", precision]:
            return cells
    return None


def _numbers(cell: str) -> list[float]:
    return [float(m.replace(" ", "")) for m in _NUMBER.findall(cell)]


@embedded
@pytest.mark.slow
@pytest.mark.parametrize(("target_name", "precision"), CASES)
def test_readme_table_matches_measurement(target_name, precision):
    fig, budget = _figures(target_name, precision), BUDGETS[target_name, precision]
    expected = _row(target_name, precision, fig)
    cells = _readme_cells(target_name, precision)
    assert cells is not None, f"{README} lacks the row\n{expected}"
    shape = [len(_numbers(c)) for c in cells[3:8]]
    assert shape == [3, 3, 3, 3, 1], f"{README}: row of {target_name} {precision} malformed; it reads\n{expected}"
    sizes, stack, instructions, modes, difference = (_numbers(c) for c in cells[3:8])
    pairs = [(sizes[0], fig.text), (stack[0], fig.stack_static), (stack[1], fig.stack_measured),
             (instructions[0], fig.instructions_mean), (instructions[1], fig.instructions_worst),
             *zip(modes, fig.mean_by_mode, strict=True), (difference[0], fig.difference)]
    stale = [(s, m) for s, m in pairs if s != pytest.approx(m, rel=README_TOLERANCE)]
    exact = [cells[2], sizes[1:], stack[2], instructions[2]]
    assert not stale and exact == [_double_arithmetic(target_name, precision), [fig.data, fig.bss], budget.stack,
                                   budget.instructions], f"{README} is stale ({stale}); the row now reads\n{expected}"
