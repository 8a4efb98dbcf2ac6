"""One campaign run in a worker process: co-simulate, summarise, extract the detection features.

:func:`run_one` is what the Dask workers execute: the real plant FMU and controller library
(loaded by the worker process itself, once: the controller library is cached by its binding and
the plant FMU is opened at the first run and reset for each later one, :func:`worker_plant`),
:func:`cosim.summary.summarize` for the run's figures,
and the two residual peaks that let any threshold be judged offline without re-running:
``r_peak_free``, the largest ``max_i |r_i|`` before the first contact (the whole run if
there is none), and ``r_peak_contact``, the largest one in the :data:`CONTACT_WINDOW` after
it; and ``contact_peak``, the plant's true contact torque in that window, ``max |tau_c,i| / theta_0,i``
(below 1 the contact never pushed as hard as the threshold: not a collision by the paper's
definition, Sect. II, "the rising of one or more residuals above a fixed threshold"; the
scorecard counts those apart). At threshold θ the run alarms falsely iff ``r_peak_free > θ`` and detects the contact
(within the window) iff ``r_peak_contact > θ``. With per-joint or dynamic thresholds the
peaks are of ``|r_i| / θ_i(t)`` times the scalar threshold, so the sweep scales the whole
threshold function. A run with ``controller.model = "identified"`` is identified first
(:mod:`cosim.identify.cache`, once per distinct plant).
"""

from __future__ import annotations

import functools
import threading

import numpy as np

from ..identify.cache import identified_mapping
from ..master import default_plant, simulate
from ..plant.fmu import PlantFMU
from ..reaction_measures import reaction_summary
from ..scenario import from_mapping
from ..summary import summarize

__all__ = ["CONTACT_WINDOW", "RESULT_FIELDS", "residual_peaks", "run_one", "worker_plant"]

#: Time after the first contact within which a detection counts for the offline sweep, s.
CONTACT_WINDOW = 0.1
#: The per-run figures :func:`run_one` returns besides the summary (times in s, torques in N m).
RESULT_FIELDS = ("t_first_contact", "true_link", "t_detect", "detection_delay", "isolated_link", "false_alarms",
                 "r_peak_free", "r_peak_contact", "contact_peak", "wall_time_s")


#: The plant FMU instances of this worker process, by FMU path and thread (a worker with several
#: threads runs several runs at once): opened once, reset for every run.
_PLANTS: dict[tuple[str, int], PlantFMU] = {}


@functools.cache
def _plant_path(robot: str, engine: str) -> str:
    return str(default_plant(robot=robot, engine=engine))  # reads the robot file: once per process, not per run


def _key(robot: str, engine: str) -> tuple[str, int]:
    return _plant_path(robot, engine), threading.get_ident()


def worker_plant(robot: str, engine: str) -> PlantFMU:
    """This thread's open instance of ``robot``'s bundled plant FMU on ``engine`` (opened at the first call)."""
    key = _key(robot, engine)
    if key not in _PLANTS:
        _PLANTS[key] = PlantFMU(key[0])
    return _PLANTS[key]


def _drop_plant(robot: str, engine: str) -> None:
    """Close and forget the instance after a failed run: the next run opens a fresh one."""
    plant = _PLANTS.pop(_key(robot, engine), None)
    if plant is not None:
        plant.close()


def residual_peaks(t: np.ndarray, r: np.ndarray, contact: np.ndarray, window: float = CONTACT_WINDOW):
    """Largest ``max_i |r_i|`` (N m) before the first contact, and within ``window`` s after it.

    Parameters
    ----------
    t : (rows,) array, s
    r : (rows, n) array, N m
    contact : (rows,) bool array
        The plant's true contact flag.

    Returns
    -------
    (float or None, float or None)
        ``None`` for an empty part (contact from the start; no contact at all).
    """
    peak = np.max(np.abs(r), axis=1)
    hits = np.flatnonzero(contact)
    if hits.size == 0:
        return float(peak.max()), None
    t0 = t[hits[0]]
    before, after = peak[: hits[0]], peak[(t >= t0) & (t < t0 + window)]
    return (float(before.max()) if before.size else None), float(after.max())


def run_one(spec: dict) -> dict:
    """Co-simulate one campaign run.

    Parameters
    ----------
    spec : dict
        ``run_id`` and ``scenario`` (a scenario mapping); optionally ``checked``, the
        :class:`~cosim.scenario.Scenario` built from that mapping, run as it is unless the mapping asks for
        the identified model (whose mapping is another).

    Returns
    -------
    dict
        :data:`RESULT_FIELDS` plus ``summary`` (the full :func:`~cosim.summary.summarize` dict).

    Raises
    ------
    cosim.master.SimulationError
        When the plant or the controller fails (the driver retries once, then records it).
    """
    mapping = identified_mapping(spec["scenario"], spec["run_id"])
    scenario = spec.get("checked")
    if scenario is None or mapping is not spec["scenario"]:
        scenario = from_mapping(mapping, spec["run_id"])
    try:
        data, info = simulate(scenario, plant=worker_plant(scenario.robot.name, scenario.engine))
    except RuntimeError:  # SimulationError, PlantError
        _drop_plant(scenario.robot.name, scenario.engine)
        raise
    summary = summarize(data, scenario.robot, scenario.controller.v_threshold, info.wall_time_s)
    summary["reaction"] = reaction_summary(data, scenario)
    # residuals relative to each joint's threshold at each sample, in units of the scalar threshold: with
    # one fixed threshold the residual itself, with per-joint or dynamic ones what a scaled threshold sees
    relative = data["residual.r"] / data["residual.threshold"] * scenario.controller.threshold
    active = data["contact.active"].astype(bool)
    free, contact = residual_peaks(data["t"], relative, active)
    theta0 = np.asarray(scenario.controller.joint_thresholds(scenario.robot.n))
    strength = residual_peaks(data["t"], data["contact.tau_contact"] / theta0, active)[1]
    result = {k: summary[k] for k in RESULT_FIELDS if k in summary}
    return {**result, "r_peak_free": free, "r_peak_contact": contact, "contact_peak": strength, "summary": summary}
