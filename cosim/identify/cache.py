"""``controller.model = "identified"``: identify a scenario's plant once, and run its controller on the result.

A scenario (or a campaign run) that asks for the identified model is first identified
against its own plant — robot file, mass, friction, payload, encoders, torque noise: what
the identification must find — with the controller's model (its ``mismatch``) as the
prior. The result is cached per distinct plant and controller setting under
``build/identify-cache/<key>/`` (written to a temporary folder and renamed, so concurrent
workers never read a half-written one), so a campaign identifies each plant once.
:func:`identified_mapping` returns the scenario mapping that points the controller at the
identified robot file (with the mismatch scales reset: the identified model replaces them)
and, with ``threshold_mode = "dynamic"`` and no coefficients given, fills in the fitted ones.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from codegen.robot_file import DEFAULT_ROBOT, robot_path

from ..defaults import default
from ..scenario import from_mapping

__all__ = ["CACHE", "distinct_identifications", "identified_mapping", "plant_key"]

CACHE = Path(__file__).resolve().parents[2] / "build" / "identify-cache"
#: Version of what an identification computes: part of the key, so a cache written by an older method
#: (2: the compensation's smoothing and the threshold's fitted floors; 3: the standstill term; 4: its
#: height at least the Coulomb coefficient) is never read as this one's.
METHOD = 4
#: Controller keys the identification depends on (its prior, and the residual its threshold fit replays).
_CONTROLLER_KEYS = ("mass_scale", "inertia_scale", "sample_time", "K", "threshold", "thresholds", "observer_omega")


def plant_key(mapping: dict) -> str:
    """16 hex digits naming what an identification of ``mapping``'s plant depends on."""
    plant = {k: v for k, v in mapping.get("plant", {}).items() if k != "obstacles"}
    controller = {k: mapping["controller"].get(k) for k in _CONTROLLER_KEYS}
    robot = hashlib.sha256(robot_path(mapping.get("robot", DEFAULT_ROBOT)).read_bytes()).hexdigest()
    key = {"robot": robot, "plant": plant, "controller": controller, "identify": mapping.get("identify", {}),
           "method": METHOD}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def _identified_folder(mapping: dict, source: str | None) -> Path:
    folder = CACHE / plant_key(mapping)
    if (folder / "identify.json").exists():
        return folder
    from .procedure import identify  # its imports (SciPy's optimiser and signal tools) only when identifying
    from .report import write_identification

    scenario = from_mapping({**mapping, "controller": {**mapping["controller"], "model": "nominal"}}, source)
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=CACHE, prefix=".tmp-"))
    try:
        write_identification(identify(scenario), scenario.name, tmp)
        with contextlib.suppress(OSError):  # another worker got there first: keep its result
            os.rename(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def identified_mapping(mapping: dict, source: str | None = None) -> dict:
    """``mapping`` with the controller on the identified model if it asks for one, else unchanged."""
    if default(mapping, "controller.model") != "identified":
        return mapping
    folder = _identified_folder(mapping, source)
    out = copy.deepcopy(mapping)
    c = out["controller"]
    c["robot"] = str(folder / "identified.toml")
    c["mass_scale"] = c["inertia_scale"] = 1.0
    if default(mapping, "controller.threshold_mode") == "dynamic" and "threshold_velocity" not in c:
        fitted = json.loads((folder / "identify.json").read_text())
        for key in ("thresholds", "threshold_velocity", "threshold_torque", "threshold_stick",
                    "threshold_stick_velocity"):
            c[key] = fitted[key]
    return out


def distinct_identifications(mappings: list[dict]) -> list[dict]:
    """One mapping per distinct plant among ``mappings`` that asks for the identified model and is not cached."""
    out = {}
    for m in mappings:
        if default(m, "controller.model") == "identified" and not (CACHE / plant_key(m) / "identify.json").exists():
            out.setdefault(plant_key(m), m)
    return list(out.values())
