"""Compliant contact between the links of a planar arm and one circular obstacle.

The plant's contact model (the paper's Sect. V: a circle of radius rho, stiffness K_c, no
friction), written symbolically so that the FMU's C comes from it. For each link the
closest point of the link segment to the obstacle centre is found; if it lies inside the
circle by a depth ``delta > 0`` the obstacle pushes it outwards along the normal with
``F = max(0, K_c delta + D_c d(delta)/dt)`` (N). The joint torque is ``J_c^T F`` (eq. 2)
with J_c the Jacobian of that material point (eqs. 9-10).

``obstacle = [c_x (m), c_y (m), rho (m), K_c (N/m), D_c (N s/m)]``.
"""

from __future__ import annotations

import casadi as ca

from .arm import PlanarArm

__all__ = ["OBSTACLE_FIELDS", "link_contacts"]

OBSTACLE_FIELDS = ("center_x", "center_y", "radius", "stiffness", "damping")


def link_contacts(arm: PlanarArm, obstacle) -> dict:
    """Contact of every link with one obstacle.

    Returns
    -------
    dict of SX
        ``tau_c`` (n, N m, summed over links), and per link (each of size n):
        ``force`` (N), ``x``, ``y`` (m, contact point), ``depth`` (m, > 0 when in contact).
    """
    n, dq = arm.n, arm.dq
    center, rho, k_c, d_c = obstacle[0:2], obstacle[2], obstacle[3], obstacle[4]
    tau_c = ca.SX.zeros(n)
    force, px, py, depth = [], [], [], []
    d = ca.SX.sym("d")
    for k in range(1, n + 1):
        base, u = arm.joint(k), arm.direction(k)
        t = ca.fmin(ca.fmax(ca.dot(center - base, u), 0), arm.l[k - 1])
        point = base + t * u
        w = point - center
        dist = ca.fmax(ca.norm_2(w), 1e-12)
        normal = w / dist
        J = ca.substitute(arm.point_jacobian(k, d), d, t)  # material point, t frozen
        delta = rho - dist
        delta_dot = -ca.dot(normal, ca.mtimes(J, dq))
        f = ca.if_else(delta > 0, ca.fmax(0, k_c * delta + d_c * delta_dot), 0)
        tau_c += ca.mtimes(J.T, normal) * f
        force.append(f)
        px.append(point[0])
        py.append(point[1])
        depth.append(delta)
    return {
        "tau_c": tau_c,
        "force": ca.vertcat(*force),
        "x": ca.vertcat(*px),
        "y": ca.vertcat(*py),
        "depth": ca.vertcat(*depth),
    }
