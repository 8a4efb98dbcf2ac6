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
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from scipy.spatial.transform import Rotation

from cosim.cli import main
from cosim.foxglove_scene import ARROW_M_PER_N, SCENE_TOPICS
from cosim.master import simulate
from cosim.mcap_log import CHUNK_SIZE, HEADER_SIZE, RunLogWriter, read_run
from cosim.mcap_recover import has_summary, recover
from cosim.run_data import TOPICS
from cosim.scenario import load_scenario

pytestmark = pytest.mark.cosim
STOP = 6.0  # s: past the collision (0.8 s) and the switch to hybrid control (~3 s)
COSIM = [sys.executable, "-m", "cosim.cli"]


def mcap_cli() -> str | None:
    """The official ``mcap`` CLI, if installed (on the PATH or where ``go install`` puts it)."""
    found = shutil.which("mcap")
    if found:
        return found
    go_bin = Path.home() / "go" / "bin" / "mcap"
    return str(go_bin) if go_bin.is_file() else None


ROOT = Path(__file__).resolve().parent.parent
NPM = ROOT / "build" / "npm" / "node_modules"  # .ci/run installs @mcap/*, protobufjs, @foxglove/rosmsg* here


def foxglove_reader(path: Path) -> dict | None:
    """What @mcap/core (the MCAP library of Foxglove's app) reads in ``path``, indexed and streaming
    (``tests/js/mcap_check.cjs``); None when node or the packages are missing."""
    node = shutil.which("node")
    if node is None or not (NPM / "@mcap" / "core").is_dir():
        return None
    done = subprocess.run([node, str(ROOT / "tests" / "js" / "mcap_check.cjs"), str(path)], capture_output=True,
                          text=True, timeout=300, env={"NODE_PATH": str(NPM), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


needs_foxglove_reader = pytest.mark.skipif(shutil.which("node") is None or not (NPM / "@mcap" / "core").is_dir(),
                                           reason="node or @mcap/core not installed (.ci/run installs them)")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("short")
    assert main(["run", "paper", "--stop-time", str(STOP), "--out", str(out)]) == 0
    return out / "run.mcap"


@pytest.fixture(scope="module")
def json_run(tmp_path_factory):
    """The same run logged with ``--log-encoding json``."""
    out = tmp_path_factory.mktemp("short-json")
    assert main(["run", "paper", "--stop-time", str(STOP), "--out", str(out), "--log-encoding", "json"]) == 0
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


@needs_foxglove_reader
def test_foxglove_mcap_library_reads_the_log_in_order(short_run):
    got = foxglove_reader(short_run)
    indexed, streamed = got["indexed"], got["streamed"]
    assert indexed["ok"] and streamed["ok"] and streamed["footer"], got
    assert streamed["backwards"] == 0  # file order is log-time order across channels
    assert indexed["messages"] == streamed["messages"] == len(file_order(short_run))
    assert indexed["metadata"] == ["scenario", "versions", "run"]
    topics, links = indexed["topics"], range(1, load_scenario("paper").robot.n + 1)
    assert topics["/tf/true"]["frames"] == [f"link{k}" for k in links]
    assert topics["/tf/measured"]["frames"] == [f"measured/link{k}" for k in links]
    assert topics["/scene/contact"]["frames"] == ["world", "world"]
    assert {t: v["schema"] for t, v in topics.items() if v["encoding"] == "protobuf"} == SCENE_TOPICS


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


def test_every_json_schema_has_single_types_and_messages_follow_it(json_run):
    import jsonschema

    with json_run.open("rb") as fh:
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
    assert absent > 100 and present > 1000  # free motion before the contact, then the identified contact on link 2
    description = json_schemas["/controller/contact_estimate"]["properties"]["distance"]["description"]
    assert "left out when identifiable is false" in description


def test_scenario_metadata_says_the_stop_time_run(short_run, tmp_path):
    with short_run.open("rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    scenario = meta["scenario"]
    assert json.loads(scenario["json"])["stop_time"] == STOP
    assert float(scenario["stop_time"]) == STOP and float(scenario["stop_time_in_file"]) == 40.0
    data, _ = read_run(short_run)
    assert data["t"][-1] == pytest.approx(STOP)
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
    writer = RunLogWriter(log, {"scenario": {"name": "paper"}, "versions": {"mcap": "x"}}, 2)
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


def test_a_damaged_chunk_ends_what_recovery_keeps(tmp_path):
    data, _ = simulate(load_scenario("paper"), stop_time=3.0)
    log = tmp_path / "run.mcap"
    writer = RunLogWriter(log, {"scenario": {"name": "paper"}}, 2)
    for stop in range(1000, data.rows + 1, 1000):
        writer.write(data, stop)
    writer.close()
    complete, _, _ = indexed(log)
    with log.open("rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    blob = bytearray(log.read_bytes()[:chunks[-1].chunk_start_offset])  # killed: no summary
    blob[chunks[2].chunk_start_offset + chunks[2].chunk_length - 50] ^= 0xFF  # in the third chunk's data
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(blob))
    assert recover(damaged).needed
    msgs, stats, _ = indexed(damaged)
    assert msgs == complete[:len(msgs)] and stats.message_count == len(msgs)
    first_two = sum(1 for _, t, _, _ in complete if t <= chunks[1].message_end_time)
    assert first_two - len(TOPICS) - len(SCENE_TOPICS) <= len(msgs) <= first_two  # chunks 1 and 2, not 3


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
    got = foxglove_reader(log)
    assert got is None or not got["indexed"]["ok"]  # Foxglove cannot open it as it is
    kept = stream_messages(log)
    assert len(kept) > 1000
    assert main(["recover", str(log)]) == 0
    msgs, stats, meta = indexed(log)
    assert stats.message_count == len(kept)
    assert msgs == kept and meta["scenario"]["name"] == "paper" and "casadi" in meta["versions"]
    times = np.array([t for _, t, _, _ in msgs], dtype=np.int64)
    assert np.all(np.diff(times) >= 0)
    got = foxglove_reader(log)
    if got is not None:  # the library of Foxglove's app opens the recovered file, indexed and streaming
        assert got["indexed"]["ok"] and got["streamed"]["ok"] and got["streamed"]["footer"], got
        assert got["indexed"]["messages"] == len(kept) and "scenario" in got["indexed"]["metadata"]
    if mcap_cli():
        done = subprocess.run([mcap_cli(), "doctor", "--strict-message-order", str(log)], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stdout + done.stderr
    assert main(["report", str(log), "--out", str(tmp_path / "report")]) == 0


def scene_messages(path: Path) -> dict[str, list]:
    """The 3D topics decoded with Foxglove's protobuf classes: topic -> [(log time ns, message)]."""
    classes = {"foxglove.FrameTransforms": FrameTransforms, "foxglove.SceneUpdate": SceneUpdate}
    out: dict[str, list] = {}
    with path.open("rb") as fh:
        for schema, channel, m in make_reader(fh).iter_messages(log_time_order=False):
            if schema.encoding == "protobuf":
                assert channel.message_encoding == "protobuf"
                files = {f.name for f in FileDescriptorSet.FromString(schema.data).file}
                assert classes[schema.name].DESCRIPTOR.file.name in files
                out.setdefault(channel.topic, []).append((m.log_time, classes[schema.name].FromString(m.data)))
    return out


def ns_of(stamp) -> int:
    return stamp.seconds * 1_000_000_000 + stamp.nanos


@pytest.fixture(scope="module")
def scene(short_run):
    return scene_messages(short_run), read_run(short_run)[0], load_scenario("paper")


def test_3d_topics_present_with_frame_ids_and_monotonic_stamps(scene):
    msgs, _, scenario = scene
    n = scenario.robot.n
    assert set(msgs) == {"/tf/true", "/tf/measured", "/scene/bodies", "/scene/contact"}
    children = {"/tf/true": {f"link{k}" for k in range(1, n + 1)},
                "/tf/measured": {f"measured/link{k}" for k in range(1, n + 1)}}
    for topic, frames in children.items():
        times = [t for t, _ in msgs[topic]]
        assert len(times) == round(STOP * 50) + 1  # 50 Hz from t = 0 to the stop time
        assert np.all(np.diff(times) == 20_000_000)
        for t, m in msgs[topic]:
            assert {tf.child_frame_id for tf in m.transforms} == frames
            assert {tf.parent_frame_id for tf in m.transforms} == {"world"}
            assert {ns_of(tf.timestamp) for tf in m.transforms} == {t}
    known = {"world"} | children["/tf/true"] | children["/tf/measured"]
    for topic in ("/scene/bodies", "/scene/contact"):
        times = [t for t, _ in msgs[topic]]
        assert np.all(np.diff(times) > 0)
        for t, m in msgs[topic]:
            assert {e.frame_id for e in m.entities} <= known
            assert {ns_of(e.timestamp) for e in m.entities} == {t}
    assert len(msgs["/scene/bodies"]) >= STOP  # at least once a second
    bodies = msgs["/scene/bodies"][0][1].entities
    boxes = {e.id: e.cubes[0].size.x for e in bodies if e.cubes}
    assert boxes == {**{f"link{k}": link.l for k, link in enumerate(scenario.robot.links, start=1)},
                     **{f"measured/link{k}": link.l for k, link in enumerate(scenario.robot.links, start=1)}}
    (obstacles,) = [e for e in bodies if e.id == "obstacles"]
    for cyl, ob in zip(obstacles.cylinders, scenario.obstacles, strict=True):
        assert (cyl.pose.position.x, cyl.pose.position.z) == tuple(ob["center"])
        assert cyl.size.x == 2 * ob["radius"]


def _planar_reference(lengths, q):
    """Joint positions and link directions of a planar serial arm, angles from hanging down (numpy)."""
    phi = np.cumsum(q)
    u = np.stack([np.sin(phi), -np.cos(phi)], axis=1)
    joints = np.vstack([[0.0, 0.0], np.cumsum(np.asarray(lengths)[:, None] * u, axis=0)[:-1]])
    return joints, u


@pytest.mark.parametrize("topic,column", [("/tf/true", "state.q"), ("/tf/measured", "state.q_meas")])
def test_transforms_are_the_arms_kinematics(scene, topic, column):
    msgs, data, scenario = scene
    lengths = [link.l for link in scenario.robot.links]
    for t, m in msgs[topic][::7]:
        row = round(t * 1e-9 / scenario.sample_time)
        joints, u = _planar_reference(lengths, data[column][row])
        for k, tf in enumerate(m.transforms):
            assert (tf.translation.x, tf.translation.y, tf.translation.z) == pytest.approx(
                (joints[k, 0], 0.0, joints[k, 1]), abs=1e-9)  # the logged q has 10 significant digits
            r = tf.rotation
            x_axis = Rotation.from_quat([r.x, r.y, r.z, r.w]).apply([1.0, 0.0, 0.0])
            np.testing.assert_allclose(x_axis, [u[k, 0], 0.0, u[k, 1]], atol=1e-9)


def _arrow(entity):
    a = entity.arrows[0]
    tip = Rotation.from_quat([a.pose.orientation.x, a.pose.orientation.y, a.pose.orientation.z,
                              a.pose.orientation.w]).apply([1.0, 0.0, 0.0]) * (a.shaft_length + a.head_length)
    start = np.array([a.pose.position.x, a.pose.position.y, a.pose.position.z])
    return start, tip / ARROW_M_PER_N  # point (m), force (N)


def test_contact_arrows_true_and_estimated_agree(scene):
    msgs, data, scenario = scene
    point_err, force_err, both = [], [], 0
    for t, m in msgs["/scene/contact"]:
        row = round(t * 1e-9 / scenario.sample_time)
        true, estimate = m.entities
        assert (true.id, estimate.id) == ("contact/true", "contact/estimate")
        in_contact = bool(data["contact.active"][row]) and data["contact.force"][row] > 0
        assert len(true.arrows) == in_contact
        assert len(estimate.arrows) == bool(data["estimate.identifiable"][row])
        if in_contact:
            start, force = _arrow(true)
            assert start == pytest.approx([data["contact.x"][row], 0.0, data["contact.y"][row]], abs=1e-9)
            assert np.linalg.norm(force) == pytest.approx(data["contact.force"][row], rel=1e-8)
            center = np.array([*scenario.obstacles[0]["center"], 0.0])[[0, 2, 1]]  # the plane's y is world z
            outward = (start - center) / np.linalg.norm(start - center)
            np.testing.assert_allclose(force / np.linalg.norm(force), outward, atol=1e-6)  # pushes the arm off
            if estimate.arrows:
                est_start, est_force = _arrow(estimate)
                point_err.append(np.linalg.norm(est_start - start))
                force_err.append(np.linalg.norm(est_force - force) / np.linalg.norm(force))
                both += 1
    assert both > 50  # the hybrid phase: the residual identifies the contact
    assert np.median(point_err) < 0.01 and np.median(force_err) < 0.1  # m; relative


LAYOUT = Path(__file__).resolve().parent.parent / "foxglove" / "layout.json"


def _panels(tree) -> list[str]:
    return [tree] if isinstance(tree, str) else _panels(tree["first"]) + _panels(tree["second"])


def _fields(schema) -> set[str]:
    """Field names of a topic's schema: a jsonschema's properties, a ros2msg's declarations."""
    if schema.encoding == "jsonschema":
        return set(json.loads(schema.data)["properties"])
    lines = [line.split("#")[0].split() for line in schema.data.decode().splitlines()]
    return {words[1] for words in lines if len(words) == 2}


@pytest.mark.parametrize("log", ["short_run", "json_run"])
def test_foxglove_layout_refers_to_what_the_log_has(log, request):
    short_run = request.getfixturevalue(log)
    layout = json.loads(LAYOUT.read_text())
    panels = _panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    assert {p.split("!")[0] for p in panels} == {"3D", "Plot", "StateTransitions"}
    with short_run.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    assert len(paths) >= 7
    for path in paths:
        topic = max((t for t in schemas if path.startswith(t + ".")), key=len)
        field = path[len(topic) + 1:].split("[")[0]
        assert field in _fields(schemas[topic]), path
    assert {"/controller/residual.threshold", "/plant/contact.force", "/controller/command.mode_name"} <= set(paths)
    topics_3d = layout["configById"]["3D!arm"]["topics"]
    assert set(topics_3d) == {t for t, s in schemas.items() if s.encoding == "protobuf"}


def test_recover_cli_on_a_complete_log_and_on_a_non_log(short_run, tmp_path, capsys):
    before = short_run.read_bytes()
    assert main(["recover", str(short_run)]) == 0
    assert "nothing to recover" in capsys.readouterr().out
    assert short_run.read_bytes() == before  # left alone
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log\n")
    assert main(["recover", str(bad)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert bad.read_text() == "not a log\n" and not list(tmp_path.glob(".*recover"))
    assert main(["recover", str(tmp_path / "missing.mcap")]) == 2
