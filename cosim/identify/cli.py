"""``cosim identify SCENARIO [--out DIR]``: identify the scenario's plant and write the robot file and report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..scenario import load_scenario
from .procedure import identify
from .report import write_identification

__all__ = ["run_identify"]


def run_identify(scenario: str, out: str | None) -> int:
    """Identify, write the files, print where they are; errors propagate to the CLI (exit 2 for bad input)."""
    sc = load_scenario(scenario)
    folder = Path(out) if out else Path("runs") / f"{sc.name}-identify"
    ident = identify(sc)
    write_identification(ident, sc.name, folder)
    truth = ident.base.of(ident.truth)
    size = np.abs(truth)
    nonzero = size > 1e-12
    error = np.where(nonzero, np.abs(ident.fit.beta - truth) / np.where(nonzero, size, 1.0), 0.0)
    sure = nonzero & (ident.fit.std < 0.01 * size)  # the base parameters the data determine to 1 %
    errors = ", ".join(f"{e:.2g}" for e in ident.validation_error)
    print(f"identified {sc.robot.name}: condition number {ident.fit.cond:.1f}, largest base-parameter error "
          f"{100 * error.max():.2f} % ({100 * error[sure].max(initial=0):.2f} % over the {int(sure.sum())} of "
          f"{int(nonzero.sum())} whose std is under 1 %), validation torque RMS error {errors} N m")
    print(f"wrote {folder}/identified.toml, identify.md, identify.json, validation_torque.png")
    return 0
