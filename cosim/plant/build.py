"""Build the plant FMU ``<robot>_plant`` of each planar robot, FMI 3.0 and FMI 2.0, from one set of C sources.

For each robot and version the build writes ``plant_variables.h`` (from
:mod:`cosim.plant.generate`; it also binds ``model.c`` to the robot's generated model) into
``build/plant/<robot>/include``, compiles ``c/model.c``, the version's glue (``c/fmi3.c`` or
``c/fmi2.c``) and ``generated/<robot>_model.c`` with :func:`codegen.build.compile_shared`
(strict warnings, hidden visibility: only the FMI functions are exported; FMI headers from
fmpy as system headers) and zips modelDescription.xml, the binary and the sources reproducibly
into ``build/fmus/<robot>_plant.fmu`` (FMI 3.0) and ``build/fmus/fmi2/<robot>_plant.fmu`` (FMI 2.0).
Each FMU is a source FMU too: ``sources/`` holds exactly the files compiled into the binary
(:func:`cosim.plant.generate.source_set`) and, for FMI 3.0, ``buildDescription.xml``, so another
platform rebuilds it (e.g. with fmpy's ``build_platform_binary``); the binary here is compiled
with the same preprocessor definitions the build description lists.
A build whose inputs are unchanged is skipped. ``--sanitize`` builds an ASan/UBSan variant
into ``build/sanitize/fmus``.

Usage: ``python -m cosim.plant.build [--robot NAME] [--engine native|mujoco] [--sanitize] [--cc CC] [--force]``
(default: every bundled robot the engine models; ``--engine mujoco``: :mod:`cosim.plant.mujoco_build`).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import sys
import zipfile
from pathlib import Path

import fmpy

from codegen.build import GENERATED, ROOT, SANITIZE, BuildError, compile_shared, report_builds, sanitized
from codegen.robot_file import DEFAULT_ROBOT, bundled_robots, load_robot
from symbolic.parameters import ArmParameters, ParameterError

from .generate import DEFINITIONS, build_description, c_header, model_description, model_identifier, source_set

__all__ = ["CSRC", "build_all", "build_fmu", "fmu_path", "main"]

CSRC = Path(__file__).resolve().parent / "c"
FMI_HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"
_PLATFORMS = {  # (FMI 3 platform tuple, FMI 2 platform folder) by machine
    "x86_64": ("x86_64-linux", "linux64"),
    "aarch64": ("aarch64-linux", "linux64"),
}


def fmu_path(fmi_version: str = "3.0", sanitize: bool | None = None, robot: str = DEFAULT_ROBOT) -> Path:
    """Where ``robot``'s FMU of ``fmi_version`` (``"3.0"`` or ``"2.0"``) is built (sanitized variant: see
    :func:`codegen.build.sanitized`)."""
    base = ROOT / "build" / ("sanitize/fmus" if sanitized(sanitize) else "fmus")
    name = f"{model_identifier(robot)}.fmu"  # robot: a name or a robot file
    return base / name if fmi_version == "3.0" else base / "fmi2" / name


def _platform_dir(fmi_version: str) -> str:
    if sys.platform != "linux" or platform.machine() not in _PLATFORMS:
        raise BuildError(f"the plant FMU is built for Linux on {sorted(_PLATFORMS)}, "
                         f"not {sys.platform}/{platform.machine()}")
    return _PLATFORMS[platform.machine()][0 if fmi_version == "3.0" else 1]


def _write_if_changed(path: Path, text: str) -> None:
    """Keep the file (and its mtime) when the text is the same."""
    if not path.exists() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def _zip(output: Path, members: dict[str, bytes]) -> None:
    """Write a reproducible zip (fixed timestamps, sorted names) atomically."""
    tmp = output.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(members):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, members[name])
    tmp.replace(output)


def build_fmu(fmi_version: str = "3.0", sanitize: bool | None = None, cc: str | None = None,
              force: bool = False, robot: str = DEFAULT_ROBOT) -> Path:
    """Build one FMU; return its path.

    Raises
    ------
    BuildError
        If the generated C is missing or the compiler fails.
    """
    files = source_set(fmi_version, robot)  # checks fmi_version
    sanitize = sanitized(sanitize)
    params = load_robot(robot)
    if not isinstance(params, ArmParameters):
        raise ParameterError("robot", f"{params.name} is spatial: the native plant models planar arms only",
                             params.source)
    model_c = GENERATED / f"{params.name}_model.c"
    if not model_c.exists():
        raise BuildError(f"{model_c} is missing: run `make codegen ROBOT={robot}` (python -m codegen.generate) first")
    work = ROOT / "build" / ("sanitize/plant" if sanitize else "plant") / params.name
    include = work / "include"
    header, xml, ident = c_header(robot), model_description(fmi_version, robot), model_identifier(robot)
    _write_if_changed(include / "plant_variables.h", header)
    where = {"c": CSRC, "generated": GENERATED, "build": include}
    paths = {f.name: where[f.origin] / f.name for f in files}
    members = {f"sources/{name}": path.read_bytes() for name, path in paths.items()}
    if fmi_version == "3.0":
        members["sources/buildDescription.xml"] = build_description(robot).encode()
    members["modelDescription.xml"] = xml.encode()
    flags = [*(f"-D{name}={value}" for name, value in DEFINITIONS.items())]
    return package(fmu_path(fmi_version, sanitize, robot), work / f"fmi{fmi_version[0]}", ident, fmi_version,
                   [paths[f.name] for f in files if f.compiled], [CSRC, include, GENERATED], flags, members,
                   sanitize, cc, force)


def package(output: Path, objects: Path, ident: str, fmi_version: str, sources: list[Path], includes: list[Path],
            flags: list[str], members: dict[str, bytes], sanitize: bool, cc: str | None, force: bool,
            libraries: tuple[str, ...] = (), binaries: dict[str, bytes] | None = None,
            headers: tuple[Path, ...] = ()) -> Path:
    """Compile ``sources`` into ``<ident>.so`` (in ``objects``) and zip it with ``members`` (name ->
    bytes) and further ``binaries`` (file name -> bytes, beside the library) into ``output``.

    Skipped when the inputs (compiler, flags, members, binaries, sources and the ``headers`` the
    sources include but the FMU does not carry) are those of the last build.
    """
    flags = ["-isystem", str(FMI_HEADERS), *flags, *([*SANITIZE, "-g"] if sanitize else [])]
    cc = cc or os.environ.get("CC", "cc")
    binaries = binaries or {}
    digest = hashlib.sha256()
    for part in [cc, *flags, *libraries]:
        digest.update(part.encode() + b"\0")
    for name, data in sorted((members | binaries).items()) + [(str(f), f.read_bytes()) for f in (*sources, *headers)]:
        digest.update(name.encode() + b"\0" + data + b"\0")
    stamp = objects / "inputs.sha256"
    if not force and output.exists() and stamp.exists() and stamp.read_text() == digest.hexdigest():
        return output
    library = compile_shared(sources, objects / f"{ident}.so", includes, flags, cc, libraries)
    output.parent.mkdir(parents=True, exist_ok=True)
    folder = f"binaries/{_platform_dir(fmi_version)}"
    _zip(output, members | {f"{folder}/{ident}.so": library.read_bytes()}
         | {f"{folder}/{name}": data for name, data in binaries.items()})
    stamp.write_text(digest.hexdigest())
    return output


def planar_robots() -> list[str]:
    """The bundled robots this native plant models (planar arms; a spatial arm needs a physics engine)."""
    return [r for r in bundled_robots() if isinstance(load_robot(r), ArmParameters)]


def build_all(sanitize: bool | None = None, cc: str | None = None, force: bool = False,
              robots: list[str] | None = None) -> list[Path]:
    """Build the FMI 3.0 and FMI 2.0 FMUs of ``robots`` (default: every bundled planar robot)."""
    return [build_fmu(version, sanitize, cc, force, robot)
            for robot in robots or planar_robots() for version in ("3.0", "2.0")]


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    ap = argparse.ArgumentParser(prog="python -m cosim.plant.build", description=__doc__.split("\n\n")[0],
                                 epilog="example: python -m cosim.plant.build --sanitize")
    ap.add_argument("--robot", action="append", help="robot name; repeatable (default: every bundled planar robot)")
    ap.add_argument("--sanitize", action="store_true", help="ASan + UBSan build into build/sanitize/fmus")
    ap.add_argument("--cc", default=None, help="C compiler (default $CC or cc)")
    ap.add_argument("--force", action="store_true", help="rebuild even if the inputs are unchanged")
    ap.add_argument("--engine", choices=("native", "mujoco"), default="native",
                    help="native: the generated model (planar arms); mujoco: MuJoCo (any robot)")
    args = ap.parse_args(argv)
    if args.engine == "mujoco":
        from . import mujoco_build

        build = mujoco_build.build_all
    else:
        build = build_all
    return report_builds(lambda: (path.relative_to(ROOT)
                                  for path in build(args.sanitize, args.cc, args.force, args.robot)))


if __name__ == "__main__":
    sys.exit(main())
