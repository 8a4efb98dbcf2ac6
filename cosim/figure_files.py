"""Matplotlib figures written as PNG files: one ``savefig`` and one PNG setting for every figure of a run
and of a campaign, and a run's figures drawn by two processes.

PIL encodes a run's figure in ~40 ms at its default zlib level 6 and in ~20 ms at level 1, the file
~5 % larger (measured on ``fig3_residuals.png``), so :data:`PNG_COMPRESS_LEVEL` is 1. Drawing is
matplotlib's Python (ticks, text layout, artists), ~0.1 s of one core per figure whatever the data,
so :func:`write_pngs` can hand every second figure to a process forked from the caller's (the data
read copy-on-write, nothing sent). The nine figures of a 200 s ``paper`` run, drawn in fresh processes,
took 1.2-1.4 s of CPU serially and 0.8 s here beside 0.7 s in the child forked: that is the wall time
with a second core free; on a machine busy with other sessions the kernel's per-session share of the
cores leaves the wall time as it was (measured at load 5-10). So that the child does not pay a first
figure's one-off costs again, one figure (``first``) is drawn before the fork and the child inherits what
it loaded; and the time-series figures are drawn on one reused axes (:func:`sheet`), their axes and tick
objects not created again (the nine figures 1.07-1.25 s of CPU before, 0.80-0.94 s after, in one warm
process; the PNGs byte-identical). A fork copies the calling thread only
(a lock another thread held would stay held in the child), so with any other thread running
(``cosim run --live``'s server) every figure is drawn here.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
import threading
from collections.abc import Callable
from pathlib import Path

__all__ = ["PNG_COMPRESS_LEVEL", "save_png", "sheet", "write_pngs"]

#: zlib level of the PNG files.
PNG_COMPRESS_LEVEL = 1

#: The one-axes figures :func:`sheet` hands out again, by size (in); each process has its own.
_SHEETS: dict = {}


def _own_fonts() -> None:
    """In a forked child: forget the mathtext parses the parent cached. Each holds the parent's FreeType
    font objects, whose font file shares its offset with the parent's: two processes reading glyphs
    through them at once fail with ``FT_Load_Glyph ... invalid outline``. Matplotlib itself forgets its
    other cached fonts in a forked child (``font_manager._get_font``), so the child opens its own."""
    mathtext = sys.modules.get("matplotlib.mathtext")
    if mathtext is not None:
        mathtext.MathTextParser._parse_cached.cache_clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_own_fonts)


def sheet(size: tuple[float, float]):
    """A figure of ``size`` (width, height in inches) with one axes, as ``(fig, ax)``, reused from the last
    call of the same size once cleared of what was drawn on it (lines, patches, collections, texts, legend,
    limits, colour cycle), so that its axes, ticks and tick labels are not created again (~a third of a
    time-series figure's drawing). It is not one of pyplot's figures: :func:`save_png` leaves it open.
    The PNG of a figure drawn on it is the same, byte for byte, as on a fresh one
    (``tests/test_figure_files.py``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig, ax = _SHEETS.get(size, (None, None))
    if fig is None or fig.get_layout_engine() is not None or len(fig.axes) != 1:
        fig = Figure(figsize=size)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        _SHEETS[size] = fig, ax
        return fig, ax
    for artist in (*ax.lines, *ax.patches, *ax.collections, *ax.texts, *ax.images):
        artist.remove()
    if ax.get_legend() is not None:
        ax.get_legend().remove()
    ax.relim()
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_autoscale_on(True)
    ax.set_prop_cycle(None)
    return fig, ax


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


def _forked(items, dpi: int) -> Callable[[], None]:
    """Draw ``items`` in a forked child; return the function that waits for it and raises its error."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: draw, report, and leave without the parent's exit handlers
        code = 0
        try:
            os.close(read)
            try:
                _draw(items, dpi)
                payload = b""
            except BaseException as exc:  # every error goes back to the parent, Ctrl-C too
                payload, code = _failure(exc), 1
            with os.fdopen(write, "wb") as fh:
                fh.write(payload)
        finally:
            os._exit(code)
    os.close(write)

    def wait() -> None:
        with os.fdopen(read, "rb") as fh:
            payload = fh.read()
        _, status = os.waitpid(pid, 0)
        if payload:
            raise pickle.loads(payload)
        if status != 0:
            raise RuntimeError(f"the process drawing figures {', '.join(Path(p).name for p, _ in items)} ended "
                               f"with wait status {status}")

    return wait


def write_pngs(figures: dict[Path, Callable], dpi: int, fork: bool = False, first: Path | None = None) -> list[Path]:
    """Draw every figure of ``figures`` (PNG path -> function returning a matplotlib Figure) into its file at
    ``dpi`` dots per inch; return the paths in the order of ``figures``.

    ``fork`` draws every second figure in a child process forked from this one (POSIX only, and only when no
    other thread runs), the rest here;
    an error of either (the first of this process's own, else the child's) is raised here, of its own type,
    once both have finished. ``first`` (one of the paths) is then drawn here before the fork, so that the
    child inherits what a process's first figure loads once (fonts, text layout and mathtext caches, the
    reused axes of :func:`sheet`: ~0.25 s of CPU that each process paid), and the others are shared out.
    """
    items = [(Path(path), make) for path, make in figures.items()]
    if not fork or len(items) < 2 or not hasattr(os, "fork") or threading.active_count() > 1:
        _draw(items, dpi)
        return [path for path, _ in items]
    ahead = [item for item in items if first is not None and item[0] == Path(first)]
    _draw(ahead, dpi)
    rest = [item for item in items if item not in ahead]
    wait = _forked(rest[1::2], dpi)
    try:
        _draw(rest[0::2], dpi)
    except BaseException:
        with contextlib.suppress(BaseException):  # this process's own error is the one raised
            wait()
        raise
    wait()
    return [path for path, _ in items]
