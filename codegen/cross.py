"""Cross-compile the controller into a static library for a microcontroller and report its footprint.

For each target of :data:`codegen.targets.TARGETS` (Cortex-M4F, Cortex-M7, RV32IMAFC) the
hand-written layer and one robot's generated laws are compiled with the target's cross gcc
under the host build's strict warnings into ``build/<target>-<precision>/<robot>/lib<robot>_controller.a``.
``--precision single`` renders a ``float`` variant of the laws into
``build/<target>-single/<robot>/generated/`` (``generated/`` is never touched): CasADi's constants become
``f`` literals and its math calls ``sinf``-style, and ``-Wdouble-promotion -Werror`` proves no
double arithmetic is left. The size report (``size_report.json``, also printed) holds
``text``/``data``/``bss`` from the target's ``size`` and the worst-case stack of
``sensorless_step``: the largest sum of ``-fstack-usage`` frames along any path of the
``-fcallgraph-info`` call graph, indirect calls resolved to every generated law; library
routines outside the archive (libm, soft-float) are listed, not counted.

Usage: ``python -m codegen.cross --target cortex-m4f|cortex-m7|rv32imafc [--precision single|double]
[--robot NAME ...]`` (default: every bundled robot).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from .build import CONTROLLER_SOURCES, GENERATED, GENERATED_RELAX, ROOT, WARNINGS, BuildError, _run, robot_define
from .generate import render_all
from .robot_file import DEFAULT_ROBOT, bundled_robots, load_robot
from .targets import TARGETS, Target

__all__ = ["PRECISIONS", "TARGETS", "StackReport", "build_dir", "build_library", "compile_objects", "float_source",
           "law_dir", "law_files", "law_names", "library_name", "main", "render_float_laws", "robot_name",
           "size_report", "stack_report", "target", "target_flags", "tool"]

CSRC = Path(__file__).resolve().parent / "c"
OPTIMIZE = ["-O2", "-ffunction-sections", "-fdata-sections"]
#: Extra flags by precision; single must compile without one implicit double.
PRECISIONS = {"double": [], "single": ["-DSENSORLESS_SINGLE", "-Dcasadi_real=float", "-Wdouble-promotion"]}
STEP = "sensorless_step"

# A C floating literal as CasADi writes it (5.0000000000000000e-01, 2.), not part of 3.8.2 or a name.
_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)(?![\w.])")
_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log",
         "log10", "sqrt", "pow", "fabs", "fmax", "fmin", "floor", "ceil", "fmod", "erf", "copysign")
_MATH_CALL = re.compile(r"\b(" + "|".join(_MATH) + r")\(")
FLT_MIN, FLT_MAX = 1.1754943508222875e-38, 3.4028234663852886e38
#: Nonzero constants below FLT_MIN are guards against division by zero (e.g. 1e-300):
#: in float they keep their role as the smallest normal float instead of becoming 0.
FLT_MIN_LITERAL = "1.17549435e-38f"


def _float_literal(match: re.Match) -> str:
    text = match.group(1)
    value = abs(float(text))
    if value > FLT_MAX:
        raise BuildError(f"constant {text} does not fit a float")
    if 0 < value < FLT_MIN:
        return FLT_MIN_LITERAL
    return text + "f"


def float_source(text: str) -> str:
    """CasADi C text with float literals (``2.f``) and float math calls (``sinf(``).

    Parameters
    ----------
    text : str
        A file written by CasADi for ``casadi_real`` = ``float``.
    """
    return _MATH_CALL.sub(lambda m: m.group(1) + "f(", _LITERAL.sub(_float_literal, text))


def robot_name(robot: str | Path = DEFAULT_ROBOT) -> str:
    """The name a robot's artefacts carry, for a bundled name or a robot file path (``robot`` below)."""
    return load_robot(robot).name


def library_name(robot: str | Path = DEFAULT_ROBOT) -> str:
    """File name of the static library, ``lib<robot>_controller.a``."""
    return f"lib{robot_name(robot)}_controller.a"


def law_files(robot: str | Path = DEFAULT_ROBOT) -> tuple[str, ...]:
    """The generated files a controller build needs: laws source and header, sizes and robot headers,
    then the fused step's source, header and argument indices."""
    name = robot_name(robot)
    return (f"{name}_laws.c", f"{name}_laws.h", f"{name}_sizes.h", f"{name}_robot.h", f"{name}_step.c",
            f"{name}_step.h", f"{name}_step_io.h")


def build_dir(target: str, precision: str, robot: str | Path = DEFAULT_ROBOT) -> Path:
    """``build/<target>-<precision>/<robot>``, where every cross-build product of that triple goes."""
    return ROOT / "build" / f"{target}-{precision}" / robot_name(robot)


def law_dir(target: str, precision: str, robot: str | Path = DEFAULT_ROBOT) -> Path:
    """Folder of the laws a build compiles: ``generated/`` for double, its float rendering for single."""
    return GENERATED if precision == "double" else build_dir(target, precision, robot) / "generated"


def render_float_laws(out: Path, robot: str | Path = DEFAULT_ROBOT) -> None:
    """Write the float rendering of the robot's laws into ``out`` (files rewritten only when their text changes)."""
    out.mkdir(parents=True, exist_ok=True)
    files = render_all(load_robot(robot), options={"casadi_real": "float"})
    for name in law_files(robot):
        text = float_source(files[name])
        path = out / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def target(name: str) -> Target:
    """The description of target ``name``; :class:`BuildError` listing the known ones otherwise."""
    if name not in TARGETS:
        raise BuildError(f"target {name!r} unknown (known: {', '.join(TARGETS)})")
    return TARGETS[name]


def tool(name: str, target_name: str) -> str:
    """Path of the target's ``<prefix><name>``; :class:`BuildError` naming the packages when missing."""
    tgt = target(target_name)
    path = tgt.tool(name)
    if path is None:
        raise BuildError(f"{tgt.tool_prefix}{name} not found: install {' '.join(tgt.packages[:2])}")
    return path


def compile_objects(sources: list[Path], objdir: Path, includes: list[Path], target_name: str, flags: list[str],
                    relaxed: Path | None = None) -> list[Path]:
    """Compile each source to ``objdir/<stem>.o`` (with its ``.su`` and ``.ci``); return the objects.

    Parameters
    ----------
    sources : list of Path
        C files; those in ``relaxed`` (generated code) get the host build's relaxed warnings.
    target_name : str
        Key of :data:`TARGETS` (selects the compiler).
    flags : list of str
        Target, optimisation and precision flags (:func:`target_flags`).
    """
    objdir.mkdir(parents=True, exist_ok=True)
    inc = [f"-I{p}" for p in includes]
    objects = []
    for src in sources:
        obj = objdir / f"{Path(src).stem}.o"
        relax = GENERATED_RELAX if relaxed is not None and Path(src).resolve().parent == relaxed.resolve() else []
        _run([tool("gcc", target_name), *WARNINGS, *relax, *flags, "-fstack-usage", "-fcallgraph-info=su", *inc,
              "-c", str(src), "-o", str(obj)])
        objects.append(obj)
    return objects


def target_flags(target_name: str, precision: str, robot: str | Path = DEFAULT_ROBOT) -> list[str]:
    """Every compiler flag of a (target, precision, robot) build."""
    tgt = target(target_name)
    if precision not in PRECISIONS:
        raise BuildError(f"precision {precision!r} must be one of {', '.join(PRECISIONS)}")
    return [*tgt.cflags, *OPTIMIZE, *PRECISIONS[precision], robot_define(robot_name(robot))]


def build_library(target_name: str = "cortex-m4f", precision: str = "double",
                  robot: str | Path = DEFAULT_ROBOT) -> Path:
    """Build ``build/<target>-<precision>/<robot>/lib<robot>_controller.a``; return its path."""
    flags = target_flags(target_name, precision, robot)
    laws = law_dir(target_name, precision, robot)
    if precision == "single":
        render_float_laws(laws, robot)
    elif not (laws / law_files(robot)[0]).exists():
        raise BuildError(f"{laws / law_files(robot)[0]} is missing: run `make generate ROBOT={robot}`")
    out = build_dir(target_name, precision, robot)
    files = law_files(robot)
    objects = compile_objects([*CONTROLLER_SOURCES, laws / files[0], laws / files[4]], out / "obj",
                              [laws, CSRC], target_name, flags, relaxed=laws)
    lib = out / library_name(robot)
    tmp = lib.with_suffix(".a.tmp")
    tmp.unlink(missing_ok=True)
    _run([tool("ar", target_name), "rcs", str(tmp), *map(str, objects)])
    tmp.replace(lib)
    return lib


@dataclass(frozen=True)
class StackReport:
    """Worst-case stack of one function over its static call tree.

    Attributes
    ----------
    bytes : int
        Largest sum of frame sizes along a call path, bytes.
    path : list of str
        That path, caller first.
    external : list of str
        Callees outside the analysed objects (libm, libgcc, libc), not counted.
    """

    bytes: int
    path: list[str]
    external: list[str]


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?\\n[^"]*?(?:\\n(\d+) bytes \((\w+)\))?"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
INDIRECT = "__indirect_call"


def _call_graph(ci_files: list[Path]) -> tuple[dict[str, int], dict[str, set[str]]]:
    """Frame bytes of each defined function and the callees of each, from ``.ci`` files."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    for path in ci_files:
        text = path.read_text()
        for name, size, kind in _NODE.findall(text):
            if size:
                if kind != "static":
                    raise BuildError(f"{path}: {name} has a {kind} stack frame; no bound can be stated")
                frames[name] = int(size)
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    return frames, calls


def stack_report(ci_files: list[Path], root: str = STEP, indirect: list[str] | None = None) -> StackReport:
    """Worst-case stack of ``root`` from GCC's ``-fcallgraph-info=su`` files.

    Parameters
    ----------
    ci_files : list of Path
        One ``.ci`` per object of the library.
    indirect : list of str, optional
        Possible targets of an indirect call (the generated laws); required if one occurs.
    """
    frames, calls = _call_graph(ci_files)
    external: set[str] = set()
    best: dict[str, tuple[int, list[str]]] = {}

    def worst(name: str, stack: tuple[str, ...]) -> tuple[int, list[str]]:
        if name in stack:
            raise BuildError(f"recursion through {name}: no static stack bound")
        if name not in best:
            callees: set[str] = set()
            for callee in calls.get(name, ()):
                if callee == INDIRECT:
                    if not indirect:
                        raise BuildError(f"{name} makes an indirect call with no known targets")
                    callees.update(indirect)
                elif callee in frames:
                    callees.add(callee)
                else:
                    external.add(callee)
            deepest = max((worst(c, (*stack, name)) for c in sorted(callees)), default=(0, []))
            best[name] = (frames[name] + deepest[0], [name, *deepest[1]])
        return best[name]

    total, path = worst(root, ())
    return StackReport(total, path, sorted(external))


def law_names(laws: Path, robot: str | Path = DEFAULT_ROBOT) -> list[str]:
    """Entry points of the generated laws (the possible targets of the layer's indirect calls)."""
    header = (laws / law_files(robot)[1]).read_text()
    return sorted(set(re.findall(rf"^int ({re.escape(robot_name(robot))}_\w+)\(const casadi_real\*\* arg", header,
                                 re.MULTILINE)))


def size_report(target_name: str = "cortex-m4f", precision: str = "double",
                robot: str | Path = DEFAULT_ROBOT) -> dict:
    """Sizes (bytes) of the built library and the worst-case stack of :data:`STEP`; written to JSON."""
    out = build_dir(target_name, precision, robot)
    lib = out / library_name(robot)
    proc = subprocess.run([tool("size", target_name), "-B", str(lib)], capture_output=True, text=True, check=True)
    keys = ("text", "data", "bss")
    objects = {}
    for line in proc.stdout.splitlines()[1:]:
        fields = line.split()  # text data bss dec hex name (ex archive)
        objects[fields[5]] = dict(zip(keys, map(int, fields[:3]), strict=True))
    sizes = {key: sum(obj[key] for obj in objects.values()) for key in keys}
    stack = stack_report(sorted((out / "obj").glob("*.ci")),
                         indirect=law_names(law_dir(target_name, precision, robot), robot))
    report = {"target": target_name, "robot": robot_name(robot), "precision": precision,
              "library": str(lib.relative_to(ROOT)), **sizes,
              "objects": objects, "stack_step_bytes": stack.bytes, "stack_path": stack.path,
              "stack_external_not_counted": stack.external}
    (out / "size_report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def main(argv: list[str] | None = None) -> int:
    """Command line: build the library, write and print its size report."""
    ap = argparse.ArgumentParser(prog="python -m codegen.cross", description=__doc__.split("\n\n")[0],
                                 epilog="example: python -m codegen.cross --target cortex-m4f --precision single")
    ap.add_argument("--target", default="cortex-m4f", help=f"one of {', '.join(TARGETS)}")
    ap.add_argument("--precision", default="double", help="double (default) or single")
    ap.add_argument("--robot", action="append",
                    help="bundled robot name or robot file path; repeatable (default: every bundled robot)")
    args = ap.parse_args(argv)
    robots = args.robot or bundled_robots()
    try:
        target_flags(args.target, args.precision)
        for robot in robots:
            load_robot(robot)
    except (BuildError, ValueError) as exc:  # ParameterError: a robot file that does not load
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for robot in robots:
        try:
            lib = build_library(args.target, args.precision, robot)
            report = size_report(args.target, args.precision, robot)
        except BuildError as exc:
            print(f"error: cross build failed: {exc}", file=sys.stderr)
            return 1
        print(f"built {lib}")
        print(f"text {report['text']} B, data {report['data']} B, bss {report['bss']} B; "
              f"worst-case stack of {STEP} {report['stack_step_bytes']} B via {' -> '.join(report['stack_path'])}")
        print(f"wrote {build_dir(args.target, args.precision, robot) / 'size_report.json'}")
    return 0

if __name__ == "__main__":
    sys.exit(main())
