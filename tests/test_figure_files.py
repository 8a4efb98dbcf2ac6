"""Figures drawn in forked processes (cosim.figure_files): the same bytes as drawn here, in order, and a
figure that cannot be written raises its own error in the caller."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

from cosim.figure_files import in_parallel, parallel_workers, write_pngs

DATA = np.sin(np.linspace(0.0, 20.0, 4000))  # read by the forked workers from the parent's memory


def _sine(k: int):
    fig, ax = plt.subplots(figsize=(3.0, 2.0))
    ax.plot(DATA * k, lw=0.8)
    ax.set_title(f"sine x {k}")
    return fig


def _figures(folder, count=5):
    return {folder / f"f{k}.png": (lambda k=k: _sine(k)) for k in range(1, count + 1)}


def test_forked_workers_write_the_bytes_drawn_here_in_order(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    here = write_pngs(_figures(tmp_path / "a"), 80, workers=1)
    forked = write_pngs(_figures(tmp_path / "b"), 80, workers=2)
    assert [p.name for p in forked] == [p.name for p in here] == [f"f{k}.png" for k in range(1, 6)]
    for a, b in zip(here, forked, strict=True):
        assert a.read_bytes() == b.read_bytes() and a.stat().st_size > 1000
    assert len({p.read_bytes() for p in here}) == 5  # five different figures, not one five times


def test_results_come_back_from_the_workers_in_order():
    assert in_parallel([lambda k=k: (k, os.getpid()) for k in range(6)], workers=2)[3][0] == 3
    pids = {pid for _, pid in in_parallel([lambda k=k: (k, os.getpid()) for k in range(6)], workers=2)}
    assert os.getpid() not in pids and len(pids) >= 1


def test_a_figure_that_cannot_be_written_raises_its_oserror_here(tmp_path):
    figures = _figures(tmp_path)
    figures[tmp_path / "missing-folder" / "f.png"] = lambda: _sine(9)
    with pytest.raises(OSError, match="missing-folder"):
        write_pngs(figures, 80, workers=2)


def test_one_worker_per_core_at_most_one_per_figure():
    cores = len(os.sched_getaffinity(0))
    assert parallel_workers(1) == 1 and parallel_workers(100) == cores and parallel_workers(2) == min(2, cores)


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
