"""How encoder quantisation reaches the residual: RMS, tick peak and hard bound.

An encoder of resolution ``Delta`` (rad) that rounds to the nearest step adds an error
``n`` in ``[-Delta/2, Delta/2]``. While a joint moves by at least one step per sample the
error is close to white and uniform (variance ``Delta^2/12``), and the residual's noise
RMS is ``sigma_i = sqrt(sum_j Delta_j^2/12 ||G_ij||_2^2)`` with ``G_ij`` the transfer from
``n_j`` to ``r_i`` (H2 norm from the discrete Lyapunov equation). When the arm creeps or
rests, the error is a sequence of isolated steps of ``Delta`` (ticks) and the residual
peak is that of the step response: ``sum_j Delta_j max_k |s_ij(k)|`` for ticks on all
joints at once. The l1 norm of the impulse response gives the bound no bounded error can
exceed: ``sum_j Delta_j/2 ||g_ij||_1``. All three are compared with the detection
threshold of Sect. II (``|r_i| > threshold``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

__all__ = ["NoisePrediction", "h2_norm", "impulse_l1", "measured_noise", "predict_noise", "step_peak"]


def h2_norm(sys) -> float:
    """H2 norm of a stable discrete SISO system, ``sqrt(sum_k g_k^2)`` (output unit / input unit)."""
    sys = ct.ss(sys)
    W = ct.dlyap(sys.A, sys.B @ sys.B.T)
    return float(math.sqrt(max((sys.C @ W @ sys.C.T + sys.D @ sys.D.T).item(), 0.0)))


def _horizon(sys, samples: int | None) -> np.ndarray:
    if samples is None:
        rho = max(float(np.max(np.abs(sys.poles()))), 1e-6)
        samples = int(min(max(50, math.log(1e-9) / math.log(rho)), 200_000)) if rho < 1 else 200_000
    return np.arange(samples) * sys.dt


def impulse_l1(sys, samples: int | None = None) -> float:
    """l1 norm ``sum_k |g_k|`` of the unit-pulse response of a discrete SISO system."""
    # python-control scales the discrete impulse by 1/dt (unit area); a unit pulse is dt times that
    resp = ct.impulse_response(sys, _horizon(sys, samples))
    return float(np.sum(np.abs(np.asarray(resp.outputs).ravel())) * sys.dt)


def step_peak(sys, samples: int | None = None) -> float:
    """``max_k |s(k)|`` of the unit-step response of a discrete SISO system."""
    resp = ct.step_response(sys, _horizon(sys, samples))
    return float(np.max(np.abs(np.asarray(resp.outputs).ravel())))


@dataclass
class NoisePrediction:
    """Predicted residual noise per joint (all in N m).

    Attributes
    ----------
    rms : list of float
        White uniform quantisation noise, RMS.
    expected_peak : list of float
        ``rms * sqrt(2 ln N)`` for ``N`` samples (the typical maximum of as many Gaussian draws).
    tick_peak : list of float
        Peak after one encoder step on every joint at once (creeping or resting arm).
    bound : list of float
        Largest possible magnitude for any error within ``+-Delta/2`` (l1 norm).
    threshold : float
        Detection threshold, N m.
    samples : int
        ``N``.
    """

    rms: list
    expected_peak: list
    tick_peak: list
    bound: list
    threshold: float
    samples: int

    @property
    def peak(self) -> list:
        """The predicted peak used for pass/fail: the larger of tick and expected peak."""
        return [max(a, b) for a, b in zip(self.tick_peak, self.expected_peak, strict=False)]

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["peak"] = self.peak
        d["peak_below_threshold"] = bool(max(self.peak) < self.threshold)
        d["bound_below_threshold"] = bool(max(self.bound) < self.threshold)
        return d


def predict_noise(G, resolution, threshold: float, samples: int) -> NoisePrediction:
    """Noise figures from ``G[i][j]``: SISO systems from encoder error ``n_j`` (rad) to ``r_i`` (N m).

    Parameters
    ----------
    G : sequence of sequence of LTI
        ``G[i][j]`` discrete, stable.
    resolution : sequence of float
        Encoder resolution per joint, rad.
    threshold : float
        Detection threshold, N m.
    samples : int
        Samples of the run the expected peak refers to.
    """
    n = len(G)
    rms, tick, bound = [], [], []
    for i in range(n):
        rms.append(math.sqrt(sum(resolution[j] ** 2 / 12 * h2_norm(G[i][j]) ** 2 for j in range(n))))
        tick.append(sum(resolution[j] * step_peak(G[i][j]) for j in range(n)))
        bound.append(sum(resolution[j] / 2 * impulse_l1(G[i][j]) for j in range(n)))
    k = math.sqrt(2 * math.log(max(samples, 2)))
    return NoisePrediction(rms, [s * k for s in rms], tick, bound, float(threshold), int(samples))


def measured_noise(r_quantised, r_exact, mask=None) -> dict:
    """RMS and peak (N m, per joint) of ``r_quantised - r_exact`` over the rows in ``mask``."""
    e = np.asarray(r_quantised) - np.asarray(r_exact)
    if mask is not None:
        e = e[np.asarray(mask, dtype=bool)]
    return {"rms": np.sqrt(np.mean(e**2, axis=0)).tolist(), "peak": np.max(np.abs(e), axis=0).tolist(),
            "samples": int(e.shape[0])}
