"""Where the obstacles of a scenario are allowed to be: not around the robot's base, not on its start pose.

An obstacle that contains the base touches link 1 at its joint axis, where a contact force
has no moment arm: the plant then reports a contact for the whole run while the joint
torques it causes are zero, which no collision detector can see. An obstacle that the
arm's start pose already penetrates starts the run in contact, so there is no collision
to detect. Both are refused before a run starts, with the reason. A link is the segment between
its joint and the next one (in the arm's plane, or in space for an arm from a URDF, whose
points come from the derived kinematics of :mod:`cosim.spatial_kinematics`).
"""

from __future__ import annotations

import numpy as np

from symbolic.parameters import ArmParameters
from symbolic.spatial_parameters import SpatialParameters

from .spatial_kinematics import chain_points
from .summary import joint_positions

__all__ = ["obstacle_fault", "segments_distance"]


def segments_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m) from point ``p`` to each segment ``a[...]``-``b[...]`` (arrays of shape (..., d), d = 2 or 3)."""
    ab, ap = b - a, p - a
    length2 = np.einsum("...i,...i", ab, ab)
    s = np.clip(np.einsum("...i,...i", ap, ab) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    return np.linalg.norm(ap - s[..., None] * ab, axis=-1)


def _links(robot: ArmParameters | SpatialParameters, q_start) -> tuple[np.ndarray, list]:
    """The base point and each link's segment (m) at ``q_start``: the plane of a planar arm, 3-D otherwise."""
    q = np.asarray(q_start, dtype=float)
    if isinstance(robot, SpatialParameters):
        points = chain_points(robot, q)[0]  # root, link frame origins 1..n, tip
        return points[0], [(points[k], points[k + 1]) for k in range(1, robot.n + 1)]
    joints = joint_positions(robot, q)[0]  # (n + 1, 2), base first
    return joints[0], [(joints[k], joints[k + 1]) for k in range(robot.n)]


def obstacle_fault(robot: ArmParameters | SpatialParameters, q_start, obstacle: dict) -> str | None:
    """Why ``obstacle`` (``center`` and ``radius``, m) cannot be used with ``robot`` at ``q_start``, or None.

    Parameters
    ----------
    q_start : sequence of float
        Start joint angles, rad.
    """
    center, radius = np.asarray(obstacle["center"], dtype=float), float(obstacle["radius"])
    base_point, links = _links(robot, q_start)
    base = float(np.linalg.norm(center - base_point))
    if base <= radius:
        return (f"contains the robot's base (its centre is {base:.4f} m from the base, its radius {radius:g} m): "
                "a force through the joint axis has no torque to detect")
    for k, (a, b) in enumerate(links):
        d = float(segments_distance(center, a, b))
        if d < radius:
            return (f"contains link {k + 1} at the start pose plant.q_start (the link passes {d:.4f} m from "
                    f"its centre, radius {radius:g} m): the run would start in contact")
    return None
