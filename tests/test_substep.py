"""The plant's default RK4 substep is fine enough: measured against a 1e-5 s reference integration
(one doStep from real contact states) and against the former 1e-4 s default in the closed loop."""

from __future__ import annotations

import pytest

from cosim.bench.substep import closed_loop, compare_summaries, one_step_errors, stiffest_obstacle, with_step
from cosim.defaults import DEFAULTS
from cosim.master import simulate
from cosim.scenario import from_mapping, load_scenario

pytestmark = [pytest.mark.cosim, pytest.mark.compiler]

STEP = DEFAULTS["plant.integration_step"]


def _paper(stop_time: float):
    paper = load_scenario("paper")
    return from_mapping({**paper.raw, "stop_time": stop_time}, paper.source)


def test_every_bundled_contact_scenario_runs_at_the_default_substep():
    for name in ("paper", "link1", "free", "arm3r_contact"):
        assert load_scenario(name).plant_parameters["integration_step"] == STEP, name


@pytest.mark.parametrize("obstacle", ["paper", "stiffest"])
def test_one_step_error_at_contact_is_far_below_an_encoder_count(obstacle):
    scenario = _paper(1.2)
    if obstacle == "stiffest":
        case, ob = stiffest_obstacle()
        assert case == "link1" and ob["stiffness"] == 400.0  # the campaign's stiffest: 100-400 N/m on link 1
        scenario = from_mapping({**scenario.raw, "plant": {**scenario.raw["plant"], "obstacles": [ob]}},
                                scenario.source)
    data, _ = simulate(with_step(scenario, 1e-5))
    errors = one_step_errors(scenario, data, (STEP, STEP / 10))
    count = min(scenario.plant_parameters[f"encoder_resolution[{i}]"] for i in (1, 2))
    for where in ("onset", "impact"):
        dq, ddq = errors[STEP][where]
        assert dq < count / 10_000 and ddq < 1e-4, (where, errors)
    # the error falls faster than the step (RK4 is 4th order away from the contact kink): the reference resolves it
    assert errors[STEP / 10]["impact"][0] < errors[STEP]["impact"][0] / 20


@pytest.mark.slow
def test_closed_loop_detects_and_switches_at_the_same_samples_as_the_former_substep():
    scenario = _paper(4.0)  # past the switch at ~3.1 s
    result = closed_loop(scenario, (STEP, 1e-4))
    assert result[STEP]["detect_sample"] == result[1e-4]["detect_sample"] == result["reference"]["detect_sample"]
    assert result[STEP]["switch_sample"] == result[1e-4]["switch_sample"]
    # through detection and the switch the arm stays within half an encoder count of the reference
    count = min(scenario.plant_parameters[f"encoder_resolution[{i}]"] for i in (1, 2))
    assert result[STEP]["max_dq_rad"] < count / 2


def test_compare_summaries_names_a_changed_figure_and_ignores_the_wall_time():
    base = {"status": "ok", "t_detect": 0.814, "t_first_contact": 0.791, "detection_delay": 0.023,
            "t_switch": 3.116, "wall_time_s": 1.0, "realtime_factor": 40.0}
    assert compare_summaries(base, {**base, "wall_time_s": 2.0, "realtime_factor": 20.0}) == []
    assert compare_summaries(base, {**base, "t_detect": 0.8141}) == []  # within the report's rounding
    changed = compare_summaries(base, {**base, "t_switch": 3.117})
    assert len(changed) == 1 and "3.116 s" in changed[0][0] and "3.117 s" in changed[0][1]
