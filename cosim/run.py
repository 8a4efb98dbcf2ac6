"""One run into a folder: ``run.mcap``, ``summary.json``, ``figures/*.png`` and ``report.md``.

:func:`run_scenario` checks the folder is writable before simulating, streams the log
while the co-simulation runs, and writes the summary and report atomically (temporary
name, then rename). A run that fails or is interrupted still closes its MCAP file and
leaves a ``summary.json`` whose ``status`` says so, never a file that looks complete.
:func:`report_from_log` rebuilds summary, figures and report from a log alone: the scenario
travels in the log's metadata.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from importlib import metadata as importlib_metadata
from pathlib import Path

from codegen.build import library_path

from .figures import write_figures
from .master import SimulationError, default_plant, simulate
from .mcap_log import RunLogWriter, read_run
from .report import render
from .scenario import Scenario, from_mapping
from .summary import summarize

__all__ = ["OutputDirError", "report_from_log", "run_scenario", "versions", "write_atomic"]

ROOT = Path(__file__).resolve().parent.parent


class OutputDirError(OSError):
    """The output folder cannot be created or written."""


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _sha256(path: Path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    except OSError:
        return "missing"


def versions(plant: Path) -> dict[str, str]:
    """Versions of everything that shaped a run (packages, git commit, binaries' hashes)."""
    out = {}
    for pkg in ("sensorless", "casadi", "fmpy", "mcap", "numpy"):
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    try:
        out["git_commit"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                                           text=True, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = "unknown"
    out["controller_library_sha256"] = _sha256(library_path())
    out["plant_fmu_sha256"] = _sha256(plant)
    out["python"] = sys.version.split()[0]
    return out


def _prepare(out_dir: Path) -> None:
    try:
        (out_dir / "figures").mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".write-test"
        probe.write_bytes(b"x" * 65536)  # a full disk fails here, before any simulation
        probe.unlink()
    except OSError as exc:
        raise OutputDirError(f"output folder {out_dir} is not writable: {exc.strerror or exc}") from None


def _finish(data, scenario: Scenario, out_dir: Path, wall: float | None, notes: list[str]) -> dict:
    summary = {"status": "ok", "scenario": scenario.name,
               **summarize(data, scenario.robot, scenario.controller.v_threshold, wall, min(scenario.controller.K))}
    figures = write_figures(data, summary, scenario.robot, scenario.obstacles, out_dir / "figures")
    write_atomic(out_dir / "report.md", render(summary, scenario.name, [p.name for p in figures], notes))
    write_atomic(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def run_scenario(scenario: Scenario, out_dir: Path, plant: Path | None = None, stop_time: float | None = None,
                 progress=None) -> dict:
    """Simulate ``scenario`` and write all run outputs into ``out_dir``; return the summary.

    Raises
    ------
    OutputDirError
        Before simulating, when ``out_dir`` is not writable.
    SimulationError
        When the run fails; ``run.mcap`` is closed and ``summary.json`` has ``status: failed``.
    """
    out_dir = Path(out_dir)
    _prepare(out_dir)
    plant = Path(plant) if plant else default_plant()
    meta = {"scenario": {"name": scenario.name, "source": scenario.source, "json": json.dumps(scenario.raw)},
            "versions": versions(plant)}
    writer = RunLogWriter(out_dir / "run.mcap", meta)
    status = "failed"
    try:
        data, info = simulate(scenario, plant, stop_time, sink=lambda d, rows: writer.write(d, rows),
                              progress=progress)
        status = "ok"
    except SimulationError as exc:
        write_atomic(out_dir / "summary.json", json.dumps(
            {"status": "failed", "error": str(exc), "time": exc.time, "rows_logged": writer.rows_written}) + "\n")
        raise
    except KeyboardInterrupt:
        status = "interrupted"
        write_atomic(out_dir / "summary.json", json.dumps(
            {"status": "interrupted", "rows_logged": writer.rows_written}) + "\n")
        raise
    finally:
        writer.add_metadata("run", {"status": status})
        writer.close()
    notes = []
    if info.missing_outputs:
        notes.append(f"the plant FMU lacks {', '.join(info.missing_outputs)}; those columns are zero")
    if info.degenerate_steps:
        notes.append(f"{info.degenerate_steps} hybrid steps had ||r|| ~ 0 and held position")
    return _finish(data, scenario, out_dir, info.wall_time_s, notes)


def report_from_log(log: Path, out_dir: Path | None = None) -> dict:
    """Rebuild ``summary.json``, figures and ``report.md`` from ``run.mcap`` alone."""
    log = Path(log)
    data, meta = read_run(log)
    if "scenario" not in meta or "json" not in meta["scenario"]:
        raise ValueError(f"{log}: no scenario metadata (not written by cosim run?)")
    scenario = from_mapping(json.loads(meta["scenario"]["json"]), meta["scenario"].get("source"))
    out_dir = Path(out_dir) if out_dir else log.parent
    _prepare(out_dir)
    notes = [f"rebuilt from {log.name} alone; wall time unknown"]
    if meta.get("run", {}).get("status") != "ok":
        notes.append("the log is incomplete (the run did not finish); figures cover what it holds")
    return _finish(data, scenario, out_dir, None, notes)
