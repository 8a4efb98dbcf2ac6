"""``cosim identify SCENARIO [--out DIR]``: identify the scenario's plant and write the robot file and report."""

from __future__ import annotations

from pathlib import Path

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
    worst = max(abs(e - t) / abs(t) for e, t in zip(ident.fit.beta, ident.base.of(ident.truth), strict=True)
                if abs(t) > 1e-12)
    errors = ", ".join(f"{e:.2g}" for e in ident.validation_error)
    print(f"identified {sc.robot.name}: condition number {ident.fit.cond:.1f}, largest base-parameter error "
          f"{100 * worst:.2f} %, validation torque RMS error {errors} N m")
    print(f"wrote {folder}/identified.toml, identify.md, identify.json, validation_torque.png")
    return 0
