"""How fine the plant's RK4 substep must be: its error, measured, against the results it would change.

``plant.integration_step`` (the FMU's fixed RK4 step inside each 1 ms doStep) costs plant time in
proportion to 1/step, so its default is chosen by what it changes, measured two ways:

* one-step error: from states of a closed-loop run (the sample whose step crosses contact onset,
  and every fifth sample of the 100 ms of impact after it) one 1 ms doStep of the plant FMU at each
  candidate substep against a 1e-5 s reference, in joint angle (rad; an encoder count of the paper
  is pi/4096 = 7.7e-4 rad) and velocity (rad/s). For the ``paper`` obstacle and for the stiffest
  obstacle of the bundled campaign (``cosim/campaigns/example.toml``, its stiffness at the top of
  its range, place and size at the middle).
* closed loop: the ``paper`` run at each candidate against the reference, the samples at which it
  detects and switches, the largest |q - q_ref| over the run, and its report (``report.md``, the
  table of the README) rendered from both summaries, compared line by line: equal text means
  equal within the stated rounding.

:func:`substep_accuracy` computes it all; ``python -m cosim.bench.substep`` prints the tables, and
``--compare BEFORE AFTER`` the report lines two ``summary.json`` files differ in.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

from ..master import default_plant, simulate
from ..plant.fmu import PlantFMU
from ..report import render
from ..scenario import from_mapping, load_scenario
from ..summary import summarize

__all__ = ["CANDIDATES", "REFERENCE_STEP", "closed_loop", "compare_summaries", "main", "one_step_errors",
           "report_lines", "stiffest_obstacle", "substep_accuracy", "with_step"]

REFERENCE_STEP = 1e-5
#: Candidate substeps, s (1e-3 is one RK4 step per 1 ms sample).
CANDIDATES = (1e-3, 5e-4, 2.5e-4, 1e-4)
CAMPAIGN = Path(__file__).resolve().parent.parent / "campaigns" / "example.toml"
#: Samples after contact onset over which the one-step error is taken (every fifth), 100 ms.
IMPACT_SAMPLES, IMPACT_STRIDE = 100, 5


def with_step(scenario, step: float):
    """``scenario`` with the plant's RK4 substep set to ``step`` (s)."""
    return dataclasses.replace(scenario, plant_parameters={**scenario.plant_parameters, "integration_step": step})


def _top(spec):
    """The largest value a campaign draw can give (a number, ``uniform`` or ``choice``)."""
    if isinstance(spec, dict):
        values = spec.get("uniform") or spec.get("choice")
        return max(values)
    return spec


def _middle(spec):
    if isinstance(spec, dict) and "uniform" in spec:
        lo, hi = spec["uniform"]
        return (np.add(lo, hi) / 2).tolist()
    return spec


def stiffest_obstacle(campaign: Path = CAMPAIGN) -> tuple[str, dict]:
    """The campaign case with the stiffest obstacle: its name and the obstacle (stiffness at the top
    of its range, centre and radius at their middle), as a scenario's ``plant.obstacles`` entry."""
    cases = tomllib.loads(Path(campaign).read_text())["cases"]
    best = max(((name, ob) for name, case in cases.items() for ob in case.get("obstacles", [])),
               key=lambda item: _top(item[1]["stiffness"]))
    name, ob = best
    return name, {"center": _middle(ob["center"]), "radius": _middle(ob["radius"]),
                  "stiffness": float(_top(ob["stiffness"])), "damping": float(_top(ob.get("damping", 0.0)))}


def _stiff_scenario(base):
    case, obstacle = stiffest_obstacle()
    raw = {**base.raw, "name": f"{base.name}-{case}-stiffest",
           "plant": {**base.raw["plant"], "obstacles": [obstacle]}}
    return from_mapping(raw, base.source), obstacle


def one_step_errors(scenario, data, steps=CANDIDATES) -> dict:
    """Largest error of one doStep at each substep in ``steps`` against :data:`REFERENCE_STEP`.

    The states are the run's true ``state.q``/``state.dq`` with the torque it commanded, at the
    sample whose step crosses contact onset (``onset``) and over the impact after it (``impact``).
    Returns, per substep, ``{"onset": (dq_rad, ddq_rad_s), "impact": (...)}``.
    """
    n, Ts = scenario.robot.n, scenario.sample_time
    active = np.asarray(data["contact.active"], dtype=bool)
    first = int(np.argmax(active))
    if not active[first]:
        raise RuntimeError(f"{scenario.name}: no contact in the run")
    samples = [first - 1, *range(first, first + IMPACT_SAMPLES, IMPACT_STRIDE)]
    names = [f"q[{i}]" for i in range(1, n + 1)] + [f"dq[{i}]" for i in range(1, n + 1)]
    plant = PlantFMU(default_plant(robot=scenario.robot.name))
    try:
        def advance(k: int, step: float) -> np.ndarray:
            start = {f"q_start[{i + 1}]": data["state.q"][k][i] for i in range(n)}
            start |= {f"dq_start[{i + 1}]": data["state.dq"][k][i] for i in range(n)}
            plant.setup({**scenario.plant_parameters, **start, "integration_step": step})
            plant.select([f"tau[{i}]" for i in range(1, n + 1)], names)
            plant.step(0.0, Ts, data["command.tau"][k])
            return plant.read()

        ref = {k: advance(k, REFERENCE_STEP) for k in samples}
        out = {}
        for step in steps:
            err = np.array([np.abs(advance(k, step) - ref[k]) for k in samples])
            out[step] = {"onset": (float(err[0, :n].max()), float(err[0, n:].max())),
                         "impact": (float(err[1:, :n].max()), float(err[1:, n:].max()))}
        return out
    finally:
        plant.close()


def report_lines(summary: dict) -> list[str]:
    """The lines of ``report.md`` rendered from ``summary``, without the wall time (which always differs)."""
    keep = {k: v for k, v in summary.items() if k not in ("wall_time_s", "realtime_factor")}
    return [line for line in render(keep, "", []).splitlines() if "real time" not in line]


def compare_summaries(before: dict, after: dict) -> list[tuple[str, str]]:
    """The report lines of ``before`` and ``after`` (two ``summary.json``) that differ, as pairs."""
    a, b = report_lines(before), report_lines(after)
    pairs = [(x, y) for x, y in zip(a, b, strict=False) if x != y]
    return pairs + ([("(report of different length)", "")] if len(a) != len(b) else [])


def closed_loop(scenario, steps=CANDIDATES) -> dict:
    """The run at each substep beside the :data:`REFERENCE_STEP` run: event samples, max |Δq|, report lines."""
    Ts = scenario.sample_time
    K = min(scenario.controller.K)

    def run(step):
        data, _ = simulate(with_step(scenario, step))
        return data, summarize(data, scenario.robot, scenario.controller.v_threshold, None, K)

    ref_data, ref_summary = run(REFERENCE_STEP)

    def sample(summary, key):
        return None if summary.get(key) is None else round(summary[key] / Ts)

    out = {"reference": {"detect_sample": sample(ref_summary, "t_detect"),
                         "switch_sample": sample(ref_summary, "t_switch")}}
    for step in steps:
        data, summary = run(step)
        out[step] = {
            "detect_sample": sample(summary, "t_detect"), "switch_sample": sample(summary, "t_switch"),
            "max_dq_rad": float(np.abs(np.asarray(data["state.q"]) - np.asarray(ref_data["state.q"])).max()),
            "report_lines_differing": [b for _, b in compare_summaries(ref_summary, summary)],
        }
    return out


def substep_accuracy(steps=CANDIDATES) -> dict:
    """Both measurements for the ``paper`` scenario and the campaign's stiffest obstacle."""
    paper = load_scenario("paper")
    stiff, obstacle = _stiff_scenario(paper)
    out = {"reference_step_s": REFERENCE_STEP, "stiffest_obstacle": obstacle}
    for label, scenario in (("paper", paper), ("stiffest", stiff)):
        data, _ = simulate(with_step(scenario, REFERENCE_STEP))
        out[label] = {"one_step": one_step_errors(scenario, data, steps), "closed_loop": closed_loop(scenario, steps)}
    return out


def _print(results: dict) -> None:
    print(f"reference substep {results['reference_step_s']:g} s; stiffest campaign obstacle "
          f"{results['stiffest_obstacle']}")
    for label in ("paper", "stiffest"):
        r = results[label]
        ref = r["closed_loop"]["reference"]
        print(f"\n{label}: reference detects at sample {ref['detect_sample']}, switches at {ref['switch_sample']}")
        print("| substep (s) | onset: Δq (rad) | onset: Δq̇ (rad/s) | impact: Δq (rad) | impact: Δq̇ (rad/s) "
              "| detect | switch | max Δq over the run (rad) | report lines differing |")
        print("|---|---|---|---|---|---|---|---|---|")
        for step in r["one_step"]:
            e, c = r["one_step"][step], r["closed_loop"][step]
            print(f"| {step:g} | {e['onset'][0]:.1e} | {e['onset'][1]:.1e} | {e['impact'][0]:.1e} | "
                  f"{e['impact'][1]:.1e} | {c['detect_sample']} | {c['switch_sample']} | {c['max_dq_rad']:.1e} | "
                  f"{len(c['report_lines_differing'])} |")
            for line in c["report_lines_differing"]:
                print(f"    differs: {line}")


def main(argv: list[str] | None = None) -> int:
    """``python -m cosim.bench.substep`` prints the tables; ``--compare BEFORE AFTER`` (two
    ``summary.json``) prints the report lines that differ and exits 1 if any does."""
    ap = argparse.ArgumentParser(prog="python -m cosim.bench.substep", description=__doc__.split("\n\n")[0])
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = ap.parse_args(argv)
    if not args.compare:
        _print(substep_accuracy())
        return 0
    before, after = (json.loads(p.read_text()) for p in args.compare)
    pairs = compare_summaries(before, after)
    for x, y in pairs:
        print(f"before: {x}\nafter:  {y}\n")
    print(f"{len(pairs)} report lines differ")
    return 1 if pairs else 0


if __name__ == "__main__":
    sys.exit(main())
