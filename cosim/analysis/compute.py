"""All numbers of the frequency-analysis report for one scenario, checked against simulations.

:func:`analyze` runs the five parts of the analysis in order and returns plain data: (1) the
residual filter of eq. (7), continuous, Euler-discretised, as implemented with the
scenario's velocity estimator, as linearised from the generated CasADi functions, and as
identified from the compiled library; (2) the reference content (``s_d`` of Sect. V,
constant ``f_d``, the free-motion computed-torque loop) and the bandwidth ratio against a
margin; (3) the encoder-noise propagation to the residual, predicted and measured in a
free-motion co-simulation; (4) the hybrid loops of eqs. (16)-(17) with and without the
residual's lag, and the contact mode; (5) the K sweep. Systems are kept under
``result["systems"]`` for plotting and are not serialised.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from .experiments import free_motion_run, library_sinusoid_response
from .filters import (
    check_filter_parameters,
    filter_figures,
    implemented_residual,
    residual_continuous,
    residual_discrete,
    response_at,
)
from .linearize import _fn, linearize_free_motion
from .loops import computed_torque_loop, contact_mode, f_loop, loop_figures, s_loop
from .noise import measured_noise, predict_noise
from .sweep import admissible_range, detection_delay, sweep_K

__all__ = ["BANDWIDTH_MARGIN", "IDENT_FREQUENCIES", "NOISE_FACTOR", "analyze"]

#: Required ratio of residual bandwidth to the highest reference frequency (Sect. IV, "larger than").
BANDWIDTH_MARGIN = 10.0
#: Stated agreement of predicted and measured noise RMS: within this factor either way.
NOISE_FACTOR = 2.0
#: Frequencies (rad/s) at which the compiled library's residual is identified.
IDENT_FREQUENCIES = (5.0, 20.0, 50.0, 150.0)
FREE_MOTION_TIME = 10.0  # s: the approach to q_d and several seconds at rest
K_SWEEP = np.unique(np.concatenate([np.logspace(0, 3, 61), [50.0]]))


def _paper_run(scenario, stop_time):
    """The scenario itself (with its obstacle) through the master; None if not available."""
    try:
        from ..master import simulate
        data, _ = simulate(scenario, stop_time=stop_time)
    except (ImportError, FileNotFoundError, AttributeError, OSError):
        return None
    return {k: np.asarray(data[k]) for k in ("t", "residual.r", "contact.tau_contact", "contact.active",
                                              "command.mode", "command.f", "command.f_d", "state.q")}


def _mass_matrix(scenario, q):
    n = scenario.robot.n
    f = _fn(scenario.robot, "momentum_theta")
    return np.column_stack([np.asarray(f(q, np.eye(n)[:, j], scenario.robot.vector())).ravel() for j in range(n)])


def analyze(scenario, identify: bool = True, simulate: bool = True) -> dict:
    """Compute the report's numbers for ``scenario`` (a :class:`cosim.scenario.Scenario`).

    Parameters
    ----------
    identify : bool
        Identify the compiled library's residual at :data:`IDENT_FREQUENCIES` (~10 s).
    simulate : bool
        Run the free-motion and scenario co-simulations (~15 s).

    Raises
    ------
    AnalysisParameterError
        K <= 0, Ts <= 0 or K Ts >= 2, bad observer bandwidth, unstable residual loop.
    """
    c = scenario.controller
    Ts = c.Ts
    for K in c.K:
        check_filter_parameters(K, Ts)
    K = float(c.K[0])
    n = scenario.robot.n
    out: dict = {"scenario": scenario.name, "source": scenario.source, "robot": scenario.robot.name,
                 "sample_time_s": Ts, "K": list(c.K),
                 "estimator": c.estimator, "observer_omega": c.observer_omega, "threshold": c.threshold,
                 "bandwidth_margin": BANDWIDTH_MARGIN}
    systems: dict = {}

    # --- 2. reference content (needed for the frequencies of part 1) ----------------------
    w_ct = math.sqrt(c.Kp[0])
    ct_loop = computed_torque_loop(w_ct)
    ct_fig = loop_figures(ct_loop, t_final=5.0)
    w_sd = 2 * math.pi * c.s_frequency
    refs = {"s_d": {"amplitude_rad_s": c.s_amplitude, "f_hz": c.s_frequency, "w_rad_s": w_sd},
            "f_d": {"value_N_m": c.f_d, "w_rad_s": 0.0},
            "computed_torque": {"omega_rad_s": w_ct, **{k: ct_fig[k] for k in ("bandwidth_rad_s", "bandwidth_hz")}}}
    w_ref = max(w_sd, ct_fig["bandwidth_rad_s"])
    refs["highest_rad_s"] = w_ref
    refs["highest_is"] = "computed_torque" if ct_fig["bandwidth_rad_s"] >= w_sd else "s_d"
    systems["computed_torque"] = ct_loop

    # --- 1. residual filters ---------------------------------------------------------------
    Hc = residual_continuous(K)
    He = residual_discrete(K, Ts)
    S = implemented_residual(K, Ts, c.estimator, c.observer_omega)
    Hi = S[0, 0]
    lin = linearize_free_motion(scenario)
    Hl = lin[0, 0]
    freqs = [w_sd, ct_fig["bandwidth_rad_s"]]
    filters = {name: filter_figures(sys, freqs, name).as_dict() for name, sys in
               (("continuous", Hc), ("euler", He), ("implemented", Hi), ("linearised_loop", Hl))}
    sampled = ct.sample_system(Hc, Ts, method="euler")
    filters["euler_matches_sample_system"] = bool(
        np.allclose(np.asarray(sampled.num[0][0]), He.num[0][0]) and np.allclose(sampled.den[0][0], He.den[0][0]))
    filters["euler_pole"] = 1 - K * Ts
    filters["implemented_poles"] = [[p.real, p.imag] for p in S.poles()]
    wcheck = np.logspace(-1, math.log10(3 * filters["implemented"]["bandwidth_rad_s"]), 200)
    filters["implemented_vs_linearised_max_rel_diff"] = float(
        np.max(np.abs(response_at(Hl, wcheck) / response_at(Hi, wcheck) - 1)))
    filters["cross_coupling_max_gain"] = float(max(np.max(np.abs(response_at(lin[i, j], wcheck)))
                                                   for i in range(n) for j in range(n) if i != j))
    ident = []
    if identify:
        for w in IDENT_FREQUENCIES:
            g = library_sinusoid_response(scenario, w)
            gl, gi = response_at(Hl, w)[0], response_at(Hi, w)[0]
            ident.append({"w_rad_s": w, "library_gain": abs(g), "library_phase_deg": math.degrees(np.angle(g)),
                          "rel_diff_linearised": float(abs(g / gl - 1)),
                          "rel_diff_implemented": float(abs(g / gi - 1))})
    filters["library_identification"] = ident
    out["filters"] = filters
    for name in ("continuous", "implemented", "linearised_loop"):
        bw = filters[name]["bandwidth_rad_s"]
        refs[f"ratio_{name}"] = bw / w_ref
        refs[f"pass_{name}"] = bool(bw / w_ref >= BANDWIDTH_MARGIN)
    out["references"] = refs
    systems.update(continuous=Hc, euler=He, implemented=Hi, implemented_ss=S, linearised=lin)

    # --- 3. noise ----------------------------------------------------------------------------
    res = [scenario.plant_parameters.get(f"encoder_resolution[{i}]", 0.0) for i in range(1, n + 1)]
    samples = round(FREE_MOTION_TIME / Ts)
    G = [[lin[i, n + j] for j in range(n)] for i in range(n)]
    pred = predict_noise(G, res, c.threshold, samples)
    M = _mass_matrix(scenario, c.q_d)
    Gs = [[S[0, 1] * float(M[i, j]) for j in range(n)] for i in range(n)]
    pred_scalar = predict_noise(Gs, res, c.threshold, samples)
    noise = {"resolution_rad": res, "predicted": pred.as_dict(), "predicted_M_scaled": pred_scalar.as_dict(),
             "M_at_q_d": M.tolist(), "factor_stated": NOISE_FACTOR,
             "estimators": {}}
    for est in ("observer", "difference", "filtered"):
        try:
            Se = implemented_residual(K, Ts, est, c.observer_omega)
        except ValueError:
            continue
        pe = predict_noise([[Se[0, 1] * float(M[i, j]) for j in range(n)] for i in range(n)], res, c.threshold, samples)
        noise["estimators"][est] = pe.as_dict()
        systems[f"estimator_{est}"] = Se
    if simulate:
        q_run = free_motion_run(scenario, FREE_MOTION_TIME, quantised=True)
        e_run = free_motion_run(scenario, FREE_MOTION_TIME, quantised=False)
        moving = np.abs(e_run["dq"][:, 0]) >= res[0] / Ts if res[0] > 0 else np.ones(len(e_run["t"]), bool)
        meas_moving = measured_noise(q_run["r"], e_run["r"], moving)
        meas_all = measured_noise(q_run["r"], e_run["r"])
        ratio = [p / m if m > 0 else math.inf for p, m in zip(pred.rms, meas_moving["rms"], strict=False)]
        over = np.nonzero(np.max(np.abs(q_run["r"]), axis=1) > c.threshold)[0]
        noise["measured"] = {
            "source": q_run["source"], "stop_time_s": FREE_MOTION_TIME,
            "moving": {**meas_moving, "window": f"|dq_1| >= Delta_1/Ts = {res[0] / Ts:.3g} rad/s"},
            "whole_run": meas_all,
            "max_abs_r_quantised": np.max(np.abs(q_run["r"]), axis=0).tolist(),
            "max_abs_r_exact": np.max(np.abs(e_run["r"]), axis=0).tolist(),
            "false_alarm_time_s": float(q_run["t"][over[0]]) if over.size else None,
            "predicted_over_measured_rms": ratio,
            "rms_within_factor": bool(all(1 / NOISE_FACTOR <= x <= NOISE_FACTOR for x in ratio)),
        }
        systems["free_motion"] = {"quantised": q_run, "exact": e_run, "moving": moving}
    out["noise"] = noise

    # --- 4. loops ------------------------------------------------------------------------------
    K_Ps, K_Is, K_Pf, K_If = c.gains
    sl_c, sl_d = s_loop(K_Ps, K_Is), s_loop(K_Ps, K_Is, Ts)
    fl_c, fl_d = f_loop(K_Pf, K_If, Hc), f_loop(K_Pf, K_If, Hi, Ts)
    loops = {
        "computed_torque": ct_fig,
        "s_loop": {"continuous": loop_figures(sl_c["T"], sl_c["L"]), "discrete": loop_figures(sl_d["T"], sl_d["L"]),
                   "ideal_characteristic": [1.0, K_Ps, K_Is]},
        "f_loop": {"ideal": {"pole": -K_If / K_Pf, "time_constant_s": K_Pf / K_If},
                   "continuous_residual": loop_figures(fl_c["T"], fl_c["L"]),
                   "implemented_residual": loop_figures(fl_d["T"], fl_d["L"]),
                   "characteristic_with_residual": [1.0, K * K_Pf, K * K_If]},
    }
    bw_res = filters["implemented"]["bandwidth_rad_s"]
    for name in ("s_loop", "f_loop"):
        key = "discrete" if name == "s_loop" else "implemented_residual"
        loops[name]["residual_bandwidth_ratio"] = bw_res / loops[name][key]["bandwidth_rad_s"]
    systems.update(s_loop=(sl_c, sl_d), f_loop=(fl_c, fl_d))

    # --- scenario run: contact torque for the sweep, contact mode, hybrid f ---------------------
    run = _paper_run(scenario, min(scenario.stop_time, 30.0)) if simulate and scenario.obstacles else None
    contact = None
    if run is not None and np.any(run["contact.active"] > 0):
        t = run["t"]
        k_c = int(np.argmax(run["contact.active"] > 0))
        k_d = int(np.argmax(run["command.mode"] > 0)) if np.any(run["command.mode"] > 0) else None
        k_s = int(np.argmax(run["command.mode"] > 1)) if np.any(run["command.mode"] > 1) else None
        win = slice(0, min(len(t), k_c + round(1.0 / Ts)))
        contact = {"t": t[win], "tau_c": run["contact.tau_contact"][win], "t_contact": float(t[k_c])}
        sc_run = {"t_contact": float(t[k_c]), "t_detect": float(t[k_d]) if k_d is not None else None,
                  "t_switch": float(t[k_s]) if k_s is not None else None}
        sc_run["predicted_detection_delay_s"] = detection_delay(Hi, contact["t"], contact["tau_c"], c.threshold,
                                                                contact["t_contact"])
        sc_run["measured_detection_delay_s"] = sc_run["t_detect"] - sc_run["t_contact"] if k_d is not None else None
        q_mode = run["state.q"][k_s] if k_s is not None else run["state.q"][min(len(t) - 1, k_c + int(1 / Ts))]
        mode = contact_mode(scenario, q_mode)
        mode["at"] = "switch" if k_s is not None else "1 s after contact"
        h_mode = response_at(Hi, mode["w_n"])[0]
        mode["residual_gain_at_mode"] = float(abs(h_mode))
        mode["residual_phase_deg_at_mode"] = math.degrees(float(np.angle(h_mode)))
        mode["residual_bandwidth_over_mode"] = bw_res / mode["w_n"]
        loops["contact_mode"] = mode
        if k_s is not None:
            sel = t >= t[k_s] + 5.0
            f_err = run["command.f"][sel] - run["command.f_d"][sel]
            if f_err.size > 64:
                spec = np.abs(np.fft.rfft(f_err - f_err.mean()))
                wf = 2 * math.pi * np.fft.rfftfreq(f_err.size, Ts)
                kmax = int(np.argmax(spec[1:]) + 1)
                sc_run["hybrid_f_mean"] = float(np.mean(run["command.f"][sel]))
                sc_run["hybrid_f_std"] = float(np.std(f_err))
                sc_run["hybrid_f_dominant_w_rad_s"] = float(wf[kmax])
        out["scenario_run"] = sc_run
        systems["scenario_run"] = run
    out["loops"] = loops

    # --- 5. K sweep -------------------------------------------------------------------------
    rows = sweep_K(scenario, K_SWEEP, w_ref, M, res, contact=contact, margin=BANDWIDTH_MARGIN, samples=samples)
    here = next(r for r in rows if abs(r["K"] - K) < 1e-9) if K in K_SWEEP else None
    for r in rows:
        r["bound_ok_and_bandwidth"] = bool(r.get("bound_ok") and r.get("bandwidth_ok"))
    out["sweep"] = {"rows": rows, "admissible_K": admissible_range(rows),
                    "admissible_K_bound": admissible_range(rows, "bound_ok_and_bandwidth"),
                    "stable_K": admissible_range(rows, "stable"),
                    "noise_ok_K": admissible_range(rows, "noise_ok"),
                    "bandwidth_ok_K": admissible_range(rows, "bandwidth_ok"),
                    "scenario_K": K, "scenario_row": here}
    out["systems"] = systems
    return out
