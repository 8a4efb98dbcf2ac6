"""The reaction comparison of a campaign: each strategy's contact measures against the impact speed.

A campaign that sweeps ``controller.reaction`` (``cosim/campaigns/reactions.toml``) asks
which strategy to choose for a given arm and impact speed. :func:`reaction_stats` gathers
the per-run :class:`~cosim.reaction_measures.ReactionMeasures` (from ``summaries.jsonl``) of
the runs that touched an obstacle, by strategy and struck link: the points of the peak force
from the detection on (the part a reaction governs) against the impact speed, and the
medians of every measure per strategy. :func:`plot_reactions` draws the points, one curve per
strategy and one panel per struck link; :func:`reaction_markdown` writes the section of
``campaign.md``. Statistics pure numpy, the plot apart, no I/O but :func:`read_reactions`.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .table import SUMMARIES

__all__ = ["CURVE_KEYS", "MEASURES", "REACTION_KEY", "plot_reactions", "reaction_markdown", "reaction_stats",
           "read_reactions"]

#: The campaign parameter whose levels are the strategies compared.
REACTION_KEY = "controller.reaction"
#: Measures tabulated per strategy: key of ReactionMeasures, heading, scale to the unit shown, unit.
MEASURES = (
    ("impact_speed", "impact speed", 1.0, "m/s"),
    ("peak_force", "peak force", 1.0, "N"),
    ("peak_force_after_detection", "peak force from detection", 1.0, "N"),
    ("contact_time_after_detection", "contact after detection", 1e3, "ms"),
    ("impulse", "impulse", 1e3, "mN s"),
    ("max_penetration", "penetration", 1e3, "mm"),
    ("moved_away", "moved away", 1e3, "mm"),
    ("time_to_rest", "time to rest", 1.0, "s"),
)
#: The per-run values of a strategy's curve, sorted by impact speed.
CURVE_KEYS = ("impact_speed", "peak_force_after_detection", "impulse")
_STYLES = ("o-", "s--", "^-", "v--", "D-", "x--", "P-", "*--")


def read_reactions(out: Path) -> dict[str, dict]:
    """Run id -> the ``reaction`` entry of its summary, from a campaign folder's ``summaries.jsonl``."""
    path = Path(out) / SUMMARIES
    found = {}
    for line in path.read_text().splitlines() if path.exists() else []:
        entry = json.loads(line)
        if entry["summary"].get("reaction"):
            found[entry["run_id"]] = entry["summary"]["reaction"]
    return found


def _median(values) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def reaction_stats(rows, reactions: dict[str, dict]) -> dict | None:
    """Per strategy and struck link, the runs' (impact speed, peak force from detection) points and medians.

    Parameters
    ----------
    rows : list of dict
        The campaign's rows; only finished runs that touched an obstacle and were detected count.
    reactions : dict
        Run id -> reaction measures (:func:`read_reactions`).

    Returns
    -------
    dict or None
        None when the campaign does not sweep :data:`REACTION_KEY`. Else ``strategies`` (in
        the order first met), ``links``, ``curves`` (``"<strategy>|<link>"`` -> sorted
        lists of :data:`CURVE_KEYS`), ``table`` (strategy ->
        runs and the median of each of :data:`MEASURES`). Runs are grouped by the link
        struck first (a later hit of another link, e.g. after a rebound, stays with it).
    """
    if not any(REACTION_KEY in r for r in rows):
        return None
    used = [reactions[r["run_id"]] for r in rows if r["status"] == "ok" and r["run_id"] in reactions]
    used = [m for m in used if m["first_link"] and m["t_detect"] is not None and m["impact_speed"] is not None]
    strategies = list(dict.fromkeys(m["strategy"] for m in used))
    links = sorted({m["first_link"] for m in used})
    curves = {}
    for s in strategies:
        for link in links:
            pts = sorted((m["impact_speed"], m["peak_force_after_detection"], m["impulse"]) for m in used
                         if m["strategy"] == s and m["first_link"] == link)
            curves[f"{s}|{link}"] = {k: [p[i] for p in pts] for i, k in enumerate(CURVE_KEYS)}
    table = {s: {"runs": sum(m["strategy"] == s for m in used),
                 **{k: _median(m[k] for m in used if m["strategy"] == s) for k, *_ in MEASURES}}
             for s in strategies}
    return {"strategies": strategies, "links": links, "curves": curves, "table": table}


def plot_reactions(stats: dict, path: Path) -> Path:
    """Peak contact force from the detection on (top) and contact impulse (bottom) against the impact
    speed, one curve per strategy, a column per link struck first."""
    links = stats["links"]
    fig, axes = plt.subplots(2, len(links), figsize=(5.4 * len(links), 7.2), layout="constrained", squeeze=False)
    colors = plt.cm.tab10(np.arange(len(stats["strategies"])) % 10)
    for col, link in enumerate(links):
        for row, (key, ylabel, scale) in enumerate((("peak_force_after_detection", "peak contact force from the "
                                                     "detection on [N]", 1.0),
                                                    ("impulse", "contact impulse [mN s]", 1e3))):
            ax = axes[row][col]
            for k, (s, color) in enumerate(zip(stats["strategies"], colors, strict=True)):
                c = stats["curves"][f"{s}|{link}"]
                ax.plot(c["impact_speed"], scale * np.asarray(c[key], float), _STYLES[k % len(_STYLES)],
                        color=color, lw=1.2, ms=5, mfc="none", label=s)
            ax.set_title(f"link {link} struck first", fontsize=10)
            ax.set_xlabel("impact speed [m/s]")
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
            if row == 1:
                ax.set_yscale("log")
        axes[0][col].legend(fontsize=8, title="reaction", title_fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _cell(v, scale: float) -> str:
    return "—" if v is None else f"{scale * v:.3g}"


def reaction_markdown(stats: dict, figure: Path) -> list[str]:
    """The ``## Reactions`` section of ``campaign.md``."""
    header = ["reaction", "runs", *(f"{name} [{unit}]" for _, name, _, unit in MEASURES)]
    body = [[f"`{s}`", row["runs"], *(_cell(row[k], scale) for k, _, scale, _ in MEASURES)]
            for s, row in stats["table"].items()]
    return ["## Reactions", "",
            "Runs that touched an obstacle and detected it, by reaction strategy (`controller.reaction`). The "
            "peak force from the detection on is the part a reaction governs: an impact shorter than the "
            "detection delay peaks before any reaction starts, the same for every strategy. Medians over the "
            "impact speeds and struck links:", "",
            f"| {' | '.join(header)} |", f"|{'---|' * len(header)}",
            *(f"| {' | '.join(map(str, r))} |" for r in body), "",
            f"![peak force against impact speed]({figure.name})", ""]
