"""Matplotlib figures written as PNG files: one ``savefig`` and one PNG setting for every figure of a run
and of a campaign, and a run's figures drawn by two processes.

PIL encodes a run's figure in ~40 ms at its default zlib level 6 and in ~20 ms at level 1, the file
~5 % larger (measured on ``fig3_residuals.png``), so :data:`PNG_COMPRESS_LEVEL` is 1. Drawing is
matplotlib's Python (ticks, text layout, legends), ~0.1 s of one core per figure whatever the data,
and importing matplotlib another ~0.2 s. :class:`ForkedDrawer` forks a process as soon as the data
are in memory (read there copy-on-write, nothing sent): it imports matplotlib while this process
computes what the figures need (a run's summary, sent over a pipe), then draws every second figure
while this one draws the rest. Measured on the 9 figures of a 200 s ``paper`` run in fresh
processes: 1.2-1.4 s of CPU serially, 0.8 s in this process and 0.7 s in the child forked. The
child is only forked when no other thread runs (a fork copies only the calling thread, and a lock
another thread held would stay held in the child); otherwise everything is drawn here.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import threading
from collections.abc import Callable
from pathlib import Path

__all__ = ["DPI", "PNG_COMPRESS_LEVEL", "ForkedDrawer", "save_png", "write_pngs"]

#: zlib level of the PNG files.
PNG_COMPRESS_LEVEL = 1
#: Resolution of a run's figures (:mod:`cosim.figures`), dots per inch.
DPI = 110


def save_png(fig, path: Path, dpi: int) -> Path:
    """Save ``fig`` as the PNG ``path`` at ``dpi`` and close it; return ``path``."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    finally:
        plt.close(fig)
    return Path(path)


def _draw(items, dpi: int) -> None:
    for path, make in items:
        save_png(make(), Path(path), dpi)


def _failure(exc: BaseException) -> bytes:
    """``exc`` pickled for the parent (as a RuntimeError naming it if it does not pickle)."""
    try:
        return pickle.dumps(exc)
    except Exception:  # an exception holding unpicklable state
        return pickle.dumps(RuntimeError(f"drawing the figures failed: {type(exc).__name__}: {exc}"))


class ForkedDrawer:
    """Figures drawn by this process and a child forked at construction.

    ``load()`` returns ``prepare``; ``prepare(arg)`` returns the figures, a dict PNG path -> function
    returning a matplotlib Figure. The child runs ``load()`` at once (the imports), then waits for ``arg``;
    :meth:`draw` sends it, runs ``load()`` and ``prepare(arg)`` here too, draws every second figure here
    while the child draws the others, and raises the first error of this process's figures, else the
    child's, of its own type. Use it as a context manager: leaving the block without :meth:`draw` (an
    error before it) ends the child. With ``fork`` false, or another thread running, or no ``os.fork``,
    there is no child and :meth:`draw` draws every figure here.
    """

    def __init__(self, load: Callable[[], Callable], dpi: int, fork: bool = True):
        self.load, self.dpi, self.pid = load, dpi, None
        if not (fork and hasattr(os, "fork") and threading.active_count() == 1):
            return
        arg_read, self.arg_write = os.pipe()
        self.result_read, result_write = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:
            os.close(self.arg_write)
            os.close(self.result_read)
            self._child(arg_read, result_write)
        os.close(arg_read)
        os.close(result_write)

    def _child(self, arg_read: int, result_write: int) -> None:
        """Draw the child's figures, report to the parent, and leave without the parent's exit handlers."""
        code = 0
        try:
            try:
                prepare = self.load()
                with os.fdopen(arg_read, "rb") as fh:
                    sent = fh.read()
                payload = b""
                if sent:  # nothing: the parent gave up before drawing
                    _draw(list(prepare(pickle.loads(sent)).items())[1::2], self.dpi)
            except BaseException as exc:  # every error goes back to the parent, Ctrl-C too
                payload, code = _failure(exc), 1
            with os.fdopen(result_write, "wb") as fh:
                fh.write(payload)
        finally:
            os._exit(code)

    def _wait(self) -> None:
        """Wait for the child; raise its error."""
        pid, self.pid = self.pid, None
        with os.fdopen(self.result_read, "rb") as fh:
            payload = fh.read()
        _, status = os.waitpid(pid, 0)
        if payload:
            raise pickle.loads(payload)
        if status != 0:
            raise RuntimeError(f"the process drawing every second figure ended with wait status {status}")

    def draw(self, arg) -> list[Path]:
        """Draw the figures of ``prepare(arg)``; return their paths in order."""
        if self.pid is not None:
            with contextlib.suppress(BrokenPipeError), os.fdopen(self.arg_write, "wb") as fh:
                fh.write(pickle.dumps(arg))  # a child that failed already has its error waiting
        try:
            items = [(Path(path), make) for path, make in self.load()(arg).items()]
            _draw(items[0::2] if self.pid is not None else items, self.dpi)
        except BaseException:
            if self.pid is not None:
                with contextlib.suppress(BaseException):  # this process's own error is the one raised
                    self._wait()
            raise
        if self.pid is not None:
            self._wait()
        return [path for path, _ in items]

    def __enter__(self) -> ForkedDrawer:
        return self

    def __exit__(self, *exc) -> None:
        if self.pid is not None:  # never drawn: closing the pipe tells the child to leave
            with contextlib.suppress(OSError):
                os.close(self.arg_write)
            with contextlib.suppress(BaseException):
                self._wait()


def write_pngs(figures: dict[Path, Callable], dpi: int, fork: bool = False) -> list[Path]:
    """Draw every figure of ``figures`` (PNG path -> function returning a matplotlib Figure) into its file at
    ``dpi`` dots per inch; return the paths in the order of ``figures``. ``fork``: every second figure in a
    forked child (:class:`ForkedDrawer`)."""
    with ForkedDrawer(lambda: lambda _: figures, dpi, fork) as drawer:
        return drawer.draw(None)
