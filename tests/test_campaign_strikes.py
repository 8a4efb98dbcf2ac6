"""Campaign strikes: obstacles placed where a link meets them on the planned path, and the robust campaign's timing.

The geometry is checked against the plain definition (the point's distance to the centre, the
path's profile solved by hand), and the bundled robust campaign's contact runs from their draws
alone: each strike is on the case's link, clear of the elbow, and early enough that the run goes
on well past the first contact even with the lag friction puts on the arm.
"""

from __future__ import annotations

import numpy as np
import pytest

from codegen.robot_file import load_robot, robot_path
from cosim.campaign import parse_campaign
from cosim.campaign.campaign_file import load_campaign
from cosim.campaign.contact_timing import contact_timing, planned_path, strike_center
from cosim.campaign.sampling import expand
from cosim.scenario import ScenarioError
from cosim.strike import time_on_path
from cosim.summary import joint_positions

ROBUST = "cosim/campaigns/robust.toml"
#: How much later (s) the plant reached the planned strikes in the robust campaign at most (measured: 0.40 s with
#: 0.02 N m Coulomb friction, which the motion controller does not compensate), with a margin.
LAG = 0.5
#: The contact window (s) and what the campaign leaves after it at least.
AFTER = 0.2


def test_the_planned_path_has_covered_the_fraction_at_its_time():
    for fraction, omega in ((0.3, 2.5), (0.5, 3.5), (0.9, 2.9)):
        t = time_on_path(fraction, omega)
        q = planned_path([0.0, 0.0], [1.5, -0.1], omega, np.array([t]))[0]
        assert q == pytest.approx(fraction * np.array([1.5, -0.1]), abs=1e-12)


@pytest.mark.parametrize("link, along", [(1, 0.6), (2, 0.8)])
def test_a_strike_puts_the_obstacle_surface_on_the_chosen_point_at_the_chosen_fraction(link, along):
    robot = load_robot(robot_path("arm2r"))
    q_start, q_d, radius, fraction = np.zeros(2), np.array([1.5, 0.1]), 0.03, 0.4
    center = np.array(strike_center(robot, q_start, q_d, link, along, fraction, radius))
    joints = joint_positions(robot, fraction * q_d)[0]
    point = joints[link - 1] + along * (joints[link] - joints[link - 1])
    assert np.linalg.norm(center - point) == pytest.approx(radius, abs=1e-12)
    omega, t_strike = 3.0, time_on_path(fraction, 3.0)
    timing = contact_timing(robot, q_start, q_d, omega, 2.0, {"center": center.tolist(), "radius": radius})
    assert timing.link == link
    assert t_strike - 0.01 <= timing.t_contact <= t_strike + 1e-3  # touching on the path's 1 ms grid


def test_every_contact_run_of_the_robust_campaign_strikes_its_link_early_and_clear_of_the_elbow():
    campaign = load_campaign(ROBUST)
    robot = load_robot(robot_path("arm2r"))
    specs = expand(campaign, validate=False)
    # the detectors run the same draws: one detector's runs are every strike
    contact = [s for s in specs if s.case != "none" and s.params["detector"] == "identified-dynamic"]
    assert len(contact) == 2 * len(specs) // 9
    for spec in contact:
        sc = spec.scenario
        fm = sc["controller"]["free_motion"]
        timing = contact_timing(robot, sc["plant"]["q_start"], fm["q_d"], fm["omega"], sc["stop_time"],
                                sc["plant"]["obstacles"][0])
        assert timing.link == int(spec.case[-1]), spec.run_id
        assert timing.t_contact + LAG <= sc["stop_time"] - AFTER, spec.run_id
        assert timing.clearance > 0.01, spec.run_id


def test_an_obstacle_with_both_a_centre_and_a_strike_is_refused_naming_it():
    ob = {"center": [0.1, 0.0], "strike": {"link": 1, "along": 0.5, "fraction": 0.3}, "radius": 0.03,
          "stiffness": 100.0}
    with pytest.raises(ScenarioError, match=r"cases\.hit\.obstacles"):
        parse_campaign({"name": "t", "base": "paper", "repeats": 1, "cases": {"hit": {"obstacles": [ob]}}})


def test_a_strike_on_a_link_the_robot_does_not_have_is_refused_naming_it():
    ob = {"strike": {"link": 3, "along": 0.5, "fraction": 0.3}, "radius": 0.03, "stiffness": 100.0}
    campaign = parse_campaign({"name": "t", "base": "paper", "repeats": 1, "cases": {"hit": {"obstacles": [ob]}}})
    with pytest.raises(ScenarioError, match=r"cases\.hit\.obstacles\[0\]\.strike\.link.*links 1\.\.2"):
        expand(campaign)
