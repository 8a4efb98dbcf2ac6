"""Where the obstacles of a scenario are allowed to be: not around the robot's base, not on its start pose.

An obstacle that contains the base touches link 1 at its joint axis, where a contact force
has no moment arm: the plant then reports a contact for the whole run while the joint
torques it causes are zero, which no collision detector can see. An obstacle that the
arm's start pose already penetrates starts the run in contact, so there is no collision
to detect. Both are refused before a run starts, with the reason.
"""

from __future__ import annotations

import numpy as np

from symbolic.parameters import ArmParameters

from .summary import joint_positions

__all__ = ["obstacle_fault"]


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance (m) from point ``p`` to the segment ``a``-``b``."""
    ab = b - a
    s = 0.0 if not ab.any() else float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def obstacle_fault(robot: ArmParameters, q_start, obstacle: dict) -> str | None:
    """Why ``obstacle`` (``center`` and ``radius``, m) cannot be used with ``robot`` at ``q_start``, or None.

    Parameters
    ----------
    q_start : sequence of float
        Start joint angles, rad.
    """
    center, radius = np.asarray(obstacle["center"], dtype=float), float(obstacle["radius"])
    joints = joint_positions(robot, np.asarray(q_start, dtype=float))[0]  # (n + 1, 2), base first
    base = float(np.linalg.norm(center - joints[0]))
    if base <= radius:
        return (f"contains the robot's base (its centre is {base:.4f} m from the base, its radius {radius:g} m): "
                "a force through the joint axis has no torque to detect")
    for k in range(robot.n):
        d = _segment_distance(center, joints[k], joints[k + 1])
        if d < radius:
            return (f"contains link {k + 1} at the start pose plant.q_start (the link passes {d:.4f} m from "
                    f"its centre, radius {radius:g} m): the run would start in contact")
    return None
