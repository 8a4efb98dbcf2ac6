"""The paper's figures for an arm from a URDF: what differs from a planar arm's.

A spatial arm moves out of any one plane, so its stroboscopic view (Fig. 2) is drawn as two
projections, on the x-z and x-y planes of the root frame, from the chain's points derived
from the robot file (:mod:`cosim.spatial_kinematics`); the obstacles are their outlines in
each projection. Fig. 7 sets the plant's normal force beside the force the controller
estimates at the known contact point (Sect. III, the norm of the Cartesian F: a frictionless
contact's force is normal). Fig. 8, the contact angle on a planar contour, has no meaning on
a sphere and is left out; the other figures (residuals, velocities, f, s, torques) are the
planar ones. Plotting only.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from . import figures
from .spatial_kinematics import chain_points
from .summary import estimated_force

__all__ = ["SPATIAL_FIGURES", "fig2_stroboscopic_projections", "fig7_contact_force"]

#: Projections of Fig. 2: (root-frame axes drawn, title).
_PLANES = (((0, 2), "x-z plane (side)"), ((0, 1), "x-y plane (top)"))


def _sampled_rows(t, summary) -> list[tuple[np.ndarray, str, str]]:
    """Rows every 0.1 s until the switch, then every 0.5 s, with their colour and label (as Fig. 2)."""
    t_end_free = summary.get("t_switch") or t[-1]
    free = np.arange(0.0, min(t_end_free, t[-1]) + 1e-9, 0.1)
    hybrid = np.arange(t_end_free, t[-1] + 1e-9, 0.5) if summary.get("t_switch") else np.zeros(0)
    return [(np.searchsorted(t, times).clip(0, len(t) - 1), color, label)
            for times, color, label in ((free, figures._BLUE, "free / collision"),
                                        (hybrid, figures._RED, "hybrid")) if len(times)]


def fig2_stroboscopic_projections(data, summary, robot, obstacles):
    """Fig. 2 for a spatial arm: the chain every 0.1 s (then 0.5 s in the hybrid phase) on two planes."""
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 5.0), layout="constrained")
    sampled = _sampled_rows(data["t"], summary)
    contact = np.column_stack([data["contact.x"], data["contact.y"], data["contact.z"]])
    for ax, ((i, j), title) in zip(axes, _PLANES, strict=True):
        for ob in obstacles:
            ax.add_patch(plt.Circle((ob["center"][i], ob["center"][j]), ob["radius"], color="0.85", ec="0.4",
                                    zorder=0))
        for rows, color, label in sampled:
            pts = chain_points(robot, data["state.q"][rows])
            for k, row in enumerate(rows):
                ax.plot(pts[k, :, i], pts[k, :, j], "-o", color=color, lw=1.0, ms=2.5, alpha=0.55,
                        label=label if k == 0 else None)
                if data["contact.active"][row]:
                    ax.plot(contact[row, i], contact[row, j], "*", color="k", ms=8)
        ax.plot([], [], "*", color="k", label="contact point")
        ax.set_aspect("equal")
        ax.set_xlabel(f"{'xyz'[i]} [m]")
        ax.set_ylabel(f"{'xyz'[j]} [m]")
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower left")
    fig.suptitle("Fig. 2 - stroboscopic view (free motion every 0.1 s, hybrid every 0.5 s)", fontsize=10)
    return fig


def fig7_contact_force(data, summary, *_):
    """Fig. 7 for a spatial arm: the plant's normal force and the estimate ||F|| at the known contact point."""
    fig, ax = figures._axes("Fig. 7 - contact force: plant (true) and Sect. III estimate", "F [N]")
    figures._line(ax, data["t"], data["contact.force"], color=figures._BLUE, lw=0.9, label="true normal force (plant)")
    known = data["estimate.identifiable"].astype(bool) & (data["command.mode"] >= 1)
    figures._line(ax, data["t"], np.where(known, estimated_force(data), np.nan), color=figures._RED, lw=0.8,
                  label="estimated ||F|| at the given contact point")
    figures._phases(ax, summary)
    ax.legend(fontsize=8)
    return fig


SPATIAL_FIGURES = {name: make for name, make in figures.FIGURES.items() if name != "fig8_contact_angle"} | {
    "fig2_stroboscopic": fig2_stroboscopic_projections, "fig7_normal_force": fig7_contact_force}
