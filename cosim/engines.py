"""The physics engines a plant FMU can be built on, and where each robot's plant FMU of each engine lives.

``native`` is this project's own plant (C generated from the same CasADi model as the
controller; planar arms only), ``mujoco`` the plant over MuJoCo's C API (any robot file,
planar or URDF; dynamics and contacts from a different, independently tested engine). A
scenario chooses one with ``plant.engine``; ``cosim run`` and campaigns take that engine's
FMU of the scenario's robot unless ``--plant`` names another. Both follow one naming
contract, so the master binds either the same way.
"""

from __future__ import annotations

from pathlib import Path

from codegen.robot_file import bundled_robots

__all__ = ["DEFAULT_ENGINE", "ENGINES", "build_hint", "plant_fmu"]

ENGINES = ("native", "mujoco")
DEFAULT_ENGINE = "native"


def plant_fmu(robot: str, engine: str = DEFAULT_ENGINE, fmi_version: str = "3.0", sanitize: bool | None = None) -> Path:
    """Where ``make fmu ROBOT=<robot> [ENGINE=mujoco]`` writes the plant FMU of ``fmi_version`` (3.0 or 2.0)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if engine == "mujoco":  # its build module imports MuJoCo: only for its FMU
        from .plant.mujoco_build import fmu_path
    else:
        from .plant.build import fmu_path
    return fmu_path(fmi_version, sanitize, robot)


def build_hint(path: Path) -> str:
    """The make command that builds ``path`` when it is where :func:`plant_fmu` puts a bundled FMU, else ''."""
    for engine in ENGINES:
        suffix = "_plant.fmu" if engine == DEFAULT_ENGINE else f"_{engine}.fmu"
        robot = path.name.removesuffix(suffix)
        if not path.name.endswith(suffix) or robot not in bundled_robots():
            continue
        if any(path == plant_fmu(robot, engine, version) for version in ("3.0", "2.0")):
            return f"make fmu ROBOT={robot}" + ("" if engine == DEFAULT_ENGINE else f" ENGINE={engine}")
    return ""
