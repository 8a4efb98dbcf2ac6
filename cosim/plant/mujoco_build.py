"""Build the MuJoCo plant FMU ``<robot>_mujoco`` of any robot, FMI 3.0 and FMI 2.0.

For each robot and version the build writes the robot's MJCF (:mod:`cosim.plant.mjcf`) and a
``plant_variables.h`` from :mod:`cosim.plant.mujoco_variables` (the struct and X-macro lists
of the native plant's header, :func:`cosim.plant.generate.c_header`, plus the chain's names
and the size of MuJoCo's integration state), compiles ``c/plant_core.c``, ``c/mujoco.c`` and
the version's glue against MuJoCo's headers and links ``libmujoco.so.<version>``, all taken
from the installed ``mujoco-core`` wheel (never a typed path), and zips
``build/fmus/<robot>_mujoco.fmu`` (FMI 3.0) and ``build/fmus/fmi2/<robot>_mujoco.fmu``
(FMI 2.0): modelDescription.xml, ``binaries/<platform>/<robot>_mujoco.so`` with MuJoCo's
library beside it (found through an rpath of ``$ORIGIN``) and ``resources/<robot>.xml``.
These are binary FMUs (no ``sources/``: rebuilding needs MuJoCo, which the FMU does not carry
as source).

Usage: ``python -m cosim.plant.build --engine mujoco [--robot NAME]`` (``make fmu ENGINE=mujoco``).
"""

from __future__ import annotations

import hashlib
import uuid
from pathlib import Path

import mujoco

from codegen.build import ROOT, BuildError, sanitized
from codegen.robot_file import bundled_robots, load_robot
from symbolic.parameters import ArmParameters

from .generate import _struct, _xmacro, render_model_description
from .mjcf import MAX_OBSTACLES, chain_names, mjcf
from .mujoco_variables import variables

__all__ = ["build_all", "build_fmu", "c_header", "fmu_path", "model_description", "model_identifier",
           "mujoco_files"]

CSRC = Path(__file__).resolve().parent / "c"
SOURCES = ("plant_core.c", "mujoco.c")  # and the version's glue
_GLUE = {"3.0": "fmi3.c", "2.0": "fmi2.c"}
_DESCRIPTION = ("{n}-joint arm {robot} simulated by MuJoCo {version} with encoders and obstacles "
                "(spheres, capsules, boxes)")


def mujoco_files() -> tuple[Path, Path]:
    """(MuJoCo's shared library, its include folder) in the installed ``mujoco-core`` wheel.

    Raises
    ------
    BuildError
        If the wheel lacks either.
    """
    folder = Path(mujoco.__file__).resolve().parent
    libraries = sorted(folder.glob("libmujoco.so.*"))
    include = folder / "include"
    if not libraries or not (include / "mujoco" / "mujoco.h").exists():
        raise BuildError(f"the mujoco-core wheel at {folder} has no libmujoco.so.* or include/mujoco/mujoco.h")
    return libraries[-1], include


def model_identifier(robot: str) -> str:
    """FMI model identifier (and FMU file stem) of ``robot``'s MuJoCo plant: ``<name>_mujoco``."""
    return f"{load_robot(robot).name}_mujoco"


def fmu_path(fmi_version: str = "3.0", sanitize: bool | None = None, robot: str = "arm2r") -> Path:
    """Where ``robot``'s MuJoCo FMU of ``fmi_version`` is built (beside the native plant's)."""
    base = ROOT / "build" / ("sanitize/fmus" if sanitized(sanitize) else "fmus")
    name = f"{model_identifier(robot)}.fmu"
    return base / name if fmi_version == "3.0" else base / "fmi2" / name


def _token(robot: str, model: str) -> str:
    digest = hashlib.sha256((repr(variables(robot)) + model + mujoco.__version__).encode()).hexdigest()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"sensorless:{model_identifier(robot)}:{digest}")) + "}"


def _state_size(model: str) -> int:
    m = mujoco.MjModel.from_xml_string(model)
    return mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION)


def _names(names: tuple[str, ...]) -> str:
    return "{" + ", ".join(f'"{n}"' for n in names) + "}"


def c_header(robot: str, model: str | None = None) -> str:
    """Text of ``plant_variables.h`` of ``robot``'s MuJoCo plant (``model``: its MJCF, default :func:`mjcf`)."""
    model = mjcf(robot) if model is None else model
    vs, params, chain = variables(robot), load_robot(robot), chain_names(robot)
    lines = [
        f"/* Variables of the {model_identifier(robot)} FMU, written by cosim.plant.mujoco_build from "
        "cosim/plant/mujoco_variables.py;",
        " * do not edit. X(vr, name, member, causality, rule, start) lists drive plant_core.c's get/set. */",
        "#ifndef PLANT_VARIABLES_H",
        "#define PLANT_VARIABLES_H",
        "#include <stdbool.h>",
        "#include <stdint.h>",
        f"#define PLANT_MODEL_IDENTIFIER \"{model_identifier(robot)}\"",
        f"#define PLANT_N {params.n} /* joints */",
        f"#define PLANT_INSTANTIATION_TOKEN \"{_token(robot, model)}\"",
        f"#define PLANT_N_OBSTACLES {MAX_OBSTACLES}",
        f"#define PLANT_ENGINE_STATE_SIZE {_state_size(model)} /* mj_stateSize(mjSTATE_INTEGRATION) */",
        f"#define PLANT_PLANAR {int(isinstance(params, ArmParameters))} /* m, l, I, h are parameters */",
        f"#define PLANT_MJCF \"{params.name}.xml\" /* in resources/ */",
        f"#define PLANT_BODIES {_names(chain.bodies)}",
        f"#define PLANT_JOINTS {_names(chain.joints)}",
        f"#define PLANT_GEOMS {_names(chain.geoms)}",
        f"#define PLANT_TIP \"{chain.tip}\"",
        "typedef struct {",
        *_struct(vs),
        "} PlantValues;",
    ]
    for kind, macro in (("Real", "PLANT_FLOAT64"), ("Integer", "PLANT_INT32"), ("Boolean", "PLANT_BOOLEAN")):
        lines += _xmacro(macro, [v for v in vs if v.type == kind])
    return "\n".join([*lines, "#endif", ""])


def model_description(fmi_version: str, robot: str, model: str | None = None) -> str:
    """modelDescription.xml of ``robot``'s MuJoCo plant for ``fmi_version`` (a binary FMU: no sources)."""
    if fmi_version not in _GLUE:
        raise ValueError(f"fmi_version must be one of {sorted(_GLUE)}, got {fmi_version!r}")
    model = mjcf(robot) if model is None else model
    params = load_robot(robot)
    text = _DESCRIPTION.format(n=params.n, robot=params.name, version=mujoco.__version__)
    return render_model_description(fmi_version, variables(robot), model_identifier(robot), text,
                                    _token(robot, model), [])


def build_fmu(fmi_version: str = "3.0", sanitize: bool | None = None, cc: str | None = None,
              force: bool = False, robot: str = "arm2r") -> Path:
    """Build ``robot``'s MuJoCo FMU of ``fmi_version``; return its path.

    Raises
    ------
    BuildError
        If MuJoCo's files are missing or the compiler fails.
    """
    from .build import package  # the native build's packaging (compile, zip, skip when unchanged)

    if fmi_version not in _GLUE:
        raise ValueError(f"fmi_version must be one of {sorted(_GLUE)}, got {fmi_version!r}")
    sanitize = sanitized(sanitize)
    library, include_mujoco = mujoco_files()
    params, model, ident = load_robot(robot), mjcf(robot), model_identifier(robot)
    work = ROOT / "build" / ("sanitize/plant" if sanitize else "plant") / f"{params.name}_mujoco"
    include = work / "include"
    header = include / "plant_variables.h"
    text = c_header(robot, model)
    if not header.exists() or header.read_text() != text:
        include.mkdir(parents=True, exist_ok=True)
        header.write_text(text)
    members = {"modelDescription.xml": model_description(fmi_version, robot, model).encode(),
               f"resources/{params.name}.xml": model.encode()}
    sources = [CSRC / name for name in (*SOURCES, _GLUE[fmi_version])]
    return package(fmu_path(fmi_version, sanitize, robot), work / f"fmi{fmi_version[0]}", ident, fmi_version,
                   sources, [CSRC, include], ["-isystem", str(include_mujoco)], members, sanitize, cc, force,
                   libraries=(str(library), "-Wl,-rpath,$ORIGIN"), binaries={library.name: library.read_bytes()},
                   headers=(header, CSRC / "model.h"))


def build_all(sanitize: bool | None = None, cc: str | None = None, force: bool = False,
              robots: list[str] | None = None) -> list[Path]:
    """Build the FMI 3.0 and FMI 2.0 MuJoCo FMUs of ``robots`` (default: every bundled robot)."""
    return [build_fmu(version, sanitize, cc, force, robot)
            for robot in robots or bundled_robots() for version in ("3.0", "2.0")]
