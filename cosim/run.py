"""One run into a folder: ``run.mcap``, ``summary.json``, ``figures/*.png`` and ``report.md``.

:func:`run_scenario` checks the folder is writable before simulating, streams the log
while the co-simulation runs, and writes the summary and report atomically (temporary
name, then rename). A run that fails or is interrupted still closes its MCAP file and
leaves a ``summary.json`` whose ``status`` says so, never a file that looks complete.
Before anything is written, :func:`check_plant` rejects a file that cannot be a plant
(not a zip, no modelDescription.xml, FMI 1.0, Model Exchange only, no binary for this
platform) and the controller library checks the scenario's controller parameters, each
with one line naming the problem.
:func:`report_from_log` rebuilds summary, figures and report from a log alone: the scenario
travels in the log's metadata.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import subprocess
import sys
import zipfile
from importlib import metadata as importlib_metadata
from pathlib import Path

from codegen.binding import Controller, ControllerError
from codegen.build import library_path
from symbolic.parameters import ArmParameters

from . import figure_processes, resources
from .defaults import LOG_ENCODING
from .engines import build_hint
from .master import SimulationError, default_plant, simulate
from .mcap_log import RunLogWriter, read_run
from .reaction_measures import reaction_summary
from .report import render
from .run_folder import FolderBusyError, clear, locked, require_empty
from .scenario import Scenario, ScenarioError, from_mapping
from .summary import phase_times, summarize

__all__ = ["OutputDirError", "PlantFileError", "RunWriteError", "check_plant", "check_resources", "report_from_log",
           "run_scenario", "versions", "write_atomic"]

ROOT = Path(__file__).resolve().parent.parent


class OutputDirError(OSError):
    """The output folder cannot be created or written."""


class PlantFileError(ValueError):
    """The plant file is not a Co-Simulation FMU of FMI 2.0 or 3.0 for this platform."""


class RunWriteError(RuntimeError):
    """Writing the run's outputs failed after the run started (e.g. the disk filled up)."""


def check_plant(path: Path) -> None:
    """Raise :class:`PlantFileError` (or ``FileNotFoundError``) unless ``path`` can be loaded as the plant.

    The required variables are checked when the FMU is bound (:mod:`cosim.master`).
    """
    from fmpy import platform, platform_tuple, supported_platforms

    from .plant.fmu import model_description

    path = Path(path)
    if not path.is_file():
        make = build_hint(path)
        raise FileNotFoundError(f"plant FMU {path} does not exist" + (f": run `{make}`" if make else ""))
    if not zipfile.is_zipfile(path):
        raise PlantFileError(f"plant {path} is not an FMU: not a zip archive")
    with zipfile.ZipFile(path) as zf:
        if "modelDescription.xml" not in zf.namelist():
            raise PlantFileError(f"plant {path} is not an FMU: it has no modelDescription.xml")
    try:
        md = model_description(path)
    except Exception as exc:  # fmpy raises bare Exceptions with multi-line validation reports
        detail = " ".join(str(exc).split())
        raise PlantFileError(f"plant FMU {path}: modelDescription.xml is not valid: {detail[:300]}") from None
    if md.fmiVersion not in ("2.0",) and not str(md.fmiVersion).startswith("3."):
        raise PlantFileError(f"plant FMU {path} is FMI {md.fmiVersion}: only FMI 2.0 and 3.0 are supported")
    if md.coSimulation is None:
        raise PlantFileError(f"plant FMU {path} is Model Exchange only: a Co-Simulation FMU is needed")
    platforms = supported_platforms(str(path))
    if not {platform, platform_tuple} & set(platforms):
        raise PlantFileError(f"plant FMU {path} has no binary for {platform_tuple} "
                             f"(it has: {', '.join(platforms) or 'none'})")


def _check_controller(scenario: Scenario) -> None:
    """The C library's own parameter rules, before any output is written."""
    try:
        Controller(scenario.controller)
    except ControllerError as exc:
        message = str(exc).split(": ", 2)[-1]
        raise ScenarioError("controller", f"is rejected by the controller library: {message}",
                            scenario.source) from None


def check_resources(scenario: Scenario, stop_time: float, out_dir: Path | None) -> resources.Needs:
    """Raise :class:`ScenarioError` (on ``stop_time``) if the run cannot fit in memory or on ``out_dir``'s disk.

    ``out_dir`` None checks the memory only.
    """
    need = resources.needs(stop_time, scenario.sample_time)
    memory = resources.available_memory()
    disk = resources.free_disk(out_dir) if out_dir is not None else None
    problems = []
    if need.memory > resources.MEMORY_SHARE * memory:
        problems.append(f"{resources.size(need.memory)} of memory ({resources.size(memory)} available)")
    if disk is not None and need.disk > disk:
        problems.append(f"{resources.size(need.disk)} of disk for run.mcap ({resources.size(disk)} free on "
                        f"{out_dir})")
    if problems:
        raise ScenarioError("stop_time", f"{stop_time:g} s at a sample time of {scenario.sample_time:g} s is "
                            f"{need.rows:.3g} rows, which need {' and '.join(problems)}: shorten the run",
                            scenario.source)
    return need


def _write_failed_summary(out_dir: Path, summary: dict) -> None:
    """``summary.json`` saying the run did not finish; nothing if even that cannot be written."""
    with contextlib.suppress(OSError):
        write_atomic(out_dir / "summary.json", json.dumps(summary) + "\n")


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise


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
        try:
            probe.write_bytes(b"x" * 65536)  # a full disk fails here, before any simulation
        finally:
            with contextlib.suppress(OSError):
                probe.unlink(missing_ok=True)
    except OSError as exc:
        raise OutputDirError(f"output folder {out_dir} is not writable: {exc.strerror or exc}") from None


def _finish(data, scenario: Scenario, out_dir: Path, wall: float | None, notes: list[str],
            status: dict | None = None, drawers=None) -> dict:
    """Summary, figures (by ``drawers``, a :class:`~cosim.figure_processes.FigureProcesses`, if given: they start
    with the part of the summary the figures read, and draw while the rest is computed) and report."""
    reaction = reaction_summary(data, scenario)
    if drawers is not None:
        drawers.start(data, {**phase_times(data), "reaction": reaction}, out_dir / "figures")
    summary = {"status": "ok", **(status or {}), "scenario": scenario.name,
               **summarize(data, scenario.robot, scenario.controller.v_threshold, wall, min(scenario.controller.K)),
               "reaction": reaction}
    if drawers is not None:
        figures = drawers.finish()
    else:
        from .figures import write_figures  # matplotlib: only once a run has data to draw

        figures = write_figures(data, summary, scenario.robot, scenario.obstacles, out_dir / "figures")
    write_atomic(out_dir / "report.md", render(summary, scenario.name, [p.name for p in figures], notes))
    write_atomic(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def scenario_metadata(scenario: Scenario, stop_time: float | None) -> dict[str, str]:
    """The log's ``scenario`` record: the scenario as run, so a ``--stop-time`` override is in it (and
    the file's own stop time beside it), and a report rebuilt from the log covers the same span."""
    raw = dict(scenario.raw)
    record = {"name": scenario.name, "source": scenario.source}
    if stop_time is not None and stop_time != scenario.stop_time:
        raw["stop_time"] = stop_time
        record["stop_time_in_file"] = repr(scenario.stop_time)
    record["stop_time"] = repr(float(raw["stop_time"]))
    record["json"] = json.dumps(raw)
    return record


def scene_topics(scenario: Scenario) -> list:
    """The 3D topics of a run (Foxglove's own schemas): the arm, obstacles and contact forces, drawn in the
    plane of a planar arm (:mod:`cosim.foxglove_scene`) or in space (:mod:`cosim.foxglove_spatial`)."""
    if isinstance(scenario.robot, ArmParameters):
        from .foxglove_scene import SceneTopics

        return [SceneTopics(scenario.robot, scenario.obstacles, scenario.sample_time)]
    from .foxglove_spatial import SpatialSceneTopics  # SciPy's rotations: spatial arms only

    points = scenario.controller.to_struct().contact_point
    return [SpatialSceneTopics(scenario.robot, scenario.obstacles, scenario.sample_time, list(points))]


def run_scenario(scenario: Scenario, out_dir: Path, plant: Path | None = None, stop_time: float | None = None,
                 progress=None, live=None, overwrite: bool = False, log_encoding: str = LOG_ENCODING) -> dict:
    """Simulate ``scenario`` and write all run outputs into ``out_dir``; return the summary.

    ``out_dir`` is locked for the run and must be empty (or not exist): a folder holding
    files is refused, unless ``overwrite``, which first removes them, so that a folder never
    holds parts of two runs. ``log_encoding`` is that of the log's topics (``cdr`` or ``json``). ``live``
    (a :class:`cosim.live.LiveView`) also serves the messages over Foxglove's WebSocket protocol, paced to
    the wall clock.

    Raises
    ------
    PlantFileError, ScenarioError, OutputDirError, FolderBusyError, FolderNotEmptyError
        Before anything is written: the plant file, the controller parameters, the memory or
        disk the run needs, or ``out_dir`` (unwritable, in use by another process, not empty).
    SimulationError
        When the run fails; ``run.mcap`` is closed and ``summary.json`` has ``status: failed``.
    RunWriteError
        When writing the outputs fails during the run (disk full); what could be written is closed.
    """
    out_dir = Path(out_dir)
    Ts = scenario.sample_time
    if stop_time is not None and not (math.isfinite(stop_time) and stop_time >= Ts):
        raise ScenarioError("stop_time", f"override must be finite and >= controller.sample_time ({Ts} s), "
                            f"got {stop_time}", scenario.source)
    plant = Path(plant) if plant else default_plant(robot=scenario.robot.name, engine=scenario.engine)
    check_plant(plant)
    _check_controller(scenario)
    stop = scenario.stop_time if stop_time is None else stop_time
    check_resources(scenario, stop, None)  # memory: before the folder is touched
    with _locked_output(out_dir):
        if not overwrite:
            require_empty(out_dir, "files of an earlier run", "choose a new --out, or pass --overwrite to replace them")
        check_resources(scenario, stop, out_dir)  # disk: once the folder is known to be writable
        try:
            clear(out_dir)
        except OSError as exc:
            raise OutputDirError(f"output folder {out_dir}: its old files cannot be removed: "
                                 f"{exc.strerror or exc}") from None
        with figure_processes.started(scenario, stop) as drawers:  # they get ready while the run simulates
            return _run(scenario, out_dir, plant, stop_time, progress, live, log_encoding, drawers)


@contextlib.contextmanager
def _locked_output(out_dir: Path):
    """:func:`~cosim.run_folder.locked`, with a folder that cannot be created as :class:`OutputDirError`."""
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(locked(out_dir))
        except FolderBusyError:
            raise
        except OSError as exc:
            raise OutputDirError(f"output folder {out_dir} is not writable: {exc.strerror or exc}") from None
        yield out_dir


def _run(scenario: Scenario, out_dir: Path, plant: Path, stop_time: float | None, progress, live,
         log_encoding: str, drawers=None) -> dict:
    _prepare(out_dir)
    meta = {"scenario": scenario_metadata(scenario, stop_time), "versions": versions(plant)}
    writer = RunLogWriter(out_dir / "run.mcap", meta, scenario.robot.n, extra=scene_topics(scenario),
                          live=live, encoding=log_encoding)
    status = {"status": "failed"}
    try:
        data, info = simulate(scenario, plant, stop_time, sink=lambda d, rows: writer.write(d, rows),
                              progress=progress, zeros=drawers.zeros if drawers is not None else None)
        status = {"status": "ok"}
    except SimulationError as exc:
        status = {"status": "failed", "error": str(exc), "time": exc.time}
        _write_failed_summary(out_dir, {**status, "rows_logged": writer.rows_written})
        raise
    except KeyboardInterrupt:
        status = {"status": "interrupted"}
        _write_failed_summary(out_dir, {**status, "rows_logged": writer.rows_written})
        raise
    except OSError as exc:  # the log's disk filled up, or its folder went away
        t = writer.rows_written * scenario.sample_time
        message = f"writing {out_dir / 'run.mcap'} failed at t = {t:.3f} s: {exc.strerror or exc}"
        status = {"status": "failed", "error": message, "time": t}
        _write_failed_summary(out_dir, {**status, "rows_logged": writer.rows_written})
        raise RunWriteError(message) from None
    finally:
        try:
            writer.add_metadata("run", status)  # how the run ended travels with the log
            writer.close()
        except OSError as exc:
            if status["status"] == "ok":  # the run itself worked: its log did not
                raise RunWriteError(f"closing {out_dir / 'run.mcap'} failed: {exc.strerror or exc}") from None
    notes = []
    if info.missing_outputs:
        notes.append(f"the plant FMU lacks {', '.join(info.missing_outputs)}; those columns are zero")
    if info.degenerate_steps:
        notes.append(f"{info.degenerate_steps} hybrid steps had ||r|| ~ 0 and held position")
    try:
        return _finish(data, scenario, out_dir, info.wall_time_s, notes, drawers=drawers)
    except OSError as exc:
        message = f"writing the figures and report into {out_dir} failed: {exc.strerror or exc}"
        _write_failed_summary(out_dir, {"status": "failed", "error": message})
        raise RunWriteError(message) from None


def _log_status(meta: dict, log: Path) -> dict:
    """How the logged run ended: ``ok``, ``failed`` / ``interrupted`` (with the error), or ``truncated``.

    A log without the final ``run`` record was cut (its writer was killed); a log written
    before the record carried the error gets it from the ``summary.json`` beside it.
    """
    run = meta.get("run")
    if run is None:
        return {"status": "truncated", "error": "the log has no end record: its writer was killed or the "
                "file was cut; figures cover the rows it holds"}
    status = {"status": run.get("status", "unknown")}
    if "error" in run:
        status["error"] = run["error"]
    if "time" in run:
        with contextlib.suppress(ValueError):
            status["time"] = float(run["time"])
    if status["status"] != "ok" and "error" not in status:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            old = json.loads((log.parent / "summary.json").read_text())
            status.update({k: old[k] for k in ("error", "time") if k in old})
    return status


def _report_folder(log: Path, out_dir: Path | None) -> tuple[Path, bool]:
    """The folder a report goes into, and whether it is the log's own folder."""
    if out_dir is None:
        return log.parent, True
    out_dir = Path(out_dir)
    return out_dir, out_dir.exists() and out_dir.resolve() == log.parent.resolve()


def report_from_log(log: Path, out_dir: Path | None = None) -> dict:
    """Rebuild ``summary.json``, figures and ``report.md`` from ``run.mcap`` alone.

    The summary keeps the run's end: a log of a failed, interrupted or killed run gives a
    summary whose ``status`` says so (with the error), never ``ok``. ``out_dir`` is the
    log's folder (default) or an empty folder: a folder holding another run's files is
    refused, so that no folder holds parts of two runs.
    """
    log = Path(log)
    try:
        data, meta = read_run(log)
    except Exception as exc:  # the mcap reader raises struct/MCAP errors on a file that is not one
        raise ValueError(f"{log}: not a readable run log ({type(exc).__name__}: {exc})") from None
    if "scenario" not in meta or "json" not in meta["scenario"]:
        raise ValueError(f"{log}: no scenario metadata (not written by cosim run?)")
    if data.rows == 0:
        raise ValueError(f"{log}: the log holds no complete block of rows (the run stopped before the first flush)")
    origin = meta["scenario"].get("source", "?")
    try:
        mapping = json.loads(meta["scenario"]["json"])
    except json.JSONDecodeError as exc:
        raise ValueError(f"{log}: the scenario in its metadata is not valid JSON ({exc})") from None
    if not isinstance(mapping, dict):
        raise ValueError(f"{log}: the scenario in its metadata is not a table")
    scenario = from_mapping(mapping, f"{log} (scenario from {origin})")
    out_dir, own = _report_folder(log, out_dir)
    status = _log_status(meta, log)
    with _locked_output(out_dir):
        if not own:
            require_empty(out_dir, "files of another run", "a report goes into the log's own folder or an empty one")
        _prepare(out_dir)
        notes = [f"rebuilt from {log.name} alone; wall time unknown"]
        if status["status"] != "ok":
            notes.append(f"the run did not finish ({status['status']}: {status.get('error', 'no error recorded')}); "
                         "figures and values cover what the log holds")
        return _finish(data, scenario, out_dir, None, notes, status)
