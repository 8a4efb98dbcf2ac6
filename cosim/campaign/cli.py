"""``cosim campaign``: load, expand and run a campaign on Dask, then write its report.

The output folder (default ``runs/<name>-campaign/``) gets ``runs.csv`` and
``summaries.jsonl`` as runs finish, then ``campaign.json`` (statistics and speed), the
PNGs and ``campaign.md``. A malformed campaign file raises
:class:`~cosim.scenario.ScenarioError` (exit 2, one line naming the key and the file).
"""

from __future__ import annotations

import json
from pathlib import Path

from codegen.binding import load_library

from ..master import default_plant
from ..run import write_atomic
from .analysis import analyze, thresholds
from .campaign_file import MISMATCH, Campaign, load_campaign
from .driver import CampaignRun, dask_client, run_campaign
from .plots import write_plots
from .report import campaign_markdown
from .sampling import expand
from .worker import CONTACT_WINDOW

__all__ = ["reference_values", "run_campaign_command", "write_report"]


def reference_values(campaign: Campaign) -> dict:
    """The base scenario's value of each grid parameter (``mismatch``: 0 %)."""
    out = {}
    for key in campaign.grid:
        node = campaign.base
        for part in key.split(".") if key != MISMATCH else ():
            node = node.get(part, {}) if isinstance(node, dict) else {}
        out[key] = 0 if key == MISMATCH else node
    return {k: v for k, v in out.items() if v != {}}


def write_report(campaign: Campaign, run: CampaignRun, out: Path) -> dict:
    """Statistics, figures and ``campaign.md`` of a finished campaign into ``out``; returns the statistics."""
    params = [*campaign.grid, *(k for k, d in campaign.random.items() if "choice" in d)]
    stats = analyze(run.rows, thresholds(campaign.thresholds), float(campaign.base["controller"]["threshold"]),
                    campaign.group, params, CONTACT_WINDOW, reference_values(campaign))
    speed = {"new": run.new, "wall_time_s": run.wall_time_s, "workers": run.workers, "throughput": run.throughput,
             "stop_time": float(campaign.base["stop_time"])}
    write_atomic(out / "campaign.json", json.dumps({"campaign": campaign.name, "speed": speed, **stats}, indent=1))
    figures = write_plots(stats, out)
    write_atomic(out / "campaign.md", campaign_markdown(campaign.name, campaign.description, stats, speed, figures))
    return stats


def run_campaign_command(args) -> int:
    """Run ``args.campaign`` (with ``workers``, ``scheduler``, ``out``, ``resume``); exit code."""
    campaign = load_campaign(args.campaign)
    specs = expand(campaign)
    out = Path(args.out) if args.out else Path("runs") / f"{campaign.name}-campaign"
    if not args.scheduler:  # a remote cluster's workers use their own builds
        load_library()
        if not default_plant().is_file():
            raise FileNotFoundError(f"plant FMU {default_plant()} not built: run `make fmu`")
    with dask_client(args.workers, args.scheduler) as client:
        run = run_campaign(specs, out, client, args.resume, label=campaign.name)
    stats = write_report(campaign, run, out)
    op = stats["operating_point"]
    rate = "" if run.throughput is None else f" ({run.throughput:.1f} runs/s on {run.workers} workers)"
    acc = stats["isolation_accuracy"]
    print(f"wrote {out}/runs.csv, campaign.md, campaign.json and figures: {run.new} new runs in "
          f"{run.wall_time_s:.1f} s{rate}, {len(specs) - run.new} resumed, {len(stats['failed'])} failed")
    print(f"at θ = {stats['operating_threshold']:g} N·m: detection {op['detected']}/{op['contact_runs']}, "
          f"false alarms {op['false_alarms']}/{op['free_runs']}, isolation accuracy "
          f"{'—' if acc is None else f'{100 * acc:.1f} %'}")
    return 0
