"""Compile the generated C and the controller layer into ``build/lib/lib<name>_controller.so``.

One library per robot: the robot-independent layer of ``codegen/c`` is compiled against the
robot's generated ``<name>_robot.h``, ``<name>_laws.c`` and ``<name>_step.c`` (the fused step,
:data:`codegen.generate.FUSED_STEP`). Only the fused step's file is compiled with
:data:`STEP_FLAGS` (``-O3``): the hand-written layer keeps ``-O2`` and strict IEEE arithmetic, which
its ``isfinite`` checks need (``-ffast-math`` would remove them).

The compiler is called with an argument list (never a shell). Hand-written C is held to
``-Wall -Wextra -Wpedantic -Werror``; CasADi's generated files get the same flags except
``-Wno-unused-parameter`` (its API passes work arrays that small functions do not use).
``--sanitize`` builds an ASan/UBSan variant into ``build/sanitize/lib``. With the environment
variable ``SENSORLESS_SANITIZE=1`` every default path (this library, the plant FMU) is the
sanitized variant, so the same tests run against it (``make sanitize``).

Usage: ``python -m codegen.build [--robot NAME] [--sanitize] [--cc CC]`` (default: every bundled robot).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from .robot_file import DEFAULT_ROBOT, bundled_robots, load_robot

__all__ = ["CONTROLLER_SOURCES", "ROOT", "SANITIZE", "STEP_FLAGS", "VARIANTS", "WARNINGS", "build_controller",
           "compile_shared", "controller_sources", "library_path", "main", "report_builds", "robot_define",
           "sanitized"]

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"
CSRC = Path(__file__).resolve().parent / "c"
WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wshadow"]
GENERATED_RELAX = ["-Wno-unused-parameter"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all"]
#: The hand-written controller layer, compiled with each robot's generated laws into its library.
CONTROLLER_SOURCES = (CSRC / "sensorless_controller.c", CSRC / "sensorless_reaction.c")
#: Flags added for the fused step's generated file only (after the common ones, so -O3 wins over -O2).
#: Without jump threading GCC merges each angle's sin and cos into one sincos call (the threading
#: copies the code after CasADi's ``arg[i] ? arg[i][j] : 0`` tests, so the two calls land on different
#: paths: 2 sin + 2 cos + 1 sincos for the 2R arm's three angles instead of 3 sincos); the values are
#: the same bits (sincos is sin and cos in one call).
STEP_FLAGS = ["-O3", "-fno-thread-jumps"]
#: Variants of the library the benchmark and the tests compare with the default one, each
#: (flags of every file, flags of the fused step's file alone): ``separate`` evaluates every law
#: on its own (the former four-function step), ``fast`` compiles the fused step's file alone with
#: -march=native -ffast-math (never the layer: fast-math removes isfinite).
VARIANTS = {
    "separate": (["-DSENSORLESS_SEPARATE_LAWS"], []),
    "fast": ([], ["-march=native", "-ffast-math"]),
}


class BuildError(RuntimeError):
    """The C compiler failed; the message holds its output."""


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")


def compile_shared(sources: list[Path], output: Path, includes: list[Path], flags: list[str],
                   cc: str | None = None, libraries: tuple[str, ...] = (),
                   extra: dict[Path, list[str]] | None = None) -> Path:
    """Compile ``sources`` into the shared object ``output``; generated files get relaxed flags;
    ``libraries`` are linker arguments after the objects (e.g. a shared library and its rpath).

    ``extra`` maps a source to flags for it alone (the fused step's ``-O3``). Objects are
    written next to ``output`` so a failed build leaves no library behind.
    """
    extra = extra or {}
    cc = cc or os.environ.get("CC", "cc")
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    inc = [f"-I{p}" for p in includes]
    objects = []
    for src in sources:
        obj = output.parent / f"{output.stem}.{Path(src).stem}.o"
        relax = GENERATED_RELAX if Path(src).resolve().parent == GENERATED else []
        _run([cc, *WARNINGS, *relax, "-O2", "-fPIC", "-fvisibility=hidden", *flags, *extra.get(src, []), *inc,
              "-c", str(src), "-o", str(obj)])
        objects.append(str(obj))
    tmp = output.with_suffix(".so.tmp")
    _run([cc, "-shared", *flags, *objects, "-o", str(tmp), *libraries, "-lm"])
    tmp.replace(output)
    return output


def sanitized(sanitize: bool | None = None) -> bool:
    """``sanitize`` if given, else whether ``SENSORLESS_SANITIZE`` asks for the sanitized builds."""
    if sanitize is not None:
        return sanitize
    return os.environ.get("SENSORLESS_SANITIZE", "") not in ("", "0")


def library_path(robot: str = DEFAULT_ROBOT, sanitize: bool | None = None) -> Path:
    """Where the controller library of ``robot`` is built (sanitized variant: see :func:`sanitized`)."""
    sanitize = sanitized(sanitize)
    return ROOT / "build" / ("sanitize/lib" if sanitize else "lib") / f"lib{robot}_controller.so"


def robot_define(robot: str) -> str:
    """The compiler flag that binds the controller layer to ``robot``'s generated header."""
    return f'-DSENSORLESS_ROBOT_HEADER="{robot}_robot.h"'


def controller_sources(robot: str, generated: Path = GENERATED) -> tuple[Path, ...]:
    """The C files of ``robot``'s controller: the hand-written layer, its laws, its fused step (last)."""
    return *CONTROLLER_SOURCES, generated / f"{robot}_laws.c", generated / f"{robot}_step.c"


def build_controller(robot: str = DEFAULT_ROBOT, sanitize: bool | None = None, cc: str | None = None,
                     variant: str | None = None) -> Path:
    """Build the controller library of ``robot`` (generated files must exist); return its path.

    ``variant`` (a key of :data:`VARIANTS`) builds ``build/lib/variants/lib<robot>_controller_<variant>.so``.
    """
    sanitize = sanitized(sanitize)
    common, step_only = VARIANTS[variant] if variant else ([], [])
    sources = controller_sources(robot)
    for generated in sources[len(CONTROLLER_SOURCES):]:
        if not generated.exists():
            raise BuildError(f"{generated} is missing: run `make codegen ROBOT={robot}` (python -m codegen.generate)")
    flags = ["-DCASADI_SYMBOL_EXPORT=__attribute__((visibility(\"default\")))", "-DSENSORLESS_EXPORT",
             robot_define(robot)]
    if sanitize:
        flags += [*SANITIZE, "-g"]
    out = library_path(robot, sanitize)
    if variant:
        out = out.parent / "variants" / f"lib{robot}_controller_{variant}.so"
    return compile_shared(list(sources), out, [GENERATED, CSRC], [*flags, *common], cc,
                          extra={sources[-1]: [*STEP_FLAGS, *step_only]})


def report_builds(builds) -> int:
    """Print each path ``builds()`` yields (a callable, so that its errors are caught here too); the
    exit code of a build command.

    A compiler failure is exit 1 with its output; a robot file that does not load is exit 2
    with the field and the file (:class:`symbolic.parameters.ParameterError`).
    """
    try:
        for path in builds():
            print(f"built {path}")
    except BuildError as exc:
        print(f"error: build failed: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    ap = argparse.ArgumentParser(prog="python -m codegen.build", description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", action="append", help="robot name; repeatable (default: every bundled robot)")
    ap.add_argument("--sanitize", action="store_true", help="ASan + UBSan build into build/sanitize/lib")
    ap.add_argument("--cc", default=None, help="C compiler (default $CC or cc)")
    args = ap.parse_args(argv)
    return report_builds(lambda: (build_controller(load_robot(r).name, args.sanitize, args.cc)
                                  for r in args.robot or bundled_robots()))


if __name__ == "__main__":
    sys.exit(main())
