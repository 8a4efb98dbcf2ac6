"""Campaign obstacles placed on the arm's path: ``strike = {link, along, fraction}`` instead of a centre.

A box of sphere centres drawn around one hand-placed strike is a poor campaign on a 7-joint arm: a
centre moved along the point's motion is reached later or, near the end of the path where the arm
creeps towards ``q_d``, never (28 of 36 link-2 runs of the first Panda campaign never touched their
sphere), and one moved sideways is grazed or struck by another link. A campaign obstacle may instead
give ``strike``: the struck link, where along its joint-to-joint segment the struck point lies
(``along``, 0 at the link's joint, 1 at the next), and the ``fraction`` of the joint-space path
from ``q_start`` to the run's ``q_d`` at which it is struck, each a number or a distribution drawn per
run. :func:`place_strike` turns the drawn values into the sphere of :func:`cosim.strike.sphere_on_path`
on the run's own path and plant link thickness, so every run's sphere is reached by its link, and by
no other link first, at a known time (:func:`cosim.strike.time_on_path`). A planar arm's obstacle is
placed by :func:`.contact_timing.strike_center` (its surface on the point of the link's centre line).
"""

from __future__ import annotations

import json

import numpy as np

from symbolic.spatial_parameters import SpatialParameters

from ..reaction_measures import link_thickness
from ..scenario import from_mapping
from ..spatial_kinematics import chain_points, link_rotations
from ..strike import sphere_on_path
from ..validation import ScenarioError
from .contact_timing import strike_center

__all__ = ["STRIKE", "place_strike", "segment_end"]

#: The obstacle field that places a sphere on the path instead of ``center``.
STRIKE = "strike"


def segment_end(robot: SpatialParameters, link: int) -> np.ndarray:
    """The next joint's origin (m) in ``link``'s frame (1-based): the end of the link's segment."""
    q = np.zeros((1, robot.n))
    chain, rotation = chain_points(robot, q)[0], link_rotations(robot, q)[0, link - 1]
    return rotation.T @ (chain[link + 1] - chain[link])


#: (robot, plant keys) as JSON -> the robot and the plant's link thickness (m): the runs of a campaign share them.
_ARMS: dict = {}


def _arm(scenario: dict, source: str | None):
    plant = {k: v for k, v in scenario.get("plant", {}).items() if k != "obstacles"}
    key = json.dumps([scenario.get("robot"), plant], sort_keys=True)
    if key not in _ARMS:
        run = from_mapping({**scenario, "plant": {**plant, "obstacles": []}}, source)
        _ARMS[key] = (run.robot, link_thickness(run))
    return _ARMS[key]


def place_strike(scenario: dict, obstacle: dict, field: str, source: str | None = None) -> dict:
    """The plain obstacle (``center``, ``radius``, ``stiffness``[, ``damping``]) that ``obstacle``'s drawn
    ``strike`` places on the path of ``scenario`` (a complete scenario mapping, obstacles aside).

    Raises
    ------
    ScenarioError
        Naming ``field`` if the link does not exist, or the point is not struck first at that fraction of
        the path (a spatial arm's other link meets the sphere before it; a planar arm's point does not move).
    """
    strike = obstacle[STRIKE]
    robot, thickness = _arm(scenario, source)
    link = int(strike["link"])
    if not 1 <= link <= robot.n:
        raise ScenarioError(f"{field}.{STRIKE}.link", f"is {link} but the robot has links 1..{robot.n}", source)
    q_start, q_d = scenario["plant"].get("q_start", [0.0] * robot.n), scenario["controller"]["free_motion"]["q_d"]
    along, fraction, radius = float(strike["along"]), float(strike["fraction"]), float(obstacle["radius"])
    try:
        if isinstance(robot, SpatialParameters):
            center = sphere_on_path(robot, q_start, q_d, link, along * segment_end(robot, link), radius, fraction,
                                    thickness).center.tolist()
        else:
            center = strike_center(robot, q_start, q_d, link, along, fraction, radius)
    except ValueError as exc:
        raise ScenarioError(f"{field}.{STRIKE}", f"{exc} (along {along:.3f}, fraction {fraction:.3f})",
                            source) from None
    return {"center": center, **{k: v for k, v in obstacle.items() if k != STRIKE}}
