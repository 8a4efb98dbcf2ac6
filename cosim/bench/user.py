"""Benchmark of what a user waits for: ``cosim run`` from prompt to prompt, and a whole campaign.

Both are timed as the user runs them, as a subprocess of the installed ``cosim`` command (start-up,
simulation, summary, figures and report; or the Dask cluster, every run and the statistics):

* ``cosim run paper --stop-time 200``: the real-time factor is 200 s over the wall time (quick: 20 s);
* ``cosim campaign`` of the bundled ``example.toml`` (1008 runs of 2 s; quick: a copy with
  ``repeats = 1``, 63 runs) on 2 local workers, in runs per second.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..campaign.table import TABLE

__all__ = ["bench_user"]

CAMPAIGN = Path(__file__).resolve().parent.parent / "campaigns" / "example.toml"


def _cosim(*args) -> float:
    """Wall time (s) of ``cosim ARGS`` in a fresh interpreter; RuntimeError with its output if it fails."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], capture_output=True, text=True)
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
        wall = _cosim("run", "paper", "--stop-time", stop, "--out", tmp / "run")
        campaign = CAMPAIGN
        if quick:
            campaign = tmp / "example-quick.toml"
            campaign.write_text(CAMPAIGN.read_text().replace("repeats = 16 ", "repeats = 1  ", 1))
        cwall = _cosim("campaign", campaign, "--workers", 2, "--out", tmp / "campaign")
        runs = _runs(tmp / "campaign")
    return {"run": {"command": f"cosim run paper --stop-time {stop:g}", "simulated_s": stop, "wall_s": wall,
                    "realtime_factor": stop / wall},
            "campaign": {"command": f"cosim campaign {CAMPAIGN.name} --workers 2", "runs": runs, "wall_s": cwall,
                         "runs_per_s": runs / cwall, "quick": quick}}
