"""When a campaign run's arm will first touch its obstacle, and how deep it would go: from the draws alone.

A contact that begins less than the contact window (100 ms) before the run stops cannot be
detected within the window, and one that only grazes the obstacle at the end of the motion
may never push harder than the threshold: neither tests the detector, both count as misses.
Under critically damped computed torque from rest with bandwidth ``omega`` (the scenario's
``free_motion``), every joint's error follows ``(1 + omega t) exp(-omega t)``, so the planned
path is ``q(t) = q_d + (q_start - q_d)(1 + omega t) exp(-omega t)``. Along it
:func:`contact_timing` finds the first time a link segment comes within an obstacle's radius
and how far the goal pose ``q_d`` would reach into it; :func:`strike_center` places an
obstacle so that a chosen point of a chosen link meets its surface at a chosen fraction of
the path (a campaign obstacle given by ``strike = {link, along, fraction}`` instead of a
``center``, :mod:`.strikes`). A strike early on the path is a collision while the arm still
moves, with the rest of the run to detect it: the plant lags the plan by what the motion
controller does not compensate (joint friction: 0.3-0.4 rad on joint 1 at 0.02 N m Coulomb
friction in the robust campaign), so a strike at the end of the plan may come at the very end
of the run, or graze the obstacle below the threshold. Planar arms; pure numpy, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symbolic.parameters import ArmParameters

from ..obstacles import segments_distance
from ..summary import joint_positions

__all__ = ["StrikeTiming", "contact_timing", "planned_path", "strike_center"]

#: Time step of the planned path, s.
STEP = 1e-3


@dataclass(frozen=True)
class StrikeTiming:
    """The planned first contact of one obstacle.

    Attributes
    ----------
    t_contact : float or None
        First time (s) a link segment is within the obstacle's radius; None if never before the stop.
    link : int or None
        The link (1-based) it touches first.
    depth : float
        How far (m) the goal pose's nearest link reaches inside the obstacle's surface (< 0: it stays outside).
    clearance : float or None
        Smallest gap (m) between the obstacle's surface and any other link up to the first contact (an
        obstacle at the elbow touches both links at once, and the plant may name either).
    """

    t_contact: float | None
    link: int | None
    depth: float
    clearance: float | None = None


def planned_path(q_start, q_d, omega: float, t: np.ndarray) -> np.ndarray:
    """Joint positions (rad, rows x n) of critically damped regulation from rest at ``q_start`` to ``q_d``."""
    q_start, q_d = np.asarray(q_start, float), np.asarray(q_d, float)
    profile = (1 + omega * t) * np.exp(-omega * t)
    return q_d + profile[:, None] * (q_start - q_d)


def strike_center(robot: ArmParameters, q_start, q_d, link: int, along: float, fraction: float,
                  radius: float) -> list[float]:
    """Centre (m) of the obstacle of ``radius`` whose surface the point ``along`` (share of its length from its
    joint) of ``link`` (1-based) meets at ``fraction`` of the straight joint-space path, ahead of the point's motion.

    Raises
    ------
    ValueError
        If the point does not move there.
    """
    q_start, q_d = np.asarray(q_start, float), np.asarray(q_d, float)
    poses = q_start + np.array([[fraction], [fraction + 1e-6]]) * (q_d - q_start)
    joints = joint_positions(robot, poses)
    point = joints[:, link - 1] + along * (joints[:, link] - joints[:, link - 1])
    motion = point[1] - point[0]
    if not np.linalg.norm(motion) > 0:
        raise ValueError(f"link {link}'s point at {along:g} of its length does not move at {fraction:g} of the path")
    return (point[0] + radius * motion / np.linalg.norm(motion)).tolist()


def _distances(robot: ArmParameters, q: np.ndarray, center) -> np.ndarray:
    """Distance (m) from ``center`` to each link segment at each row of ``q``: rows x n."""
    joints = joint_positions(robot, q)  # rows x (n + 1) x 2
    return segments_distance(np.asarray(center, float), joints[:, :-1], joints[:, 1:])


def contact_timing(robot: ArmParameters, q_start, q_d, omega: float, stop_time: float, obstacle: dict) -> StrikeTiming:
    """The planned first contact with ``obstacle`` (``center`` m, ``radius`` m) within ``stop_time`` s."""
    t = np.arange(0.0, stop_time + STEP / 2, STEP)
    gaps = _distances(robot, planned_path(q_start, q_d, omega, t), obstacle["center"]) - obstacle["radius"]
    depth = obstacle["radius"] - float(np.min(_distances(robot, np.atleast_2d(q_d), obstacle["center"])))
    hits = np.flatnonzero((gaps < 0).any(axis=1))
    if hits.size == 0:
        return StrikeTiming(None, None, depth)
    k = hits[0]
    link = int(np.argmin(gaps[k]))
    others = np.delete(gaps[: k + 1], link, axis=1)
    return StrikeTiming(float(t[k]), link + 1, depth, float(others.min()) if others.size else None)
