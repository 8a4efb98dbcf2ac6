"""The joint torques as a linear function of the dynamic parameters, and the base parameters.

The torque of eq. (1) with joint friction (:mod:`symbolic.friction`) is linear in the
dynamic parameters ``pi = [m_k, m_k h_k, J_k, b_k, c_k]`` (per field, k = 1..n: mass (kg),
first moment (kg m), inertia about joint k, ``J_k = I_k + m_k h_k^2`` (kg m^2), viscous
(N m s/rad) and Coulomb (N m) friction), once the lengths, gravity and the friction's
smoothing velocity are known:

.. math:: \\tau = M(q) \\ddot q + c(q, \\dot q) + g(q) + \\tau_f(\\dot q) = Y(q, \\dot q, \\ddot q)\\,\\pi .

:func:`regressor` obtains Y as CasADi's Jacobian of that torque with respect to ``pi``,
the torque coming from :class:`symbolic.arm.PlanarArm` with ``theta`` written in terms of
``pi`` (``h = s/m``, ``I = J - s^2/m``); nothing of Y is typed. Because the torque is
linear in ``pi``, the Jacobian does not depend on the point it is taken at; it is taken at
a uniform rod per link, and the tests check ``Y pi = tau`` for other ``pi``.

The same holds for the generalized momentum of eq. (3) and its rate, eq. (4) with friction,
``dp/dt = tau - alpha - tau_f``: :func:`momentum_regressor` gives ``Y_p`` and ``Y_h`` with
``p = Y_p(q, dq) pi`` and ``alpha + tau_f = Y_h(q, dq) pi``, so that over any interval
``[Y_p]_a^b pi + (int_a^b Y_h dt) pi = int_a^b tau dt``: a linear model of the parameters
that needs joint velocities but no accelerations.

Not every column of Y is independent: a planar arm's torques never see ``m_1`` and see
``m_k`` (k >= 2) only together with the links before it. :func:`base_parameters` stacks Y
over random states and takes a QR decomposition with column pivoting,
``W P = Q [R_11 R_12; 0 0]``: the first ``r`` pivoted columns (``|R_ii|`` above a relative
tolerance) are independent, and the others are ``W_2 = W_1 R_11^{-1} R_12``, so
``W pi = W_1 pi_b`` with the base parameters ``pi_b = pi_1 + R_11^{-1} R_12 pi_2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from .arm import PlanarArm
from .friction import friction_torque
from .parameters import ArmParameters
from .spatial_parameters import SpatialParameters

__all__ = ["PI_FIELDS", "BaseParameters", "base_parameters", "momentum_regressor", "pi_names", "pi_of",
           "random_states", "regressor", "stack", "theta_of"]

#: Fields of ``pi``, each with one entry per joint, and their units.
PI_FIELDS = {"m": "kg", "mh": "kg m", "J": "kg m^2", "b": "N m s/rad", "c": "N m"}
#: A pivot ``|R_ii|`` below this fraction of the largest is a dependent column.
RANK_TOLERANCE = 1e-9


def pi_names(n: int) -> list[str]:
    """``["m_1", ..., "c_n"]``: the entries of ``pi`` for an ``n``-joint arm."""
    return [f"{f}_{k}" for f in PI_FIELDS for k in range(1, n + 1)]


def pi_of(robot: ArmParameters, viscous=None, coulomb=None, payload: float = 0.0) -> np.ndarray:
    """``pi`` of ``robot`` with friction and a point mass ``payload`` (kg) at the last link's tip.

    The payload adds ``(p, p l_n, p l_n^2)`` to the last link's ``(m, m h, J)``: a point
    mass at distance ``l_n`` from joint n (checked against the loaded model in the tests).
    """
    n = robot.n
    m = np.array([k.m for k in robot.links])
    s = np.array([k.m * k.h for k in robot.links])
    J = np.array([k.I + k.m * k.h**2 for k in robot.links])
    length = robot.links[-1].l
    m[-1], s[-1], J[-1] = m[-1] + payload, s[-1] + payload * length, J[-1] + payload * length**2
    b = np.zeros(n) if viscous is None else np.asarray(viscous, float)
    c = np.zeros(n) if coulomb is None else np.asarray(coulomb, float)
    return np.concatenate([m, s, J, b, c])


def theta_of(pi, lengths, g0: float):
    """``theta`` of :mod:`symbolic.parameters` from the inertial part of ``pi`` (numbers or SX)."""
    n = len(lengths)
    m, s, J = pi[:n], pi[n:2 * n], pi[2 * n:3 * n]
    return ca.vertcat(m, ca.DM(list(lengths)), J - s**2 / m, s / m, g0)


def _parametrisation(robot: ArmParameters | SpatialParameters):
    """(arm, pi, theta(pi), a point of pi): the model over ``theta`` written in terms of the linear parameters.

    The point (a uniform rod per planar link, the robot file's values for a spatial arm) has
    positive masses, where ``theta(pi)`` is defined.
    """
    n = robot.n
    if isinstance(robot, SpatialParameters):
        from .spatial import SpatialArm
        from .spatial_regressor import spatial_pi_of, spatial_theta_of

        pi = ca.SX.sym("pi", len(spatial_pi_of(robot)))
        return SpatialArm(robot), pi, spatial_theta_of(pi, robot.g0), spatial_pi_of(robot)
    pi = ca.SX.sym("pi", 5 * n)
    lengths = [k.l for k in robot.links]
    rod = np.concatenate([np.ones(n), np.array(lengths) / 2, np.array(lengths) ** 2 / 3, np.zeros(2 * n)])
    return PlanarArm(n), pi, theta_of(pi, lengths, robot.g0), rod


def _linear_forms(robot: ArmParameters | SpatialParameters, velocity: float):
    """(arm, jacobian) where ``jacobian(expr)`` is d expr / d pi of an expression linear in pi.

    ``expr`` is written over ``arm``'s symbols with ``theta`` of :func:`_parametrisation`; the
    Jacobian is taken at that function's point (any point gives the same, expr being linear).
    The friction coefficients are the last ``2 n`` entries of ``pi``.
    """
    arm, pi, theta, point = _parametrisation(robot)
    friction = friction_torque(arm.dq, ca.vertcat(pi[pi.shape[0] - 2 * robot.n:], velocity))

    def jacobian(expr, with_friction: bool):
        expr = arm.bind(expr, theta=theta) + (friction if with_friction else 0)
        return ca.substitute(ca.jacobian(expr, pi), pi, ca.DM(point))

    return arm, jacobian


def regressor(robot: ArmParameters | SpatialParameters, velocity: float) -> ca.Function:
    """``Y(q, dq, ddq)`` (n x len(pi)) of ``robot``'s lengths and gravity, Coulomb smoothing ``velocity`` (rad/s)."""
    arm, jacobian = _linear_forms(robot, velocity)
    ddq = ca.SX.sym("ddq", robot.n)
    Y = jacobian(ca.mtimes(arm.M, ddq) + arm.c + arm.g, True)
    return ca.Function("regressor", [arm.q, arm.dq, ddq], [Y], ["q", "dq", "ddq"], ["Y"])


def momentum_regressor(robot: ArmParameters | SpatialParameters, velocity: float) -> ca.Function:
    """``(q, dq) -> (Y_p, Y_h)``, each n x len(pi): ``p = Y_p pi`` (eq. 3) and ``alpha + tau_f = Y_h pi`` (eq. 4)."""
    arm, jacobian = _linear_forms(robot, velocity)
    return ca.Function("momentum_regressor", [arm.q, arm.dq], [jacobian(arm.p, False), jacobian(arm.alpha, True)],
                       ["q", "dq"], ["Y_p", "Y_h"])


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters ``pi_b = combination @ pi`` and which columns of Y carry them.

    Attributes
    ----------
    columns : tuple of int
        Indices into ``pi`` of the independent columns of Y, in pivot order (``W_1``).
    combination : ndarray, shape (r, 5n)
        ``pi_b = combination @ pi``; row i is 1 at ``columns[i]`` plus the dependent columns' weights.
    names : tuple of str
        A readable name per base parameter, e.g. ``J_1 + 0.0223 m_2``.
    """

    columns: tuple[int, ...]
    combination: np.ndarray
    names: tuple[str, ...]

    def of(self, pi) -> np.ndarray:
        """Base parameters of a full parameter vector ``pi``."""
        return self.combination @ np.asarray(pi, float)

    def reduce(self, Y: np.ndarray) -> np.ndarray:
        """The base regressor ``W_1``: the independent columns of a (stacked) ``Y``."""
        return Y[:, list(self.columns)]


def random_states(n: int, count: int, rng: np.random.Generator) -> list[tuple[np.ndarray, ...]]:
    """``count`` random (q, dq, ddq): angles over a turn, up to 2 rad/s and 5 rad/s^2."""
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)) for _ in range(count)]


def stack(Y: ca.Function, states) -> np.ndarray:
    """``Y`` evaluated at each (q, dq, ddq) of ``states``, stacked row-wise."""
    return np.vstack([np.array(Y(*s)) for s in states])


def base_parameters(Y: ca.Function, n: int, samples: int = 100, seed: int = 0,
                    names: list[str] | None = None) -> BaseParameters:
    """Base parameters of ``Y`` from QR with column pivoting of Y stacked over ``samples`` random states;
    ``names`` of the entries of ``pi`` (default :func:`pi_names`, a planar arm's)."""
    W = stack(Y, random_states(n, samples, np.random.default_rng(seed)))
    _, R, perm = scipy.linalg.qr(W, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rank = int(np.sum(d > RANK_TOLERANCE * d[0]))
    weights = scipy.linalg.solve_triangular(R[:rank, :rank], R[:rank, rank:])
    weights[np.abs(weights) < 1e-12] = 0.0
    combination = np.zeros((rank, W.shape[1]))
    combination[np.arange(rank), perm[:rank]] = 1.0
    combination[:, perm[rank:]] = weights
    names = names or pi_names(n)
    labels = []
    for row in combination:
        terms = [names[j] if abs(w - 1) < 1e-12 else f"{w:.6g} {names[j]}" for j, w in enumerate(row) if w != 0]
        labels.append(" + ".join(terms).replace("+ -", "- "))
    return BaseParameters(tuple(int(j) for j in perm[:rank]), combination, tuple(labels))
