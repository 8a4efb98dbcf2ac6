"""From an experiment's encoder readings and torques to the base parameters, and a physical full set.

The parameters are estimated from the momentum form of the dynamics, eqs. (3)-(4) with
friction, integrated over short windows ``[a, b]``:

.. math:: \\left[Y_p\right]_a^b \\pi + \\int_a^b Y_h \\,dt\\; \\pi = \\int_a^b \tau\\, dt ,

which needs q and dq but no acceleration, and integrates the commanded torque exactly (it
is held over each sample). It needs one derivative of the encoder readings fewer than the
acceleration form ``tau = Y(q, dq, ddq) pi``, which on the ``rough`` plant with the paper's
encoders left errors of 5-60 % on the inertia and friction base parameters at any cut-off
of 2-15 Hz (measured before slow windows were left out, below, which is what brought both
below 2 % for the momentum form; README, identification). Velocities come from the encoder readings
through a zero-phase Butterworth low-pass (``scipy.signal.sosfiltfilt``: no lag, so q and
dq stay aligned with the torque) and central differences; identify.md reports their error
against the plant's true velocity.

Least squares on the base regressor gives the base parameters. A robot file needs the full
set (masses, centres of mass, inertias): :func:`physical_set` finds the full set nearest to
the model one had (scaled per field) whose base projection equals the estimate and which
is physically consistent (mass > 0, centre of mass on the link, inertia about the centre
of mass >= 0, the planar form of the pseudo-inertia's positivity), by SLSQP.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize
import scipy.signal

from symbolic.regressor import BaseParameters

from .experiment import Record

__all__ = ["ConsistencyError", "LeastSquares", "Samples", "filtered_velocity", "friction_estimate", "inertial_rows",
           "least_squares", "momentum_samples", "physical_set"]

#: Filter order and the time (s) dropped at both ends of a record (the filter's start-up).
ORDER, EDGE = 4, 0.5


class ConsistencyError(ValueError):
    """The estimate admits no physically consistent full set (the message says which rule fails)."""


@dataclass(frozen=True)
class Samples:
    """Rows of the momentum form per window, as mean torques: ``W pi = tau`` (N m), window end times ``t`` (s).

    ``dq_error`` is the RMS error (rad/s, per joint) of the filtered velocity against the plant's truth.
    """

    W: np.ndarray
    tau: np.ndarray
    t: np.ndarray
    dq_error: np.ndarray


def _blocks(fn_out, count: int, n: int) -> np.ndarray:
    """A mapped CasADi output (n x count p) as count x n x p."""
    return np.array(fn_out).reshape(n, count, -1).transpose(1, 0, 2)


def momentum_samples(record: Record, Yph: ca.Function, cutoff: float, window: float, stride: float,
                     slowest: float = 0.0) -> Samples:
    """Windows of ``window`` s every ``stride`` s of ``record``; velocities filtered at ``cutoff`` Hz.

    Windows in which a joint's filtered speed falls below ``slowest`` (rad/s) are left out:
    near a velocity reversal the smooth Coulomb term ``c tanh(dq/v_s)`` turns over within
    a few v_s, where a velocity error of a fraction of v_s is a large error of the term.
    """
    Ts = record.t[1] - record.t[0]
    count, n = record.q_meas.shape
    q = _filtered(record, cutoff)
    dq = np.gradient(q, Ts, axis=0)
    Y_p, Y_h = (_blocks(y, count, n) for y in Yph.map(count)(q.T, dq.T))
    C_h = np.concatenate([np.zeros((1, *Y_h.shape[1:])), np.cumsum(0.5 * (Y_h[1:] + Y_h[:-1]) * Ts, axis=0)])
    C_tau = np.concatenate([np.zeros((1, n)), np.cumsum(record.tau[:-1] * Ts, axis=0)])
    edge, width, step = round(EDGE / Ts), round(window / Ts), max(1, round(stride / Ts))
    a = np.arange(edge, count - edge - width, step)
    moving = np.min(np.abs(dq), axis=1) >= slowest
    run = np.concatenate([[0], np.cumsum(~moving)])  # slow samples before each index
    a = a[run[a + width + 1] - run[a] == 0]
    b = a + width
    W = ((Y_p[b] - Y_p[a] + C_h[b] - C_h[a]) / (width * Ts)).reshape(-1, Y_p.shape[2])
    tau = ((C_tau[b] - C_tau[a]) / (width * Ts)).ravel()
    inner = slice(edge, count - edge)
    dq_error = np.sqrt(np.mean((dq[inner] - record.dq[inner]) ** 2, axis=0))
    return Samples(W, tau, record.t[b], dq_error)


def _filtered(record: Record, cutoff: float) -> np.ndarray:
    """The encoder readings of ``record`` through the zero-phase low-pass at ``cutoff`` Hz (rad)."""
    sos = scipy.signal.butter(ORDER, cutoff, fs=1.0 / (record.t[1] - record.t[0]), output="sos")
    return scipy.signal.sosfiltfilt(sos, record.q_meas, axis=0)


def filtered_velocity(record: Record, cutoff: float) -> np.ndarray:
    """Joint velocities (rad/s) of ``record``: its encoders through the zero-phase low-pass, central differences."""
    return np.gradient(_filtered(record, cutoff), record.t[1] - record.t[0], axis=0)


@dataclass(frozen=True)
class LeastSquares:
    """Base-parameter estimate ``beta``, its standard deviation ``std``, ``cond`` of the base regressor and
    the RMS fit error per joint (N m)."""

    beta: np.ndarray
    std: np.ndarray
    cond: float
    rms_error: np.ndarray


def least_squares(base: BaseParameters, samples: Samples, n: int) -> LeastSquares:
    """Ordinary least squares of the base parameters on momentum-form rows."""
    W = base.reduce(samples.W)
    beta, *_ = np.linalg.lstsq(W, samples.tau, rcond=None)
    error = samples.tau - W @ beta
    dof = max(1, len(error) - len(beta))
    cov = (error @ error / dof) * np.linalg.pinv(W.T @ W)
    return LeastSquares(beta, np.sqrt(np.diag(cov)), float(np.linalg.cond(W)),
                        np.sqrt(np.mean(error.reshape(-1, n) ** 2, axis=0)))


def inertial_rows(base: BaseParameters, beta: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The base parameters free of friction: their rows over the inertial part of ``pi`` and their estimates.

    ``pi`` ends with the ``2 n`` friction coefficients, each a base parameter of its own.
    """
    size = base.combination.shape[1] - 2 * n
    inertial = np.all(base.combination[:, size:] == 0, axis=1)
    return base.combination[inertial][:, :size], beta[inertial]


def friction_estimate(base: BaseParameters, beta: np.ndarray, n: int) -> np.ndarray:
    """``[b_1..b_n, c_1..c_n]`` from the friction base parameters; one below zero (a joint without friction,
    read through noise) becomes 0."""
    size = base.combination.shape[1] - 2 * n
    friction = np.zeros(2 * n)
    for row, value in zip(base.combination, beta, strict=True):
        if np.any(row[size:] != 0):
            friction[int(np.flatnonzero(row)[0]) - size] = max(value, 0.0)
    return friction


def physical_set(base: BaseParameters, beta: np.ndarray, prior: np.ndarray, lengths) -> np.ndarray:
    """The full ``pi`` nearest ``prior`` whose base projection is ``beta``, with physical links and friction.

    The friction coefficients come from :func:`friction_estimate`. The inertial base
    parameters are matched exactly.

    Raises
    ------
    ConsistencyError
        If no physical set matches ``beta`` (e.g. a base inertia below what the masses need).
    """
    n = len(lengths)
    length = np.asarray(lengths, float)
    rows, target = inertial_rows(base, beta, n)
    prior = np.asarray(prior, float)[:3 * n]
    scale = np.maximum(np.abs(prior), 1e-3 * np.max(np.abs(prior)))

    def rules(x):
        m, s, J = x[:n], x[n:2 * n], x[2 * n:]
        return np.concatenate([m - 1e-6 * scale[:n], s, m * length - s, J * m - s**2])

    result = scipy.optimize.minimize(
        lambda x: np.sum(((x - prior) / scale) ** 2), prior, method="SLSQP",
        constraints=[{"type": "eq", "fun": lambda x: (rows @ x - target) / np.abs(target).clip(1e-9)},
                     {"type": "ineq", "fun": rules}], options={"maxiter": 500, "ftol": 1e-16})
    x = result.x
    mismatch = np.max(np.abs(rows @ x - target) / np.abs(target).clip(1e-9))
    if np.min(rules(x)) < -1e-9 * np.max(np.abs(prior)) or mismatch > 1e-6:
        raise ConsistencyError("the identified base parameters admit no physically consistent robot (mass > 0, "
                               f"centre of mass on the link, inertia >= 0): {result.message}")
    return np.concatenate([x, friction_estimate(base, beta, n)])
