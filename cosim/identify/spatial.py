"""What identification needs to know of a spatial (URDF) arm: its parameters, limits and a physical full set.

The estimate itself is the planar arm's (:mod:`.estimate`: momentum form, base parameters
by pivoted QR, least squares); this module holds only what differs for a URDF arm:

* the standard parameters ``pi`` of :mod:`symbolic.spatial_regressor` of a robot, and back;
* the excitation's limits: the URDF's joint window, speed and effort limits, each taken at
  ``identify.limit_fraction`` of its range (and inside ``q_start +- identify.q_range``);
* :func:`spatial_physical_set`: the full set nearest the prior whose base projection equals
  the estimate, every link *physically consistent*. Each link's 4 x 4 pseudo-inertia
  (:func:`symbolic.spatial_regressor.pseudo_inertia`) is written as ``L L^T`` with L lower
  triangular and its diagonal ``exp(d)`` (a log-Cholesky parametrisation), so every point
  the optimiser (IPOPT, the base projection as equality constraints) visits is positive
  definite: mass > 0, the inertia about the COM positive definite and its principal moments
  satisfying the triangle inequality, by construction rather than by a check after.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from symbolic.regressor import BaseParameters
from symbolic.spatial_parameters import LINK_FIELDS, SpatialLink, SpatialParameters
from symbolic.spatial_regressor import pseudo_inertia

from .estimate import ConsistencyError, friction_estimate, inertial_rows

__all__ = ["spatial_limits", "spatial_physical_set", "spatial_prior"]

_TRIL = np.tril_indices(4)
#: The factor's diagonal stays above 1/FLOOR of the prior's: the pseudo-inertia strictly positive
#: definite (a nearest set on the boundary would be a mass on a plane, line or point).
FLOOR = 100.0


def spatial_prior(robot: SpatialParameters, theta) -> SpatialParameters:
    """``robot`` with the controller's model ``theta`` (mass, COM, inertia about the COM per link)."""
    size = len(LINK_FIELDS)
    links = tuple(SpatialLink(k.name, k.joint, float(theta[size * i]), tuple(theta[size * i + 1:size * i + 4]),
                              tuple(theta[size * i + 4:size * (i + 1)])) for i, k in enumerate(robot.links))
    return replace(robot, links=links, friction=None)


def spatial_limits(robot: SpatialParameters, q_start, q_range: float, fraction: float, speed: float | None,
                   torque: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q_min, q_max, speed, torque) per joint: ``fraction`` of the URDF's limits, ``q_start +- q_range`` and
    the scenario's ``identify.speed_limit`` / ``torque_limit`` when it sets them (rad, rad/s, N m)."""
    low, high = np.array(robot.joint_limits, float).T
    centre, half = 0.5 * (low + high), 0.5 * fraction * (high - low)
    q0 = np.asarray(q_start, float)
    q_min, q_max = np.maximum(centre - half, q0 - q_range), np.minimum(centre + half, q0 + q_range)
    v = fraction * np.asarray(robot.velocity_limits, float)
    tau = fraction * np.asarray(robot.effort_limits, float)
    return q_min, q_max, np.minimum(v, speed if speed else np.inf), np.minimum(tau, torque if torque else np.inf)


def _pi_of_factor(z):
    """The ten standard parameters of one link (SX) from the 10 entries of its log-Cholesky factor (SX)."""
    L = ca.SX.zeros(4, 4)
    for entry, (i, j) in enumerate(zip(*_TRIL, strict=True)):
        L[i, j] = ca.exp(z[entry]) if i == j else z[entry]
    J = ca.mtimes(L, L.T)
    sigma, s, m = J[:3, :3], J[:3, 3], J[3, 3]
    inertia = ca.trace(sigma) * ca.SX.eye(3) - sigma
    return ca.vertcat(m, s, inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1], inertia[1, 2], inertia[2, 2])


def _factor_of(p: np.ndarray) -> np.ndarray:
    L = np.linalg.cholesky(pseudo_inertia(p))
    L[np.diag_indices(4)] = np.log(np.diag(L))
    return L[_TRIL]


def spatial_physical_set(base: BaseParameters, beta: np.ndarray, prior: np.ndarray, n: int) -> np.ndarray:
    """The full ``pi`` nearest ``prior`` (scaled per entry) whose base projection is ``beta``, every link physical.

    Solved by IPOPT (CasADi's ``nlpsol``, exact derivatives) from the prior's factors, the factors'
    diagonals bounded below by 1/:data:`FLOOR` of the prior's.

    Raises
    ------
    ConsistencyError
        If the solver finds no consistent set that matches the inertial base parameters to 1e-6.
    """
    size = len(LINK_FIELDS)
    rows, target = inertial_rows(base, beta, n)
    prior = np.asarray(prior, float)[:size * n]
    scale = np.maximum(np.abs(prior), 1e-3 * np.max(np.abs(prior)))
    z = ca.SX.sym("z", size * n)
    full = ca.vertcat(*[_pi_of_factor(z[size * k:size * (k + 1)]) for k in range(n)])
    norm = np.abs(target).clip(1e-9)
    problem = {"x": z, "f": ca.sumsqr((full - prior) / scale), "g": (ca.mtimes(ca.DM(rows), full) - target) / norm}
    solver = ca.nlpsol("physical_set", "ipopt", problem, {"ipopt.print_level": 0, "print_time": 0,
                                                        "ipopt.sb": "yes", "ipopt.tol": 1e-12})
    z0 = np.concatenate([_factor_of(prior[size * k:size * (k + 1)]) for k in range(n)])
    diagonal = np.tile([i == j for i, j in zip(*_TRIL, strict=True)], n)
    low = np.where(diagonal, z0 - np.log(FLOOR), -np.inf)
    result = solver(x0=z0, lbg=0, ubg=0, lbx=low)
    x = np.array(ca.Function("full", [z], [full])(result["x"])).ravel()
    mismatch = np.max(np.abs(rows @ x - target) / norm)
    if mismatch > 1e-6:
        raise ConsistencyError("the identified base parameters admit no physically consistent robot found by the "
                               f"solver (base parameters matched to {mismatch:.2g} only: "
                               f"{solver.stats()['return_status']})")
    return np.concatenate([x, friction_estimate(base, beta, n)])
