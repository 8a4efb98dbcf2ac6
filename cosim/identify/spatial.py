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
  the optimiser (SLSQP, the base projection as equality constraints) visits is positive
  definite: mass > 0, the inertia about the COM positive definite and its principal moments
  satisfying the triangle inequality, by construction rather than by a check after.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.optimize

from symbolic.regressor import BaseParameters
from symbolic.spatial_parameters import LINK_FIELDS, SpatialLink, SpatialParameters
from symbolic.spatial_regressor import pseudo_inertia

from .estimate import ConsistencyError, friction_estimate, inertial_rows

__all__ = ["spatial_limits", "spatial_physical_set", "spatial_prior"]

_TRIL = np.tril_indices(4)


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


def _pi_of_factor(z: np.ndarray) -> np.ndarray:
    """The ten standard parameters of one link from the 10 entries of its log-Cholesky factor."""
    L = np.zeros((4, 4))
    L[_TRIL] = z
    L[np.diag_indices(4)] = np.exp(np.diag(L))
    J = L @ L.T
    sigma, s, m = J[:3, :3], J[:3, 3], J[3, 3]
    inertia = np.trace(sigma) * np.eye(3) - sigma
    return np.array([m, *s, inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1], inertia[1, 2], inertia[2, 2]])


def _factor_of(p: np.ndarray) -> np.ndarray:
    L = np.linalg.cholesky(pseudo_inertia(p))
    L[np.diag_indices(4)] = np.log(np.diag(L))
    return L[_TRIL]


def spatial_physical_set(base: BaseParameters, beta: np.ndarray, prior: np.ndarray, n: int) -> np.ndarray:
    """The full ``pi`` nearest ``prior`` (scaled per entry) whose base projection is ``beta``, every link physical.

    Raises
    ------
    ConsistencyError
        If the optimiser finds no consistent set that matches the inertial base parameters to 1e-6.
    """
    size = len(LINK_FIELDS)
    rows, target = inertial_rows(base, beta, n)
    prior = np.asarray(prior, float)[:size * n]
    scale = np.maximum(np.abs(prior), 1e-3 * np.max(np.abs(prior)))

    def full(z):
        return np.concatenate([_pi_of_factor(z[size * k:size * (k + 1)]) for k in range(n)])

    z0 = np.concatenate([_factor_of(prior[size * k:size * (k + 1)]) for k in range(n)])
    norm = np.abs(target).clip(1e-9)
    result = scipy.optimize.minimize(
        lambda z: np.sum(((full(z) - prior) / scale) ** 2), z0, method="SLSQP",
        constraints=[{"type": "eq", "fun": lambda z: (rows @ full(z) - target) / norm}],
        options={"maxiter": 500, "ftol": 1e-14})
    x = full(result.x)
    mismatch = np.max(np.abs(rows @ x - target) / norm)
    if mismatch > 1e-6:
        raise ConsistencyError("the identified base parameters admit no physically consistent robot found by the "
                               f"optimiser (base parameters matched to {mismatch:.2g} only): {result.message}")
    return np.concatenate([x, friction_estimate(base, beta, n)])
