"""The log sink runs beside the C loop (cosim/master.py): it gets every block once, in order, final, and its
errors reach the caller."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from cosim.master import BLOCK, simulate
from cosim.scenario import load_scenario


def test_the_sink_sees_each_block_once_in_order_with_its_final_rows():
    seen, threads = [], set()

    def sink(data, stop):
        threads.add(threading.current_thread().name)
        seen.append((stop, data["state.q"][:stop].copy(), data["t"][:stop].copy()))

    data, info = simulate(load_scenario("paper"), stop_time=3.5, sink=sink, loop="c")
    stops = [s for s, _, _ in seen]
    assert stops == [BLOCK, 2 * BLOCK, 3 * BLOCK, info.rows]  # the last: the tail, from the final flush
    for stop, q, t in seen:  # what the sink read is what the run ends with: no row still being written
        np.testing.assert_array_equal(q, data["state.q"][:stop])
        np.testing.assert_array_equal(t, data["t"][:stop])
    assert any(name.startswith("sink") for name in threads)  # beside the loop, not in it


def test_an_error_of_the_sink_reaches_the_caller():
    def sink(data, stop):
        if stop >= 2 * BLOCK:
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        simulate(load_scenario("paper"), stop_time=5.0, sink=sink, loop="c")
