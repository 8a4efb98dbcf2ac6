"""A spatial arm's torques as a linear function of its standard inertial parameters and friction.

The torque of :class:`symbolic.spatial.SpatialArm` with joint friction is linear in the
*standard* parameters of each link k (Atkeson, An and Hollerbach's), taken in link k's frame:

    pi_k = [m, m c_x, m c_y, m c_z, Jxx, Jxy, Jxz, Jyy, Jyz, Jzz]

(kg, kg m, kg m^2), the mass, the first moment ``s = m c`` and the inertia ``J`` about the
link frame's origin, followed by the friction ``b_1..b_n, c_1..c_n`` of :mod:`symbolic.friction`.
``theta`` of :mod:`symbolic.spatial_parameters` (mass, COM, inertia about the COM) is a
non-linear function of them, by the parallel-axis theorem
``I_C = J - (|s|^2 E - s s^T) / m``, ``c = s / m`` (:func:`spatial_theta_of`);
:mod:`symbolic.regressor` substitutes it into the arm's torque and takes CasADi's Jacobian
with respect to ``pi``, exactly as for a planar arm. Nothing of Y is typed.

:func:`spatial_pi_of` gives ``pi`` of a robot file (with a payload folded into the last link),
:func:`spatial_robot_of` the robot file values of a ``pi`` (its inverse), both numeric.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from .friction import JointFriction
from .spatial_parameters import LINK_FIELDS, SpatialLink, SpatialParameters

__all__ = ["SPATIAL_PI_FIELDS", "inertia_matrix", "pseudo_inertia", "spatial_pi_names", "spatial_pi_of",
           "spatial_robot_of", "spatial_theta_of"]

#: The ten standard parameters of one link, in their order within ``pi``, and their units.
SPATIAL_PI_FIELDS = {"m": "kg", "mcx": "kg m", "mcy": "kg m", "mcz": "kg m", "Jxx": "kg m^2", "Jxy": "kg m^2",
                     "Jxz": "kg m^2", "Jyy": "kg m^2", "Jyz": "kg m^2", "Jzz": "kg m^2"}
_SIX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # (Ixx, Ixy, Ixz, Iyy, Iyz, Izz) in a 3 x 3 matrix


def spatial_pi_names(n: int) -> list[str]:
    """``["m_1", "mcx_1", ..., "Jzz_n", "b_1", ..., "c_n"]``: the entries of ``pi`` for ``n`` links."""
    return [f"{f}_{k}" for k in range(1, n + 1) for f in SPATIAL_PI_FIELDS] + \
        [f"{f}_{k}" for f in ("b", "c") for k in range(1, n + 1)]


def inertia_matrix(six):
    """The symmetric 3 x 3 matrix (numpy or SX) of ``(Ixx, Ixy, Ixz, Iyy, Iyz, Izz)``."""
    xx, xy, xz, yy, yz, zz = (six[i] for i in range(6))
    rows = ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))
    if isinstance(xx, (ca.SX, ca.MX)):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def _shift(s, m, sign):
    """``sign (|s|^2 E - s s^T) / m``, the parallel-axis term of a first moment ``s`` (numpy or SX)."""
    if isinstance(m, (ca.SX, ca.MX)):
        return sign * (ca.dot(s, s) * ca.SX.eye(3) - ca.mtimes(s, s.T)) / m
    s = np.asarray(s, float)
    return sign * (s @ s * np.eye(3) - np.outer(s, s)) / m


def spatial_theta_of(pi, g0: float) -> ca.SX:
    """``theta`` (mass, COM, inertia about the COM per link, then g0) of the inertial part of ``pi`` (SX)."""
    size = len(LINK_FIELDS)
    n = pi.shape[0] // (size + 2)
    out = []
    for k in range(n):
        p = pi[size * k:size * (k + 1)]
        m, s = p[0], p[1:4]
        I_c = inertia_matrix(p[4:10]) - _shift(s, m, 1)
        out += [m, *[s[i] / m for i in range(3)], *[I_c[i, j] for i, j in _SIX]]
    return ca.vertcat(*out, g0)


def _link_pi(mass: float, com, inertia) -> np.ndarray:
    """Standard parameters of one link from its mass (kg), COM (m) and inertia about the COM (kg m^2)."""
    s = mass * np.asarray(com, float)
    J = inertia_matrix(inertia) + _shift(s, mass, 1)
    return np.array([mass, *s, *(J[i, j] for i, j in _SIX)])


def spatial_pi_of(robot: SpatialParameters, viscous=None, coulomb=None, payload: float = 0.0,
                  tip=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``pi`` of ``robot`` with friction and a point mass ``payload`` (kg) at ``tip`` (m, in link n's frame).

    The payload adds ``(p, p r, p (|r|^2 E - r r^T))`` to the last link's ``(m, s, J)``.
    """
    n = robot.n
    links = [_link_pi(k.mass, k.com, k.inertia) for k in robot.links]
    r = np.asarray(tip, float)
    links[-1] = links[-1] + payload * np.array([1.0, *r, *((r @ r * np.eye(3) - np.outer(r, r))[i, j]
                                                           for i, j in _SIX)])
    b = np.zeros(n) if viscous is None else np.asarray(viscous, float)
    c = np.zeros(n) if coulomb is None else np.asarray(coulomb, float)
    return np.concatenate([*links, b, c])


def pseudo_inertia(p) -> np.ndarray:
    """The 4 x 4 pseudo-inertia ``[[Sigma, s], [s^T, m]]``, ``Sigma = tr(J)/2 E - J``, of one link's ten entries.

    It is the second moment of the link's mass distribution; it is positive definite exactly
    when some positive density has these parameters (Wensing, Kim and Slotine), which implies
    m > 0, the inertia about the COM positive definite and its principal moments satisfying
    the triangle inequality.
    """
    m, s, J = p[0], np.asarray(p[1:4], float), inertia_matrix(p[4:10])
    out = np.zeros((4, 4))
    out[:3, :3] = 0.5 * np.trace(J) * np.eye(3) - J
    out[:3, 3] = out[3, :3] = s
    out[3, 3] = m
    return out


def spatial_robot_of(pi: np.ndarray, template: SpatialParameters, velocity: float) -> SpatialParameters:
    """The robot file values of a full ``pi`` (structure of ``template``, friction smoothing ``velocity``)."""
    n, size = template.n, len(LINK_FIELDS)
    links = []
    for k, link in enumerate(template.links):
        p = np.asarray(pi[size * k:size * (k + 1)], float)
        m, s = p[0], p[1:4]
        I_c = inertia_matrix(p[4:10]) - _shift(s, m, 1)
        links.append(SpatialLink(link.name, link.joint, float(m), tuple(map(float, s / m)),
                                 tuple(float(I_c[i, j]) for i, j in _SIX)))
    b, c = pi[size * n:size * n + n], pi[size * n + n:]
    friction = JointFriction(tuple(map(float, b)), tuple(map(float, c)), velocity)
    return replace(template, links=tuple(links), friction=friction)
