"""Writing the figures (cosim.figure_files): in order, a figure that cannot be written raises its own error,
and the run figures' axes sit where a layout engine would put them."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

from cosim.figure_files import write_pngs

DATA = np.sin(np.linspace(0.0, 20.0, 4000))


def _sine(k: int):
    fig, ax = plt.subplots(figsize=(3.0, 2.0))
    ax.plot(DATA * k, lw=0.8)
    ax.set_title(f"sine x {k}")
    return fig


def _figures(folder, count=5):
    return {folder / f"f{k}.png": (lambda k=k: _sine(k)) for k in range(1, count + 1)}


def test_figures_are_written_in_order_each_its_own(tmp_path):
    paths = write_pngs(_figures(tmp_path), 80)
    assert [p.name for p in paths] == [f"f{k}.png" for k in range(1, 6)]
    assert len({p.read_bytes() for p in paths}) == 5 and all(p.stat().st_size > 1000 for p in paths)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


@pytest.mark.parametrize("fork", [False, True])
def test_a_figure_that_cannot_be_written_raises_its_oserror(tmp_path, fork, alone):
    figures = _figures(tmp_path)
    figures[tmp_path / "missing-folder" / "f.png"] = lambda: _sine(9)  # the 6th: the forked child's with fork
    with pytest.raises(OSError, match="missing-folder"):
        write_pngs(figures, 80, fork=fork)
    assert not plt.get_fignums()  # the figure that failed is closed too


def test_forked_figures_are_the_serial_ones_in_order(tmp_path, alone):
    """Half the figures drawn in a forked child: the same files, byte for byte, in the same order."""
    for folder in ("serial", "forked"):
        (tmp_path / folder).mkdir()
    serial = write_pngs(_figures(tmp_path / "serial", 7), 80)
    forked = write_pngs(_figures(tmp_path / "forked", 7), 80, fork=True)
    assert [p.name for p in forked] == [p.name for p in serial] == [f"f{k}.png" for k in range(1, 8)]
    assert [p.read_bytes() for p in forked] == [p.read_bytes() for p in serial]


@pytest.fixture
def alone(monkeypatch):
    """write_pngs forks only while no other thread runs; a suite leaves some behind (dask's offload thread,
    tqdm's monitor: daemons), so the tests that need the fork see this thread alone."""
    monkeypatch.setattr("cosim.figure_files.threading.active_count", lambda: 1)


def test_the_first_figure_is_drawn_here_before_the_fork(tmp_path, alone):
    """``first`` is drawn by this process before any other figure (so the child inherits what it loaded), the
    rest shared out between both processes; the files are the serial ones, in the order given."""
    import os
    import time

    def logged(path, k):
        path.with_suffix(".who").write_text(f"{os.getpid()} {time.monotonic_ns()}")
        return _sine(k)

    for folder in ("serial", "forked"):
        (tmp_path / folder).mkdir()
    serial = write_pngs(_figures(tmp_path / "serial"), 80)
    figures = {path: (lambda path=path, k=k: logged(path, k))
               for k, path in enumerate(_figures(tmp_path / "forked"), start=1)}
    first = tmp_path / "forked" / "f3.png"
    forked = write_pngs(figures, 80, fork=True, first=first)
    assert [p.name for p in forked] == [p.name for p in serial]
    assert [p.read_bytes() for p in forked] == [p.read_bytes() for p in serial]
    who = {p.name: tuple(map(int, p.with_suffix(".who").read_text().split())) for p in forked}
    assert who["f3.png"][0] == os.getpid()
    assert who["f3.png"][1] < min(when for name, (_, when) in who.items() if name != "f3.png")
    assert sorted(pid == os.getpid() for pid, _ in who.values()) == [False, False, True, True, True]


def test_forked_child_error_reaches_the_caller_with_its_type(tmp_path, alone):
    """An error in a figure the child draws is raised in the caller as the error it was (here a ValueError),
    after this process drew its own figures; its own error comes first when both fail."""
    figures = _figures(tmp_path, 4)
    paths = list(figures)

    def bad():
        raise ValueError("no such column: contact.q")

    figures[paths[1]] = bad  # every second figure is the child's
    with pytest.raises(ValueError, match=r"contact\.q"):
        write_pngs(figures, 80, fork=True)
    assert paths[0].exists() and paths[2].exists()  # this process's figures were written
    figures[paths[0]] = lambda: (_ for _ in ()).throw(KeyError("own"))
    with pytest.raises(KeyError, match="own"):
        write_pngs(figures, 80, fork=True)


@pytest.fixture(scope="module")
def paper_run():
    from cosim.master import simulate
    from cosim.reaction_measures import reaction_summary
    from cosim.scenario import load_scenario
    from cosim.summary import summarize

    scenario = load_scenario("paper")
    data, info = simulate(scenario, stop_time=4.0)
    summary = summarize(data, scenario.robot, scenario.controller.v_threshold, info.wall_time_s)
    return data, {**summary, "reaction": reaction_summary(data, scenario)}, scenario


@pytest.mark.cosim
def test_run_figures_axes_where_a_layout_engine_would_put_them(paper_run):
    """The fitted left margin (no layout pass) leaves the tick labels and the y label the room that
    matplotlib's constrained layout gives them, to 3 pixels of the 770."""
    from cosim import figures

    data, summary, scenario = paper_run
    for name, make in figures.FIGURES.items():
        fig = figures._fitted(make, data, summary, scenario.robot, scenario.obstacles)
        if fig.axes[0].get_aspect() != "auto":  # Fig. 2: equal aspect, centred
            plt.close(fig)
            continue
        fitted = fig.axes[0].get_position().x0
        fig.set_layout_engine("constrained")
        fig.canvas.draw()
        assert fitted == pytest.approx(fig.axes[0].get_position().x0, abs=3 / 770), name
        assert fitted > 0.06, name  # room for labels at all
        plt.close(fig)


def test_no_fork_while_another_thread_runs(tmp_path, monkeypatch):
    """A fork copies only the calling thread: with another one running (a live view's server) every figure
    is drawn here."""
    import threading

    def refuse():
        raise AssertionError("forked while another thread ran")

    monkeypatch.setattr("os.fork", refuse)
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        paths = write_pngs(_figures(tmp_path, 3), 80, fork=True)
    finally:
        stop.set()
        other.join()
    assert all(p.exists() for p in paths)


@pytest.mark.cosim
def test_a_reused_sheet_draws_the_png_of_a_fresh_figure(paper_run, tmp_path, monkeypatch):
    """Every run figure drawn on reused axes (cosim.figure_files.sheet, after the other figures in
    reverse order left their lines, legends, limits and left margin on it) is the PNG, byte for byte,
    of the same figure on a fresh pyplot figure; and the sheet is cleared, not piled up."""
    from cosim import figure_files, figures

    data, summary, scenario = paper_run

    def draw(name, make, mode):
        path = tmp_path / f"{name}-{mode}.png"
        figure_files.save_png(figures._fitted(make, data, summary, scenario.robot, scenario.obstacles), path, 80)
        return path.read_bytes()

    backwards = {name: draw(name, make, "backwards") for name, make in reversed(figures.FIGURES.items())}
    again = {name: draw(name, make, "again") for name, make in figures.FIGURES.items()}
    _, ax = figure_files.sheet((7.0, 3.4))
    assert not ax.lines and ax.get_legend() is None and ax.get_xlim() == (0.0, 1.0)
    monkeypatch.setattr(figures, "sheet", lambda size: plt.subplots(figsize=size))
    fresh = {name: draw(name, make, "fresh") for name, make in figures.FIGURES.items()}
    assert len(set(fresh.values())) == len(fresh)  # the figures differ at all
    for name in fresh:
        assert backwards[name] == again[name] == fresh[name], name
