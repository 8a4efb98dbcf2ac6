"""Excitation trajectories for identification: a finite Fourier series per joint, optimised.

Each joint follows (Swevers et al.'s periodic excitation, in our notation)

.. math:: q_i(t) = c_i + \\sum_{l=1}^{L} \\frac{a_{il}}{l\\omega_f}\\sin(l\\omega_f t)
          - \\frac{b_{il}}{l\\omega_f}\\cos(l\\omega_f t),

periodic with ``2 pi / omega_f``, with closed-form velocity and acceleration (no
differentiation of data is needed to plan it). :func:`optimise` chooses the coefficients
``a, b`` that minimise the condition number of the base regressor stacked over one period,
subject to the joint's position window, speed and (nominal-model) torque limits at every
sampled instant (scipy SLSQP), so that least squares gets every base parameter from data
that is well spread and the arm stays where it may go. A well-conditioned regressor is
what makes the estimate insensitive to the encoder and filtering noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize

from symbolic.regressor import BaseParameters

__all__ = ["ExcitationError", "FourierExcitation", "Limits", "check", "optimise", "random_excitation", "stacked"]


class ExcitationError(ValueError):
    """No excitation within the limits, or one that leaves them; the message names the limit."""


@dataclass(frozen=True)
class Limits:
    """Where the joints may go: ``q_min, q_max`` (rad, per joint), ``speed`` (rad/s), ``torque`` (N m), the last
    two one for all joints or one per joint."""

    q_min: np.ndarray
    q_max: np.ndarray
    speed: float | np.ndarray
    torque: float | np.ndarray


@dataclass(frozen=True)
class FourierExcitation:
    """A Fourier series per joint: centre ``c`` (rad, n), coefficients ``a, b`` (rad/s, n x L), ``omega`` (rad/s)."""

    c: np.ndarray
    a: np.ndarray
    b: np.ndarray
    omega: float

    def at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at times ``t`` (s): arrays of shape (len(t), n)."""
        t = np.atleast_1d(np.asarray(t, float))[:, None, None]
        w = self.omega * np.arange(1, self.a.shape[1] + 1)
        s, co = np.sin(w * t), np.cos(w * t)
        q = self.c + np.sum((self.a * s - self.b * co) / w, axis=2)
        dq = np.sum(self.a * co + self.b * s, axis=2)
        ddq = np.sum(w * (-self.a * s + self.b * co), axis=2)
        return q, dq, ddq

    @property
    def period(self) -> float:
        """s."""
        return 2 * np.pi / self.omega


def stacked(Y: ca.Function, q, dq, ddq) -> np.ndarray:
    """``Y`` at every row of (q, dq, ddq) (each samples x n), stacked: (samples n) x p."""
    count, n = q.shape
    out = np.array(Y.map(count)(q.T, dq.T, ddq.T))  # n x (count p), block k is sample k
    return out.reshape(n, count, -1).transpose(1, 0, 2).reshape(count * n, -1)


def _violations(traj: FourierExcitation, t, Y, pi, limits: Limits) -> dict[str, np.ndarray]:
    """Margins (>= 0 inside) of each limit at times t."""
    q, dq, ddq = traj.at(t)
    tau = (stacked(Y, q, dq, ddq) @ pi).reshape(q.shape)
    return {"position": np.concatenate([(q - limits.q_min).ravel(), (limits.q_max - q).ravel()]),
            "speed": (limits.speed - np.abs(dq)).ravel(), "torque": (limits.torque - np.abs(tau)).ravel()}


#: Instants per period at which :func:`check` judges an excitation (the optimiser uses fewer).
CHECK_SAMPLES = 400


def check(traj: FourierExcitation, Y, pi, limits: Limits, samples: int = CHECK_SAMPLES) -> None:
    """Raise :class:`ExcitationError` naming the first limit ``traj`` leaves."""
    t = np.linspace(0, traj.period, samples, endpoint=False)
    for name, margin in _violations(traj, t, Y, pi, limits).items():
        if np.min(margin) < -1e-9:
            raise ExcitationError(f"the excitation violates the joint {name} limit by {-np.min(margin):.4g} "
                                  f"({ {'position': 'rad', 'speed': 'rad/s', 'torque': 'N m'}[name]})")


_INFEASIBLE = ("no excitation keeps every joint within its position, speed and torque limits (even at rest in the "
               "window's centre): widen identify.q_min/q_max or raise identify.torque_limit")


def _inside(margins, size: int, seed: int) -> np.ndarray:
    """Random coefficients shrunk until ``margins`` are all >= 0."""
    return _shrunk(np.random.default_rng(seed).normal(size=size), margins, 0.7)


def _shrunk(x: np.ndarray, margins, factor: float) -> np.ndarray:
    """``x`` times ``factor`` as often as needed for ``margins`` to be all >= 0 (or x vanishing)."""
    while np.min(margins(x)) < 0 and np.max(np.abs(x)) > 1e-6:
        x = factor * x
    return x


def _family(limits: Limits, harmonics: int, omega: float):
    """(coefficients -> FourierExcitation) centred in the joint window."""
    n = len(limits.q_min)
    c = 0.5 * (limits.q_min + limits.q_max)

    def traj(x):
        a, b = x[:n * harmonics].reshape(n, harmonics), x[n * harmonics:].reshape(n, harmonics)
        return FourierExcitation(c, a, b, omega)

    return traj


def random_excitation(Y: ca.Function, pi, limits: Limits, harmonics: int, omega: float, seed: int,
                      samples: int = 120) -> FourierExcitation:
    """A random Fourier excitation within ``limits`` (not optimised): the validation trajectory."""
    traj = _family(limits, harmonics, omega)
    t = np.linspace(0, 2 * np.pi / omega, samples, endpoint=False)

    def margins(x):
        return np.concatenate(list(_violations(traj(x), t, Y, pi, limits).values()))

    x = _inside(margins, 2 * len(limits.q_min) * harmonics, seed)
    if np.min(margins(x)) < -1e-9:
        raise ExcitationError(_INFEASIBLE)
    return traj(x)


def optimise(Y: ca.Function, base: BaseParameters, pi, limits: Limits, harmonics: int, omega: float,
             seed: int = 0, samples: int = 120, iterations: int = 150) -> tuple[FourierExcitation, float]:
    """The excitation of least ``cond(W_b)`` within ``limits``, and that condition number.

    Parameters
    ----------
    Y, base : the regressor and its base parameters (:mod:`symbolic.regressor`).
    pi : array
        The parameters the torque limit is judged with (the model one has before identifying).
    harmonics : int
        L, the number of harmonics per joint.
    omega : float
        Base angular frequency, rad/s.
    iterations : int
        SLSQP's iteration limit (each costs about 4 p regressor stacks, p = 2 n L coefficients).

    Raises
    ------
    ExcitationError
        When no coefficients keep every sample within the limits.
    """
    n = len(limits.q_min)
    t = np.linspace(0, 2 * np.pi / omega, samples, endpoint=False)
    traj = _family(limits, harmonics, omega)

    def cost(x):
        q, dq, ddq = traj(x).at(t)
        return np.log10(np.linalg.cond(base.reduce(stacked(Y, q, dq, ddq))))

    def margins(x):
        return np.concatenate(list(_violations(traj(x), t, Y, pi, limits).values()))

    x0 = _inside(margins, 2 * n * harmonics, seed)
    if np.min(margins(x0)) < -1e-9:
        raise ExcitationError(_INFEASIBLE)
    result = scipy.optimize.minimize(cost, x0, method="SLSQP", constraints=[{"type": "ineq", "fun": margins}],
                                     options={"maxiter": iterations, "ftol": 1e-6})
    best = result.x if np.min(margins(result.x)) >= -1e-9 else x0
    # between the optimiser's instants a limit may be crossed: shrink until check()'s instants pass too
    dense = np.linspace(0, 2 * np.pi / omega, CHECK_SAMPLES, endpoint=False)
    best = _shrunk(best, lambda x: np.concatenate(list(_violations(traj(x), dense, Y, pi, limits).values())), 0.99)
    return traj(best), float(10 ** cost(best))
