"""The CDR run log against readers that are not ours, and against the run it logged.

The independent decoders are ``mcap-ros2-support`` (the ROS 2 decoder of the ``mcap`` Python
project: its own ``ros2msg`` parser and CDR reader) and, where node has them, Foxglove's own
``@foxglove/rosmsg`` and ``@foxglove/rosmsg2-serialization`` (``tests/js/mcap_check.cjs``). The
numbers must be the run's doubles bit for bit; the JSON option must still give what ``%.10g`` keeps.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from test_mcap_log import foxglove_reader, needs_foxglove_reader

from cosim import cdr_log
from cosim.cli import main
from cosim.master import simulate
from cosim.mcap_log import RunLogWriter, read_run
from cosim.run import scene_topics
from cosim.run_data import _NULLABLE, MODE_NAMES, NUMBER_FORMAT, TOPICS, RunData
from cosim.scenario import load_scenario

pytestmark = pytest.mark.cosim
STOP = 3.0  # s: past the collision (0.8 s) and into the collision mode


def write_log(path, data: RunData, scenario, encoding: str):
    """``data`` logged block by block as ``cosim run`` does (3D topics included)."""
    writer = RunLogWriter(path, {"scenario": {"name": scenario.name}}, data.joints, extra=scene_topics(scenario),
                          encoding=encoding)
    for stop in range(1000, data.rows + 1000, 1000):
        writer.write(data, min(stop, data.rows))
    writer.close()
    return path


def logged(data: RunData, column: str) -> np.ndarray:
    """What a log must hold of ``column``: the run's values, NaN for an estimate value while not identifiable."""
    values = data[column]
    short, name = column.split(".", 1)
    if short == "estimate" and name in _NULLABLE:
        values = np.where(data["estimate.identifiable"], values, np.nan)
    return values


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    scenario = load_scenario("paper")
    data, _ = simulate(scenario, stop_time=STOP)
    folder = tmp_path_factory.mktemp("cdr")
    return scenario, data, {enc: write_log(folder / f"{enc}.mcap", data, scenario, enc) for enc in ("cdr", "json")}


def decoded(path) -> dict[str, list]:
    """Every message of the run's topics decoded by mcap-ros2-support: topic -> [(log time, message)]."""
    out: dict[str, list] = {t.name: [] for t in TOPICS}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages(topics=list(out), log_time_order=False):
            assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
            assert schema.name == cdr_log.schema_name(next(t for t in TOPICS if t.name == channel.topic))
            out[channel.topic].append((message.log_time, msg))
    return out


def test_an_independent_ros2_decoder_reads_the_runs_doubles_bit_for_bit(paper):
    _, data, logs = paper
    msgs = decoded(logs["cdr"])
    for topic in TOPICS:
        got = msgs[topic.name]
        assert len(got) == data.rows, topic.name
        assert [t for t, _ in got] == list(np.round(data["t"] * 1e9).astype(np.int64))
        for name, *_ in topic.fields:
            values = [getattr(m, name) for _, m in got]
            if name == "mode_name":
                assert values == [MODE_NAMES[k] for k in data["command.mode"]]
                continue
            expect = logged(data, f"{topic.short}.{name}")
            np.testing.assert_array_equal(np.asarray(values, dtype=expect.dtype), expect,
                                          err_msg=f"{topic.name} {name}")
    assert {m.mode_name for _, m in msgs["/controller/command"]} == {"free", "collision"}  # both strings decoded
    assert np.isnan(msgs["/controller/contact_estimate"][0][1].distance)  # free motion: unknown


def test_read_run_of_a_cdr_log_is_the_run_bit_for_bit(paper):
    _, data, logs = paper
    back, meta = read_run(logs["cdr"])
    assert meta["scenario"] == {"name": "paper"}
    assert set(back) == set(data)
    np.testing.assert_array_equal(back["t"], np.round(data["t"] * 1e9) * 1e-9)  # log time, ns
    for column in set(data) - {"t"}:
        assert back[column].dtype == data[column].dtype, column
        np.testing.assert_array_equal(back[column], logged(data, column), err_msg=column)


def _ten_digits(values: np.ndarray) -> np.ndarray:
    return np.array([float(NUMBER_FORMAT % v) for v in values.ravel()]).reshape(values.shape)


def test_json_option_keeps_what_ten_digits_keep(paper):
    _, data, logs = paper
    back, _ = read_run(logs["json"])
    cdr, _ = read_run(logs["cdr"])
    np.testing.assert_array_equal(back["t"], cdr["t"])
    for column in set(data) - {"t"}:
        expect = logged(data, column)
        if expect.dtype == np.float64:
            expect = _ten_digits(expect)
        np.testing.assert_array_equal(back[column], expect, err_msg=column)


def test_both_encodings_in_log_time_order_with_the_3d_topics_between(paper):
    _, data, logs = paper
    for path in logs.values():
        with path.open("rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            order = [(c.topic, m.log_time) for _, c, m in reader.iter_messages(log_time_order=False)]
        times = np.array([t for _, t in order], dtype=np.int64)
        assert np.all(np.diff(times) >= 0), path.name
        assert {topic for topic, _ in order} > {t.name for t in TOPICS} | {"/tf/true", "/scene/contact"}
        first_row = [topic for topic, t in order if t == 0]
        assert first_row[:len(TOPICS)] == [t.name for t in TOPICS]  # the rows' topics first, then the 3D topics
        assert len(order) > data.rows * len(TOPICS)


@needs_foxglove_reader
def test_foxglove_decodes_every_cdr_message_to_the_same_numbers(paper):
    _, data, logs = paper
    got = foxglove_reader(logs["cdr"])
    assert got["indexed"]["ok"] and got["streamed"]["ok"], got
    topics = got["indexed"]["topics"]
    if "first" not in topics[TOPICS[0].name]:
        pytest.skip("@foxglove/rosmsg2-serialization not installed (.ci/run installs it)")
    for topic in TOPICS:
        entry = topics[topic.name]
        assert entry["encoding"] == "cdr" and entry["messages"] == data.rows
        for row, key in ((0, "first"), (-1, "last")):
            for name, *_ in topic.fields:
                value = entry[key][name]
                if name == "mode_name":
                    assert value == MODE_NAMES[data["command.mode"][row]]
                    continue
                expect = logged(data, f"{topic.short}.{name}")[row]
                value = np.asarray(value, dtype=float)
                np.testing.assert_array_equal(np.where(value == None, np.nan, value) if value.dtype == object  # noqa: E711
                                              else value, np.asarray(expect, dtype=float), err_msg=f"{topic} {name}")


def test_a_forged_schema_is_refused_naming_the_topic(paper, tmp_path):
    logs = paper[2]
    blob = logs["cdr"].read_bytes()
    schema = cdr_log.layouts(2)[2].schema.encode()  # /controller/residual
    assert blob.count(schema) == 1  # in the summary (the first chunk is compressed)
    forged = schema.replace(b"float64[2] threshold", b"float64[2] thresh0ld")
    (tmp_path / "forged.mcap").write_bytes(blob.replace(schema, forged))
    with pytest.raises(ValueError, match="/controller/residual"):
        read_run(tmp_path / "forged.mcap")


def test_a_mode_without_a_name_is_refused_by_the_c_encoder(paper):
    _, data, _ = paper
    bad = RunData({k: v.copy() for k, v in data.items()})
    bad["command.mode"][7] = len(MODE_NAMES)
    with pytest.raises(RuntimeError, match="cdr_records refused the block of rows 0:10"):
        cdr_log.records(bad, [1, 2, 3, 4, 5], 0, 10)
    channels, _, records, ends = cdr_log.records(data, [1, 2, 3, 4, 5], 0, 10)
    assert len(ends) == 50 and list(channels[:5]) == [1, 2, 3, 4, 5] and ends[-1] == len(records)


def _close(a, b, where: str = "$") -> list[str]:
    """Where two summaries differ beyond what JSON's 10 significant digits explain (anything but a float: at
    all). A figure made of differences of logged values (a torque jump per sample, the impact speed from
    joint angles 1 ms apart) carries the rounding amplified: 3e-7 relative at most on the paper run."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{where}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in _close(a[k], b[k], f"{where}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _close(x, y, f"{where}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        return [] if a == pytest.approx(b, rel=1e-6, abs=1e-12) else [f"{where}: {a} != {b}"]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def test_report_summary_from_a_cdr_log_is_the_runs_and_from_json_within_its_rounding(tmp_path):
    summaries = {}
    for enc in ("cdr", "json"):
        out = tmp_path / f"run-{enc}"
        assert main(["run", "paper", "--stop-time", str(STOP), "--out", str(out), "--log-encoding", enc]) == 0
        assert main(["report", str(out / "run.mcap"), "--out", str(tmp_path / f"report-{enc}")]) == 0
        summaries[enc] = json.loads((tmp_path / f"report-{enc}" / "summary.json").read_text())
    run = json.loads((tmp_path / "run-cdr" / "summary.json").read_text())  # from the run's memory
    timing = {k for k in run if "wall" in k or "realtime" in k}
    assert timing and all(summaries["cdr"][k] is None for k in timing)  # unknown when rebuilt from a log
    assert {k: v for k, v in summaries["cdr"].items() if k not in timing} == {
        k: v for k, v in run.items() if k not in timing}  # every figure to the last bit
    assert _close(summaries["cdr"], summaries["json"]) == []
    assert _close({"x": 0.3644450144}, {"x": 0.3644451169}) == []
    assert _close({"x": 0.36444}, {"x": 0.36445}) == ["$.x: 0.36444 != 0.36445"]
    assert _close({"x": [1, "a"]}, {"x": [1, "b"]}) == ["$.x[1]: 'a' != 'b'"]


def test_the_panda_runs_topics_round_trip_on_the_mujoco_plant(tmp_path):
    """A 7-joint arm on the MuJoCo plant: fixed arrays of 7 (and 6 for s), the spatial estimate's Cartesian
    force, every topic back bit for bit, and the independent decoder agrees."""
    from cosim.engines import plant_fmu

    scenario = load_scenario("panda_contact")
    fmu = plant_fmu(scenario.robot.name, "mujoco")
    if not fmu.exists():
        pytest.fail(f"{fmu} not built: make fmu ROBOT={scenario.robot.name} ENGINE=mujoco")
    data, _ = simulate(scenario, stop_time=1.5)  # link 4 touches the sphere at 1.12 s
    log = write_log(tmp_path / "panda.mcap", data, scenario, "cdr")
    back, _ = read_run(log)
    assert back.joints == scenario.robot.n == 7 and back["command.s"].shape == (data.rows, 6)
    for column in set(data) - {"t"}:
        np.testing.assert_array_equal(back[column], logged(data, column), err_msg=column)
    assert np.isfinite(back["estimate.force_x"]).any() and np.isnan(back["estimate.distance"]).all()
    msgs = decoded(log)
    last = msgs["/controller/command"][-1][1]
    np.testing.assert_array_equal(np.asarray(last.tau), data["command.tau"][-1])
    np.testing.assert_array_equal(np.asarray(msgs["/plant/state"][-1][1].q), data["state.q"][-1])


def test_indexed_read_is_the_message_by_message_read_and_a_cut_log_reads_to_its_cut(paper, tmp_path, monkeypatch):
    """The chunk-by-chunk read through the message indexes gives what the mcap library's messages give; a log
    without its summary (a killed writer) is read message by message up to its last complete chunk."""
    import cosim.mcap_log as mcap_log

    _, data, logs = paper
    fast, meta = read_run(logs["cdr"])
    blob = logs["cdr"].read_bytes()
    with logs["cdr"].open("rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[:chunks[-2].chunk_start_offset + 100])  # into the next-to-last chunk
    partial, _ = read_run(cut)
    monkeypatch.setattr(mcap_log, "_indexed_cdr", lambda *a: None)
    slow, meta_slow = read_run(logs["cdr"])
    assert meta == meta_slow and set(fast) == set(slow)
    for column in fast:
        np.testing.assert_array_equal(fast[column], slow[column], err_msg=column)
    assert 0 < partial.rows < data.rows
    for column in fast:
        np.testing.assert_array_equal(partial[column], fast[column][:partial.rows], err_msg=column)


def test_an_unknown_log_encoding_is_refused_before_any_file(tmp_path, capsys):
    with pytest.raises(ValueError, match="log encoding must be one of cdr, json, got 'xml'"):
        RunLogWriter(tmp_path / "run.mcap", {}, 2, encoding="xml")
    assert not (tmp_path / "run.mcap").exists()
    with pytest.raises(SystemExit) as exit_code:
        main(["run", "paper", "--out", str(tmp_path / "out"), "--log-encoding", "xml"])
    assert exit_code.value.code == 2 and "--log-encoding: invalid choice: 'xml'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("encoding", ["cdr", "json"])
def test_a_log_cut_inside_a_message_index_is_read_to_its_last_chunk(paper, tmp_path, encoding):
    """A kill can cut the file in a chunk's message index (written after the chunk): the mcap readers raise
    struct's error there, which ends what is read like any other cut."""
    _, data, logs = paper
    blob = logs[encoding].read_bytes()
    with logs[encoding].open("rb") as fh:
        chunk = make_reader(fh).get_summary().chunk_indexes[1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[:chunk.chunk_start_offset + chunk.chunk_length + 30])  # 30 bytes into its indexes
    back, _ = read_run(cut)
    assert 0 < back.rows < data.rows
    expect = data["state.q_meas"][:back.rows]
    np.testing.assert_array_equal(back["state.q_meas"], _ten_digits(expect) if encoding == "json" else expect)
