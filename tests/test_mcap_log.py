"""The run log as the official MCAP tools and Foxglove read it: message order, schemas, metadata.

The checks use the ``mcap`` library's own readers (CRCs validated) and, when the official
``mcap`` CLI is on the PATH (``.ci/run`` tries to install it), ``mcap doctor``.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from cosim.cli import main
from cosim.master import simulate
from cosim.mcap_log import CHUNK_SIZE, HEADER_SIZE, RunLogWriter
from cosim.mcap_recover import has_summary, recover
from cosim.run_data import TOPICS
from cosim.scenario import load_scenario

pytestmark = pytest.mark.cosim
STOP = 3.0  # s: past the collision (0.8 s) and the switch to hybrid control
COSIM = [sys.executable, "-m", "cosim.cli"]


def mcap_cli() -> str | None:
    """The official ``mcap`` CLI, if installed (on the PATH or where ``go install`` puts it)."""
    found = shutil.which("mcap")
    if found:
        return found
    go_bin = Path.home() / "go" / "bin" / "mcap"
    return str(go_bin) if go_bin.is_file() else None


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("short")
    assert main(["run", "paper", "--stop-time", str(STOP), "--out", str(out)]) == 0
    return out / "run.mcap"


def file_order(path: Path) -> list[tuple[str, int]]:
    """(topic, log time) of every message in file order, CRCs checked."""
    with path.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        return [(c.topic, m.log_time) for _, c, m in reader.iter_messages(log_time_order=False)]


def test_messages_in_log_time_order_across_channels(short_run):
    order = file_order(short_run)
    times = np.array([t for _, t in order])
    assert len({topic for topic, _ in order}) >= 5
    backwards = int(np.count_nonzero(np.diff(times.astype(np.int64)) < 0))
    assert backwards == 0, f"log time goes backwards {backwards} times in file order"
    assert times[-1] == round(STOP * 1e9)


@pytest.mark.skipif(mcap_cli() is None, reason="the official mcap CLI is not installed")
def test_mcap_doctor_strict_order(short_run):
    done = subprocess.run([mcap_cli(), "doctor", "--strict-message-order", str(short_run)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "less than the latest log time" not in done.stdout + done.stderr


def union_types(schema, where: str = "$") -> list[str]:
    """Places in a JSON schema that declare more than one type (a list of types, anyOf/oneOf): the
    JSON-schema parsers of Foxglove and Lichtblick reject them and drop the topic."""
    found = []
    if isinstance(schema, dict):
        if isinstance(schema.get("type"), list):
            found.append(f"{where}.type = {schema['type']}")
        found += [f"{where}.{k}" for k in ("anyOf", "oneOf") if k in schema]
        for key, value in schema.items():
            found += union_types(value, f"{where}.{key}")
    elif isinstance(schema, list):
        for i, value in enumerate(schema):
            found += union_types(value, f"{where}[{i}]")
    return found


def test_union_type_checker_finds_them():
    assert union_types({"properties": {"d": {"type": ["number", "null"]}}}) == ["$.properties.d.type = "
                                                                             "['number', 'null']"]
    assert union_types({"items": [{"oneOf": [{"type": "number"}]}]}) == ["$.items[0].oneOf"]
    assert union_types({"type": "object", "properties": {"x": {"type": "number"}}}) == []


def test_every_json_schema_has_single_types_and_messages_follow_it(short_run):
    import jsonschema

    with short_run.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        json_schemas = {c.topic: json.loads(schemas[c.schema_id].data) for c in summary.channels.values()
                        if schemas[c.schema_id].encoding == "jsonschema"}
        assert len(json_schemas) >= 5
        for topic, schema in json_schemas.items():
            assert union_types(schema) == [], topic
        fh.seek(0)
        absent = present = 0
        for _, channel, message in make_reader(fh).iter_messages(topics=["/controller/contact_estimate"]):
            msg = json.loads(message.data)
            jsonschema.validate(msg, json_schemas[channel.topic])
            assert None not in msg.values()
            if msg["identifiable"]:
                present += 1
                assert np.isfinite(msg["distance"]) and np.isfinite(msg["force_normal"])
            else:
                absent += 1
                assert "distance" not in msg and "force_normal" not in msg and "force_tangential" not in msg
    assert absent > 100 and present > 50  # free motion before the contact, then the identified contact on link 2
    description = json_schemas["/controller/contact_estimate"]["properties"]["distance"]["description"]
    assert "left out when identifiable is false" in description


def test_scenario_metadata_says_the_stop_time_run(short_run, tmp_path):
    with short_run.open("rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    scenario = meta["scenario"]
    assert json.loads(scenario["json"])["stop_time"] == STOP
    assert float(scenario["stop_time"]) == STOP and float(scenario["stop_time_in_file"]) == 40.0
    assert main(["report", str(short_run), "--out", str(tmp_path)]) == 0  # rebuilt over the same span
    assert json.loads((tmp_path / "summary.json").read_text())["scenario"] == "paper"


def stream_messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    """(topic, log time, sequence, payload) read front to back by the mcap library, up to a truncated tail."""
    out = []
    with path.open("rb") as fh:
        try:
            for _, channel, m in NonSeekingReader(fh, validate_crcs=True).iter_messages(log_time_order=False):
                out.append((channel.topic, m.log_time, m.sequence, m.data))
        except (McapError, EOFError, ValueError):
            pass
    return out


def indexed(path: Path):
    """Messages (as :func:`stream_messages`), statistics and metadata through the summary and index."""
    with path.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        msgs = [(c.topic, m.log_time, m.sequence, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
    return msgs, summary.statistics, meta


def test_a_log_cut_where_a_kill_leaves_it_is_recovered_to_its_last_chunk(tmp_path):
    data, _ = simulate(load_scenario("paper"), stop_time=5.0)
    log = tmp_path / "run.mcap"
    writer = RunLogWriter(log, {"scenario": {"name": "paper"}, "versions": {"mcap": "x"}})
    for stop in range(1000, data.rows + 1, 1000):
        writer.write(data, stop)
        killed = tmp_path / f"killed-{stop}.mcap"
        shutil.copy(log, killed)  # what is on disk now: a kill leaves exactly this
    writer.close()
    complete, _, _ = indexed(log)
    kept = stream_messages(killed)
    assert recover(killed).needed
    msgs, stats, meta = indexed(killed)
    assert msgs == kept == complete[:len(kept)]  # every message of the complete chunks, nothing else
    assert stats.message_count == len(kept) and stats.channel_message_counts
    lost = complete[len(kept):len(complete) - (data.rows - 5000) * len(TOPICS)]
    assert sum(HEADER_SIZE + len(m[3]) for m in lost) <= CHUNK_SIZE  # at most the chunk being filled
    assert meta["scenario"] == {"name": "paper"} and meta["versions"] == {"mcap": "x"}
    assert meta["run"]["status"] == "incomplete"
    assert not recover(killed).needed  # a second time: complete, left alone
    early = tmp_path / "killed-1000.mcap"  # cut before the first chunk closed: metadata, no message
    assert recover(early).needed and indexed(early)[2]["scenario"] == {"name": "paper"}


def test_sigkilled_run_recovers_with_cosim_recover(tmp_path):
    proc = subprocess.Popen([*COSIM, "run", "paper", "--out", str(tmp_path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    log = tmp_path / "run.mcap"
    deadline = time.time() + 60
    while not (log.exists() and log.stat().st_size > 400_000) and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert not has_summary(log)
    kept = stream_messages(log)
    assert len(kept) > 1000
    assert main(["recover", str(log)]) == 0
    msgs, stats, meta = indexed(log)
    assert stats.message_count == len(kept)
    assert msgs == kept and meta["scenario"]["name"] == "paper" and "casadi" in meta["versions"]
    times = np.array([t for _, t, _, _ in msgs], dtype=np.int64)
    assert np.all(np.diff(times) >= 0)
    if mcap_cli():
        done = subprocess.run([mcap_cli(), "doctor", "--strict-message-order", str(log)], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stdout + done.stderr
    assert main(["report", str(log), "--out", str(tmp_path / "report")]) == 0
