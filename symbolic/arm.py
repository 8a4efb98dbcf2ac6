"""Lagrangian model of a planar serial arm with n revolute joints, in CasADi SX.

Conventions: relative joint angles ``q``; base at the origin; x right, y up; gravity
``g0`` along -y; ``q = 0`` hangs straight down, so link k points along
``(sin phi_k, -cos phi_k)`` with ``phi_k = q_1 + ... + q_k``. The link frame's y axis
(the link normal) is that direction turned by +90 degrees, as in the paper's eqs. (9)-(10).

From the kinetic and potential energy the class derives M(q) (Hessian of the kinetic
energy in q_dot), g(q), c(q, q_dot) = M_dot q_dot - 1/2 d(q_dot^T M q_dot)/dq, the
alpha vector of eq. (4) and the momentum p = M q_dot of eq. (3). The kinetic energy is
written in the relative angles (:meth:`PlanarArm.speed_squared`: the dot product of two link
directions' derivatives is the cosine of the angle between the links), so M depends on the
cosines of relative angles only and M_dot q_dot and the gradient share one Jacobian of
M q_dot: the same terms in a fraction of the operations (the 2R arm's forward dynamics in 80
operations where the absolute angles gave 255), which is what the generated C evaluates
at every sample and every RK4 stage. Nothing here is typed
from a closed form: every term comes out of differentiation, so the same code serves
any n. All expressions depend on the symbolic parameter vector ``theta`` of
:mod:`symbolic.parameters`.
"""

from __future__ import annotations

import casadi as ca

from .joint_space import JointSpaceModel
from .parameters import theta_size

__all__ = ["PlanarArm"]


class PlanarArm(JointSpaceModel):
    """Symbolic dynamics of an ``n``-joint planar arm.

    Parameters
    ----------
    n : int
        Number of revolute joints, ``n >= 1``.

    Attributes
    ----------
    q, dq, tau, theta : casadi.SX
        Joint angles (rad), velocities (rad/s), joint torques (N m) and parameters.
    M, c, g, alpha, p, energy : casadi.SX
        Inertia matrix (kg m^2), Coriolis/centrifugal vector (N m), gravity vector (N m),
        eq. (4) (N m), generalized momentum eq. (3) (kg m^2/s), total energy (J).
    """

    def __init__(self, n: int):
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        self.n = n
        self.q = ca.SX.sym("q", n)
        self.dq = ca.SX.sym("dq", n)
        self.tau = ca.SX.sym("tau", n)
        self.theta = ca.SX.sym("theta", theta_size(n))
        th = self.theta
        self.m, self.l, self.I, self.h = (th[i * n:(i + 1) * n] for i in range(4))
        self.g0 = th[4 * n]
        self._derive()

    # --- kinematics -------------------------------------------------------------------
    def angle(self, k: int, q=None) -> ca.SX:
        """Absolute angle phi_k (rad) of link ``k`` (1-based) measured from hanging down."""
        q = self.q if q is None else q
        return ca.sum1(q[:k])

    def rotation(self, first: int, last: int, q=None) -> tuple[ca.SX, ca.SX]:
        """cos and sin of q_first + ... + q_last (1-based, inclusive; 1 and 0 when empty), composed
        joint by joint from each joint's own rotation (cos q_i, sin q_i): the model holds one sin and
        one cos per joint, and their derivatives are the same two, whatever the number of joints."""
        q = self.q if q is None else q
        c, s = ca.SX(1), ca.SX(0)
        for i in range(first - 1, last):
            ci, si = ca.cos(q[i]), ca.sin(q[i])
            c, s = (ci, si) if i == first - 1 else (c * ci - s * si, s * ci + c * si)
        return c, s

    def direction(self, k: int, q=None) -> ca.SX:
        """Unit vector along link ``k``, from its joint towards its tip."""
        c, s = self.rotation(1, k, q)
        return ca.vertcat(s, -c)

    def normal(self, k: int, q=None) -> ca.SX:
        """Unit normal of link ``k``: the y axis of its frame (+90 deg from the link axis)."""
        c, s = self.rotation(1, k, q)
        return ca.vertcat(c, s)

    def joint(self, k: int, q=None) -> ca.SX:
        """Position (m) of joint ``k`` (1-based; joint 1 is the base, joint n+1 the tip)."""
        p = ca.SX.zeros(2)
        for j in range(1, k):
            p = p + self.l[j - 1] * self.direction(j, q)
        return p

    def point(self, k: int, d, q=None) -> ca.SX:
        """Position (m) of the point at distance ``d`` (m) from joint ``k`` along link ``k``."""
        return self.joint(k, q) + d * self.direction(k, q)

    def speed_squared(self, k: int, d) -> ca.SX:
        """|v|^2 (m^2/s^2) of the point at distance ``d`` (m) along link ``k``, in relative angles.

        v = sum_j b_j omega_j u'(phi_j) with b_j = l_j for the links before k and b_k = d,
        omega_j = q_dot_1 + ... + q_dot_j, and u'(phi_i) . u'(phi_j) = cos(phi_i - phi_j) =
        cos(q_{j+1} + ... + q_i).
        """
        b = [self.l[j] for j in range(k - 1)] + [d]
        w = [b[j] * ca.sum1(self.dq[: j + 1]) for j in range(k)]
        acc = 0
        for i in range(k):
            acc += w[i] ** 2
            for j in range(i):
                acc += 2 * w[i] * w[j] * self.rotation(j + 2, i + 1)[0]
        return acc

    def point_jacobian(self, k: int, d) -> ca.SX:
        """Linear-velocity Jacobian J_c (2 x n) of that point, as in eqs. (9)-(10)."""
        return ca.jacobian(self.point(k, d), self.q)

    # --- dynamics ---------------------------------------------------------------------
    def _extra_energy(self) -> tuple:
        """Kinetic and potential energy (J) of bodies carried besides the links: none here."""
        return 0, 0

    def _derive(self) -> None:
        n, q, dq = self.n, self.q, self.dq
        kinetic, potential = 0, 0
        for k in range(1, n + 1):
            pc = self.point(k, self.h[k - 1])
            omega = ca.sum1(dq[:k])
            kinetic += 0.5 * self.m[k - 1] * self.speed_squared(k, self.h[k - 1]) + 0.5 * self.I[k - 1] * omega**2
            potential += self.m[k - 1] * self.g0 * pc[1]
        extra_kinetic, extra_potential = self._extra_energy()
        kinetic, potential = kinetic + extra_kinetic, potential + extra_potential
        self.kinetic, self.potential = kinetic, potential
        self.energy = kinetic + potential
        self.M = ca.simplify(ca.hessian(kinetic, dq)[0])
        self.g = ca.gradient(potential, q)
        dmdq = ca.jacobian(ca.mtimes(self.M, dq), q)  # column i: dM/dq_i dq
        half_dm = 0.5 * ca.mtimes(dmdq.T, dq)  # 1/2 dq^T dM/dq_i dq, i = 1..n
        mdot_dq = ca.mtimes(dmdq, dq)
        self.c = mdot_dq - half_dm
        self.alpha = self.g - half_dm  # eq. (4)
        self.p = ca.mtimes(self.M, dq)  # eq. (3)
