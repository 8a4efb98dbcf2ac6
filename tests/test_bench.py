"""The benchmark suite runs and gives sane numbers (no timing thresholds), and the fast paths equal the slow ones."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from cosim.bench import render_table, run_bench
from cosim.master import default_plant, simulate
from cosim.mcap_log import CHUNK_SIZE, ChunkedWriter, MessageBlock, interleave
from cosim.run_data import TOPICS, json_schema
from cosim.scenario import load_scenario

pytestmark = [pytest.mark.cosim, pytest.mark.compiler]


@pytest.mark.slow
def test_quick_bench_runs_and_numbers_are_sane(tmp_path):
    out = tmp_path / "results.json"
    assert run_bench(quick=True, out=out) == 0
    r = json.loads(out.read_text())
    c, p, w = r["controller"], r["plant"], r["runs"]
    for value in (c["c_ns_per_step"], c["casadi_python_ns_per_step"], c["numpy_ns_per_step"],
                  c["ctypes_ns_per_step"], p["c_ns_per_step"], p["fmpy_ns_per_step"], p["plantfmu_ns_per_step"],
                  w["no_log"]["realtime_factor"], w["full_log"]["realtime_factor"], w["batch"]["s_per_run_no_log"]):
        assert math.isfinite(value) and value > 0
    # equal work was checked before timing; a C step is no slower than a call through Python
    assert c["check"]["max_abs_diff_casadi_Nm"] < 1e-9 and c["check"]["max_abs_diff_numpy_Nm"] < 1e-9
    assert c["flops"]["total"] > 100 and c["flops_fused_step"]["total"] <= c["flops"]["total"]
    assert w["full_log"]["rows"] == w["no_log"]["rows"] == round(w["simulated_s"] / 0.001) + 1
    assert r["machine"]["cpus"] >= 1 and r["machine"]["cpu_model"]
    table = render_table(r)
    assert "real time" in table and "controller step in C" in table
    cases = {(c["scenario"], c["engine"]): c for c in r["engines"]["cases"]}
    assert set(cases) == {("paper", "native"), ("paper", "mujoco"), ("panda_contact", "mujoco")}
    for case in cases.values():
        assert case["plant"]["c_doStep_ns"] > 0 and math.isfinite(case["realtime_factor"]) and case["run_wall_s"] > 0
    assert cases["panda_contact", "mujoco"]["joints"] == load_scenario("panda_contact").robot.n
    assert "mujoco plant" in table


@pytest.mark.parametrize("fmi", ["3.0", "2.0"])
def test_c_loop_gives_the_python_loops_rows(fmi):
    scenario = load_scenario("paper")
    fast, info_c = simulate(scenario, default_plant(fmi), stop_time=4.0, loop="c")
    slow, info_p = simulate(scenario, default_plant(fmi), stop_time=4.0, loop="python")
    assert info_c.rows == info_p.rows == 4001
    assert info_c.degenerate_steps == info_p.degenerate_steps
    for key in fast:
        assert np.array_equal(fast[key], slow[key], equal_nan=fast[key].dtype.kind == "f"), key  # NaN: not estimated
    assert fast["command.mode"].max() >= 1  # the window includes the collision


def test_block_writer_writes_the_libraries_bytes():
    """The block writer's bytes are mcap.Writer's for the same messages in the same (log-time) order."""
    data, _ = simulate(load_scenario("paper"), stop_time=3.0)

    def fill(w, add):
        w.start(profile="", library="sensorless")
        channels = []
        for topic in TOPICS:
            sid = w.register_schema(topic.name, "jsonschema", json.dumps(json_schema(topic, 2)).encode())
            channels.append(w.register_channel(topic.name, "json", sid))
        w.add_metadata("scenario", {"name": "paper"})
        for start in range(0, data.rows, 1000):
            stop = min(start + 1000, data.rows)
            times = (data["t"][start:stop] * 1e9).round().astype("int64").tolist()
            add(w, [(channel, times, data.encode(topic, start, stop), start)
                    for channel, topic in zip(channels, TOPICS, strict=True)])
        w.add_metadata("run", {"status": "ok"})
        w.finish()

    def in_time_order(blocks):
        """(channel, log time, payload, sequence) row by row, the channels of a row in order."""
        rows = [list(zip([c] * len(t), t, p, range(s, s + len(t)), strict=True)) for c, t, p, s in blocks]
        return [m for row in zip(*rows, strict=True) for m in row]

    def per_message(w, blocks):
        for channel, ns, msg, seq in in_time_order(blocks):
            w.add_message(channel, ns, msg, ns, seq)

    def one_by_one(w, blocks):
        for channel, ns, msg, seq in in_time_order(blocks):
            w.add_messages(channel, [ns], [msg], seq)

    def as_block(w, blocks):
        w.add_block(interleave([MessageBlock.of_payloads(c, t, p, range(s, s + len(t))) for c, t, p, s in blocks]))

    ref, lean, records = io.BytesIO(), io.BytesIO(), io.BytesIO()
    fill(Writer(ref, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD), per_message)
    fill(ChunkedWriter(lean, CHUNK_SIZE), one_by_one)
    fill(ChunkedWriter(records, CHUNK_SIZE), as_block)
    assert len(ref.getvalue()) > 2 * CHUNK_SIZE // 10  # several chunks
    assert lean.getvalue() == ref.getvalue()
    assert records.getvalue() == ref.getvalue()
