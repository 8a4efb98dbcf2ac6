"""The optimised excitation of an identification, cached on disk by what it depends on.

Designing the excitation (:func:`.excitation.optimise`) is the slow step of identifying a
7-joint arm: 408 s for the Panda's 56 Fourier coefficients against 52 s for both co-simulated
experiments (identify.md, "Time taken"). It depends only on the regressor's structure (the
robot file), the limits, the prior model the torque limit is judged with, the number of
harmonics, the base frequency, the seed and the optimiser's iteration budget, never on the
plant's truth, so plants that differ only in friction or payload (a campaign's draws) share one
design. Entries are JSON under ``build/identify-cache/excitations/<key>.json``, written to a
temporary file and renamed (concurrent campaign workers never read half a file).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .excitation import FourierExcitation

__all__ = ["EXCITATIONS", "cached_design", "design_key"]

EXCITATIONS = Path(__file__).resolve().parents[2] / "build" / "identify-cache" / "excitations"


def design_key(robot_text: str, *parts) -> str:
    """16 hex digits of the robot file's text and the design's settings (numbers and arrays)."""
    plain = [np.asarray(p, float).tolist() if isinstance(p, (np.ndarray, list, tuple)) else p for p in parts]
    return hashlib.sha256(json.dumps([robot_text, plain], sort_keys=True, default=str).encode()).hexdigest()[:16]


def cached_design(key: str, design: Callable[[], FourierExcitation]) -> FourierExcitation:
    """The excitation stored under ``key``, or ``design()``'s, stored."""
    path = EXCITATIONS / f"{key}.json"
    if path.exists():
        d = json.loads(path.read_text())
        return FourierExcitation(np.array(d["c"]), np.array(d["a"]), np.array(d["b"]), float(d["omega"]))
    traj = design()
    EXCITATIONS.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=EXCITATIONS, prefix=".tmp-")
    with os.fdopen(fd, "w") as fh:
        json.dump({"c": traj.c.tolist(), "a": traj.a.tolist(), "b": traj.b.tolist(), "omega": traj.omega}, fh)
    os.replace(tmp, path)
    return traj
