"""Benchmark of what a user waits for: ``cosim run`` from prompt to prompt, and a whole campaign.

Both are timed as the user runs them, as a subprocess of the installed ``cosim`` command (start-up,
simulation, summary, figures and report; or the Dask cluster, every run and the statistics):

* ``cosim run paper --stop-time 200``: the real-time factor is 200 s over the wall time (quick: 20 s), after
  a first short run that wrote the bytecode (as every run after a user's first);
* ``cosim campaign`` of the bundled ``example.toml`` (1008 runs of 2 s; quick: a copy with
  ``repeats = 1``, 63 runs) on 2 local workers, in runs per second.

Where the run's time goes is measured apart in another fresh interpreter (``python -m cosim.bench.user
STOP``, :func:`phases`): the imports, the run with its log and without, the summary, the figures
and the report, so that the prompt-to-prompt time without the log is known as well; the campaign's
own ``campaign.json`` gives the time of its runs alone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..campaign.table import TABLE

__all__ = ["bench_user"]

CAMPAIGN = Path(__file__).resolve().parent.parent / "campaigns" / "example.toml"


def phases(stop: float, out: Path) -> dict:
    """Wall times (s) of the parts of ``cosim run paper --stop-time STOP --out OUT``, run in this interpreter
    (call it first thing in a fresh one): ``imports``, ``run_log`` / ``run_no_log`` (the co-simulation with
    its MCAP log / without), ``summary``, ``figures`` and ``report``."""
    t0 = time.perf_counter()
    from ..figures import write_figures
    from ..master import simulate
    from ..mcap_log import RunLogWriter
    from ..reaction_measures import reaction_summary
    from ..report import render
    from ..run import scene_topics
    from ..scenario import load_scenario
    from ..summary import summarize

    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    times = {"imports": time.perf_counter() - t0}
    t = time.perf_counter()
    scenario = load_scenario("paper")
    simulate(scenario, stop_time=stop)
    times["run_no_log"] = time.perf_counter() - t
    t = time.perf_counter()
    writer = RunLogWriter(out / "run.mcap", {}, scenario.robot.n, extra=scene_topics(scenario))
    data, info = simulate(scenario, stop_time=stop, sink=writer.write)
    writer.close()
    times["run_log"] = time.perf_counter() - t
    t = time.perf_counter()
    summary = {**summarize(data, scenario.robot, scenario.controller.v_threshold, info.wall_time_s,
                           min(scenario.controller.K)), "reaction": reaction_summary(data, scenario)}
    times["summary"] = time.perf_counter() - t
    t = time.perf_counter()
    figures = write_figures(data, summary, scenario.robot, scenario.obstacles, out / "figures")
    times["figures"] = time.perf_counter() - t
    t = time.perf_counter()
    (out / "report.md").write_text(render(summary, scenario.name, [p.name for p in figures], []))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    times["report"] = time.perf_counter() - t
    return times


def _phases(stop: float, out: Path) -> dict:
    """:func:`phases` in a fresh interpreter, with the interpreter's own start (``python -c pass``) beside."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    python = time.perf_counter() - t0
    proc = subprocess.run([sys.executable, "-m", "cosim.bench.user", str(stop), str(out)], capture_output=True,
                          text=True, env=_user_env())
    if proc.returncode != 0:
        raise RuntimeError(f"cosim.bench.user {stop} failed: {proc.stderr.strip()[-1500:]}")
    times = json.loads(proc.stdout)
    times["python"] = python
    without_log = python + sum(v for k, v in times.items() if k not in ("python", "run_log"))
    return {**times, "without_log_s": without_log, "without_log_realtime_factor": stop / without_log}


def _user_env() -> dict:
    """This environment as a user's Python has it: writing bytecode (``PYTHONDONTWRITEBYTECODE`` unset; set, every
    command compiled the project's ~50 modules again, ~0.09 s of CPU before the run)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def _cosim(*args) -> float:
    """Wall time (s) of ``cosim ARGS`` in a fresh interpreter; RuntimeError with its output if it fails."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], capture_output=True, text=True,
                          env=_user_env())
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"cosim {' '.join(map(str, args))} failed: {proc.stderr.strip()[-1500:]}")
    return wall


def _runs(out: Path) -> int:
    """Rows of a campaign's run table (one per run)."""
    with (out / TABLE).open() as fh:
        return sum(1 for _ in fh) - 1


def bench_user(quick: bool) -> dict:
    stop = 20.0 if quick else 200.0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        _cosim("run", "paper", "--stop-time", 1, "--out", tmp / "first")  # a user's first run: bytecode written
        wall = _cosim("run", "paper", "--stop-time", stop, "--out", tmp / "run")
        campaign = CAMPAIGN
        if quick:
            campaign = tmp / "example-quick.toml"
            campaign.write_text(CAMPAIGN.read_text().replace("repeats = 16 ", "repeats = 1  ", 1))
        cwall = _cosim("campaign", campaign, "--workers", 2, "--out", tmp / "campaign")
        runs = _runs(tmp / "campaign")
        runs_s = json.loads((tmp / "campaign" / "campaign.json").read_text())["speed"]["wall_time_s"]
        parts = _phases(stop, tmp / "phases")
    return {"run": {"command": f"cosim run paper --stop-time {stop:g}", "simulated_s": stop, "wall_s": wall,
                    "realtime_factor": stop / wall, "phases": parts},
            "campaign": {"command": f"cosim campaign {CAMPAIGN.name} --workers 2", "runs": runs, "wall_s": cwall,
                         "runs_per_s": runs / cwall, "quick": quick, "runs_wall_s": runs_s,
                         "runs_phase_per_s": runs / runs_s}}


if __name__ == "__main__":
    print(json.dumps(phases(float(sys.argv[1]), Path(sys.argv[2]))))
