"""The campaign's scorecard: each detector's rates against the targets, counted by hand on synthetic rows."""

from __future__ import annotations

import pytest

from cosim.campaign import parse_campaign
from cosim.campaign.report import _scorecard
from cosim.campaign.scorecard import meets, scorecard
from cosim.scenario import ScenarioError


def _row(detector: str, struck: int, isolated: int, t_detect: float | None, peak: float = 3.0) -> dict:
    t0 = 0.5 if struck else None
    delay = None if t_detect is None or not struck else t_detect - t0
    return {"status": "ok", "detector": f'"{detector}"', "true_link": struck, "t_first_contact": t0,
            "t_detect": t_detect, "detection_delay": delay, "isolated_link": isolated,
            "contact_peak": peak if struck else None}


def test_the_scorecard_counts_detection_only_within_the_window_and_isolation_over_those():
    rows = [_row("a", 0, 0, None), _row("a", 0, 2, 1.0),  # one false alarm in two free runs
            _row("a", 1, 1, 0.52), _row("a", 2, 1, 0.53),  # detected, the second isolated wrongly
            _row("a", 2, 2, 0.65),  # detected 150 ms after the contact: not within 100 ms
            _row("a", 1, 1, 0.3),   # alarmed before the contact
            _row("a", 1, 0, None, 0.9),  # missed; its contact torque stayed below theta_0
            _row("b", 0, 0, None), _row("b", 1, 1, 0.51)]
    a, b = scorecard(rows, "detector", 0.1)
    assert (a["level"], b["level"]) == ('"a"', '"b"')
    assert (a["false_alarms"], a["free_runs"], a["false_alarm_rate"]) == (1, 2, 0.5)
    assert (a["detected"], a["contact_runs"], a["detection_rate"], a["early_alarms"]) == (2, 5, 0.4, 1)
    assert (a["isolated"], a["isolation"]) == (1, 0.5)
    assert (a["sub_threshold"], a["sub_threshold_detected"], a["collision_detection_rate"]) == (1, 0, 0.5)
    assert a["median_delay"] == pytest.approx(0.025)
    assert (b["false_alarm_rate"], b["detection_rate"], b["isolation"]) == (0.0, 1.0, 1.0)
    targets = {"false_alarm_rate": 0.01, "detection_rate": 0.99, "isolation": 0.98, "median_delay": 0.03}
    assert [meets(a[k], v, k) for k, v in targets.items()] == [False, False, False, True]
    assert [meets(b[k], v, k) for k, v in targets.items()] == [True, True, True, True]
    text = "\n".join(_scorecard({"group": "detector", "targets": targets, "window": 0.1, "levels": [a, b]}))
    assert ("| `\"a\"` | **50.0 % (1/2)** | **40.0 % (2/5, 1 early)** | **50.0 % (1/2)** | 25 ms | "
            "1 (0 detected); 50.0 % of the others |") in text
    assert "| target | ≤ 1.0 % | ≥ 99.0 % | ≥ 98.0 % | ≤ 30 ms | — |" in text


def test_a_target_rate_above_one_is_refused_naming_it():
    with pytest.raises(ScenarioError, match=r"analysis\.targets\.detection_rate"):
        parse_campaign({"name": "t", "base": "paper", "repeats": 1, "grid": {"mismatch": [0, 5]},
                        "analysis": {"targets": {"detection_rate": 1.5}}})
