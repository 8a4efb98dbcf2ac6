"""One line per level of the campaign's group (e.g. per detector) against the campaign's targets.

The campaign-wide headline mixes the levels; when they are detectors compared on the same
draws, a reader needs each one's false alarms, detection, isolation and delay side by side,
and beside what was asked of them (``[analysis] targets``). A contact run counts as
*detected* here only if the collision was declared at or after the first contact and within
the contact window (100 ms); isolation is over the runs so detected. A contact whose true contact
torque stayed below the threshold θ_0 throughout the window (``contact_peak`` < 1) is not a
collision by the paper's definition (Sect. II: a collision is the residual, which follows the
contact torque, rising above the threshold); it stays in the detection rate as a miss if
missed, and is counted apart (``sub_threshold``, and the rate over the others,
``collision_detection_rate``) so a reader sees how many misses no detector at θ_0 could avoid.
Pure numpy, no I/O.
"""

from __future__ import annotations

import numpy as np

from .analysis import _contact, _free, _level, _order, _rate

__all__ = ["TARGET_KEYS", "meets", "scorecard"]

#: Target names, and whether a level meets one at or below (``"max"``) or at or above (``"min"``) it.
TARGET_KEYS = {"false_alarm_rate": "max", "detection_rate": "min", "isolation": "min", "median_delay": "max"}


def _line(rows, window: float) -> dict:
    contact, free = _contact(rows), _free(rows)
    after = [r for r in contact if r["t_detect"] is not None and r["t_detect"] >= r["t_first_contact"]]
    in_window = [r for r in after if r["detection_delay"] <= window]
    alarms = sum(r["t_detect"] is not None for r in free)
    correct = sum(r["isolated_link"] == r["true_link"] for r in in_window)
    hit = {id(r) for r in in_window}
    weak = [r for r in contact if r.get("contact_peak") is not None and r["contact_peak"] < 1]
    collisions = [r for r in contact if all(r is not w for w in weak)]
    return {"free_runs": len(free), "false_alarms": alarms, "false_alarm_rate": _rate(alarms, len(free)),
            "contact_runs": len(contact), "detected": len(in_window), "detection_rate": _rate(len(in_window),
                                                                                               len(contact)),
            "sub_threshold": len(weak), "sub_threshold_detected": sum(id(r) in hit for r in weak),
            "collision_detection_rate": _rate(sum(id(r) in hit for r in collisions), len(collisions)),
            "early_alarms": sum(r["t_detect"] is not None and r["t_detect"] < r["t_first_contact"] for r in contact),
            "isolated": correct, "isolation": _rate(correct, len(in_window)),
            "median_delay": float(np.median([r["detection_delay"] for r in in_window])) if in_window else None}


def scorecard(rows, group: str, window: float) -> list[dict]:
    """Per level of ``group`` (finished runs): :func:`_line`'s counts and rates, with ``level``; delays in s."""
    ok = [r for r in rows if r["status"] == "ok"]
    levels = sorted({_level(r[group]) for r in ok}, key=_order)
    return [{"level": level, **_line([r for r in ok if _level(r[group]) == level], window)} for level in levels]


def meets(value, target: float, key: str) -> bool | None:
    """Whether ``value`` meets ``target`` for :data:`TARGET_KEYS` ``key`` (None when there is no value)."""
    if value is None:
        return None
    return value <= target if TARGET_KEYS[key] == "max" else value >= target
