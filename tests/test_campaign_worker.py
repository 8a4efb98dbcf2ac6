"""A campaign worker opens the plant FMU once and resets it for every later run: its results are
those of a fresh FMU per run, also after a run that failed (the failed instance is replaced)."""

from __future__ import annotations

import pytest

from cosim.campaign import worker
from cosim.campaign.campaign_file import load_campaign
from cosim.campaign.sampling import expand
from cosim.master import SimulationError, simulate
from cosim.reaction_measures import reaction_summary
from cosim.scenario import from_mapping
from cosim.summary import summarize

pytestmark = [pytest.mark.cosim, pytest.mark.compiler]

CAMPAIGN = """
name = "reuse"
base = "paper"
stop_time = 1.2
seed = 7
repeats = 2

[random]
"plant.torque_noise" = { choice = [0.0, 0.005] }
"controller.free_motion.omega" = { uniform = [2.5, 3.5] }

[cases.link1]
obstacles = [{ center = [0.085, -0.05], radius = 0.03, stiffness = { uniform = [150.0, 400.0] } }]

[cases.link2]
obstacles = [{ center = [0.4, 0.0], radius = 0.2, stiffness = 50.0 }]

[cases.none]

[cases.diverge]
obstacles = [{ center = [0.4, 0.0], radius = 0.2, stiffness = 1e9 }]
"""


def _fresh(spec: dict) -> dict:
    """The run on a plant FMU opened for it alone (the former worker)."""
    scenario = from_mapping(spec["scenario"], spec["run_id"])
    data, info = simulate(scenario)
    summary = summarize(data, scenario.robot, scenario.controller.v_threshold, info.wall_time_s)
    return summary | {"reaction": reaction_summary(data, scenario)}


def _figures(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_time_s", "realtime_factor")}


def test_runs_on_the_reused_plant_equal_runs_on_a_fresh_one(tmp_path):
    path = tmp_path / "reuse.toml"
    path.write_text(CAMPAIGN)
    specs = [{"run_id": s.run_id, "scenario": s.scenario, "case": s.case} for s in expand(load_campaign(path))]
    ok, bad = [s for s in specs if s["case"] != "diverge"], [s for s in specs if s["case"] == "diverge"]
    worker._PLANTS.clear()
    compared = failed = 0
    for spec in ok[:3] + bad[:1] + ok[3:6]:  # a failing run between good ones
        try:
            reused = worker.run_one(spec)
        except SimulationError as exc:
            with pytest.raises(SimulationError) as fresh_exc:
                _fresh(spec)
            assert str(fresh_exc.value) == str(exc) and not worker._PLANTS  # the failed instance is dropped
            failed += 1
            continue
        assert _figures(reused["summary"]) == _figures(_fresh(spec)), spec["run_id"]
        compared += 1
    assert compared >= 5 and failed == 1
    assert len(worker._PLANTS) == 1  # one instance served every run after the failure
