"""Frequency analysis of a scenario's residual, estimator and loops (``cosim analyze``).

Sect. IV of the paper asks the bandwidth of the residual filters (eq. 7) to exceed that
of the force and motion references and makes performance hang on the residual as a
torque measure. This package states that as numbers and plots for one scenario, with
python-control systems: :mod:`.filters` (eq. 7 and the discrete loop the library runs),
:mod:`.linearize` (the whole sampled loop from the generated CasADi functions),
:mod:`.noise` (encoder quantisation), :mod:`.loops` (computed torque, eqs. 16-17, contact
mode), :mod:`.sweep` (K trade-off), :mod:`.experiments` (checks against the compiled
library and the co-simulation), :mod:`.compute` (all of it), :mod:`.plots` and
:mod:`.report`. :func:`run_analysis` is the entry point of the CLI.
"""

from __future__ import annotations

from pathlib import Path

from .filters import AnalysisParameterError

__all__ = ["AnalysisParameterError", "run_analysis"]


def run_analysis(scenario, out_dir: Path, identify: bool = True, simulate: bool = True) -> dict:
    """Analyse ``scenario`` and write ``analysis.json``, the PNG figures and ``analysis.md`` to ``out_dir``.

    Parameters
    ----------
    scenario : cosim.scenario.Scenario
        From :func:`cosim.scenario.load_scenario`.
    out_dir : Path
        Created if missing.
    identify, simulate : bool
        Run the compiled-library identification and the co-simulations (about 30 s in all).

    Returns
    -------
    dict
        The analysis (JSON-safe, as written to ``analysis.json``).

    Raises
    ------
    AnalysisParameterError
        (a ``ValueError``) naming the parameter: K <= 0, sample time <= 0, K Ts >= 2,
        observer bandwidth <= 0, or an unstable residual loop.
    """
    from .compute import analyze
    from .plots import write_figures
    from .report import to_json, write_json, write_markdown

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = analyze(scenario, identify=identify, simulate=simulate)
    figures = write_figures(result, out_dir)
    write_json(result, out_dir / "analysis.json")
    write_markdown(result, out_dir / "analysis.md", figures)
    return to_json(result)
