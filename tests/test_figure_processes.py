"""The run's figures drawn by the processes forked before the run (cosim.figure_processes): the PNGs of the
serial drawing byte for byte, the run's columns read from shared memory, a drawer's error raised here with
its type, a drawer that died replaced by drawing here, no fork beside another thread, and two processes
drawing the same mathtext at once after a fork."""

from __future__ import annotations

import logging
import os
import re
import threading

import pytest

from cosim import figure_processes
from cosim.figure_processes import started
from cosim.figures import SUMMARY_KEYS
from cosim.master import simulate
from cosim.reaction_measures import reaction_summary
from cosim.scenario import load_scenario
from cosim.summary import summarize

pytestmark = pytest.mark.cosim

STOP = 3.0


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


def _summary(data, scenario):
    return {**summarize(data, scenario.robot, scenario.controller.v_threshold, 0.0),
            "reaction": reaction_summary(data, scenario)}


@pytest.fixture(scope="module")
def serial(scenario, tmp_path_factory):
    """The figures drawn in this process, one after the other: name -> PNG bytes."""
    from cosim.figure_files import write_pngs
    from cosim.figures import figure_makers

    data, _ = simulate(scenario, stop_time=STOP)
    out = tmp_path_factory.mktemp("serial")
    paths = write_pngs(figure_makers(data, _summary(data, scenario), scenario.robot, scenario.obstacles, out), 110)
    return {p.name: p.read_bytes() for p in paths}


@pytest.fixture
def alone(monkeypatch):
    """No fork while another thread runs; a suite leaves daemons behind (dask, tqdm), so these tests see none."""
    monkeypatch.setattr(figure_processes.threading, "enumerate", lambda: [threading.current_thread()])


def _drawn(scenario, out, caplog):
    """Simulate into the drawers' shared memory and let them draw; the paths and the drawers' pid."""
    with caplog.at_level(logging.DEBUG, "cosim"), started(scenario, STOP) as drawers:
        assert drawers is not None, caplog.text
        data, _ = simulate(scenario, stop_time=STOP, zeros=drawers.zeros)
        assert all(drawers._base <= column.ctypes.data < drawers._base + len(drawers.shared) for column in
                   data.values())  # every column in the shared memory: nothing copied
        pid = drawers.pid
        summary = _summary(data, scenario)  # the drawers get what the figures read of it
        paths = drawers.write(data, {key: summary[key] for key in SUMMARY_KEYS}, out)
    return paths, pid


def test_drawers_write_the_serial_pngs_in_order(scenario, serial, tmp_path, caplog, alone):
    """From the summary's SUMMARY_KEYS alone, the PNGs drawn serially from the whole summary."""
    paths, pid = _drawn(scenario, tmp_path, caplog)
    assert [p.name for p in paths] == list(serial)
    assert {p.name: p.read_bytes() for p in paths} == serial
    assert "2 drawers forked before the run" in caplog.text
    with pytest.raises(ProcessLookupError):  # ended and waited for
        os.kill(pid, 0)


def test_a_drawer_error_is_raised_here_with_its_type(scenario, tmp_path, caplog, alone, monkeypatch):
    from cosim import figures

    def broken(*_):
        raise ValueError("no such column: contact.q")

    monkeypatch.setitem(figures.FIGURES, "fig7_normal_force", broken)  # the forked drawers inherit it
    with pytest.raises(ValueError, match=r"contact\.q"):
        _drawn(scenario, tmp_path, caplog)


def test_drawers_that_died_are_replaced_by_drawing_here(scenario, serial, tmp_path, caplog, alone, monkeypatch):
    def dies(robot):
        os._exit(3)

    monkeypatch.setattr(figure_processes, "_warm_up", dies)
    paths, _ = _drawn(scenario, tmp_path, caplog)
    assert {p.name: p.read_bytes() for p in paths} == serial
    assert "9 of 9 drawn here" in caplog.text


def test_no_drawers_while_another_thread_runs(scenario, caplog):
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, name="live-server")
    other.start()
    try:
        with caplog.at_level(logging.DEBUG, "cosim"), started(scenario, STOP) as drawers:
            assert drawers is None
    finally:
        stop.set()
        other.join()
    # the threads named are the live ones: this test's, and any an earlier test of the suite left (dask, tqdm)
    assert re.search(r"other threads run \((?:[\w-]+, )*live-server(?:, [\w-]+)*\)", caplog.text), caplog.text


def test_two_processes_draw_after_a_fork_each_with_its_own_fonts(scenario, tmp_path):
    """A first figure drawn before the fork (the first drawer's warm-up), then every figure drawn by parent
    and child at once, three times: without the child forgetting the parent's cached mathtext parses (their
    FreeType fonts share the parent's file offset) FT_Load_Glyph failed in one process or both ("invalid
    outline"; here in about one run of this test in three)."""
    from cosim import figures
    from cosim.figure_files import save_png

    data, _ = simulate(scenario, stop_time=STOP)
    summary = _summary(data, scenario)
    makers = figures.figure_makers(data, summary, scenario.robot, scenario.obstacles, tmp_path)
    figure_processes._warm_up(scenario.robot)  # as the first drawer before it forks the second
    failures = []
    for _ in range(3):  # forked again after drawing them all: the child inherits every figure's text
        pid = os.fork()
        failed = 0
        for path, make in makers.items():
            try:
                save_png(make(), path.with_name(f"{path.stem}-{pid == 0}.png"), figures.DPI)
            except RuntimeError:
                failed += 1
        if pid == 0:
            os._exit(min(failed, 100))
        _, status = os.waitpid(pid, 0)
        failures.append((failed, os.waitstatus_to_exitcode(status)))
    assert failures == [(0, 0)] * 3
