"""The three-link arm end to end: detection, isolation (eq. 8) and the hybrid law with n = 3.

What the two-link paper arm cannot exercise: a residual with three components, the
Householder basis T of eq. (12) with s in R^2, and eq. (8) over three links. Runs the bundled
``arm3r_contact`` scenario through its own plant FMU (``arm3r_plant``) and controller library
(``libarm3r_controller.so``), and variants of it with the obstacle placed where the swing
reaches link 1, link 2 or link 3 first.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from codegen.robot_file import read_toml
from cosim.cli import main
from cosim.master import simulate
from cosim.scenario import from_mapping, scenario_path
from cosim.summary import summarize

pytestmark = pytest.mark.cosim

#: Obstacle (centre m, radius m) whose first contact with the swinging arm is on link k: the
#: tangent point from the base lies at 0.17 m (link 1), 0.40 m (link 2), 0.63 m (link 3) from it.
OBSTACLE_ON_LINK = {1: ([0.2, 0.0], 0.1), 2: ([0.42, 0.05], 0.15), 3: ([0.62, -0.1], 0.06)}


def _variant(link: int) -> dict:
    data = read_toml(scenario_path("arm3r_contact"))
    data = copy.deepcopy(data)
    center, radius = OBSTACLE_ON_LINK[link]
    data["plant"]["obstacles"][0].update(center=center, radius=radius)
    return data


@pytest.mark.parametrize("link", [1, 2, 3])
def test_contact_on_each_link_is_isolated(link):
    scenario = from_mapping(_variant(link))
    data, _ = simulate(scenario, stop_time=2.5)
    s = summarize(data, scenario.robot, scenario.controller.v_threshold, K=min(scenario.controller.K))
    assert s["false_alarms"] == 0
    assert s["true_link"] == link == s["isolated_link"]
    assert 0.0 < s["detection_delay"] < 0.05
    # eq. (8): the contact Jacobian of link k has no column for joints j > k, so their residuals
    # stay at the free-motion noise while the struck link's rises far above the threshold.
    t_detect, thr = s["t_detect"], scenario.controller.threshold
    after = (data["t"] >= t_detect) & (data["t"] <= t_detect + 0.3)
    r = np.abs(data["residual.r"][after])
    assert r[:, link - 1].max() > 2 * thr
    if link < 3:
        assert r[:, link:].max() < thr


def test_arm3r_contact_holds_the_force_with_s_in_r2(tmp_path):
    assert main(["run", "arm3r_contact", "--out", str(tmp_path), "--stop-time", "20"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["false_alarms"] == 0 and s["isolated_link"] == 2 == s["true_link"]
    h = s["hybrid"]
    assert abs(h["f_mean"] - 0.2) < 0.05 * 0.2  # f_d = 0.2 N m
    assert h["contact_lost_fraction"] == 0.0
    assert h["s_rms_error"] < 0.02  # rad/s, against s_d amplitude 0.1 rad/s per component
    from cosim.mcap_log import read_run

    data, _ = read_run(tmp_path / "run.mcap")
    hybrid = data["command.mode"] == 2
    assert data["command.s"].shape[1] == 2  # s in R^2, eq. (12) with n = 3
    assert np.ptp(data["command.s_d"][hybrid], axis=0).min() > 0.15
    assert sorted((tmp_path / "figures").glob("*.png"))
