"""The arm's poses in Foxglove's 3D world, as CasADi functions: what the C writer of the 3D topics evaluates.

The run log's 3D topics (``cosim.foxglove_scene``) are written in C (``cosim/c/scene_rows.c``) from two
functions generated per robot into ``generated/<name>_scene.c`` (``codegen.generate``), both with the same
signature for a planar and a spatial arm, so the C never knows which it draws:

* ``<name>_link_poses(q, theta) -> poses`` (7 x n): column k-1 is link k's frame in the world, position
  (m) then unit quaternion (x, y, z, w);
* ``<name>_estimate_arrow(q, theta, link, estimate, contact_point) -> point, force`` (3 each, m and N,
  world): where the contact force the controller estimates (Sect. III) acts on the arm at ``q`` and
  what it is, for ``link`` (1-based) and the estimate's three numbers: (distance along the link,
  normal force, tangential force) for a planar arm, the Cartesian force (root frame) at
  ``contact_point[:, link - 1]`` (m, link frame) for a spatial one.

A planar arm's plane is drawn upright: plane x -> world x, plane y (up, against gravity) -> world z;
link k's frame is the rotation about world -y taking world x to the link's direction, half angle from
``atan2``. A spatial arm's frames are its URDF chain's (adam-robotics through
:class:`symbolic.spatial.SpatialArm`), the quaternion from the rotation matrix by the branch SciPy's
``Rotation.from_matrix`` takes (the largest of the diagonal and the trace), so the sign matches the
former NumPy path's.
"""

from __future__ import annotations

import casadi as ca

from .arm import PlanarArm

__all__ = ["scene_functions"]


def _planar_world(p) -> ca.SX:
    """A plane vector in world coordinates (plane y is world z)."""
    return ca.vertcat(p[0], 0, p[1])


def _planar_pose(arm: PlanarArm, k: int) -> ca.SX:
    half = ca.atan2(arm.direction(k)[1], arm.direction(k)[0]) / 2
    return ca.vertcat(_planar_world(arm.joint(k)), 0, -ca.sin(half), 0, ca.cos(half))


def quaternion(R) -> ca.SX:
    """Unit quaternion (x, y, z, w) of a rotation matrix, by the branch of the largest of its diagonal and
    trace (the first of equal ones), as ``scipy.spatial.transform.Rotation.from_matrix``."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    cases = [ca.vertcat(1 - trace + 2 * R[0, 0], R[1, 0] + R[0, 1], R[2, 0] + R[0, 2], R[2, 1] - R[1, 2]),
             ca.vertcat(R[1, 0] + R[0, 1], 1 - trace + 2 * R[1, 1], R[2, 1] + R[1, 2], R[0, 2] - R[2, 0]),
             ca.vertcat(R[2, 0] + R[0, 2], R[2, 1] + R[1, 2], 1 - trace + 2 * R[2, 2], R[1, 0] - R[0, 1]),
             ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], 1 + trace)]
    decision = [R[0, 0], R[1, 1], R[2, 2], trace]
    best, q = decision[0], cases[0]
    for d, case in zip(decision[1:], cases[1:], strict=True):
        q = ca.if_else(d > best, case, q)
        best = ca.fmax(best, d)
    return q / ca.norm_2(q)


def _spatial_pose(arm, k: int) -> ca.SX:
    H = arm.frame(k)
    return ca.vertcat(H[:3, 3], quaternion(H[:3, :3]))


def scene_functions(arm, prefix: str) -> list[ca.Function]:
    """``<prefix>_link_poses`` and ``<prefix>_estimate_arrow`` of ``arm`` (a planar or a spatial arm)."""
    planar = isinstance(arm, PlanarArm)
    cols = range(1, arm.n + 1)
    poses = ca.horzcat(*[(_planar_pose if planar else _spatial_pose)(arm, k) for k in cols])
    link, estimate = ca.SX.sym("link"), ca.SX.sym("estimate", 3)
    contact_point = ca.SX.sym("contact_point", 3, arm.n)
    if planar:
        d, fn, ft = estimate[0], estimate[1], estimate[2]
        at = [(arm.point(k, d), fn * arm.normal(k) + ft * arm.direction(k)) for k in cols]
        at = [(_planar_world(p), _planar_world(f)) for p, f in at]
    else:
        at = [(arm.point(k, contact_point[:, k - 1]), estimate) for k in cols]
    point = sum((link == k) * p for k, (p, _) in zip(cols, at, strict=True))
    force = sum((link == k) * f for k, (_, f) in zip(cols, at, strict=True))
    opts = {"cse": True}
    # dense outputs: the C reads every entry (a planar arm's zeros are structural)
    poses, point, force = ca.densify(poses), ca.densify(point), ca.densify(force)
    return [ca.Function(f"{prefix}_link_poses", [arm.q, arm.theta], [poses], ["q", "theta"], ["poses"], opts),
            ca.Function(f"{prefix}_estimate_arrow", [arm.q, arm.theta, link, estimate, contact_point],
                        [point, force], ["q", "theta", "link", "estimate", "contact_point"], ["point", "force"],
                        opts)]
