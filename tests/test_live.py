"""``cosim run --live``: the run served over Foxglove's WebSocket protocol, read by a client on localhost.

The client speaks the protocol as Foxglove's app does (subprotocol ``foxglove.sdk.v1``, the
one the SDK's server accepts: advertised channels as JSON, subscribe, binary message frames
of opcode 1 with the subscription id and the log time), with tornado's WebSocket client.
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import time

import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from tornado.websocket import websocket_connect

from cosim.foxglove_scene import SCENE_TOPICS
from cosim.run_data import TOPICS

pytestmark = [pytest.mark.cosim, pytest.mark.slow]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def watch(port: int, topics: list[str], seconds: float, advertised: set[str]) -> tuple[dict, dict[str, list]]:
    """Connect, wait for ``advertised`` topics, subscribe to ``topics``, and collect messages for ``seconds``."""
    deadline = time.monotonic() + 60
    while True:
        try:
            conn = await websocket_connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    channels: dict[str, dict] = {}
    while not advertised <= set(channels):
        msg = await conn.read_message()
        assert msg is not None, "the server closed before advertising"
        if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
            channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
    subs = {i: topic for i, topic in enumerate(topics, start=1)}
    await conn.write_message(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": channels[topic]["id"]} for i, topic in subs.items()]}))
    got: dict[str, list] = {topic: [] for topic in topics}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = await conn.read_message()
        if msg is None:
            break
        if isinstance(msg, bytes) and msg[0] == 1:
            sub, log_time = struct.unpack_from("<IQ", msg, 1)
            got[subs[sub]].append((log_time, time.monotonic(), msg[13:]))
    conn.close()
    return channels, got


def test_live_run_is_served_over_foxglove_websocket(tmp_path):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", "paper", "--stop-time", "4", "--live", str(port),
                             "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        channels, got = asyncio.run(watch(port, ["/controller/residual", "/tf/true"], seconds=1.5,
                                          advertised={t.name for t in TOPICS} | set(SCENE_TOPICS)))
    finally:
        out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert f"ws://127.0.0.1:{port}" in err and "wrote" in out
    assert channels["/tf/true"]["encoding"] == "protobuf" and channels["/tf/true"]["schemaName"] == \
        "foxglove.FrameTransforms"
    residual, tf = got["/controller/residual"], got["/tf/true"]
    assert len(residual) > 500 and len(tf) > 25  # 1 kHz and 50 Hz over more than half a second
    ch = channels["/controller/residual"]  # the run log's CDR message, decoded by mcap-ros2-support
    assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg"
    decode = DecoderFactory().decoder_for("cdr", Schema(id=1, name=ch["schemaName"], encoding="ros2msg",
                                                        data=ch["schema"].encode()))
    first = decode(residual[0][2])
    assert len(first.r) == 2 and len(first.threshold) == 2 and abs(first.r[0]) < first.threshold[0]
    frames = FrameTransforms.FromString(tf[-1][2])
    assert [f.child_frame_id for f in frames.transforms] == ["link1", "link2"]
    times = [t for t, _, _ in residual]
    assert times == sorted(times) and times[1] - times[0] == 1_000_000
    sim = (times[-1] - times[0]) * 1e-9  # paced to the wall clock: simulated time ~ elapsed time
    wall = residual[-1][1] - residual[0][1]
    assert 0.7 * wall < sim < 1.3 * wall + 0.05
    assert (tmp_path / "run.mcap").is_file() and (tmp_path / "summary.json").is_file()


def test_live_on_a_port_in_use_is_exit_2_and_writes_nothing(tmp_path, capsys):
    from cosim.cli import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["run", "paper", "--stop-time", "0.01", "--live", str(port), "--out", str(tmp_path / "o")]) == 2
    assert f"--live {port}: cannot serve on 127.0.0.1:{port}" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
