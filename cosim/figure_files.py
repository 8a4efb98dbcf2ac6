"""A set of matplotlib figures written as PNG files, drawn side by side in processes forked from this one.

Drawing is what a user waits for after a run: matplotlib lays out and rasterises each figure on one
core (0.1-0.3 s for each of a run's nine figures, as many again for a campaign's), and the figures do
not depend on each other. :func:`write_pngs` forks one worker per core (at most one per figure) once
the data are in memory, so each worker reads them copy-on-write: what crosses a process boundary is
a figure's name on the way in and its path, or the exception that drawing it raised, on the way back.
Where ``fork`` does not exist, or there is one core or one figure, the figures are drawn here, one
after the other, to the same bytes.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

__all__ = ["parallel_workers", "save_png", "write_pngs"]

#: The figures of the :func:`write_pngs` call in progress, by file path: read by the forked workers.
_PENDING: dict[Path, tuple[Callable, int]] = {}


def save_png(fig, path: Path, dpi: int) -> Path:
    """Save ``fig`` as the PNG ``path`` at ``dpi`` and close it; return ``path``."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
    return Path(path)


def _draw(path: Path) -> Path:
    make, dpi = _PENDING[path]
    return save_png(make(), path, dpi)


def parallel_workers(figures: int) -> int:
    """Processes :func:`write_pngs` draws ``figures`` figures in: one per core this process may use, at most
    one per figure; 1 (draw here) without ``fork``."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    return max(1, min(figures, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1))


def write_pngs(figures: dict[Path, Callable], dpi: int, workers: int | None = None) -> list[Path]:
    """Draw every figure of ``figures`` (PNG path -> function returning a matplotlib Figure) into its file.

    Parameters
    ----------
    figures : dict
        In the order the paths are returned.
    dpi : int
        Resolution of every file, dots per inch.
    workers : int, optional
        Processes to draw in (default :func:`parallel_workers`); 1 draws in this process.

    Raises
    ------
    Exception
        The first exception a figure raised, of its own type (an ``OSError`` when a file cannot be
        written); ``concurrent.futures.process.BrokenProcessPool`` if a worker died.
    """
    paths = [Path(p) for p in figures]
    workers = parallel_workers(len(paths)) if workers is None else workers
    if workers <= 1 or len(paths) <= 1:
        return [save_png(make(), path, dpi) for path, make in zip(paths, figures.values(), strict=True)]
    _PENDING.update({path: (make, dpi) for path, make in zip(paths, figures.values(), strict=True)})
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_draw, paths))
    finally:
        for path in paths:
            _PENDING.pop(path, None)
