"""Write the C code of one robot's CasADi functions into ``generated/``.

For robot ``<name>`` this writes ``<name>_dynamics.c/.h``, ``<name>_model.c/.h`` and
``<name>_laws.c/.h`` (one CasADi code generator per group of :mod:`symbolic.functions`,
each file self-contained), ``<name>_sizes.h`` (dimensions, the largest work-array sizes of
the laws, and the robot's default parameter vector) and ``<name>_robot.h``, which binds the
robot-independent controller layer to this robot (``SENSORLESS_N``, ``SENSORLESS_LAW(fn)``
-> ``<name>_fn`` ...), so that the hand-written C sizes every buffer at compile time, needs
no heap and names no robot. Every artefact is named after the robot, acados-style.

``<name>_step.c/.h`` and ``<name>_step_io.h`` are the controller's fused step, the laws of
:data:`FUSED_STEP` as one function with shared subexpressions (:mod:`codegen.fused`), with index
macros of its arguments by name; a planar arm's file holds ``<name>_step_tip`` too, the same step
with the tip contact model (:func:`fused_steps`).

``<name>_dynamics.c`` is the model for users on a host: it is generated with CasADi's own
``casadi_int`` so that ``casadi.external("<name>_mass_matrix", "lib.so")`` loads it. The
files the controller and the plant compile use ``casadi_int = int``, native on 32-bit
microcontrollers (they are called only from our C, never through ``casadi.external``).

Generation is idempotent: a file is rewritten only when its text changes, so running it
twice leaves ``git diff`` empty and timestamps untouched.

Usage: ``python -m codegen.generate [--robot NAME|PATH] [--out generated] [--check]`` (default:
every bundled robot of ``codegen/robots``).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
from pathlib import Path

import casadi as ca

from symbolic.friction import FRICTION_LAYOUT, friction_size
from symbolic.functions import build
from symbolic.parameters import ArmParameters, ParameterError

from .fused import collision_threshold, fuse, io_names, velocity_estimate
from .robot_file import bundled_robots, load_robot

__all__ = ["CODEGEN_OPTIONS", "FUSED_STEP", "HOST_GROUPS", "fused_step", "fused_steps", "generate", "main",
           "render_all"]

ROOT = Path(__file__).resolve().parent.parent
#: ``casadi_int = int`` keeps index arithmetic native on 32-bit microcontrollers.
CODEGEN_OPTIONS = {"with_header": True, "casadi_int": "int", "verbose": False}
#: Groups generated with CasADi's default ``casadi_int`` (``long long``): the documented host
#: contract, loadable with ``casadi.external``.
HOST_GROUPS = ("dynamics",)
#: The laws the controller's fused step (``<name>_step``, :mod:`codegen.fused`) computes in one
#: function, in order; an entry ``(name, (law, ...))`` is the first of those laws the robot has,
#: its outputs named after ``name`` (the contact estimate: the planar internal model, else the tip
#: model of a spatial arm; the other model is evaluated on its own when a run selects it). The first
#: two select between a law and what the layer has (:func:`codegen.fused.selecting`): the observer's
#: velocity or another estimator's, the dynamic threshold or the fixed one.
#: Adding a generated law to the step is one line here.
FUSED_STEP = (
    "velocity_estimate",
    "collision_threshold",
    "residual_step",
    "isolated_link",
    "computed_torque",
    "hybrid_torque",
    ("identify", ("identify_internal", "identify_tip")),
)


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
    ident = next(f for f in laws if f.name().startswith(f"{prefix}_identify_")).size1_out(0)
    lines = [
        f"/* Sizes of the generated {prefix} functions (written by codegen.generate; do not edit). */",
        f"#ifndef {up}_SIZES_H",
        f"#define {up}_SIZES_H",
        f"#define {up}_N {params.n} /* joints */",
        f"#define {up}_THETA_SIZE {len(params.vector())} /* {params.theta_layout} */",
        f"#define {up}_THETA_POSITIVE_INDEX {{{', '.join(map(str, params.theta_positive))}}}"
        " /* entries of theta that must be > 0 */",
        f"#define {up}_IDENT_SIZE {ident} /* link, distance, force_normal, force_tangential, moment, identifiable */",
        f"#define {up}_FRICTION_SIZE {friction_size(params.n)} /* {FRICTION_LAYOUT} */",
        *(f"#define {up}_SZ_{k.upper()} {v}" for k, v in sizes.items()),
        f"/* Default parameters of {prefix}, from its robot file: {params.theta_units}. */",
        f"#define {up}_THETA_DEFAULT {{{theta}}}",
        *_contact_point_lines(params, laws, prefix),
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _contact_point_lines(params, laws: list[ca.Function], prefix: str) -> list[str]:
    """Size and default (each link's tip in its own frame) of the point law's ``contact_point`` input, if any."""
    law = next((f for f in laws if f.name() == f"{prefix}_identify_point"), None)
    if law is None:
        return []
    from symbolic.functions import link_tips, model_of

    up = prefix.upper()
    tips = ", ".join(repr(float(v)) for v in link_tips(model_of(params)).T.full().ravel())
    return [f"#define {up}_CONTACT_POINT_SIZE {law.numel_in(4)} /* 3 x n, m: link k's assumed contact point in "
            "its frame */",
            f"#define {up}_CONTACT_POINT_DEFAULT {{{tips}}} /* each link's tip (the next joint's origin) */"]


#: What the controller layer needs of a robot, in its own generic names.
_ROBOT_ALIASES = ("N", "THETA_SIZE", "THETA_POSITIVE_INDEX", "IDENT_SIZE", "FRICTION_SIZE", "SZ_IW", "SZ_W")


def _robot_header(prefix: str, laws: list[ca.Function], steps: list[ca.Function]) -> str:
    up = prefix.upper()
    has_internal = int(any(f.name() == f"{prefix}_identify_internal" for f in laws))
    has_point = int(any(f.name() == f"{prefix}_identify_point" for f in laws))
    has_step_tip = int(any(f.name() == f"{prefix}_step_tip" for f in steps))  # of fused_steps
    lines = [
        f"/* Binds the robot-independent controller layer (codegen/c) to {prefix}: build it with",
        f' * -DSENSORLESS_ROBOT_HEADER=\'"{prefix}_robot.h"\' (written by codegen.generate; do not edit). */',
        f"#ifndef {up}_ROBOT_H",
        f"#define {up}_ROBOT_H",
        f'#include "{prefix}_sizes.h"',
        f'#define SENSORLESS_ROBOT_NAME "{prefix}"',
        f'#define SENSORLESS_LAWS_HEADER "{prefix}_laws.h"',
        f"#define SENSORLESS_LAW(fn) {prefix}_##fn",
        *(f"#define SENSORLESS_{k} {up}_{k}" for k in _ROBOT_ALIASES),
        f"#define SENSORLESS_HAS_IDENTIFY_INTERNAL {has_internal} /* the planar 'internal' contact model */",
        f"#define SENSORLESS_HAS_IDENTIFY_POINT {has_point} /* the contact model at a given point per link */",
        *([f"#define SENSORLESS_CONTACT_POINT_SIZE {up}_CONTACT_POINT_SIZE",
           f"#define SENSORLESS_CONTACT_POINT_DEFAULT {up}_CONTACT_POINT_DEFAULT"] if has_point else []),
        f'#define SENSORLESS_STEP_HEADER "{prefix}_step.h" /* the fused step, codegen.generate.FUSED_STEP */',
        f'#include "{prefix}_step_io.h"',
        f"#define SENSORLESS_STEP {prefix}_step",
        f"#define SENSORLESS_HAS_STEP_TIP {has_step_tip} /* 1: {prefix}_step_tip, the fused step of the tip model */",
        *([f"#define SENSORLESS_STEP_TIP {prefix}_step_tip"] if has_step_tip else []),
        f"#define SENSORLESS_STEP_IN(x) {up}_STEP_IN_##x",
        f"#define SENSORLESS_STEP_OUT(x) {up}_STEP_OUT_##x",
        *(f"#define SENSORLESS_STEP_SZ_{k} {up}_STEP_SZ_{k}" for k in ("ARG", "RES", "IW", "W")),
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _scene_header(prefix: str, scene: list[ca.Function]) -> str:
    """Binds the writer of the log's 3D topics (cosim/c/scene_rows.c) to the robot's scene functions."""
    up = prefix.upper()
    sizes = {k: max(getattr(f, f"sz_{k}")() for f in scene) for k in ("arg", "res", "iw", "w")}
    return "\n".join([f"#ifndef {up}_SCENE_BINDING_H", f"#define {up}_SCENE_BINDING_H",
                      f'#define SENSORLESS_SCENE_HEADER "{prefix}_scene.h" /* symbolic.scene_kinematics */',
                      *(f"#define SENSORLESS_SCENE_SZ_{k.upper()} {v}" for k, v in sizes.items()), "#endif", ""])


def fused_step(laws: list[ca.Function], prefix: str, fold_theta=None, choice: str | None = None) -> ca.Function:
    """``<prefix>_step``: the :data:`FUSED_STEP` laws of ``laws`` as one function (θ folded if given).

    ``choice`` (a law of an entry with alternatives, e.g. ``identify_tip``) takes that law for its
    entry, in ``<prefix>_step_<what follows the entry's name>`` (``arm2r_step_tip``); else each
    entry takes the first of its laws the robot has.
    """
    by_name = {f.name().removeprefix(f"{prefix}_"): f for f in laws}
    by_name["velocity_estimate"] = velocity_estimate(by_name["velocity_observer"], f"{prefix}_velocity_estimate")
    by_name["collision_threshold"] = collision_threshold(by_name["threshold"], f"{prefix}_collision_threshold")
    entries = [(entry, (entry,)) if isinstance(entry, str) else entry for entry in FUSED_STEP]
    members = [(name, by_name[choice if choice in alternatives else next(a for a in alternatives if a in by_name)])
               for name, alternatives in entries]
    suffix = next((choice.removeprefix(f"{name}_") for name, alternatives in entries if choice in alternatives), None)
    return fuse(f"{prefix}_step" + (f"_{suffix}" if suffix else ""), members,
                None if fold_theta is None else {"theta": fold_theta})


def fused_steps(laws: list[ca.Function], prefix: str, fold_theta=None) -> list[ca.Function]:
    """``<prefix>_step`` and one step for every other law of an entry's alternatives the robot has
    (a planar arm's ``<prefix>_step_tip``: a run with the tip contact model gets its estimate from a
    fused step too). Same inputs and outputs, by name, in every one."""
    names = {f.name().removeprefix(f"{prefix}_") for f in laws}
    others = [law for entry in FUSED_STEP if not isinstance(entry, str)
              for law in [a for a in entry[1] if a in names][1:]]
    return [fused_step(laws, prefix, fold_theta, choice) for choice in (None, *others)]


def _step_header(prefix: str, steps: list[ca.Function]) -> str:
    """Index macros of the fused steps' inputs and outputs (the same in each), and their work-array sizes."""
    up = prefix.upper()
    ins, outs = io_names(steps[0])
    if any(io_names(step) != (ins, outs) for step in steps):
        raise ValueError(f"the fused steps of {prefix} differ in their inputs or outputs")
    lines = [f"/* Argument indices and sizes of {prefix}_step (written by codegen.generate; do not edit). */",
             f"#ifndef {up}_STEP_IO_H", f"#define {up}_STEP_IO_H",
             *(f"#define {up}_STEP_IN_{name} {i}" for i, name in enumerate(ins)),
             *(f"#define {up}_STEP_OUT_{name} {i}" for i, name in enumerate(outs)),
             *(f"#define {up}_STEP_SZ_{k.upper()} {max(getattr(step, f'sz_{k}')() for step in steps)}"
               for k in ("arg", "res", "iw", "w")),
             "#endif", ""]
    return "\n".join(lines)


def render_all(params: ArmParameters, prefix: str | None = None, options: dict | None = None) -> dict[str, str]:
    """Every generated file's text, by file name, without touching the disk."""
    prefix = prefix or params.name
    options = {**CODEGEN_OPTIONS, **(options or {})}
    fold = options.pop("fold_theta", False)
    groups = build(params, prefix)
    files: dict[str, str] = {}
    for group, functions in groups.items():
        group_options = {k: v for k, v in options.items() if not (k == "casadi_int" and group in HOST_GROUPS)}
        files.update(_render(functions, f"{prefix}_{group}.c", group_options))
    files[f"{prefix}_sizes.h"] = _sizes_header(params, groups["laws"], prefix)
    steps = fused_steps(groups["laws"], prefix, params.vector() if fold else None)
    files[f"{prefix}_robot.h"] = (_robot_header(prefix, groups["laws"], steps)
                                  + _scene_header(prefix, groups["scene"]))
    files.update(_render(steps, f"{prefix}_step.c", options))
    files[f"{prefix}_step_io.h"] = _step_header(prefix, steps)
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


def _stale(params: ArmParameters, out: Path) -> list[str]:
    return [n for n, t in render_all(params).items() if not (out / n).exists() or (out / n).read_text() != t]


def main(argv: list[str] | None = None) -> int:
    """Command line: generate, or with ``--check`` report stale files and exit 1."""
    ap = argparse.ArgumentParser(prog="python -m codegen.generate", description=__doc__.split("\n\n")[0],
                                 epilog="example: python -m codegen.generate --robot arm3r")
    ap.add_argument("--robot", action="append",
                    help="robot name (codegen/robots) or robot file path; repeatable (default: every bundled robot)")
    ap.add_argument("--out", type=Path, default=ROOT / "generated", help="output folder (default generated/)")
    ap.add_argument("--check", action="store_true", help="do not write; exit 1 if any file is stale")
    ap.add_argument("--fold-constants", action="store_true",
                    help="fold the robot file's parameters into <name>_step.c (an embedded build of a known arm; "
                         "theta stays in the signature, unused); needs an --out other than generated/")
    args = ap.parse_args(argv)
    if args.fold_constants and args.out.resolve() == (ROOT / "generated").resolve():
        print("error: --fold-constants: give an --out other than generated/ (it holds the theta-input step)",
              file=sys.stderr)
        return 2
    try:
        robots = [load_robot(r) for r in (args.robot or bundled_robots())]
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        stale = [name for params in robots for name in _stale(params, args.out)]
        for name in stale:
            print(f"stale: {args.out / name}", file=sys.stderr)
        return 1 if stale else 0
    for params in robots:
        try:
            changed = generate(params, args.out, options={"fold_theta": True} if args.fold_constants else None)
        except OSError as exc:  # e.g. a read-only generated/ whose files are stale
            print(f"error: cannot write {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
            return 1
        for path in changed:
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
