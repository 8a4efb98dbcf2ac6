"""Matplotlib figures written as PNG files, drawn side by side in processes forked from this one.

Drawing is what a user waits for after a run: matplotlib lays out and rasterises each figure on one
core (0.1-0.3 s for each of a run's nine figures, as many again for a campaign's), and the figures do
not depend on each other. :func:`in_parallel` (and :func:`write_pngs` through it) forks one worker per
core (at most one per figure) once the data are in memory, so each worker reads them copy-on-write:
what crosses a process boundary is a task's index on the way in and its path, or the exception that
drawing it raised, on the way back.
Where ``fork`` does not exist, or there is one core or one figure, the figures are drawn here, one
after the other, to the same bytes.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")

__all__ = ["in_parallel", "parallel_workers", "save_png", "write_pngs"]

#: The tasks of the :func:`in_parallel` call in progress: read by the forked workers.
_PENDING: list[Callable] = []


#: zlib level of the PNG files: 1 encodes a figure in half the time of PIL's default 6, the file ~5 % larger.
PNG_COMPRESS_LEVEL = 1


def save_png(fig, path: Path, dpi: int) -> Path:
    """Save ``fig`` as the PNG ``path`` at ``dpi`` and close it; return ``path``."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    finally:
        plt.close(fig)
    return Path(path)


def _call(index: int):
    return _PENDING[index]()


def parallel_workers(tasks: int) -> int:
    """Processes :func:`in_parallel` runs ``tasks`` tasks in: one per core this process may use, at most one
    per task; 1 (run here) without ``fork``."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    return max(1, min(tasks, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1))


def in_parallel(tasks: list[Callable[[], T]], workers: int | None = None) -> list[T]:
    """Call every task (a function without arguments that draws and writes a figure, say) in forked processes.

    Parameters
    ----------
    tasks : list of callable
        Their results (picklable) are returned in this order.
    workers : int, optional
        Processes (default :func:`parallel_workers`); 1 calls the tasks here, one after the other.

    Raises
    ------
    Exception
        The first exception a task raised, of its own type (an ``OSError`` when a file cannot be
        written); ``concurrent.futures.process.BrokenProcessPool`` if a worker died.
    """
    workers = parallel_workers(len(tasks)) if workers is None else workers
    if workers <= 1 or len(tasks) <= 1 or _PENDING:  # a task of a worker runs its own tasks in place
        return [task() for task in tasks]
    _PENDING.extend(tasks)
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_call, range(len(tasks))))
    finally:
        _PENDING.clear()


def write_pngs(figures: dict[Path, Callable], dpi: int, workers: int | None = None) -> list[Path]:
    """Draw every figure of ``figures`` (PNG path -> function returning a matplotlib Figure) into its file
    (:func:`in_parallel`); return the paths in the order of ``figures``.

    ``dpi`` is the resolution of every file, dots per inch.
    """
    return in_parallel([partial(_make_and_save, make, Path(path), dpi) for path, make in figures.items()], workers)


def _make_and_save(make: Callable, path: Path, dpi: int) -> Path:
    return save_png(make(), path, dpi)
