"""Symbolic model of a fixed-base spatial serial arm from a URDF, in CasADi SX.

The spatial counterpart of :class:`symbolic.arm.PlanarArm`, with the same attributes and
methods so that every law of :mod:`symbolic.laws` runs on it unchanged. The rigid-body
algebra is not ours: ADAM (``adam-robotics``) parses the URDF and runs the composite
rigid-body algorithm (M) and the recursive Newton-Euler algorithm (gravity and bias force)
on CasADi expressions. ADAM is floating-base; with the base frame fixed at the identity
and the base velocity zero, the joint block of its M and of its bias force are the
fixed-base M(q) and c(q, q_dot) + g(q).

Before ADAM's algorithms are built, the inertial data it parsed for the ``n`` moving links
is replaced by the symbols of ``theta`` (:mod:`symbolic.spatial_parameters`), so the model
stays a function of the parameters as the planar one does. From M the class derives, by
differentiation and never by retyping, alpha of eq. (4), ``alpha = g - d/dq (1/2 q_dot^T M
q_dot)``, and the momentum ``p = M q_dot`` of eq. (3); c comes from the Newton-Euler bias
force (the Christoffel form ``M_dot q_dot - 1/2 d(q_dot^T M q_dot)/dq`` agrees, which the
tests check, but is a larger expression).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import casadi as ca
from adam.casadi.casadi_like import CasadiLike, SpatialMath
from adam.core import RBDAlgorithms
from adam.model import Model, build_model_factory
from adam.model.abc_factories import Inertia, Inertial, Pose

from .joint_space import JointSpaceModel
from .spatial_parameters import LINK_FIELDS, SpatialParameters, spatial_theta_size

__all__ = ["SpatialArm"]


def _explicit_urdf(text: str) -> str:
    """The URDF with its optional elements written out (URDF defaults), as ADAM requires.

    ADAM reads ``origin`` of every joint and inertial and ``axis`` of every joint without
    defaults; the URDF specification makes them optional (identity pose, axis ``1 0 0``).
    """
    robot = ET.fromstring(text)
    joints = robot.findall("joint")  # direct children: a <transmission> has <joint> elements too
    for owner in [*joints, *robot.findall("link/inertial")]:
        origin = owner.find("origin")
        if origin is None:
            origin = ET.SubElement(owner, "origin")
        for key in ("xyz", "rpy"):
            origin.set(key, origin.get(key, "0 0 0"))
    for joint in joints:
        if joint.get("type") != "fixed" and joint.find("axis") is None:
            ET.SubElement(joint, "axis", {"xyz": "1 0 0"})
    return ET.tostring(robot, encoding="unicode")


def _symbolic_inertial(t: ca.SX) -> Inertial:
    """ADAM inertial data from the ten entries of one link in ``theta``."""
    m, c, (ixx, ixy, ixz, iyy, iyz, izz) = t[0], t[1:4], (t[i] for i in range(4, 10))
    matrix = ca.vertcat(ca.horzcat(ixx, ixy, ixz), ca.horzcat(ixy, iyy, iyz), ca.horzcat(ixz, iyz, izz))
    inertia = Inertia(matrix=CasadiLike(matrix), ixx=ixx, ixy=ixy, ixz=ixz, iyy=iyy, iyz=iyz, izz=izz)
    return Inertial(mass=CasadiLike(m), inertia=inertia, origin=Pose(xyz=CasadiLike(c), rpy=CasadiLike(ca.DM.zeros(3))))


class SpatialArm(JointSpaceModel):
    """Symbolic dynamics of the chain root -> tip of a URDF arm with ``n`` revolute joints.

    Parameters
    ----------
    params : SpatialParameters
        Structure (URDF text, chain) of the arm; its numbers are *not* baked in: every
        expression depends on the symbol ``theta``, whose default is ``params.vector()``.

    Attributes
    ----------
    n : int
        Number of joints.
    q, dq, tau, theta : casadi.SX
        Joint angles (rad), velocities (rad/s), torques (N m) and parameters (``10 n + 1``).
    M, c, g, alpha, p : casadi.SX
        Inertia matrix (kg m^2), Coriolis/centrifugal vector (N m), gravity vector (N m),
        eq. (4) (N m) and the generalized momentum of eq. (3) (kg m^2/s).
    kinetic, potential, energy : casadi.SX
        Kinetic, potential (zero at the root's z = 0) and total energy, J.
    link_names, joint_names : tuple of str
        URDF names of the moving links (link k is moved by joint k) and of the joints.
    tip : str
        URDF name of the tip link (fixed to link n, or link n itself).
    """

    def __init__(self, params: SpatialParameters):
        self.n = n = params.n
        self.link_names, self.joint_names = params.link_names, params.joint_names
        self.tip = params.tip
        self.q = ca.SX.sym("q", n)
        self.dq = ca.SX.sym("dq", n)
        self.tau = ca.SX.sym("tau", n)
        self.theta = ca.SX.sym("theta", spatial_theta_size(n))
        self.g0 = self.theta[len(LINK_FIELDS) * n]
        math = SpatialMath()
        model = Model.build(factory=build_model_factory(description=_explicit_urdf(params.urdf), math=math),
                            joints_name_list=list(self.joint_names))
        size = len(LINK_FIELDS)
        for k, name in enumerate(self.link_names):
            model.links[name].inertial = _symbolic_inertial(self.theta[size * k:size * (k + 1)])
        self._model = model
        self._rbd = RBDAlgorithms(model=model, math=math)
        self._base = ca.SX.eye(4)
        self._derive()

    # --- kinematics -------------------------------------------------------------------
    def frame(self, k: int, q=None) -> ca.SX:
        """Homogeneous transform (4 x 4, m) from the root to the frame of link ``k`` (1-based)."""
        if not 1 <= k <= self.n:
            raise ValueError(f"link index must be in 1..{self.n}, got {k}")
        return self._frame_of(self.link_names[k - 1], q)

    def _frame_of(self, name: str, q=None) -> ca.SX:
        q = self.q if q is None else q
        return self._rbd.forward_kinematics(name, self._base, q).array

    def tip_offset(self) -> ca.DM:
        """Origin of the tip link (m, 3) in the frame of link n: the chain's tip as a point of link n."""
        H_n, H_tip = self.frame(self.n), self._frame_of(self.tip)
        local = ca.mtimes(H_n[:3, :3].T, H_tip[:3, 3] - H_n[:3, 3])
        return ca.Function("tip_offset", [self.q], [local])(ca.DM.zeros(self.n))

    def point(self, k: int, offset, q=None) -> ca.SX:
        """World position (m, 3) of the point ``offset`` (m, 3, in link ``k``'s frame)."""
        H = self.frame(k, q)
        return ca.mtimes(H[:3, :3], ca.vertcat(*[offset[i] for i in range(3)])) + H[:3, 3]

    def point_jacobian(self, k: int, offset) -> ca.SX:
        """Linear-velocity Jacobian J_c (3 x n, m/rad) of that point; columns > k are zero."""
        return ca.jacobian(self.point(k, offset), self.q)

    # --- dynamics ---------------------------------------------------------------------
    def _derive(self) -> None:
        n, q, dq, rbd, base = self.n, self.q, self.dq, self._rbd, self._base
        gravity = ca.vertcat(0, 0, -self.g0, 0, 0, 0)
        zero6 = ca.SX.zeros(6)
        self.M = rbd.crba(base, q)[0].array[6:, 6:]
        self.g = rbd.rnea(base, q, zero6, ca.SX.zeros(n), gravity).array[6:]
        bias = rbd.rnea(base, q, zero6, dq, gravity).array[6:]  # c + g
        self.c = bias - self.g
        self.kinetic = 0.5 * ca.mtimes([dq.T, self.M, dq])
        self.potential = self._potential()
        self.energy = self.kinetic + self.potential
        self.alpha = self.g - ca.gradient(self.kinetic, q)  # eq. (4)
        self.p = ca.mtimes(self.M, dq)  # eq. (3)

    def _potential(self) -> ca.SX:
        """Gravity potential of every link (moving links with theta, others constant)."""
        potential = 0
        for name, link in self._model.links.items():
            mass = link.inertial.mass.array
            com = ca.vertcat(link.inertial.origin.xyz.array, 1)
            z = ca.mtimes(self._frame_of(name)[2, :], com)
            potential += mass * self.g0 * z
        return potential
