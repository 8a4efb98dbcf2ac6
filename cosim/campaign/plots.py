"""The campaign's figures, drawn from the statistics of :mod:`~cosim.campaign.analysis`.

ROC curves (one per level of the group parameter, e.g. model mismatch, plus all runs) beside
the rates against the threshold (or, when the campaign sets detection and false-alarm targets,
beside the ROC's corner with the targets' region); the detection-delay histogram by struck link; the
isolation confusion table; for every swept parameter, the free-motion noise floor and the
rates per level; and the rates over the first two swept parameters (e.g. mismatch x K).
Each function saves one PNG (Agg backend) and returns its path; :func:`write_plots` writes
them all. Plotting only: every number comes from the analysis.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..figure_files import save_png
from .analysis import label

__all__ = ["plot_breakdown", "plot_confusion", "plot_cross", "plot_delays", "plot_roc", "write_plots"]


def _save(fig, path: Path) -> Path:
    return save_png(fig, path, 120)


def _mark_threshold(ax, theta: float) -> None:
    ax.axvline(theta, color="k", ls="-.", lw=0.9, label=f"threshold {theta:g} N·m")


def plot_roc(stats: dict, path: Path) -> Path:
    """ROC curves (per group level and all runs) and both rates against the threshold."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.5, 4.2), layout="constrained")
    th = np.asarray(stats["roc"]["threshold"])
    k = int(np.flatnonzero(th == stats["operating_threshold"])[0])
    curves = [(f"{stats['roc_group']} {label(lvl)}", c) for lvl, c in stats["roc_by_group"].items()]
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(curves), 1)))
    for (name, c), color in zip(curves, colors, strict=False):
        ax.plot(c["false_alarm_rate"], c["detection_rate"], "-", color=color, lw=1.2, label=name)
        ax.plot(c["false_alarm_rate"][k], c["detection_rate"][k], "o", color=color, ms=5)
    r = stats["roc"]
    ax.plot(r["false_alarm_rate"], r["detection_rate"], "k-", lw=2.2, label="all runs")
    ax.plot(r["false_alarm_rate"][k], r["detection_rate"][k], "ks", ms=7,
            label=f"θ = {th[k]:g} N·m (markers)")
    ax.set_xlabel("false-alarm rate (free runs with max|r| > θ)")
    ax.set_ylabel(f"detection rate (max|r| > θ within {1e3 * stats['contact_window']:g} ms of contact)")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"ROC over the threshold θ ({r['contact_runs']} contact, {r['free_runs']} free runs)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    targets = stats.get("scorecard", {}).get("targets", {})
    if curves and {"false_alarm_rate", "detection_rate"} <= set(targets):
        _target_corner(bx, curves, colors, k, targets, stats["operating_threshold"])
        return _save(fig, path)
    bx.semilogx(th, r["detection_rate"], "-", color="tab:blue", label="detection rate")
    bx.semilogx(th, r["false_alarm_rate"], "--", color="tab:red", label="false-alarm rate")
    _mark_threshold(bx, stats["operating_threshold"])
    bx.set_xlabel("threshold θ [N·m]")
    bx.set_ylabel("rate")
    bx.set_ylim(-0.02, 1.02)
    bx.set_title("rates against the threshold, all runs", fontsize=10)
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=8)
    return _save(fig, path)


def _target_corner(ax, curves, colors, k: int, targets: dict, theta: float) -> None:
    """The ROC's top-left corner with the targets' region (false alarms <= target, detection >= target)."""
    fa, det = targets["false_alarm_rate"], targets["detection_rate"]
    ax.fill_between([-0.01, fa], det, 1.01, color="tab:green", alpha=0.2, lw=0,
                    label=f"targets: false alarms ≤ {100 * fa:g} %, detection ≥ {100 * det:g} %")
    for (name, c), color in zip(curves, colors, strict=False):
        ax.plot(c["false_alarm_rate"], c["detection_rate"], "-", color=color, lw=1.4, label=name)
        ax.plot(c["false_alarm_rate"][k], c["detection_rate"][k], "o", color=color, ms=6)
    ax.set_xlim(-0.01, 0.3)
    ax.set_ylim(0.7, 1.005)
    ax.set_xlabel("false-alarm rate")
    ax.set_ylabel("detection rate within the window")
    ax.set_title(f"corner of the ROC and the targets (markers: θ = {theta:g} N·m)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")


def plot_delays(stats: dict, path: Path) -> Path:
    """Histogram of the detection delays (ms) of the detected contact runs, by struck link."""
    fig, ax = plt.subplots(figsize=(7.0, 3.6), layout="constrained")
    all_ms = [1e3 * d for ds in stats["delays"].values() for d in ds]
    bins = np.arange(0, (max(all_ms) if all_ms else 1) + 2, 1.0)
    for i, (link, ds) in enumerate(stats["delays"].items()):
        s = stats["delay_stats"][link]
        if ds:
            ax.hist(1e3 * np.asarray(ds), bins=bins, histtype="stepfilled", alpha=0.55, color=f"C{i}",
                    label=f"link {link}: n = {s['n']}, median {1e3 * s['median']:.0f} ms, p90 {1e3 * s['p90']:.0f} ms")
    ax.set_xlabel("detection delay after the first contact [ms]")
    ax.set_ylabel("runs")
    ax.set_title(f"Detection delay at the runs' threshold ({stats['operating_threshold']:g} N·m)", fontsize=10)
    ax.grid(True, alpha=0.3)
    if all_ms:  # a campaign without detected contacts has nothing to label (matplotlib would warn)
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_confusion(stats: dict, path: Path) -> Path:
    """The true link against the isolated link, as a shaded count table."""
    table = np.asarray(stats["confusion"])
    fig, ax = plt.subplots(figsize=(4.6, 3.8), layout="constrained")
    ax.imshow(table, cmap="Blues")
    names = [f"link {k}" if k else "none" for k in stats["links"]]
    ax.set_xticks(range(len(names)), names)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("isolated by the controller (eq. 8)")
    ax.set_ylabel("struck in the plant")
    for (i, j), n in np.ndenumerate(table):
        ax.text(j, i, str(n), ha="center", va="center", color="white" if n > table.max() / 2 else "black")
    acc = stats["isolation_accuracy"]
    ax.set_title(f"Isolation: {'—' if acc is None else f'{100 * acc:.1f} %'} of detected contacts correct",
                 fontsize=10)
    return _save(fig, path)


def plot_breakdown(stats: dict, key: str, path: Path) -> Path:
    """Noise floor (free runs' max|r|) and the rates at the operating threshold per level of ``key``."""
    rows = stats["breakdown"][key]
    x = np.arange(len(rows))
    labels = [r["label"] for r in rows]
    theta = stats["operating_threshold"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.5, 3.8), layout="constrained")

    def col(name, field):
        return np.array([np.nan if r[name][field] is None else r[name][field] for r in rows], float)

    med, p90, top = col("noise_floor", "median"), col("noise_floor", "p90"), col("noise_floor", "max")
    ax.semilogy(x, med, "o-", color="tab:blue", label="median")
    ax.semilogy(x, p90, "v--", color="tab:blue", alpha=0.7, label="90th percentile")
    ax.semilogy(x, top, "^:", color="tab:blue", alpha=0.7, label="max")
    ax.axhline(theta, color="k", ls="-.", lw=0.9, label=f"threshold {theta:g} N·m")
    ax.set_ylabel("free-motion max|r| [N·m]")
    ax.set_title(f"Noise floor (free-run max|r|) by {key}", fontsize=10)

    def rate(name):
        return np.array([np.nan if r[name] is None else r[name] for r in rows], float)

    bx.plot(x, rate("false_alarm_rate"), "s-", color="tab:red", label="false-alarm rate (free runs)")
    bx.plot(x, rate("detection_rate"), "o-", color="tab:green", label="detected after contact")
    bx.plot(x, rate("early_alarm_rate"), "d--", color="tab:orange", label="alarm before contact")
    bx.set_ylim(-0.03, 1.03)
    bx.set_ylabel("share of runs")
    fixed = ", ".join(f"{k} {v}" for k, v in stats["reference"].items() if k != key)
    bx.set_title(f"Outcomes at θ = {theta:g} N·m" + (f" ({fixed})" if fixed else ""), fontsize=9)
    for a in (ax, bx):
        a.set_xticks(x, labels, fontsize=8)
        a.set_xlabel(key + (" [%]" if key == "mismatch" else ""))
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    return _save(fig, path)


def plot_cross(stats: dict, path: Path) -> Path:
    """False-alarm and detection rates at the operating threshold over two swept parameters."""
    c = stats["cross"]
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 3.9), layout="constrained")
    for ax, field, title in zip(axes, ("false_alarm_rate", "detection_rate"),
                                ("false-alarm rate (runs without contact)", "detected after contact (contact runs)"),
                                strict=True):
        grid = np.array([[np.nan if v is None else v for v in line] for line in c[field]], float)
        im = ax.imshow(grid, cmap="RdYlGn_r" if field == "false_alarm_rate" else "RdYlGn", vmin=0, vmax=1,
                       aspect="auto")
        for (i, j), v in np.ndenumerate(grid):
            ax.text(j, i, "—" if np.isnan(v) else f"{100 * v:.0f} %", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(c["cols"])), c["cols"], fontsize=8)
        ax.set_yticks(range(len(c["rows"])), c["rows"], fontsize=8)
        ax.set_xlabel(c["keys"][1])
        ax.set_ylabel(c["keys"][0] + (" [%]" if c["keys"][0] == "mismatch" else ""))
        ax.set_title(f"{title}, θ = {stats['operating_threshold']:g} N·m", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8)
    return _save(fig, path)


def _serial(calls: list) -> list:
    return [fn(*args) for fn, args in calls]


def write_plots(stats: dict, out: Path, draw=None) -> dict:
    """All figures into ``out``.

    ``draw(calls)``, if given, draws them: it calls each ``(function, arguments)`` of the list, on any
    process that shares ``out`` (a local cluster's workers, :func:`~cosim.campaign.driver.on_workers`), and
    returns the results in order; by default they are drawn here, one after the other.

    Returns
    -------
    dict
        ``roc``, ``delays``, ``isolation``, ``cross`` (``None`` without two swept
        parameters): paths; ``breakdown``: parameter key -> path
        (``by-<key>.png``, dots as dashes).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    calls = {"roc": (plot_roc, (stats, out / "roc.png")), "delays": (plot_delays, (stats, out / "delays.png")),
             "isolation": (plot_confusion, (stats, out / "isolation.png"))}
    if stats["cross"]:
        calls["cross"] = (plot_cross, (stats, out / "cross.png"))
    calls.update({("by", key): (plot_breakdown, (stats, key, out / f"by-{key.replace('.', '-')}.png"))
                  for key in stats["breakdown"]})
    drawn = dict(zip(calls, (draw or _serial)(list(calls.values())), strict=True))
    return {"roc": drawn["roc"], "delays": drawn["delays"], "isolation": drawn["isolation"],
            "cross": drawn.get("cross"), "breakdown": {key: drawn["by", key] for key in stats["breakdown"]}}
