"""Where the links of a spatial arm are, for figures, obstacle checks and summaries: derived, never retyped.

The points come from the same symbolic model the controller is generated from
(:class:`symbolic.spatial.SpatialArm`, adam-robotics over the robot's URDF), as CasADi
functions evaluated for many rows at once with ``map``: the chain's points (the root, the
origin of every link frame, the tip), the orientation of every link frame, and a point given in
a link's frame. The functions of
a robot are built once per process (building the model costs about a second).
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from symbolic.spatial_parameters import SpatialParameters

__all__ = ["chain_points", "link_point", "link_rotations"]


@functools.cache
def _functions(params: SpatialParameters) -> tuple[ca.Function, ca.Function, ca.Function]:
    from symbolic.spatial import SpatialArm

    arm = SpatialArm(params)
    theta = ca.DM(params.vector())
    frames = [arm.frame(k)[:3, 3] for k in range(1, arm.n + 1)]
    tip = arm.frame(arm.n)[:3, :3] @ arm.tip_offset() + frames[-1]
    chain = ca.Function("chain", [arm.q], [ca.substitute(ca.horzcat(ca.SX.zeros(3), *frames, tip), arm.theta, theta)])
    k, offset = ca.SX.sym("k"), ca.SX.sym("offset", 3)
    point = sum((k == j) * arm.point(j, offset) for j in range(1, arm.n + 1))
    rotations = ca.horzcat(*[arm.frame(j)[:3, :3] for j in range(1, arm.n + 1)])  # 3 x 3n
    return (chain, ca.Function("point", [arm.q, k, offset], [ca.substitute(point, arm.theta, theta)]),
            ca.Function("rotations", [arm.q], [ca.substitute(rotations, arm.theta, theta)]))


def chain_points(params: SpatialParameters, q) -> np.ndarray:
    """Points of the chain (m, root frame) for rows of ``q`` (rad): shape (rows, n + 2, 3).

    Index 0 is the root's origin, index k (1..n) the origin of link k's frame (on joint k's
    axis), index n + 1 the tip; link k runs from index k to index k + 1.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    rows, n = q.shape
    chain = _functions(params)[0]
    if rows == 0:
        return np.zeros((0, n + 2, 3))
    out = np.array(chain.map(rows)(q.T))  # 3 x rows (n + 2)
    return out.reshape(3, rows, n + 2).transpose(1, 2, 0)


def link_point(params: SpatialParameters, q, link, offset) -> np.ndarray:
    """World position (m, root frame) of ``offset`` (m, in the frame of ``link``, 1-based) for rows of ``q``.

    ``link`` is one link or one per row; rows with link 0 give NaN. Shape (rows, 3).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    rows = q.shape[0]
    link = np.broadcast_to(np.asarray(link, dtype=float), (rows,))
    offset = np.broadcast_to(np.asarray(offset, dtype=float), (rows, 3))
    if rows == 0:
        return np.zeros((0, 3))
    out = np.array(_functions(params)[1].map(rows)(q.T, link[None, :], offset.T)).T
    out[link == 0] = np.nan
    return out



def link_rotations(params: SpatialParameters, q) -> np.ndarray:
    """Rotation of every link frame in the root frame for rows of ``q`` (rad): shape (rows, n, 3, 3)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    rows, n = q.shape
    if rows == 0:
        return np.zeros((0, n, 3, 3))
    out = np.array(_functions(params)[2].map(rows)(q.T))  # 3 x rows (3 n), each 3 x 3 block column-major
    return out.reshape(3, rows, n, 3).transpose(1, 2, 0, 3)
