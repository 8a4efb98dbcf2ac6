"""What every arm model of the project shares once M, c and g are known: eq. (1) and binding.

:class:`symbolic.arm.PlanarArm` and :class:`symbolic.spatial.SpatialArm` differ in how they
obtain the joint-space terms; the laws of :mod:`symbolic.laws` only need those terms, the
forward dynamics and the substitution of estimates for the model's symbols, given here once.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["JointSpaceModel"]


class JointSpaceModel:
    """Mixin over a model of ``n`` joints with SX attributes ``q, dq, tau, theta, M, c, g, alpha, p``."""

    n: int
    q: ca.SX
    dq: ca.SX
    tau: ca.SX
    theta: ca.SX
    M: ca.SX
    c: ca.SX
    g: ca.SX
    alpha: ca.SX
    p: ca.SX

    def forward_dynamics(self, tau_total=None) -> ca.SX:
        """Joint accelerations (rad/s^2) from eq. (1) with total joint torque ``tau_total``."""
        tau_total = self.tau if tau_total is None else tau_total
        return ca.solve(self.M, tau_total - self.c - self.g)

    def bind(self, expr, q=None, dq=None, theta=None) -> ca.SX:
        """``expr`` with q, dq or theta replaced by other expressions (e.g. estimates)."""
        old, new = [], []
        for sym, val in ((self.q, q), (self.dq, dq), (self.theta, theta)):
            if val is not None:
                old.append(sym)
                new.append(val)
        return ca.substitute([expr], old, new)[0] if old else expr
