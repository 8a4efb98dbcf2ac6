"""Place a sphere where a chosen point of a chosen link of a spatial arm will strike it.

Under critically damped computed torque with one bandwidth for every joint (the scenario's
``free_motion.omega``) from rest towards a constant ``q_d``, every joint's error follows the same
scalar profile ``(1 + w t) exp(-w t)``, so the arm moves along the straight joint-space segment
from ``q_start`` to ``q_d``. :func:`sphere_on_path` puts the sphere's surface on the chosen
point when the arm is a given fraction of the way along, ahead of the point's motion, and checks
that no other link comes within the sphere earlier, so the struck link is the chosen one. The
numbers of ``panda_contact.toml`` and the three-link test come from here; the kinematics are the
derived ones (:mod:`cosim.spatial_kinematics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symbolic.spatial_parameters import SpatialParameters

from .obstacles import segments_distance
from .spatial_kinematics import chain_points, link_point

__all__ = ["Strike", "sphere_on_path", "time_on_path"]

#: Poses sampled along the path to check that the chosen link is the first one struck.
_SAMPLES = 200


@dataclass(frozen=True)
class Strike:
    """Where the sphere goes and how far the other links stay from it.

    Attributes
    ----------
    center : ndarray
        Sphere centre, m, root frame.
    offset : ndarray
        The struck point on the link's surface, m, in the link's frame: the contact point to give the
        controller (``controller.contact_point.offset``).
    normal : ndarray
        Unit direction from the struck point to the centre at the strike pose (the part of the point's
        motion across the link there); the contact force on the arm is along ``-normal``.
    clearance : float
        Smallest distance (m) from the sphere's surface of any other link before the strike pose.
    """

    center: np.ndarray
    offset: np.ndarray
    normal: np.ndarray
    clearance: float


def sphere_on_path(robot: SpatialParameters, q_start, q_d, link: int, offset, radius: float,
                   fraction: float = 0.6, link_radius: float = 0.0) -> Strike:
    """The sphere of ``radius`` (m) that ``offset`` (m, ``link``'s frame) touches at ``fraction`` of the path.

    ``link_radius`` (m) is the thickness of the plant's links around their joint-to-joint segments (a
    capsule's radius): the sphere then touches the link's surface, ``link_radius`` ahead of ``offset``
    (a point on the segment) along the part of its motion across the link, the capsule's normal there.
    Along the motion itself, a centre ahead of a link moving partly lengthwise lies nearer the segment than
    ``radius + link_radius``: the capsule was already in the sphere before the strike (on the Panda's link
    4 from the start of the path).

    Raises
    ------
    ValueError
        If another link meets the sphere first (clearance <= 0), the link's own capsule does (elsewhere
        than at the point: the point's motion is not normal to the link), or the point does not move there.
    """
    q_start, q_d = np.asarray(q_start, dtype=float), np.asarray(q_d, dtype=float)
    s = np.linspace(0.0, fraction, _SAMPLES + 1)
    path = q_start + s[:, None] * (q_d - q_start)
    points = link_point(robot, path, link, offset)
    motion = points[-1] - points[-2]
    if not np.linalg.norm(motion) > 0:
        raise ValueError(f"link {link}'s point does not move at {fraction:g} of the path from q_start to q_d")
    ends = chain_points(robot, path[-1:])[0, [link, link + 1]]
    axis = (ends[1] - ends[0]) / max(np.linalg.norm(ends[1] - ends[0]), 1e-300)
    normal = motion - (motion @ axis) * axis  # across the link: the capsule's surface normal at the point
    if not np.linalg.norm(normal) > 1e-9 * np.linalg.norm(motion):
        raise ValueError(f"link {link}'s point moves along its link at {fraction:g} of the path")
    normal /= np.linalg.norm(normal)
    center = points[-1] + (radius + link_radius) * normal
    chain = chain_points(robot, path[:-1])
    others = [k for k in range(1, robot.n + 1) if k != link]
    clearance = float(segments_distance(center, chain[:, others], chain[:, [k + 1 for k in others]]).min()
                      - radius - link_radius)
    if clearance <= 0:
        raise ValueError(f"another link meets the sphere before link {link} does (clearance {clearance:.4f} m)")
    own = segments_distance(center, chain[:, link], chain[:, link + 1]) - radius - link_radius
    if own.min() <= 0:
        raise ValueError(f"link {link}'s capsule meets the sphere at {s[int(np.argmax(own <= 0))]:.3f} of the path, "
                         f"before the point does at {fraction:g}")
    at_strike = np.repeat(path[-1:], 3, axis=0)
    axes = link_point(robot, at_strike, link, np.eye(3)) - link_point(robot, at_strike, link, np.zeros(3))
    surface = np.asarray(offset, dtype=float) + link_radius * (axes @ normal)  # row i: the link's axis i, R e_i
    return Strike(center, surface, normal, float(clearance))


def time_on_path(fraction: float, omega: float) -> float:
    """Time (s) from rest at which the arm is ``fraction`` of the way along its path at bandwidth ``omega`` (rad/s).

    Solves ``1 - (1 + w t) exp(-w t) = fraction`` (the critically damped profile above) by bisection; the
    left side increases with t, so the root is unique.
    """
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"fraction must be in [0, 1), got {fraction}")
    lo, hi = 0.0, 1.0
    while 1.0 - (1.0 + hi) * np.exp(-hi) < fraction:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 1.0 - (1.0 + mid) * np.exp(-mid) < fraction else (lo, mid)
    return 0.5 * (lo + hi) / omega
