"""Running a campaign's runs on ``dask.distributed``, recording each as it finishes.

:func:`dask_client` gives a client of a local cluster (one single-threaded worker process
per core asked for, forked from this one on Linux) or of any running scheduler by address,
so the same campaign runs on a multi-machine cluster unchanged (each worker machine needs
this package and the built plant FMU and controller library). :func:`run_campaign` submits
every run not already in the results table in batches of up to :data:`BATCH` runs per task
(a task's scheduling and result round trip cost as much as a 2 s run), each run retried once
when it raises (:func:`run_batch`), and appends a row per run as its batch completes: ``ok``
with its figures or ``failed`` with the error, never losing the campaign. A batch that kills
its worker is, on a local cluster, rescheduled once; then each of its runs goes again as a
task of its own (rescheduled once too), so that only the run that crashes is recorded as
failed.
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import dask
from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from ..defaults import CONNECT_TIMEOUT
from .sampling import RunSpec
from .table import ResultsTable, foreign_rows
from .worker import RESULT_FIELDS, run_one

__all__ = ["BATCH", "CampaignRun", "SchedulerError", "batch_size", "check_scheduler", "dask_client", "on_workers",
           "run_batch", "run_campaign"]

#: Most runs in one task.
BATCH = 16
#: Fewest tasks per worker (while batches hold more than one run): the last ones balance the load.
TASKS_PER_WORKER = 4


class SchedulerError(ValueError):
    """The ``--scheduler`` address is not a Dask scheduler that answers."""


def check_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Raise :class:`SchedulerError` unless a Dask scheduler answers at ``address`` within ``timeout`` s.

    ``distributed.Client`` waits without end for a handshake from a port that accepts the
    connection but speaks another protocol (any HTTP server); this asks the address for its
    identity with a deadline first.
    """
    from distributed.comm import connect

    if not timeout > 0:
        raise SchedulerError(f"--connect-timeout must be > 0 s, got {timeout}")

    async def identity():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded():
        return await asyncio.wait_for(identity(), timeout)

    try:
        reply = asyncio.run(bounded())
    except OSError as exc:  # TimeoutError included
        detail = str(exc) or type(exc).__name__
        raise SchedulerError(f"no Dask scheduler answered at {address} within {timeout:g} s ({detail}): nothing "
                             "listens there, another service does, or the scheduler is not up yet") from None
    except Exception as exc:  # a service that answers with bytes that are no Dask message
        raise SchedulerError(f"{address} is not a Dask scheduler: {type(exc).__name__}: {exc}") from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise SchedulerError(f"{address} answers but is not a Dask scheduler (identity {str(reply)[:80]})")


@dataclass
class CampaignRun:
    """What one invocation of a campaign did.

    Attributes
    ----------
    rows : list of dict
        One row per run of the campaign (this invocation's and resumed ones), in spec order.
    new : int
        Runs executed by this invocation (the others were in the table already).
    wall_time_s : float
        Wall time of this invocation's runs, from the first submission to the last row, s.
    workers : int
        Dask workers the runs were spread over.
    """

    rows: list[dict]
    new: int
    wall_time_s: float
    workers: int

    @property
    def throughput(self) -> float | None:
        """Runs per second of this invocation (``None`` if it ran nothing)."""
        return self.new / self.wall_time_s if self.new and self.wall_time_s > 0 else None


@contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None,
                timeout: float = CONNECT_TIMEOUT) -> Iterator[Client]:
    """A client of the scheduler at ``scheduler``, or of a local cluster of ``workers`` processes.

    The local cluster allows one worker death per task: a run that crashes its worker
    process is rescheduled once, then recorded as failed. A ``scheduler`` that does not
    answer within ``timeout`` s raises :class:`SchedulerError`.
    """
    if scheduler:
        check_scheduler(scheduler, timeout)
        with Client(scheduler, timeout=timeout) as client:
            yield client
        return
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    # worker-saturation 1.0: a worker holds only the batch it executes, so a crashing run takes no
    # queued batch down with it; workers forked from this process start with its imports and libraries
    with (dask.config.set({"distributed.scheduler.allowed-failures": 1,
                           "distributed.scheduler.worker-saturation": 1.0,
                           "distributed.worker.multiprocessing-method": _start_method()}),
          LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                       dashboard_address=":0") as cluster,  # any free port: runs can coexist
          Client(cluster) as client):
        yield client


def batch_size(runs: int, workers: int) -> int:
    """Runs per task: :data:`BATCH` at most, and at least :data:`TASKS_PER_WORKER` tasks per worker."""
    return max(1, min(BATCH, math.ceil(runs / (TASKS_PER_WORKER * max(workers, 1)))))


def run_batch(runner: Callable[[dict], dict], specs: list[dict]) -> list[tuple[str, dict | None, str | None]]:
    """Run each of ``specs`` with ``runner``, each retried once when it raises.

    Returns
    -------
    list of (run_id, result, error)
        In the order of ``specs``: ``(run_id, result, None)`` for a run that finished, ``(run_id, None,
        "<ExceptionType>: <message>")`` for one that raised twice.
    """
    out = []
    for spec in specs:
        for attempt in range(2):
            try:
                out.append((spec["run_id"], runner(spec), None))
                break
            except Exception as exc:
                if attempt:
                    out.append((spec["run_id"], None, f"{type(exc).__name__}: {exc}"))
    return out


def _call(call: tuple):
    function, args = call
    return function(*args)


def on_workers(client: Client) -> Callable[[list], list]:
    """``draw(calls)``: each ``(function, arguments)`` of ``calls`` a task on ``client``'s cluster, the results in
    order. A finished campaign's figures are drawn so by its local workers, idle by then (one process drew the
    eight figures of ``example.toml`` in 2.5-2.9 s; the workers share them out)."""
    def draw(calls: list) -> list:
        return client.gather(client.map(_call, calls, pure=False))

    return draw


def _submit(client: Client, runner, batch: list[RunSpec]):
    key = f"cosim-run-{batch[0].run_id}" + (f"-and-{len(batch) - 1}" if len(batch) > 1 else "")
    return client.submit(run_batch, runner, [{"run_id": s.run_id, "scenario": s.scenario, "checked": s.checked}
                                             for s in batch], key=key)


def _start_method() -> str:
    """How the local cluster starts its worker processes: ``fork`` on Linux (a worker is up in ~0.2 s with
    everything this process imported, the controller library loaded; ``spawn`` took ~2 s to start the
    cluster and ~0.7 s more to import the worker's modules at the first run), else ``spawn``."""
    return "fork" if sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods() \
        else "spawn"


def _row(spec: RunSpec, status: str, error: str | None, result: dict | None) -> dict:
    return {"run_id": spec.run_id, "case": spec.case, "status": status, "error": error, **spec.params,
            **{k: (result or {}).get(k) for k in RESULT_FIELDS}}


def run_campaign(specs: list[RunSpec], out: Path, client: Client, resume: bool = False,
                 runner: Callable[[dict], dict] = run_one, label: str = "campaign") -> CampaignRun:
    """Run ``specs`` on ``client``'s cluster, appending each run to ``out``'s results table.

    Parameters
    ----------
    specs : list of RunSpec
        All runs of the campaign (:func:`~cosim.campaign.sampling.expand`).
    out : Path
        Output folder: ``runs.csv`` and ``summaries.jsonl``.
    resume : bool
        Keep the runs already in the table and run only the others; otherwise the table
        must not exist yet.
    runner : callable(dict) -> dict
        The task, :func:`~cosim.campaign.worker.run_one` (replaceable, e.g. to inject faults).
    label : str
        Progress-bar label (the bar shows on a terminal only).

    Raises
    ------
    TableError
        A table exists and ``resume`` is false, or it was written by another campaign.
    """
    with ResultsTable(out, list(specs[0].params)) as table:
        done = table.open(resume)
        foreign_rows(table.path, done, {s.run_id for s in specs})
        todo = [s for s in specs if s.run_id not in done]
        rows = dict(done)
        workers = len(client.scheduler_info()["workers"])
        by_id = {s.run_id: s for s in todo}
        size = batch_size(len(todo), workers)
        start = time.perf_counter()
        futures = [_submit(client, runner, todo[i:i + size]) for i in range(0, len(todo), size)]
        batches = {f.key: todo[i * size:(i + 1) * size] for i, f in enumerate(futures)}
        with tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", desc=label, disable=None) as bar:
            pending = as_completed(futures)
            for future in pending:
                batch = batches.pop(future.key)
                if future.status == "finished":
                    results = future.result()
                elif len(batch) > 1:  # it killed its worker twice: each run on its own finds the one that does
                    for spec in batch:
                        single = _submit(client, runner, [spec])
                        batches[single.key] = [spec]
                        pending.add(single)
                    future.release()
                    continue
                else:
                    exc = future.exception()
                    results = [(batch[0].run_id, None, f"{type(exc).__name__}: {exc}")]
                for run_id, result, error in results:
                    spec = by_id[run_id]
                    row = _row(spec, "failed" if error else "ok", error, result)
                    table.append(row, None if error else result["summary"])
                    rows[run_id] = row
                future.release()
                bar.update(len(results))
        wall = time.perf_counter() - start
    ordered = [rows[s.run_id] for s in specs]
    return CampaignRun(ordered, len(todo), wall, workers)
