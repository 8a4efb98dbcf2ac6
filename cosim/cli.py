"""The ``cosim`` command: run, report, recover, analyze, identify, campaign, bench.

Exit codes: 0 success, 1 runtime failure (the simulation diverged, the disk filled up
mid-run), 2 bad usage or input (a scenario key, a plant FMU that breaks the naming
contract, an output folder that cannot be written, is in use by another cosim process or
holds files of another run, a run too long for memory or disk, a library or FMU not built yet: the
message says which `make` target builds it), 130 interrupted. Errors are one line on stderr;
``--debug`` adds the traceback.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time
import traceback
from pathlib import Path

from .defaults import CONNECT_TIMEOUT, LOG_ENCODING, LOG_ENCODINGS

__all__ = ["build_parser", "main"]

EPILOG = """examples:
  cosim run paper                         the paper's Sect. V experiment into runs/paper-<time>/
  cosim run paper --stop-time 10 --out /tmp/p
  cosim run paper --live                  watch it in Foxglove (ws://localhost:8765) while it runs
  cosim run my.toml --plant other/Plant.fmu   any FMI 2.0/3.0 plant with tau[i] in, q_meas[i] out
  cosim report runs/paper-20261213-101500/run.mcap
  cosim recover runs/paper-20261213-101500/run.mcap   a killed run's log, with index and footer again
  cosim analyze paper --out /tmp/analysis
  cosim identify paper --out /tmp/id     identify the plant; then controller.robot = "/tmp/id/identified.toml"
  cosim campaign cosim/campaigns/example.toml --workers 2
  cosim bench --quick
"""


#: Characters of an error line; what input repeats in a message (a huge array, a whole file) is cut.
MAX_MESSAGE = 600


class UsageError(ValueError):
    """Bad input: exit code 2."""


def _progress(total: float, label: str):
    """A tqdm bar on a terminal, nothing otherwise."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    tqdm.monitor_interval = 0  # no monitor thread: with it alive no figure process is forked, no fast exit
    bar = tqdm(total=round(total, 3), unit="s sim", desc=label, leave=False,
               bar_format="{desc} {bar} {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")

    def update(t):
        bar.n = min(round(t, 3), bar.total)
        bar.refresh()

    return update, bar.close


def cmd_run(args) -> int:
    from .run import run_scenario
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if args.plant and not Path(args.plant).is_file():
        raise UsageError(f"--plant {args.plant}: no such file")
    live = _live_view(args.live)
    update, close = _progress(args.stop_time or scenario.stop_time, scenario.name)
    try:
        summary = run_scenario(scenario, out, args.plant, args.stop_time, progress=update, live=live,
                               overwrite=args.overwrite, log_encoding=args.log_encoding)
    finally:
        close()
        if live is not None:
            live.close()
    _print_summary(summary, f"wrote {out}/run.mcap, summary.json, report.md, figures/")
    return 0


def _live_view(port: int | None):
    """The WebSocket server of ``--live [PORT]`` (None without it)."""
    if port is None:
        return None
    from .live import LiveView

    try:
        live = LiveView(port)
    except Exception as exc:  # the SDK raises its own error for a port in use
        raise UsageError(f"--live {port}: cannot serve on 127.0.0.1:{port}: {exc}") from None
    print(f"serving the run live on ws://127.0.0.1:{live.port} (Foxglove: Open connection, Foxglove WebSocket), "
          "paced to real time", file=sys.stderr, flush=True)
    return live


def _print_summary(summary: dict, wrote: str) -> None:
    def f(v, unit="s"):
        return "—" if v is None else f"{v:.3f} {unit}"

    h = summary.get("hybrid") or {}
    print(wrote)
    if summary.get("status", "ok") != "ok":
        print(f"the run did not finish ({summary['status']}: {summary.get('error', 'no error recorded')}); "
              f"these values cover the {summary.get('simulated_time_s', 0):.3f} s its log holds")
    print(f"first contact {f(summary['t_first_contact'])}, detected {f(summary['t_detect'])} "
          f"(link {summary['isolated_link']}), switch {f(summary['t_switch'])}, false alarms {summary['false_alarms']}")
    if h:
        print(f"hybrid: f mean {h['f_mean']:.4f} N m, s rms error {h['s_rms_error']:.4f} rad/s, "
              f"contact lost {100 * h['contact_lost_fraction']:.1f} %")
    if summary.get("realtime_factor"):
        print(f"{summary['realtime_factor']:.0f}x real time")


def cmd_report(args) -> int:
    from .run import report_from_log

    if not Path(args.log).is_file():
        raise UsageError(f"{args.log}: no such file")
    out = Path(args.out) if args.out else Path(args.log).parent
    summary = report_from_log(Path(args.log), Path(args.out) if args.out else None)
    _print_summary(summary, f"wrote {out}/summary.json, report.md, figures/ from {args.log}")
    return 0


def cmd_recover(args) -> int:
    from .mcap_recover import recover

    if not Path(args.log).is_file():
        raise UsageError(f"{args.log}: no such file")
    result = recover(Path(args.log), Path(args.out) if args.out else None)
    if not result.needed:
        print(f"{args.log} is complete (it has its summary and footer): nothing to recover")
    else:
        print(f"recovered {result.messages} messages (t = {result.first_s:.3f} to {result.last_s:.3f} s) and "
              f"metadata {', '.join(result.metadata) or 'none'} into {result.path}")
    return 0


def cmd_analyze(args) -> int:
    from .analysis import run_analysis
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-analysis"
    run_analysis(scenario, out)
    print(f"wrote {out}/analysis.json, analysis.md and plots")
    return 0


def cmd_campaign(args) -> int:
    from .campaign.cli import run_campaign_command

    return run_campaign_command(args)


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(quick=args.quick, out=Path(args.out) if args.out else None)


def cmd_identify(args) -> int:
    from .identify.cli import run_identify

    return run_identify(args.scenario, args.out)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cosim", description="Sensorless collision detection: co-simulation, "
                                 "reports, analysis, campaigns, benchmarks.", epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="co-simulate a scenario", epilog=EPILOG,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", help="bundled scenario name (paper, link1, ...) or a TOML path")
    run.add_argument("--out", help="output folder (default runs/<scenario>-<timestamp>)")
    run.add_argument("--plant",
                     help="plant FMU (FMI 2.0 or 3.0; default build/fmus/<robot>_plant.fmu of the scenario's robot)")
    run.add_argument("--stop-time", type=float, help="override the scenario's stop time, s")
    run.add_argument("--live", nargs="?", const=8765, type=int, metavar="PORT",
                     help="serve the run to Foxglove over WebSocket while it runs, in real time (default port 8765)")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the files of an earlier run in --out (otherwise a non-empty --out is refused)")
    run.add_argument("--log-encoding", choices=LOG_ENCODINGS, default=LOG_ENCODING,
                     help=f"encoding of run.mcap's topics: ROS 2 CDR or JSON, both read by Foxglove and cosim report "
                          f"(default {LOG_ENCODING})")
    run.set_defaults(func=cmd_run)
    rep = sub.add_parser("report", help="rebuild summary, figures and report from run.mcap")
    rep.add_argument("log", help="a run.mcap written by cosim run")
    rep.add_argument("--out", help="output folder: the log's folder (default) or an empty one")
    rep.set_defaults(func=cmd_report)
    rec = sub.add_parser("recover", help="rewrite the run.mcap of a killed run with its index and footer")
    rec.add_argument("log", help="a run.mcap whose writer was killed")
    rec.add_argument("--out", help="write the recovered log here (default: replace the log)")
    rec.set_defaults(func=cmd_recover)
    ana = sub.add_parser("analyze", help="frequency analysis of a scenario's observer and loops")
    ana.add_argument("scenario")
    ana.add_argument("--out", help="output folder (default runs/<scenario>-analysis)")
    ana.set_defaults(func=cmd_analyze)
    ide = sub.add_parser("identify", help="identify a scenario's plant (excitation, least squares, robot file)")
    ide.add_argument("scenario")
    ide.add_argument("--out", help="output folder (default runs/<scenario>-identify)")
    ide.set_defaults(func=cmd_identify)
    cam = sub.add_parser("campaign", help="many randomised runs on dask.distributed")
    cam.add_argument("campaign", help="campaign TOML")
    cam.add_argument("--workers", type=int, default=2, help="local cluster workers (default 2)")
    cam.add_argument("--scheduler", help="address of a running Dask scheduler (instead of a local cluster)")
    cam.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT,
                     help=f"seconds --scheduler has to answer as a Dask scheduler (default {CONNECT_TIMEOUT:g})",
                     metavar="S")
    cam.add_argument("--out", help="output folder (default runs/<campaign>-campaign)")
    cam.add_argument("--resume", action="store_true", help="skip runs already in the output table")
    cam.set_defaults(func=cmd_campaign)
    ben = sub.add_parser("bench", help="benchmarks (writes bench/results.json)")
    ben.add_argument("--quick", action="store_true", help="a short smoke run of every benchmark")
    ben.add_argument("--out", help="results file (default bench/results.json)")
    ben.set_defaults(func=cmd_bench)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    from symbolic.parameters import ParameterError

    from .master import SimulationError
    from .run import OutputDirError, RunWriteError
    from .run_folder import FolderBusyError, FolderNotEmptyError
    from .validation import short

    args = build_parser().parse_args(argv)
    if args.debug:  # the choices made for speed (e.g. where the figures are drawn) as debug lines
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("cosim: %(name)s: %(message)s"))
        logging.getLogger("cosim").addHandler(handler)
        logging.getLogger("cosim").setLevel(logging.DEBUG)
    try:
        try:
            return args.func(args)
        except Exception:
            if args.debug:  # here, while the exception is still the one being handled
                traceback.print_exc()
            raise
    except KeyboardInterrupt:
        print("cosim: interrupted; the log was closed", file=sys.stderr)
        return 130
    except (ParameterError, UsageError, OutputDirError, FileNotFoundError, FolderBusyError,
            FolderNotEmptyError) as exc:
        code, msg = 2, str(exc)
    except ValueError as exc:  # e.g. a plant that breaks the naming contract
        code, msg = 2, str(exc)
    except SimulationError as exc:
        code, msg = 1, f"simulation failed at {exc}"
    except RunWriteError as exc:  # e.g. the disk filled up during the run
        code, msg = 1, str(exc)
    except Exception as exc:
        code, msg = 1, f"{type(exc).__name__}: {exc}"
    print(f"cosim: error: {short(' '.join(msg.split()), MAX_MESSAGE)}", file=sys.stderr)
    return code


def entry() -> None:
    """The console script (and ``python -m cosim.cli``): :func:`main`, then the process ends at once.

    The interpreter's own teardown (a last garbage collection over every object of matplotlib, CasADi and
    the run's data) took 0.1-0.5 s after the last line was printed. By then every file a command writes is
    closed, so when no other thread is alive but daemon threads (which the interpreter does not wait for
    either: after a campaign, Dask's offload thread and tqdm's monitor; the teardown took 0.4-0.5 s there)
    the output is flushed and the process leaves with ``os._exit`` (exit handlers skipped); otherwise it
    exits as usual.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    if all(t.daemon for t in threading.enumerate() if t is not threading.current_thread()):
        os._exit(code)
    logging.getLogger(__name__).debug("normal exit: other threads run (%s)",
                                      ", ".join(t.name for t in threading.enumerate()[1:]))
    sys.exit(code)


if __name__ == "__main__":
    entry()
