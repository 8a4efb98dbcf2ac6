"""The prompt-to-prompt bench's parts (cosim.bench.user.phases) and their rows in the bench table."""

from __future__ import annotations

import json

import pytest

from cosim.bench import _user_parts
from cosim.bench.user import phases

pytestmark = pytest.mark.cosim


def test_phases_time_every_part_of_a_run_and_write_its_files(tmp_path):
    times = phases(2.0, tmp_path)
    assert set(times) == {"imports", "run_no_log", "run_log", "summary", "figures", "report"}
    assert all(t >= 0 for t in times.values()) and times["figures"] > 0 and times["run_log"] > 0
    assert len(list((tmp_path / "figures").glob("*.png"))) == 9
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["simulated_time_s"] == pytest.approx(2.0) and (tmp_path / "report.md").stat().st_size > 0


def test_user_rows_state_the_parts_and_the_runs_alone():
    ph = {"python": 0.05, "imports": 0.6, "run_log": 1.2, "run_no_log": 0.5, "summary": 0.15, "figures": 0.7,
          "report": 0.001, "without_log_s": 2.0, "without_log_realtime_factor": 100.0}
    rows = _user_parts({"phases": ph}, {"runs_wall_s": 12.6, "runs_phase_per_s": 80.0})
    assert len(rows) == 2
    assert "imports 0.60 s" in rows[0] and "1.20 s with the log / 0.50 s without" in rows[0]
    assert "| 2.0 s without the log | 100× real time without the log |" in rows[0]
    assert "| 12.6 s | 80 runs/s |" in rows[1]
    assert _user_parts({}, {}) == []
