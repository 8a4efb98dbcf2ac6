"""A run's figures drawn by two processes forked before the run, which get ready while it simulates.

Of ``cosim run paper --stop-time 200`` from prompt to prompt, drawing the nine figures was the largest
part, and a third of it was what any process pays once before its first figure: importing matplotlib,
loading fonts, mathtext and PIL, creating the reused axes of :func:`cosim.figure_files.sheet`. The
simulation keeps one core busy (the C loop, the log written on a second thread) and leaves the other
mostly idle, so :func:`started` forks a drawer before the run; it imports :mod:`cosim.figures`, draws
one figure of made-up data into memory (:func:`_warm_up`), and forks a second drawer that inherits all
of it. The run's columns are made in memory both drawers share (:meth:`FigureProcesses.zeros`, given to
:func:`cosim.master.simulate`: an anonymous shared mapping made before the fork, sized for the run, so
nothing is copied or pickled). Once the run is over, :meth:`FigureProcesses.start` sends them what the
figures read of its summary (:data:`cosim.figures.SUMMARY_KEYS`); they take the figures one at a time
from a queue (a pipe of figure numbers) while this process computes the rest of the summary, and
:meth:`FigureProcesses.finish` returns once both have written their files and exited, before the
command returns. The figures are the same functions on the same numbers as
:func:`cosim.figures.write_figures`, and the PNGs byte-identical (``tests/test_figure_processes.py``).

A fork copies the calling thread only (a lock another thread holds stays held in the child), so with
another thread running (``cosim run --live``'s server) no drawer is forked; nor when the shared
columns would not fit in memory beside the run. Then, and for a drawer that ended without an answer,
the figures are drawn in this process as before; an error a drawer raised is raised here with its own
type. ``--debug`` logs which path was taken and why.
"""

from __future__ import annotations

import contextlib
import io
import logging
import mmap
import os
import pickle
import threading
from pathlib import Path

import numpy as np

from . import resources
from .figure_files import _draw, _failure
from .run_data import RunData

__all__ = ["FigureProcesses", "started"]

log = logging.getLogger(__name__)

#: Drawers forked before the run (the machine's two cores: the run's and the other).
DRAWERS = 2
#: Byte alignment of each column in the shared mapping (as numpy's own allocations, for SIMD loops).
_ALIGN = 64


def _columns(shared, layout) -> RunData:
    return RunData({name: np.ndarray(shape, dtype, buffer=shared, offset=offset)
                    for name, dtype, shape, offset in layout})


def _warm_up(robot) -> None:
    """Draw the first figure (:data:`cosim.figures.FIRST`) of made-up data into memory, as PNG: what a process
    loads for its first figure is then loaded (matplotlib, fonts, mathtext, PIL, the reused axes)."""
    from . import figures

    data = RunData.allocate(2000, robot.n)
    data["t"][:] = np.arange(2000) * 1e-3
    data["residual.r"][:] = np.sin(np.outer(data["t"], np.arange(1, robot.n + 1)))
    data["residual.threshold"][:] = 0.5
    fig = figures._fitted(figures.FIGURES[figures.FIRST], data, {"t_detect": 0.5, "t_switch": 1.0}, robot, [])
    fig.savefig(io.BytesIO(), dpi=figures.DPI, format="png")


def _take(queue: int) -> int | None:
    """The number of the next figure to draw from the queue both drawers read (None once it is empty)."""
    token = os.read(queue, 1)
    return token[0] if token else None


def _serve(k: int, request_fd: int, answer_fd: int, queue: tuple[int, int], shared, robot, obstacles) -> None:
    """Drawer ``k``: wait for the request (layout, summary, folder); the first drawer queues the numbers of the
    run's figures; each drawer then draws the next one taken from the queue until it is empty (the drawers share
    the figures as they finish them, whatever each costs), and answers with the ones it drew. An empty request
    (the run failed, or was interrupted) ends it without drawing."""
    from . import figures

    with os.fdopen(request_fd, "rb") as fh:
        request = fh.read()
    if k == 0:
        with os.fdopen(queue[1], "wb") as fh:  # an empty queue for the second drawer, if nothing is drawn
            layout, summary, out_dir = pickle.loads(request) if request else (None, None, None)
            makers = figures.figure_makers(_columns(shared, layout), summary, robot, obstacles,
                                           Path(out_dir)) if request else {}
            fh.write(bytes(range(len(makers))))
    if not request:
        return
    drawn = []
    try:
        if k != 0:
            layout, summary, out_dir = pickle.loads(request)
            makers = figures.figure_makers(_columns(shared, layout), summary, robot, obstacles, Path(out_dir))
        items = list(makers.items())
        while (number := _take(queue[0])) is not None:
            _draw(items[number:number + 1], figures.DPI)
            drawn.append(number)
        answer = pickle.dumps(("ok", [str(path) for path in makers], drawn))
    except BaseException as exc:  # every error goes back to the parent, Ctrl-C too
        answer = pickle.dumps(("error", _failure(exc)))
    with os.fdopen(answer_fd, "wb") as fh:
        fh.write(answer)


def _drawer(pipes: list, queue: tuple[int, int], shared, robot, obstacles) -> None:
    """The first drawer's process: get ready, fork the second, serve; never returns."""
    code = 1
    try:
        for request, answer in pipes:  # the parent's ends
            os.close(request[1])
            os.close(answer[0])
        _warm_up(robot)
        k = 0
        second = os.fork()
        if second == 0:
            k = 1
            os.close(queue[1])  # the first drawer fills the queue: its end closed, the queue reads as empty
        mine, other = pipes[k], pipes[1 - k]
        os.close(other[0][0])
        os.close(other[1][1])
        _serve(k, mine[0][0], mine[1][1], queue, shared, robot, obstacles)
        if second:
            os.waitpid(second, 0)
        code = 0
    except BaseException:  # nothing to print: the parent draws what got no answer
        pass
    finally:
        os._exit(code)


class FigureProcesses:
    """The drawers forked by :func:`started`; :meth:`write` hands them the run."""

    def __init__(self, robot, obstacles, capacity: int):
        self.robot, self.obstacles = robot, obstacles
        self.shared = mmap.mmap(-1, capacity)  # anonymous and shared: the drawers see what is written into it
        self._base = np.frombuffer(self.shared, np.uint8).ctypes.data  # its address here (and in the drawers)
        self._free = 0
        pipes = [(os.pipe(), os.pipe()) for _ in range(DRAWERS)]
        queue = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:
            _drawer(pipes, queue, self.shared, robot, obstacles)
        os.close(queue[0])
        os.close(queue[1])
        self.requests = [request[1] for request, _ in pipes]
        self.answers = [answer[0] for _, answer in pipes]
        for request, answer in pipes:
            os.close(request[0])
            os.close(answer[1])

    def zeros(self, shape, dtype=np.float64) -> np.ndarray:
        """A zero-filled array in the shared memory while room is left there (else ``numpy.zeros``): the run's
        columns made here (``simulate(zeros=...)``) reach the drawers without a copy."""
        dtype = np.dtype(dtype)
        size = int(np.prod(shape)) * dtype.itemsize
        if self._free + size > len(self.shared):
            return np.zeros(shape, dtype)
        out = np.ndarray(shape, dtype, buffer=self.shared, offset=self._free)
        self._free += -(-size // _ALIGN) * _ALIGN
        return out

    def _layout(self, data: RunData) -> list[tuple[str, str, tuple, int]] | None:
        """(column, dtype, shape, byte offset) of each column of ``data`` in the shared memory, the columns made
        elsewhere copied in; None when they do not fit."""
        layout = []
        for name, column in data.items():
            at = column.__array_interface__["data"][0] - self._base
            if not (column.flags.c_contiguous and 0 <= at <= len(self.shared) - column.nbytes):
                shared = self.zeros(column.shape, column.dtype)
                at = shared.__array_interface__["data"][0] - self._base
                if not 0 <= at < len(self.shared):
                    return None
                shared[...] = column
            layout.append((name, column.dtype.str, column.shape, at))
        return layout

    def write(self, data: RunData, summary: dict, out_dir: Path) -> list[Path]:
        """Draw the figures of ``data`` and ``summary`` into ``out_dir`` (as :func:`cosim.figures.write_figures`);
        return the paths once every file is written."""
        self.start(data, summary, out_dir)
        return self.finish()

    def start(self, data: RunData, summary: dict, out_dir: Path) -> None:
        """Hand the drawers the figures of ``data`` and ``summary`` (what of a run's summary the figures read:
        :data:`cosim.figures.SUMMARY_KEYS`) to draw into ``out_dir``; :meth:`finish` waits for them."""
        out_dir = Path(out_dir)
        self._job = data, summary, out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        layout = self._layout(data)
        if layout is not None:
            request = pickle.dumps((layout, summary, str(out_dir)))
        else:
            log.debug("figures: the run's columns outgrew the shared memory; drawn here")
            request = b""
        for fd in self.requests:
            with contextlib.suppress(BrokenPipeError), os.fdopen(fd, "wb") as fh:  # a drawer that died: no reader
                fh.write(request)
        self.requests = []

    def finish(self) -> list[Path]:
        """Wait for the drawers handed a run by :meth:`start`; the paths of its figures, in order, once every
        file is written (those of a drawer that gave no answer drawn here); a drawer's error is raised here."""
        data, summary, out_dir = self._job
        answers = self._answers()
        errors = [pickle.loads(answer[1]) for answer in answers if answer is not None and answer[0] == "error"]
        if errors:
            raise errors[0]
        drawn = {number for answer in answers if answer is not None for number in answer[2]}
        paths = next((answer[1] for answer in answers if answer is not None), None)
        if paths is not None and len(drawn) == len(paths):
            return [Path(path) for path in paths]
        return self._draw_here(data, summary, out_dir, drawn)

    def _answers(self) -> list:
        """Each drawer's answer (None: it ended without one); every drawer has exited when this returns."""
        answers = []
        for fd in self.answers:
            with os.fdopen(fd, "rb") as fh:
                payload = fh.read()
            answers.append(pickle.loads(payload) if payload else None)
        self.answers = []
        self.close()
        return answers

    def _draw_here(self, data, summary, out_dir: Path, drawn: set[int]) -> list[Path]:
        """Draw here the figures no drawer answered for (all but the numbers ``drawn``); the paths of every figure,
        in order."""
        from . import figures

        items = list(figures.figure_makers(data, summary, self.robot, self.obstacles, out_dir).items())
        log.debug("figures: %d of %d drawn here (a drawer ended without an answer)", len(items) - len(drawn),
                  len(items))
        _draw([item for number, item in enumerate(items) if number not in drawn], figures.DPI)
        return [path for path, _ in items]

    def close(self) -> None:
        """End the drawers (without drawing, if :meth:`write` was not called) and wait for them."""
        for fd in self.requests + self.answers:
            with contextlib.suppress(OSError):
                os.close(fd)
        self.requests, self.answers = [], []
        if self.pid:
            with contextlib.suppress(ChildProcessError):
                os.waitpid(self.pid, 0)
            self.pid = 0


@contextlib.contextmanager
def started(scenario, stop_time: float):
    """:class:`FigureProcesses` for a run of ``scenario`` to ``stop_time`` (s), or None where the figures are to be
    drawn in this process (no ``fork``, another thread running, not enough memory for the shared columns);
    the drawers are ended and waited for on leaving."""
    need = resources.needs(stop_time, scenario.sample_time)
    one = RunData.allocate(1, scenario.robot.n)
    capacity = need.rows * sum(column.nbytes for column in one.values()) + _ALIGN * len(one)
    threads = [t.name for t in threading.enumerate() if t is not threading.current_thread()]
    why = None
    if not hasattr(os, "fork"):
        why = "no fork on this platform"
    elif threads:
        why = f"other threads run ({', '.join(threads)}): a fork would copy this one only"
    elif capacity > resources.MEMORY_SHARE * resources.available_memory() - need.memory:
        why = f"{resources.size(capacity)} of shared columns would not fit in memory beside the run"
    if why is not None:
        log.debug("figures drawn in this process: %s", why)
        yield None
        return
    processes = FigureProcesses(scenario.robot, scenario.obstacles, capacity)
    log.debug("figures: %d drawers forked before the run (%s shared)", DRAWERS, resources.size(capacity))
    try:
        yield processes
    finally:
        processes.close()
