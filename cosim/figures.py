"""The paper's Figs. 2-9 drawn from one run's columns.

Each ``fig*`` function takes the run's :class:`~cosim.run_data.RunData` and its summary
and returns a matplotlib Figure; :func:`write_figures` saves them all as PNG
(:mod:`cosim.figure_files`). Phase lines (detection, switch) are drawn dash-dotted as in the
paper. The axes sit at places set here rather than by a layout engine, whose layout pass cost
as much as drawing the figure again: fixed :data:`MARGINS`, but the left one fitted to the
widest y tick label (:func:`_fit_left`, measured without drawing). Plotting only: every number
comes from :mod:`cosim.summary`.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from symbolic.parameters import ArmParameters

from .decimate import envelope
from .figure_files import sheet, write_pngs
from .summary import joint_positions

__all__ = ["FIGURES", "MARGINS", "SUMMARY_KEYS", "figure_makers", "write_figures"]

#: Where the axes of a time-series figure (7 x 3.4 in) sit, as fractions of the figure (the left one a
#: first guess, then :func:`_fit_left`).
MARGINS = {"left": 0.11, "right": 0.985, "bottom": 0.14, "top": 0.925}
#: Left of the y tick labels (pt): the figure's edge to the axis label, its height, the label's pad.
_LEFT_OF_TICK_LABELS = 3.0 + 11.7 + 4.0
#: Resolution of the PNG files, dots per inch.
DPI = 110

#: The figure drawn before the others are shared out with a forked process (:func:`cosim.figure_files.write_pngs`):
#: a time-series one with mathtext in its legend, so that it loads all a first figure loads.
FIRST = "fig3_residuals"

#: The keys of a run's summary the figures read (all they are given by :mod:`cosim.figure_processes`, which
#: starts drawing while the rest of the summary is computed).
SUMMARY_KEYS = ("t_detect", "t_switch", "reaction")

_BLUE, _RED = "tab:blue", "tab:red"
#: Joint i is drawn in colour i: blue and red as the paper's first two, then the tab cycle.
_JOINT_COLORS = (_BLUE, _RED, "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive")


def _line(ax, t, y, **style) -> None:
    """``y`` over ``t`` as a line, reduced to the figure's resolution (:func:`cosim.decimate.envelope`)."""
    ax.plot(*envelope(t, y), **style)


def _per_joint(ax, t, values, symbol: str, **style) -> None:
    """One line per joint (column of ``values``), labelled ``symbol_i``."""
    for i in range(values.shape[1]):
        _line(ax, t, values[:, i], color=_JOINT_COLORS[i % len(_JOINT_COLORS)], lw=0.8, label=f"${symbol}_{i + 1}$",
              **style)


def _axes(title: str, ylabel: str, size=(7.0, 3.4)):
    fig, ax = sheet(size)
    fig.subplots_adjust(**MARGINS)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _fit_left(fig, ax) -> None:
    """Move the left edge of ``ax`` (the figure's only axes) to just leave room for its widest y tick label
    and the y label, as a layout engine would, from the labels' text measured without drawing."""
    from matplotlib.textpath import TextToPath

    locs = ax.yaxis.get_majorticklocs()
    lo, hi = sorted(ax.get_ylim())
    shown = (locs >= lo - 1e-9 * (hi - lo)) & (locs <= hi + 1e-9 * (hi - lo))  # ticks past the limits are not drawn
    labels = [s for s, keep in zip(ax.yaxis.get_major_formatter().format_ticks(locs), shown, strict=True) if keep]
    ticks = ax.yaxis.get_major_ticks()[0]
    prop = ticks.label1.get_fontproperties()
    width = max((TextToPath().get_text_width_height_descent(s, prop, ismath="TeX" if "$" in s else False)[0]
                 for s in labels if s), default=0.0)
    points = _LEFT_OF_TICK_LABELS + width + ticks.get_tick_padding() + ticks.get_pad()
    fig.subplots_adjust(left=points / 72.0 / fig.get_figwidth())


def _fitted(make, *args):
    """The figure ``make(*args)`` with a one-axes time-series figure's left margin fitted (:func:`_fit_left`)."""
    fig = make(*args)
    if len(fig.axes) == 1 and fig.axes[0].get_aspect() == "auto" and fig.get_layout_engine() is None:
        _fit_left(fig, fig.axes[0])
    return fig


def _phases(ax, summary: dict) -> None:
    for key, label in (("t_detect", "detection"), ("t_switch", "switch")):
        if summary.get(key) is not None:
            ax.axvline(summary[key], color="k", ls="-.", lw=0.9, label=f"{label} {summary[key]:.3f} s")


def fig2_stroboscopic(data, summary, robot, obstacles):
    """Fig. 2: the arm every few hundred ms in free and contact motion, contact points as stars."""
    fig, ax = plt.subplots(figsize=(6.0, 5.4))
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.09, top=0.95)  # the equal aspect centres the box
    t = data["t"]
    for ob in obstacles:
        ax.add_patch(plt.Circle(ob["center"], ob["radius"], color="0.85", ec="0.4", zorder=0))
    t_end_free = summary.get("t_switch") or t[-1]
    free_times = np.arange(0.0, min(t_end_free, t[-1]) + 1e-9, 0.1)
    hybrid_times = np.arange(t_end_free, t[-1] + 1e-9, 0.5) if summary.get("t_switch") else []
    for times, color, label in ((free_times, _BLUE, "free / collision"), (hybrid_times, _RED, "hybrid")):
        if len(times) == 0:
            continue
        rows = np.searchsorted(t, times).clip(0, len(t) - 1)
        pts = joint_positions(robot, data["state.q"][rows])  # (poses, joints + 1, 2): one artist for all poses
        ax.add_collection(LineCollection(pts, colors=color, lw=1.0, alpha=0.55))
        ax.plot(pts[:, :, 0].ravel(), pts[:, :, 1].ravel(), "o", color=color, ms=2.5, alpha=0.55, ls="none")
        ax.plot([], [], "-o", color=color, lw=1.0, ms=2.5, alpha=0.55, label=label)
        touching = rows[data["contact.active"][rows].astype(bool)]
        ax.plot(data["contact.x"][touching], data["contact.y"][touching], "*", color="k", ms=8, ls="none")
    ax.plot([], [], "*", color="k", label="contact point")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Fig. 2 - stroboscopic view (free motion every 0.1 s, hybrid every 0.5 s)", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(True, alpha=0.3)
    return fig


def fig3_residuals(data, summary, *_):
    """Fig. 3: residuals with the threshold and the phase lines."""
    fig, ax = _axes("Fig. 3 - residuals r (eq. 5)", "r [N m]")
    r, thr = data["residual.r"], data["residual.threshold"]
    _per_joint(ax, data["t"], r, "r")
    if np.ptp(thr) == 0:  # one fixed threshold for every joint, as in the paper
        ax.axhline(thr[0, 0], color="0.5", ls=":", lw=0.8, label=f"threshold ±{thr[0, 0]:g}")
        ax.axhline(-thr[0, 0], color="0.5", ls=":", lw=0.8)
    else:
        for i in range(data.joints):
            color = _JOINT_COLORS[i % len(_JOINT_COLORS)]
            _line(ax, data["t"], thr[:, i], color=color, ls=":", lw=0.8, label=f"threshold ±θ_{i + 1}(t)")
            _line(ax, data["t"], -thr[:, i], color=color, ls=":", lw=0.8)
    _phases(ax, summary)
    ax.legend(fontsize=8, ncol=3)
    return fig


def fig4_joint_velocities(data, summary, *_):
    """Fig. 4: joint velocities, true and as estimated by the controller."""
    fig, ax = _axes("Fig. 4 - joint velocities", "dq [rad/s]")
    for i in range(data.joints):
        color = _JOINT_COLORS[i % len(_JOINT_COLORS)]
        _line(ax, data["t"], data["state.dq"][:, i], color=color, lw=0.9, label=f"$\\dot q_{i + 1}$ true")
        _line(ax, data["t"], data["command.dq_est"][:, i], color=color, lw=0.6, ls="--", alpha=0.7,
              label=f"$\\dot q_{i + 1}$ estimated")
    _phases(ax, summary)
    ax.legend(fontsize=8, ncol=3)
    return fig


def _hybrid_axes(data, summary, title, ylabel, actual, desired):
    fig, ax = _axes(title, ylabel)
    hyb = data["command.mode"] == 2
    actual, desired = np.atleast_2d(actual.T).T, np.atleast_2d(desired.T).T  # one column per component
    many = actual.shape[1] > 1
    for i in range(actual.shape[1]):
        tag = f" {i + 1}" if many else ""
        _line(ax, data["t"], actual[:, i], color=_JOINT_COLORS[2 * i % len(_JOINT_COLORS)], lw=0.8,
              label=f"actual{tag}")
        _line(ax, data["t"][hyb], desired[hyb, i], color=_JOINT_COLORS[(2 * i + 1) % len(_JOINT_COLORS)], ls="--",
              lw=1.2, label=f"desired{tag}")
    _phases(ax, summary)
    ax.legend(fontsize=8, ncol=2)
    return fig, ax


def fig5_force_norm(data, summary, *_):
    """Fig. 5: f = ||r|| against f_d."""
    fig, _ = _hybrid_axes(data, summary, "Fig. 5 - norm f = ||r|| of the joint contact torque (eq. 11)",
                          "f [N m]", data["command.f"], data["command.f_d"])
    return fig


def fig6_s(data, summary, *_):
    """Fig. 6: s = T^# dq against s_d (zero outside the hybrid phase)."""
    fig, _ = _hybrid_axes(data, summary, "Fig. 6 - parameter s (eq. 12) and s_d", "s [rad/s]",
                          data["command.s"], data["command.s_d"])
    return fig


def fig7_normal_force(data, summary, *_):
    """Fig. 7: the true Cartesian normal force at the contact (unknown to the controller)."""
    fig, ax = _axes("Fig. 7 - Cartesian normal force at the contact (plant)", "F [N]")
    _line(ax, data["t"], data["contact.force"], color=_BLUE, lw=0.8)
    _phases(ax, summary)
    return fig


def fig8_contact_angle(data, summary, *_):
    """Fig. 8: angular position of the contact point on the obstacle contour."""
    fig, ax = _axes("Fig. 8 - contact point angle on the obstacle contour", "angle [deg]")
    angle = np.where(data["contact.active"].astype(bool), np.degrees(data["contact.angle"]), np.nan)
    _line(ax, data["t"], angle, color=_BLUE, lw=0.9)
    _phases(ax, summary)
    return fig


def fig9_torques(data, summary, *_):
    """Fig. 9: commanded joint torques."""
    fig, ax = _axes("Fig. 9 - control torques", "tau [N m]")
    _per_joint(ax, data["t"], data["command.tau"], "\\tau")
    _phases(ax, summary)
    ax.legend(fontsize=8, ncol=2)
    return fig


#: Time (s) shown before the first contact and, at least, after it in the reaction figure.
_REACTION_BEFORE, _REACTION_AFTER = 0.05, 0.5


def fig_reaction_force(data, summary, *_):
    """The true contact force around the collision, with detection, reaction start and release marked."""
    rm = summary.get("reaction") or {}
    fig, ax = _axes(f"Contact force and the reaction '{rm.get('strategy', '?')}'", "normal contact force F [N]")
    t, force = data["t"], data["contact.force"]
    active = data["contact.active"].astype(bool)
    shown = slice(None)
    if active.any():
        t0 = t[active][0]
        episode_end = max(rm.get("t_release") or t0, t0 + 3 * (rm.get("contact_time_after_detection") or 0.0))
        ax.set_xlim(t0 - _REACTION_BEFORE, min(t[-1], max(episode_end, t0 + _REACTION_AFTER)) + _REACTION_BEFORE)
        first, last = np.searchsorted(t, ax.get_xlim())
        shown = slice(first, last + 1)  # the line reduced within the window shown
    _line(ax, t[shown], force[shown], color=_BLUE, lw=0.9, label="F (plant)")
    same = rm.get("t_react") == rm.get("t_detect")
    for key, label, style in (("t_detect", "detection" + (" = reaction starts" if same else ""), "-."),
                              ("t_react", "reaction starts", ":"), ("t_release", "release", "--")):
        if rm.get(key) is not None and not (key == "t_react" and same):
            ax.axvline(rm[key], color="k" if key != "t_release" else "tab:green", ls=style, lw=1.0,
                       label=f"{label} {rm[key]:.3f} s")
    if rm.get("peak_force") is not None:
        ax.set_ylim(0.0, 1.15 * rm["peak_force"])
    ax.legend(fontsize=8)
    return fig


FIGURES = {
    "fig2_stroboscopic": fig2_stroboscopic,
    "fig3_residuals": fig3_residuals,
    "fig4_joint_velocities": fig4_joint_velocities,
    "fig5_force_norm": fig5_force_norm,
    "fig6_s": fig6_s,
    "fig7_normal_force": fig7_normal_force,
    "fig8_contact_angle": fig8_contact_angle,
    "fig9_torques": fig9_torques,
    "reaction_force": fig_reaction_force,
}


def figure_makers(data, summary: dict, robot, obstacles: list[dict], out_dir: Path) -> dict:
    """Every figure of a run, in order, as ``out_dir/<name>.png`` -> the function that draws it: those of
    :data:`FIGURES` (a spatial arm's: :data:`cosim.figures_spatial.SPATIAL_FIGURES`)."""
    from .figures_spatial import SPATIAL_FIGURES

    makers = FIGURES if isinstance(robot, ArmParameters) else SPATIAL_FIGURES
    return {Path(out_dir) / f"{name}.png": partial(_fitted, make, data, summary, robot, obstacles)
            for name, make in makers.items()}


def write_figures(data, summary: dict, robot, obstacles: list[dict], out_dir: Path) -> list[Path]:
    """Save every figure of :func:`figure_makers` as ``out_dir/<name>.png``; return the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return write_pngs(figure_makers(data, summary, robot, obstacles, out_dir), DPI, fork=True,
                      first=out_dir / f"{FIRST}.png")
