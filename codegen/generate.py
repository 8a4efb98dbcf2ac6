"""Write the C code of one robot's CasADi functions into ``generated/``.

For robot ``<name>`` this writes ``<name>_dynamics.c/.h``, ``<name>_model.c/.h`` and
``<name>_laws.c/.h`` (one CasADi code generator per group of :mod:`symbolic.functions`,
each file self-contained) and ``<name>_sizes.h`` (dimensions, the largest work-array
sizes of the laws, and the robot's default parameter vector), so that the hand-written C
layer can size every buffer at compile time and needs no heap.

Generation is idempotent: a file is rewritten only when its text changes, so running it
twice leaves ``git diff`` empty and timestamps untouched.

Usage: ``python -m codegen.generate [--robot arm2r] [--out generated] [--check]``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
from pathlib import Path

import casadi as ca

from symbolic.functions import build
from symbolic.parameters import ArmParameters, ParameterError

from .robot_file import load_robot

__all__ = ["CODEGEN_OPTIONS", "generate", "main"]

ROOT = Path(__file__).resolve().parent.parent
#: ``casadi_int = int`` keeps index arithmetic native on 32-bit microcontrollers.
CODEGEN_OPTIONS = {"with_header": True, "casadi_int": "int", "verbose": False}


def _render(functions: list[ca.Function], filename: str, options: dict) -> dict[str, str]:
    """C source and header text of ``functions`` as CasADi writes them."""
    gen = ca.CodeGenerator(filename, options)
    for f in functions:
        gen.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        gen.generate(tmp + "/")
        stem = Path(filename).stem
        return {name: (Path(tmp) / name).read_text() for name in (f"{stem}.c", f"{stem}.h")}


def _sizes_header(params: ArmParameters, laws: list[ca.Function], prefix: str) -> str:
    up = prefix.upper()
    theta = ", ".join(repr(v) for v in params.vector())
    sizes = {k: max(getattr(f, f"sz_{k}")() for f in laws) for k in ("arg", "res", "iw", "w")}
    lines = [
        f"/* Sizes of the generated {prefix} functions (written by codegen.generate; do not edit). */",
        f"#ifndef {up}_SIZES_H",
        f"#define {up}_SIZES_H",
        f"#define {up}_N {params.n} /* joints */",
        f"#define {up}_THETA_SIZE {len(params.vector())} /* [m_i, l_i, I_i, h_i, g0] */",
        f"#define {up}_IDENT_SIZE 6 /* link, distance, force_normal, force_tangential, moment, identifiable */",
        *(f"#define {up}_SZ_{k.upper()} {v}" for k, v in sizes.items()),
        f"/* Parameters of codegen/robots/{prefix}.toml: kg, m, kg m^2, m, m/s^2. */",
        f"#define {up}_THETA_DEFAULT {{{theta}}}",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def render_all(params: ArmParameters, prefix: str | None = None, options: dict | None = None) -> dict[str, str]:
    """Every generated file's text, by file name, without touching the disk."""
    prefix = prefix or params.name
    options = {**CODEGEN_OPTIONS, **(options or {})}
    groups = build(params, prefix)
    files: dict[str, str] = {}
    for group, functions in groups.items():
        files.update(_render(functions, f"{prefix}_{group}.c", options))
    files[f"{prefix}_sizes.h"] = _sizes_header(params, groups["laws"], prefix)
    return files


def generate(params: ArmParameters, out: Path, prefix: str | None = None, options: dict | None = None) -> list[Path]:
    """Write the files of :func:`render_all` into ``out``; return those whose text changed."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    changed = []
    for name, text in render_all(params, prefix, options).items():
        path = out / name
        if path.exists() and path.read_text() == text:
            continue
        tmp = path.with_suffix(path.suffix + ".tmp")
        try:
            tmp.write_text(text)
            tmp.replace(path)
        except OSError as exc:
            with contextlib.suppress(OSError):  # never a half-written file beside the real one
                tmp.unlink(missing_ok=True)
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        changed.append(path)
    return changed


def main(argv: list[str] | None = None) -> int:
    """Command line: generate, or with ``--check`` report stale files and exit 1."""
    ap = argparse.ArgumentParser(prog="python -m codegen.generate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="arm2r", help="bundled robot name or TOML path (default arm2r)")
    ap.add_argument("--out", type=Path, default=ROOT / "generated", help="output folder (default generated/)")
    ap.add_argument("--check", action="store_true", help="do not write; exit 1 if any file is stale")
    args = ap.parse_args(argv)
    try:
        params = load_robot(args.robot)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        stale = [n for n, t in render_all(params).items()
                 if not (args.out / n).exists() or (args.out / n).read_text() != t]
        for name in stale:
            print(f"stale: {args.out / name}", file=sys.stderr)
        return 1 if stale else 0
    try:
        changed = generate(params, args.out)
    except OSError as exc:  # e.g. a read-only generated/ whose files are stale
        print(f"error: cannot write {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    for path in changed:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
