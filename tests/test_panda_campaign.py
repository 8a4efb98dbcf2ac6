"""The Panda robust campaign's strikes, from the draws and the geometry alone (no simulation).

Every contact run's sphere must be met first by the link its case names, at a time that leaves
the run at least 200 ms after the first contact. The check walks each run's straight joint-space
path finely and finds the first link capsule to touch the sphere (a scan over all links, not the
construction of :func:`cosim.strike.sphere_on_path`), and times it with the critically damped
profile. Campaign files that place spheres by ``strike`` are also checked for bad input.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim.campaign import expand, load_campaign, parse_campaign
from cosim.campaign.strikes import segment_end
from cosim.scenario import ScenarioError, from_mapping
from cosim.spatial_kinematics import chain_points, link_point
from cosim.strike import sphere_on_path, time_on_path

CAMPAIGN = Path(__file__).resolve().parents[1] / "cosim" / "campaigns" / "robust_panda.toml"
AFTER_CONTACT = 0.2   # s that each contact run must keep after its first contact
#: s by which the first contact on panda_rough came later than on the ideal path in the campaign (at most
#: 0.42 s over its contact runs with the identified model: MuJoCo's dry friction holds joint 1 back)
FRICTION_LAG = 0.45
LINK_RADIUS = 0.04    # m: the MuJoCo plant's capsules (cosim.plant.mjcf.LINK_RADIUS)
STEPS = 2000          # poses along the whole path: < 0.6 ms apart (0.37 omega of it per second at most)


@pytest.fixture(scope="module")
def specs():
    return expand(load_campaign(CAMPAIGN), validate=False)


def _capsule_distance(p, a, b):
    """Distance (m) from ``p`` to segments a-b (shape (..., 3)), minus the capsule radius."""
    ab, ap = b - a, p - a
    s = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(ap - s[..., None] * ab, axis=-1) - LINK_RADIUS


def _first_touch(robot, q_start, q_d, obstacle):
    """(fraction of the path, link) where a link's capsule first reaches the sphere, or (None, None)."""
    s = np.linspace(0.0, 1.0, STEPS + 1)
    chain = chain_points(robot, q_start + s[:, None] * (q_d - q_start))  # (poses, n + 2, 3)
    gap = _capsule_distance(np.asarray(obstacle["center"]), chain[:, 1:-1], chain[:, 2:]) - obstacle["radius"]
    touching = gap <= 0.0  # (poses, n): link k is column k - 1
    if not touching.any():
        return None, None
    row = int(np.argmax(touching.any(axis=1)))
    return s[row], [int(k) + 1 for k in np.flatnonzero(touching[row])]


def test_every_strike_is_met_first_by_its_link_with_time_left(specs):
    contact = [spec for spec in specs if spec.scenario["plant"]["obstacles"]]
    assert len(contact) >= 3 * 60 and len(specs) - len(contact) >= 3 * 30  # per detector: >= 60 and >= 30
    robot = from_mapping(contact[0].scenario).robot
    latest = 0.0
    distinct = {str((spec.case, spec.scenario["plant"]["obstacles"], spec.scenario["controller"]["free_motion"])): spec
                for spec in contact}  # the detectors share their draws
    assert len(distinct) == len(contact) // 3
    for spec in distinct.values():
        link = int(spec.case.removeprefix("link"))
        sc = spec.scenario
        fraction, links = _first_touch(robot, np.array(sc["plant"]["q_start"]),
                                       np.array(sc["controller"]["free_motion"]["q_d"]), sc["plant"]["obstacles"][0])
        assert links == [link] and 0.3 - 1.0 / STEPS <= fraction <= 0.7 + 1.0 / STEPS, (spec.case, fraction, links)
        t_contact = time_on_path(fraction, sc["controller"]["free_motion"]["omega"])
        latest = max(latest, t_contact)
        assert sc["stop_time"] - t_contact >= AFTER_CONTACT + FRICTION_LAG, (spec.case, spec.params, t_contact)
    assert latest > 1.0  # the draws do reach late in the path (fractions up to 0.7 at the slowest omega)
    assert {spec.case for spec in contact} == {"link2", "link4"}


@pytest.mark.parametrize(("link", "along", "fraction"), [(4, 0.25, 0.5), (4, 0.8, 0.4), (2, 0.5, 0.6)])
def test_the_struck_link_meets_the_sphere_first_where_the_point_does(link, along, fraction):
    """The sphere touches the link's capsule first at ``fraction`` of the path and at the chosen point: before
    the fix the centre lay ahead along the point's motion, which on link 4 has a part along the link, and
    the capsule was inside the sphere from the start of the path."""
    sc = load_campaign(CAMPAIGN).base
    robot = from_mapping(sc).robot
    q_start, q_d = np.array(sc["plant"]["q_start"]), np.array(sc["controller"]["free_motion"]["q_d"])
    point = along * segment_end(robot, link)
    strike = sphere_on_path(robot, q_start, q_d, link, point, 0.03, fraction, LINK_RADIUS)
    first, links = _first_touch(robot, q_start, q_d, {"center": strike.center, "radius": 0.03})
    assert links == [link] and first == pytest.approx(fraction, abs=1.5 / STEPS)
    at = link_point(robot, q_start + fraction * (q_d - q_start), link, point)[0]
    assert np.linalg.norm(at - strike.center) == pytest.approx(0.03 + LINK_RADIUS, abs=1e-12)


def test_draws_are_reproducible(specs):
    again = expand(load_campaign(CAMPAIGN), validate=False)
    assert [s.run_id for s in again] == [s.run_id for s in specs]
    assert again[0].scenario["plant"]["obstacles"] == specs[0].scenario["plant"]["obstacles"]


def test_time_on_path_solves_the_profile():
    """At w t = 1 the critically damped profile is 1 - 2/e of the way; the time solves it everywhere."""
    assert time_on_path(1.0 - 2.0 / np.e, 2.0) == pytest.approx(0.5, rel=1e-12)
    for fraction in (0.1, 0.5, 0.85):
        x = 3.0 * time_on_path(fraction, 3.0)
        assert 1.0 - (1.0 + x) * np.exp(-x) == pytest.approx(fraction, abs=1e-12)


def test_segment_end_is_the_urdf_joint_offset(specs):
    """Link 2's segment ends at joint 3, 0.316 m along -y of link 2's frame, link 4's at joint 5 (the Panda
    URDF's joint3 and joint5 origins)."""
    robot = from_mapping(specs[0].scenario).robot
    np.testing.assert_allclose(segment_end(robot, 2), [0.0, -0.316, 0.0], atol=1e-12)
    np.testing.assert_allclose(segment_end(robot, 4), [-0.0825, 0.384, 0.0], atol=1e-12)


def _campaign(strike: dict, base: str = "panda_rough") -> dict:
    data = tomllib.loads(CAMPAIGN.read_text())
    data.update(base=base, repeats=1, grid={}, random={})
    data.pop("analysis")
    data["cases"] = {"hit": {"obstacles": [{"strike": strike, "radius": 0.03, "stiffness": 1000.0}]}}
    return data


@pytest.mark.parametrize(("strike", "base", "field", "message"), [
    ({"link": 6, "along": 0.9, "fraction": 0.5}, "panda_rough", "cases.hit.obstacles[0].strike",
     "another link meets the sphere"),
    ({"link": 9, "along": 0.5, "fraction": 0.5}, "panda_rough", "cases.hit.obstacles[0].strike.link",
     "links 1..7"),
    ({"link": 2, "along": 1.5, "fraction": 0.5}, "panda_rough", "cases.hit.obstacles[0].strike.along",
     "must be a number in [0, 1]"),
    ({"link": 2, "along": 0.5, "fraction": {"uniform": [0.0, 0.5]}}, "panda_rough",
     "cases.hit.obstacles[0].strike.fraction", "must be a number in (0, 1]"),
    ({"link": 1, "along": 0.0, "fraction": 0.5}, "paper", "cases.hit.obstacles[0].strike", "does not move"),
    ({"link": 3, "along": 0.5, "fraction": 0.5}, "paper", "cases.hit.obstacles[0].strike.link", "links 1..2"),
])
def test_a_bad_strike_names_its_field(strike, base, field, message):
    with pytest.raises(ScenarioError) as err:
        expand(parse_campaign(_campaign(strike, base), "bad.toml", CAMPAIGN))
    assert err.value.field == field and message in str(err.value) and "bad.toml" in str(err.value)


def test_an_obstacle_needs_a_center_or_a_strike():
    data = _campaign({"link": 2, "along": 0.5, "fraction": 0.5})
    data["cases"]["hit"]["obstacles"][0]["center"] = [0.1, 0.0, 0.5]  # both
    with pytest.raises(ScenarioError):
        parse_campaign(data, "bad.toml", CAMPAIGN)
