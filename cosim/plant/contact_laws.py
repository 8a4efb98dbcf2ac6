"""Where MuJoCo's contact law differs from the native plant's: one impact measured through both FMUs.

The native plant pushes a link out of a circle with the spring-damper F = max(0, K_c delta +
D_c d(delta)/dt) of :mod:`symbolic.contact`, a force law. MuJoCo solves a soft constraint: the
normal force is f = (a_ref - a0) / (A + R) >= 0 with a reference acceleration from solref and a
regulariser R from solimp's impedance d (cosim/plant/c/mujoco.c, ``contact_solref``, maps K_c
and D_c to solref so that f = K_c delta + D_c rate when R >> A). :func:`impact` swings the
paper's link 2 into the paper's circle (no controller, no gravity work against the contact but
the arm's own) and records the peak normal force, the deepest penetration and the contact's
duration for one plant (sampled every 1 ms; the depth from the link's contact point);
:func:`compare` does it for the native plant and for MuJoCo at several impedances d.
``python -m cosim.plant.contact_laws`` prints the table of the README.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .build import build_fmu
from .fmu import PlantFMU
from .mujoco_build import build_fmu as build_mujoco_fmu

__all__ = ["IMPACT", "Impact", "compare", "impact"]

#: The impact: arm2r from q = (1, 0) at dq = (3, 0) rad/s into the paper's circle, 0.5 s in 1 ms steps.
#: Both plants integrate at 1e-4 s here, not at the run default: the stiff obstacle's impact lasts
#: 4 ms, which the default 1e-3 s step resolves in 4 steps only; this compares contact laws, not steps.
IMPACT = {"q_start[1]": 1.0, "dq_start[1]": 3.0, "obstacle[1].center_x": 0.4, "obstacle[1].center_y": 0.0,
          "obstacle[1].radius": 0.2, "integration_step": 1e-4}
CENTRE, RADIUS = np.array([0.4, 0.0]), 0.2


@dataclass(frozen=True)
class Impact:
    """One impact through one plant.

    Attributes
    ----------
    plant : str
        Which plant (and MuJoCo impedance d).
    stiffness, damping : float
        K_c (N/m) and D_c (N s/m) of the circle.
    peak_force : float
        Largest normal contact force, N.
    peak_depth : float
        Deepest penetration of the link's contact point into the circle, m.
    contact_time : float
        Time in contact, s.
    """

    plant: str
    stiffness: float
    damping: float
    peak_force: float
    peak_depth: float
    contact_time: float


def impact(path: Path, label: str, stiffness: float, damping: float = 0.0, extra: dict | None = None,
           steps: int = 500, h: float = 1e-3) -> Impact:
    """Swing :data:`IMPACT` through the plant FMU at ``path`` with the circle's K_c, D_c."""
    names = ["contact.force", "contact.x", "contact.y"]
    with PlantFMU(path) as plant:
        plant.setup(IMPACT | {"obstacle[1].stiffness": stiffness, "obstacle[1].damping": damping} | (extra or {}))
        plant.select(["tau[1]", "tau[2]"], names)
        rows = []
        for k in range(steps):
            plant.step(k * h, h, (0.0, 0.0))
            rows.append(plant.read())
    rows = np.array(rows)
    force, point = rows[:, 0], rows[:, 1:3]
    touching = force > 0
    depth = np.where(touching, RADIUS - np.linalg.norm(point - CENTRE, axis=1), 0.0)
    return Impact(label, stiffness, damping, float(force.max()), float(depth.max()), float(touching.sum() * h))


def compare(stiffness: float, damping: float = 0.0, impedances=(1e-4, 1e-2, 0.5, 0.9, 0.99)) -> list[Impact]:
    """The impact through the native plant and through MuJoCo at each impedance d."""
    out = [impact(build_fmu("3.0", robot="arm2r"), "native", stiffness, damping)]
    mujoco = build_mujoco_fmu("3.0", robot="arm2r")
    out += [impact(mujoco, f"MuJoCo d={d:g}", stiffness, damping, {"contact_impedance": d}) for d in impedances]
    return out


def main() -> int:
    """Print the comparison for the paper's K_c (50 N/m) and a stiff, damped obstacle."""
    print("| plant | K_c (N/m) | D_c (N s/m) | peak force (N) | peak depth (mm) | in contact (ms) |")
    print("|---|---|---|---|---|---|")
    for stiffness, damping in ((50.0, 0.0), (5000.0, 5.0)):
        for r in compare(stiffness, damping):
            print(f"| {r.plant} | {r.stiffness:g} | {r.damping:g} | {r.peak_force:.4g} | {1e3 * r.peak_depth:.3g} | "
                  f"{1e3 * r.contact_time:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
