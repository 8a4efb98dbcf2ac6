"""``cosim campaign``: load, expand and run a campaign on Dask, then write its report.

The output folder (default ``runs/<name>-campaign/``) gets ``runs.csv`` and
``summaries.jsonl`` as runs finish, then ``campaign.json`` (statistics and speed), the
PNGs and ``campaign.md``. A malformed campaign file raises
:class:`~cosim.scenario.ScenarioError` (exit 2, one line naming the key and the file).
The folder is locked for the campaign (a second one on it is refused) and keeps the
campaign's key (:mod:`.keys`): ``--resume`` of a campaign whose base scenario, robot file,
distributions or builds changed is refused, naming the key. More local workers than cores
are capped to the cores (each run is single-threaded: more only compete), and Dask's own
log lines, tracebacks included, show only with ``--debug``.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path

from codegen.binding import load_library
from codegen.robot_file import DEFAULT_ROBOT, load_robot, robot_path

from .. import resources
from ..defaults import CONNECT_TIMEOUT, default
from ..engines import build_hint
from ..identify.cache import distinct_identifications, identified_mapping
from ..master import default_plant
from ..run import write_atomic
from ..run_folder import locked
from ..scenario import ScenarioError
from .analysis import analyze, thresholds
from .campaign_file import DETECTOR, DETECTORS, MISMATCH, Campaign, load_campaign
from .driver import CampaignRun, dask_client, on_workers, run_campaign
from .keys import KEY_FILE, campaign_key, changed_keys
from .plots import write_plots
from .reactions import plot_reactions, reaction_markdown, reaction_stats, read_reactions
from .report import campaign_markdown
from .sampling import expand
from .scorecard import scorecard
from .table import TABLE, TableError, foreign_rows, read_rows
from .worker import CONTACT_WINDOW

#: A campaign of at least this many runs says so on stderr while it is expanded.
ANNOUNCE_RUNS = 1000

__all__ = ["check_key", "reference_values", "run_campaign_command", "write_report"]


def reference_values(campaign: Campaign) -> dict:
    """The base scenario's value of each grid parameter (``mismatch``: 0 %)."""
    out = {}
    for key in campaign.grid:
        node = campaign.base
        for part in key.split(".") if key not in (MISMATCH, DETECTOR) else ():
            node = node.get(part, {}) if isinstance(node, dict) else {}
        out[key] = {MISMATCH: 0, DETECTOR: DETECTORS[0]}.get(key, node)
    return {k: v for k, v in out.items() if v != {}}


def write_report(campaign: Campaign, run: CampaignRun, out: Path, draw=None) -> dict:
    """Statistics, figures and ``campaign.md`` of a finished campaign into ``out``; returns the statistics.

    ``draw`` draws the figures (:func:`~cosim.campaign.plots.write_plots`; default: here, one by one)."""
    params = [*campaign.grid, *(k for k, d in campaign.random.items() if "choice" in d)]
    stats = analyze(run.rows, thresholds(campaign.thresholds), float(campaign.base["controller"]["threshold"]),
                    campaign.group, params, CONTACT_WINDOW, reference_values(campaign),
                    n_links=load_robot(robot_path(campaign.base.get("robot", DEFAULT_ROBOT))).n)
    speed = {"new": run.new, "wall_time_s": run.wall_time_s, "workers": run.workers, "throughput": run.throughput,
             "stop_time": float(campaign.base["stop_time"])}
    stats["reactions"] = reaction_stats(run.rows, read_reactions(out))
    if campaign.group is not None:
        stats["scorecard"] = {"group": campaign.group, "targets": campaign.targets, "window": CONTACT_WINDOW,
                              "levels": scorecard(run.rows, campaign.group, CONTACT_WINDOW)}
    write_atomic(out / "campaign.json", json.dumps({"campaign": campaign.name, "speed": speed, **stats}, indent=1))
    figures = write_plots(stats, out, draw)
    text = campaign_markdown(campaign.name, campaign.description, stats, speed, figures)
    if stats["reactions"]:
        figure = plot_reactions(stats["reactions"], out / "reactions.png")
        text += "\n".join(reaction_markdown(stats["reactions"], figure))
    write_atomic(out / "campaign.md", text)
    return stats


def _expand(campaign: Campaign) -> list:
    """:func:`expand` with a line and, on a terminal, a progress bar for a large campaign."""
    from tqdm import tqdm

    if campaign.size >= ANNOUNCE_RUNS:
        print(f"cosim: expanding and checking the {campaign.size:,} runs of {campaign.name} ...", file=sys.stderr)
    with tqdm(total=campaign.size, unit="run", desc="expanding", disable=None, leave=False) as bar:
        return expand(campaign, progress=bar.update)


def _workers(asked: int) -> int:
    """Local workers: at most one per core this process may use, with a warning when capped."""
    cores = len(os.sched_getaffinity(0))
    if asked > cores:
        print(f"cosim: warning: --workers {asked} is more than the {cores} cores: using {cores} (each run is "
              "single-threaded; more workers only compete for the cores)", file=sys.stderr)
        return cores
    return asked


def _check_memory(campaign: Campaign, specs: list, workers: int) -> None:
    """Refuse a campaign whose longest runs, ``workers`` at a time, would not fit in memory."""
    longest = max(specs, key=lambda s: s.scenario["stop_time"] / s.scenario["controller"]["sample_time"])
    stop, Ts = float(longest.scenario["stop_time"]), float(longest.scenario["controller"]["sample_time"])
    need, memory = resources.needs(stop, Ts), resources.available_memory()
    if workers * need.memory > resources.MEMORY_SHARE * memory:
        raise ScenarioError("stop_time", f"{stop:g} s at a sample time of {Ts:g} s is {need.rows:.3g} rows per run, "
                            f"so {workers} concurrent runs need {resources.size(workers * need.memory)} of memory "
                            f"({resources.size(memory)} available): shorten the runs or use fewer workers",
                            campaign.source)


def check_key(out: Path, key: dict, resume: bool, run_ids: set[str]) -> None:
    """Refuse to start in ``out`` unless it is new, or ``resume`` and its campaign matches.

    Parameters
    ----------
    key : dict
        :func:`~cosim.campaign.keys.campaign_key` of the campaign.
    run_ids : set of str
        Ids of the campaign's runs.

    Raises
    ------
    TableError
        A table exists without ``resume``; a row of it is corrupt; the stored key differs
        (the message names the changed keys, with their old and new values); or the table
        holds runs that are not runs of this campaign.
    """
    table = out / TABLE
    if table.exists() and not resume:
        raise TableError(f"{table} exists: pass --resume to continue that campaign, or another --out")
    rows = read_rows(table) if resume and table.exists() else []  # checked before a cluster starts
    stored = out / KEY_FILE
    if resume and stored.exists():
        _compare_key(out, stored, key)
    foreign_rows(table, rows, run_ids)


def _compare_key(out: Path, stored: Path, key: dict) -> None:
    try:
        old = json.loads(stored.read_text())
    except (OSError, ValueError) as exc:
        raise TableError(f"{stored}: cannot be read ({exc}): start the campaign in another --out") from None
    changed = changed_keys(old, json.loads(json.dumps(key)))
    if changed:
        first = "; ".join(f"{k}: {a} -> {b}" for k, a, b in changed[:3])
        more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
        raise TableError(f"--resume refused: the campaign in {out} was run with other settings: {first}{more}; "
                         "its results cannot be mixed with these: start it in another --out")


def _robots(specs) -> list[str]:
    """Names of the robots the runs of ``specs`` use, whose builds the local workers load."""
    files = {s.scenario.get("robot", DEFAULT_ROBOT) for s in specs}
    return sorted({load_robot(robot_path(f)).name for f in files})


def _plants(specs) -> list[tuple[str, str]]:
    """(robot name, plant engine) of the runs of ``specs``: the plant FMUs the local workers load."""
    pairs = {(s.scenario.get("robot", DEFAULT_ROBOT), default(s.scenario, "plant.engine")) for s in specs}
    return sorted({(load_robot(robot_path(f)).name, engine) for f, engine in pairs})


def run_campaign_command(args) -> int:
    """Run ``args.campaign`` (with ``workers``, ``scheduler``, ``out``, ``resume``); exit code."""
    campaign = load_campaign(args.campaign)
    specs = _expand(campaign)
    out = Path(args.out) if args.out else Path("runs") / f"{campaign.name}-campaign"
    workers = args.workers
    if not args.scheduler:  # a remote cluster's workers use their own builds
        for name in _robots(specs):
            load_library(robot=name)
        for name, engine in _plants(specs):
            plant = default_plant(robot=name, engine=engine)
            if not plant.is_file():
                raise FileNotFoundError(f"plant FMU {plant} not built: run `{build_hint(plant)}`")
        if workers < 1:
            raise ValueError(f"--workers must be >= 1, got {workers}")
        workers = _workers(workers)
        _check_memory(campaign, specs, min(workers, len(specs)))
    if not getattr(args, "debug", False):
        _quiet_dask()
    key = campaign_key(campaign)
    with locked(out, "campaign folder"):
        check_key(out, key, args.resume, {s.run_id for s in specs})
        write_atomic(out / KEY_FILE, json.dumps(key, indent=1, sort_keys=True) + "\n")
        with dask_client(workers, args.scheduler, getattr(args, "connect_timeout", CONNECT_TIMEOUT)) as client:
            # every distinct plant that needs one is identified first, once, on the workers
            client.gather(client.map(identified_mapping, distinct_identifications([s.scenario for s in specs]),
                                     source=campaign.source))
            run = run_campaign(specs, out, client, args.resume, label=campaign.name)
            # the local workers draw the figures (a remote cluster's would write them on their own machines)
            stats = write_report(campaign, run, out, None if args.scheduler else on_workers(client))
    op = stats["operating_point"]
    rate = "" if run.throughput is None else f" ({run.throughput:.1f} runs/s on {run.workers} workers)"
    acc = stats["isolation_accuracy"]
    print(f"wrote {out}/runs.csv, campaign.md, campaign.json and figures: {run.new} new runs in "
          f"{run.wall_time_s:.1f} s{rate}, {len(specs) - run.new} resumed, {len(stats['failed'])} failed")
    print(f"at θ = {stats['operating_threshold']:g} N·m: detection {op['detected']}/{op['contact_runs']}, "
          f"false alarms {op['false_alarms']}/{op['free_runs']}, isolation accuracy "
          f"{'—' if acc is None else f'{100 * acc:.1f} %'}")
    return 0


def _quiet_dask() -> None:
    """Dask's log lines (worker restarts, failed tasks with tracebacks) off here and in its worker processes.

    Each failed run is recorded in the table with its error; the log would repeat it with a
    traceback. Worker processes read the setting from the environment when they start.
    """
    os.environ["DASK_LOGGING__DISTRIBUTED"] = "critical"
    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
