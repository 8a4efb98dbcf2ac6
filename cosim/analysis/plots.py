"""Figures of the frequency-analysis report, drawn from the data :func:`cosim.analysis.compute.analyze` returns.

Plotting only: every number comes from the analysis result, nothing is computed here
beyond frequency and step responses of the systems it carries. Each function writes one
PNG and returns its path; :func:`write_figures` writes them all. The Agg backend is used
so that the report can be made without a display.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import control as ct
import matplotlib.pyplot as plt
import numpy as np

from .filters import response_at

__all__ = [
    "FIGURES",
    "loops_bode",
    "loops_step",
    "noise_trace",
    "residual_bode",
    "residual_step",
    "sweep_K",
    "write_figures",
]

FIGURES = ("residual_bode.png", "residual_step.png", "loops_step.png", "loops_bode.png", "noise.png", "sweep_K.png")
_STYLE = {"continuous": ("K/(s+K), eq. (7)", "k", "-"), "euler": ("Euler, exact velocity", "tab:blue", "--"),
          "implemented": ("implemented (scenario's estimator)", "tab:red", "-"),
          "linearised": ("whole loop, linearised", "tab:orange", ":")}



def _save(fig, path: Path) -> Path:
    """Lay out, write as PNG and close ``fig``; return ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

def _markers(ax, a, labels=True):
    marks = [(a["references"]["s_d"]["w_rad_s"], "s_d 0.1 Hz", "tab:green"),
             (a["references"]["computed_torque"]["bandwidth_rad_s"], "computed torque", "tab:purple"),
             (a["loops"]["f_loop"]["implemented_residual"]["bandwidth_rad_s"], "f loop", "tab:brown")]
    if "contact_mode" in a["loops"]:
        marks.append((a["loops"]["contact_mode"]["w_n"], "contact mode", "tab:gray"))
    marks.append((math.pi / a["sample_time_s"], "Nyquist", "k"))
    for w, name, col in marks:
        ax.axvline(w, color=col, lw=0.8, ls="-.")
        if labels:
            ax.text(w, 0.02, " " + name, rotation=90, color=col, fontsize=7, transform=ax.get_xaxis_transform(),
                    va="bottom")


def residual_bode(a, path: Path) -> Path:
    s = a["systems"]
    w = np.logspace(-1, math.log10(math.pi / a["sample_time_s"]), 600)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5))
    for key, sys in (("continuous", s["continuous"]), ("euler", s["euler"]), ("implemented", s["implemented"]),
                     ("linearised", s["linearised"][0, 0])):
        h = response_at(sys, w)
        label, col, ls = _STYLE[key]
        ax1.semilogx(w, 20 * np.log10(np.abs(h)), color=col, ls=ls, label=label)
        ax2.semilogx(w, np.degrees(np.unwrap(np.angle(h))), color=col, ls=ls)
    ident = a["filters"]["library_identification"]
    if ident:
        wi = [r["w_rad_s"] for r in ident]
        ax1.semilogx(wi, [20 * math.log10(r["library_gain"]) for r in ident], "o", mfc="none", color="tab:red",
                     ms=8, label="compiled library, identified")
        ax2.semilogx(wi, [r["library_phase_deg"] for r in ident], "o", mfc="none", color="tab:red", ms=8)
    ax1.axhline(-3.01, color="0.6", lw=0.8)
    ax1.set_ylim(-40, 5)
    ax1.set_ylabel("gain r/tau_c (dB)")
    ax2.set_ylabel("phase (deg)")
    ax2.set_ylim(-270, 10)
    ax2.set_xlabel("frequency (rad/s)")
    _markers(ax1, a)
    _markers(ax2, a, labels=False)
    ax1.legend(fontsize=8, loc="lower left")
    K, Ts = a["K"][0], a["sample_time_s"]
    ax1.set_title(f"Residual filter, scenario '{a['scenario']}': K = {K:g} rad/s, Ts = {Ts * 1e3:g} ms, "
                  f"estimator {a['estimator']} ({a['observer_omega']:g} rad/s)", fontsize=9)
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def residual_step(a, path: Path) -> Path:
    s = a["systems"]
    Ts = a["sample_time_s"]
    t = np.arange(0, 0.15, Ts)
    fig, ax = plt.subplots(figsize=(7, 4))
    tc = np.linspace(0, 0.15, 600)
    ax.plot(tc, ct.step_response(s["continuous"], tc).outputs, "k-", label=_STYLE["continuous"][0])
    for key in ("euler", "implemented"):
        label, col, ls = _STYLE[key]
        ax.step(t, np.asarray(ct.step_response(s[key], t).outputs).ravel(), where="post", color=col, ls=ls,
                label=label)
    for est in ("difference", "filtered"):
        sys = s.get(f"estimator_{est}")
        if sys is not None:
            ax.step(t, np.asarray(ct.step_response(sys[0, 0], t).outputs).ravel(), where="post", lw=0.8,
                    label=f"implemented, {est} estimator")
    ax.set_xlabel("time after a contact-torque step (s)")
    ax.set_ylabel("r / tau_c")
    ax.set_title("Residual response to a step of contact torque (noise-free)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def loops_step(a, path: Path) -> Path:
    s = a["systems"]
    Ts = a["sample_time_s"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    tc = np.linspace(0, 8, 2000)
    td = np.arange(0, 8, Ts)
    ax1.plot(tc, ct.step_response(s["computed_torque"], tc).outputs, label="computed torque q/q_d")
    sl_c, sl_d = s["s_loop"]
    ax1.plot(tc, ct.step_response(sl_c["T"], tc).outputs, label="s loop, PI only (no ds_d/dt)")
    ax1.step(td, np.asarray(ct.step_response(sl_d["T"], td).outputs).ravel(), where="post", ls="--",
             label="s loop, discrete")
    ax1.set_title("Motion loops (step of the reference)", fontsize=9)
    fl_c, fl_d = s["f_loop"]
    t2 = np.linspace(0, 20, 4000)
    td2 = np.arange(0, 20, Ts)
    ax2.plot(t2, np.ones_like(t2), "k:", label="f loop, ideal eq. (16): f = f_d")
    ax2.plot(t2, ct.step_response(fl_c["T"], t2).outputs, label="f loop with K/(s+K)")
    ax2.step(td2, np.asarray(ct.step_response(fl_d["T"], td2).outputs).ravel(), where="post", ls="--",
             label="f loop with implemented residual")
    ax2.set_title("Force loop, eq. (17), measured through the residual (step of f_d)", fontsize=9)
    for ax in (ax1, ax2):
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def loops_bode(a, path: Path) -> Path:
    s = a["systems"]
    w = np.logspace(-2, math.log10(math.pi / a["sample_time_s"]), 800)
    fl_c, fl_d = s["f_loop"]
    sl_c, sl_d = s["s_loop"]
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for sys, label, ls in ((fl_c["L"], "f loop, L = C_f K/(s+K)", "-"), (fl_d["L"], "f loop, implemented", "--"),
                           (sl_c["L"], "s loop, L = (K_Ps + K_Is/s)/s", "-"), (sl_d["L"], "s loop, discrete", "--")):
        h = response_at(sys, w)
        ax1.semilogx(w, 20 * np.log10(np.abs(h)), ls=ls, label=label)
        ax2.semilogx(w, np.degrees(np.unwrap(np.angle(h))), ls=ls)
    m = a["loops"]["f_loop"]["implemented_residual"]["margins"]
    ax1.axhline(0, color="k", lw=0.8)
    ax2.axhline(-180, color="k", lw=0.8)
    ax1.set_ylim(-60, 60)
    ax1.set_ylabel("loop gain (dB)")
    ax2.set_ylabel("phase (deg)")
    ax2.set_xlabel("frequency (rad/s)")
    ax1.set_title(f"Hybrid loops: f-loop margins with the residual: GM {20 * math.log10(m['gain_margin']):.2f} dB, "
                  f"PM {m['phase_margin_deg']:.1f} deg at {m['w_phase_crossover']:.2f} rad/s", fontsize=9)
    _markers(ax1, a)
    _markers(ax2, a, labels=False)
    ax1.legend(fontsize=8, loc="lower left")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def noise_trace(a, path: Path) -> Path:
    fm = a["systems"].get("free_motion")
    nz = a["noise"]
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    if fm is None:
        axes[0].text(0.5, 0.5, "no simulation", ha="center", transform=axes[0].transAxes)
    else:
        t = fm["quantised"]["t"]
        e = fm["quantised"]["r"] - fm["exact"]["r"]
        p = nz["predicted"]
        thr = a["threshold"]
        for i, ax in enumerate(axes[:2]):
            ax.plot(t, fm["quantised"]["r"][:, i], lw=0.5, color="tab:blue", label="r, quantised encoders")
            ax.plot(t, e[:, i], lw=0.3, color="tab:cyan", alpha=0.6, label="r(quantised) - r(exact)")
            for v, col, label in ((p["rms"][i], "tab:green", "predicted RMS"),
                                  (p["tick_peak"][i], "tab:orange", "predicted tick peak"),
                                  (p["bound"][i], "tab:red", "l1 bound"), (thr, "k", "threshold")):
                ax.axhline(v, color=col, lw=1, ls="--" if col != "k" else "-", label=label)
                ax.axhline(-v, color=col, lw=1, ls="--" if col != "k" else "-")
            ax.set_ylabel(f"r_{i + 1} (N m)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, ncol=3, loc="upper right")
        axes[2].semilogy(t, np.maximum(np.abs(fm["exact"]["dq"][:, 0]), 1e-6), label="|dq_1| (ideal-encoder run)")
        axes[2].semilogy(t, np.maximum(np.abs(fm["quantised"]["dq"][:, 0]), 1e-6), lw=0.5,
                         label="|dq_1| (quantised run)")
        axes[2].set_ylim(1e-5, 10)
        axes[2].axhline(nz["resolution_rad"][0] / a["sample_time_s"], color="k", ls=":",
                        label="one encoder step per sample")
        axes[2].fill_between(t, 0, 1, where=fm["moving"], color="tab:green", alpha=0.15,
                             transform=axes[2].get_xaxis_transform(), label="window of the RMS check")
        axes[2].set_ylabel("rad/s")
        axes[2].set_xlabel("time (s)")
        axes[2].legend(fontsize=7)
        axes[2].grid(alpha=0.3)
        m = nz["measured"]
        axes[0].set_title(f"Free motion without obstacle ({m['source']}): encoder noise in r. RMS in the window: "
                          f"measured {m['moving']['rms'][0]:.2g}, predicted {p['rms'][0]:.2g} N m", fontsize=8)
    return _save(fig, path)


def sweep_K(a, path: Path) -> Path:
    rows = [r for r in a["sweep"]["rows"] if r.get("stable")]
    K = np.array([r["K"] for r in rows])

    def col(k):
        return np.array([r.get(k, np.nan) if r.get(k) is not None else np.nan for r in rows], dtype=float)

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9))
    ax = axes[0]
    ax.loglog(K, col("bandwidth_ratio"), label="residual bandwidth / highest reference frequency")
    ax.axhline(a["bandwidth_margin"], color="k", ls="--", label=f"margin {a['bandwidth_margin']:g}x")
    ax.set_ylabel("ratio")
    ax = axes[1]
    ax.loglog(K, col("noise_rms"), label="noise RMS")
    ax.loglog(K, col("noise_peak"), label="predicted peak (tick)")
    ax.loglog(K, col("noise_bound"), label="l1 bound")
    ax.axhline(a["threshold"], color="k", label="threshold")
    if "measured" in a["noise"]:
        m = a["noise"]["measured"]
        ax.plot([a["K"][0]], [m["moving"]["rms"][0]], "o", color="tab:blue", mfc="none", label="measured RMS")
        ax.plot([a["K"][0]], [m["whole_run"]["peak"][0]], "s", color="tab:orange", mfc="none", label="measured peak")
    ax.set_ylabel("r noise (N m)")
    ax = axes[2]
    ax.semilogx(K, 1e3 * col("detection_delay_s"), label="detection delay, scenario collision")
    sr = a.get("scenario_run")
    if sr and sr.get("measured_detection_delay_s") is not None:
        ax.plot([a["K"][0]], [1e3 * sr["measured_detection_delay_s"]], "o", mfc="none", label="co-simulation")
    ax.set_ylabel("delay (ms)")
    ax.set_ylim(0, min(200, np.nanmax(1e3 * col("detection_delay_s")) * 1.1 if np.any(np.isfinite(col(
        "detection_delay_s"))) else 200))
    ax = axes[3]
    ax.loglog(K, 100 * col("ref_error"), label="|1 - H| at highest reference frequency (%)")
    ax.loglog(K, col("f_loop_damping"), label="f-loop damping ratio")
    ax.loglog(K, col("f_loop_stability_margin"), label="f-loop stability margin min|1 + L|")
    ax.set_xlabel("residual gain K (rad/s)")
    ax.set_xlim(min(r["K"] for r in a["sweep"]["rows"]), max(r["K"] for r in a["sweep"]["rows"]))
    rng = a["sweep"]["admissible_K"]
    unstable = [r["K"] for r in a["sweep"]["rows"] if not r.get("stable")]
    for ax in axes:
        if rng:
            ax.axvspan(rng[0], rng[1], color="tab:green", alpha=0.12)
        if unstable:
            ax.axvspan(min(unstable), max(unstable), color="0.5", alpha=0.25, hatch="//",
                       label="residual + estimator loop unstable")
        ax.axvline(a["K"][0], color="tab:red", lw=1)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    title = f"K sweep (Ts {a['sample_time_s'] * 1e3:g} ms, {a['estimator']} estimator). Green: noise peak < threshold "
    title += f"and bandwidth margin held, K = {rng[0]:.3g}..{rng[1]:.3g}" if rng else "and margin: no K"
    axes[0].set_title(title + f"; red: K = {a['K'][0]:g}", fontsize=8)
    return _save(fig, path)


def write_figures(a, out_dir: Path) -> list[Path]:
    """All figures of :data:`FIGURES` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [fn(a, out_dir / name) for fn, name in zip(
        (residual_bode, residual_step, loops_step, loops_bode, noise_trace, sweep_K), FIGURES, strict=False)]
