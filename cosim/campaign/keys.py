"""What determines a campaign run's result, as a key: the scenario, the robot file, the builds.

A run's id hashes its complete scenario mapping together with :func:`build_key`: the
content of the robot file the scenario names, and the plant FMU and controller library the
workers load. Editing the robot file or rebuilding either binary therefore changes every
id, so ``--resume`` can never pair an old result with a new campaign. The campaign folder
also keeps :data:`KEY_FILE`, the campaign-level part of the key (base scenario, seed,
distributions, cases, builds), so that a refused resume can say which key changed.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

from codegen.build import library_path
from codegen.robot_file import DEFAULT_ROBOT, load_robot, robot_path

from ..defaults import default
from ..master import default_plant

__all__ = ["KEY_FILE", "build_key", "campaign_key", "changed_keys", "digest"]

#: The campaign key in the campaign's output folder.
KEY_FILE = "campaign-key.json"


@functools.cache
def _digest(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def digest(path: Path) -> str:
    """First 16 hex digits of the SHA-256 of a file's content (``missing`` if it cannot be read)."""
    try:
        st = Path(path).stat()
        return _digest(str(path), st.st_mtime_ns, st.st_size)
    except OSError:
        return "missing"


def build_key(scenario: dict) -> dict:
    """Robot file, plant FMU and controller library of a run, each with its content digest."""
    robot = robot_path(scenario.get("robot", DEFAULT_ROBOT))
    name = load_robot(robot).name
    plant, library = default_plant(robot=name, engine=default(scenario, "plant.engine")), library_path(name)
    return {"robot_file": str(robot), "robot_sha256": digest(robot), "plant_fmu": str(plant),
            "plant_sha256": digest(plant), "controller_library": str(library), "controller_sha256": digest(library)}


def campaign_key(campaign) -> dict:
    """The parts of a :class:`~cosim.campaign.campaign_file.Campaign` that every run's result depends on.

    Grid values and ``repeats`` are left out: adding some adds runs and leaves the others,
    so a resume may extend a campaign that way.
    """
    return {"base": campaign.base, "seed": campaign.seed, "random": campaign.random, "cases": campaign.cases,
            "builds": build_key(campaign.base)}


def _flat(value, prefix: str = "") -> dict:
    if isinstance(value, dict) and value:
        out = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: json.dumps(value, sort_keys=True)}


def changed_keys(old: dict, new: dict) -> list[tuple[str, str, str]]:
    """(dotted key, old value, new value) of every key of ``old`` that ``new`` lacks or differs in."""
    a, b = _flat(old), _flat(new)
    return [(k, a[k], b.get(k, "absent")) for k in sorted(a) if a[k] != b.get(k, "absent")]
