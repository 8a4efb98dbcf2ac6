"""The trade-off in the residual gain K: faster detection and truer torque against more noise.

For each K the implemented residual loop (:func:`cosim.analysis.filters.implemented_residual`,
scenario's sample time and velocity estimator) gives: its -3 dB bandwidth and the ratio
to the highest reference frequency (Sect. IV asks the first to exceed the second); the
error ``abs(1 - H)`` of r as a torque measure at that frequency; the detection delay for
the scenario's own collision (the plant's contact torque of a co-simulation fed through
H, first ``|r_i| > threshold``, noise-free); the quantisation noise (RMS, tick peak, l1
bound, from the M-scaled model ``r = M H_n n``); and the damping and phase margin of the
f loop (eq. 17) closed through that residual. :func:`admissible_range` marks the K
interval where the predicted noise peak stays below the threshold and the bandwidth
ratio meets the margin.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from .filters import AnalysisParameterError, bandwidth, implemented_residual, response_at
from .loops import HALF_POWER_DB, f_loop, loop_figures
from .noise import h2_norm, impulse_l1, step_peak

__all__ = ["admissible_range", "detection_delay", "sweep_K"]


def detection_delay(H, t, tau_c, threshold: float, t_contact: float) -> float:
    """Seconds from ``t_contact`` to the first ``|r_i| > threshold`` with ``r_i = H tau_c,i``; nan if never."""
    r = np.vstack([ct.forced_response(H, T=t, U=tau_c[:, i]).outputs for i in range(tau_c.shape[1])])
    hit = np.nonzero(np.max(np.abs(r), axis=0) > threshold)[0]
    return float(t[hit[0]] - t_contact) if hit.size else math.nan


def sweep_K(scenario, K_values, w_ref: float, M, resolution, contact=None, margin: float = 10.0,
            samples: int = 4000) -> list[dict]:
    """Figures of the residual for each K (rad/s).

    Parameters
    ----------
    w_ref : float
        Highest reference frequency, rad/s.
    M : array (n, n)
        Inertia matrix at the operating point, kg m^2.
    resolution : sequence of float
        Encoder resolution per joint, rad.
    contact : dict, optional
        ``t`` (s, uniform at Ts), ``tau_c`` (samples x n, N m), ``t_contact`` (s): the
        collision the detection delay is measured on.
    margin : float
        Required ratio of residual bandwidth to ``w_ref``.
    samples : int
        Run length for the expected noise peak.
    """
    c = scenario.controller
    M = np.asarray(M)
    res = np.asarray(resolution, dtype=float)
    hy_K_Pf, hy_K_If = c.gains[2], c.gains[3]
    rows = []
    for K in K_values:
        row = {"K": float(K)}
        try:
            S = implemented_residual(float(K), c.Ts, c.estimator, c.observer_omega)
        except AnalysisParameterError as exc:
            row.update(stable=False, reason=str(exc))
            rows.append(row)
            continue
        H, Hn = S[0, 0], S[0, 1]
        bw = bandwidth(H, HALF_POWER_DB)
        h_ref = response_at(H, w_ref)[0]
        hn2, hn_step, hn_l1 = h2_norm(Hn), step_peak(Hn), impulse_l1(Hn)
        rms = [math.sqrt(float(np.sum((M[i] * res) ** 2)) / 12) * hn2 for i in range(len(res))]
        tick = [float(np.sum(np.abs(M[i]) * res)) * hn_step for i in range(len(res))]
        bound = [float(np.sum(np.abs(M[i]) * res / 2)) * hn_l1 for i in range(len(res))]
        peak = [max(a, s * math.sqrt(2 * math.log(samples))) for a, s in zip(tick, rms, strict=False)]
        f = f_loop(hy_K_Pf, hy_K_If, H, c.Ts)
        ff = loop_figures(f["T"], f["L"], t_final=5.0)
        row.update(stable=True, bandwidth_rad_s=bw, bandwidth_ratio=bw / w_ref, bandwidth_ok=bw / w_ref >= margin,
                   ref_error=float(abs(1 - h_ref)), ref_phase_deg=math.degrees(float(np.angle(h_ref))),
                   noise_rms=max(rms), noise_tick_peak=max(tick), noise_peak=max(peak), noise_bound=max(bound),
                   noise_ok=max(peak) < c.threshold, bound_ok=max(bound) < c.threshold,
                   f_loop_damping=ff["min_damping"], f_loop_phase_margin_deg=ff["margins"]["phase_margin_deg"],
                   f_loop_stability_margin=ff["margins"]["stability_margin"],
                   f_loop_gain_margin=ff["margins"]["gain_margin"], f_loop_stable=ff["stable"])
        if contact is not None:
            row["detection_delay_s"] = detection_delay(H, contact["t"], contact["tau_c"], c.threshold,
                                                       contact["t_contact"])
        row["admissible"] = bool(row["bandwidth_ok"] and row["noise_ok"])
        rows.append(row)
    return rows


def admissible_range(rows, key: str = "admissible") -> list | None:
    """``[K_min, K_max]`` of the contiguous run of sweep rows with ``row[key]`` true (the widest one)."""
    best, cur = None, []
    for row in rows:
        if row.get(key):
            cur.append(row["K"])
            if best is None or len(cur) > len(best):
                best = list(cur)
        else:
            cur = []
    return [best[0], best[-1]] if best else None
