"""Benchmark of whole co-simulation runs: real-time factor with and without the MCAP log, batches.

Besides the current code path (C inner loop, block MCAP writer) the same session measures
the former path (the Python per-step loop, one ``mcap.Writer.add_message`` per
message) so that every speed-up is a ratio measured side by side. The current run log is the one
``cosim run`` writes, the 3D topics for Foxglove included (the former path wrote the JSON topics only).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from ..master import simulate
from ..mcap_log import CHUNK_SIZE, RunLogWriter, register_topics
from ..run import scene_topics
from ..run_data import TOPICS
from .timing import median

__all__ = ["MessageWriter", "bench_runs"]


class MessageWriter:
    """The former run log writer, the benchmark's reference: one ``Writer.add_message`` per message (same bytes)."""

    def __init__(self, path: Path, n: int):
        self._fh = Path(path).open("wb")
        self._w = Writer(self._fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="sensorless")
        self._channels = register_topics(self._w, n)
        self.rows_written = 0

    def write(self, data, stop: int) -> None:
        start = self.rows_written
        if stop <= start:
            return
        times = (data["t"][start:stop] * 1e9).round().astype("int64").tolist()
        payloads = [data.encode(topic, start, stop) for topic in TOPICS]
        add = self._w.add_message
        for seq, (ns, *row) in enumerate(zip(times, *payloads, strict=True), start=start):
            for channel, msg in zip(self._channels, row, strict=True):  # in log-time order across channels
                add(channel, ns, msg, ns, seq)
        self.rows_written = stop

    def close(self) -> None:
        self._w.finish()
        self._fh.close()


def _run(scenario, stop, loop: str, writer_cls, folder: Path):
    """Wall time (s) of one run, with the log written by ``writer_cls`` (None: no log), and its data."""
    t0 = time.perf_counter()
    writer = None
    if writer_cls is RunLogWriter:
        writer = RunLogWriter(folder / "run.mcap", {"bench": {"loop": loop}}, scenario.robot.n,
                              extra=scene_topics(scenario))
    elif writer_cls is not None:
        writer = writer_cls(folder / "run.mcap", scenario.robot.n)
    data, info = simulate(scenario, stop_time=stop, sink=writer.write if writer else None, loop=loop)
    if writer is not None:
        writer.close()
    return time.perf_counter() - t0, data, info


def bench_runs(scenario, quick: bool) -> dict:
    stop = 5.0 if quick else scenario.stop_time
    reps = 2 if quick else 3
    out: dict = {"scenario": scenario.name, "simulated_s": stop}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cases = {
            "no_log": ("c", None, reps),
            "full_log": ("c", RunLogWriter, reps),
            "before_no_log": ("python", None, 1 if quick else 2),
            "before_full_log": ("python", MessageWriter, 1),
        }
        data = None
        for name, (loop, writer, n) in cases.items():
            walls = []
            for _ in range(n):
                wall, d, info = _run(scenario, stop, loop, writer, folder)
                walls.append(wall)
                data = data or d
            w = median(walls)
            out[name] = {"loop": loop, "log": "none" if writer is None else writer.__name__, "wall_s": w,
                         "realtime_factor": stop / w, "rows": info.rows, "repeats": n}
            if writer is not None:
                out[name]["mcap_bytes"] = (folder / "run.mcap").stat().st_size
        out["speedup_full_log"] = out["before_full_log"]["wall_s"] / out["full_log"]["wall_s"]
        out["speedup_no_log"] = out["before_no_log"]["wall_s"] / out["no_log"]["wall_s"]

        # where the logging time goes, on the finished data of one run
        rows = data.rows
        t0 = time.perf_counter()
        blocks = [(s, min(s + 1000, rows)) for s in range(0, rows, 1000)]
        for topic in TOPICS:
            for a, b in blocks:
                data.encode(topic, a, b)
        encode = time.perf_counter() - t0
        logs = {}
        for cls in (RunLogWriter, MessageWriter):
            t0 = time.perf_counter()
            w = cls(folder / "x.mcap", {}, data.joints) if cls is RunLogWriter else cls(folder / "x.mcap", data.joints)
            for _, b in blocks:
                w.write(data, b)
            w.close()
            logs[cls.__name__] = time.perf_counter() - t0
        messages = rows * len(TOPICS)
        out["logging"] = {
            "messages": messages, "encode_json_s": encode, "encode_ns_per_message": encode / messages * 1e9,
            "write_block_writer_s": logs["RunLogWriter"], "write_per_message_writer_s": logs["MessageWriter"],
            "mcap_ns_per_message_block_writer": (logs["RunLogWriter"] - encode) / messages * 1e9,
            "mcap_ns_per_message_add_message": (logs["MessageWriter"] - encode) / messages * 1e9,
        }

        # a batch of runs in one process: the cost per run of a campaign
        n_batch = 3 if quick else 10
        t0 = time.perf_counter()
        for _ in range(n_batch):
            simulate(scenario, stop_time=stop)
        no_log = (time.perf_counter() - t0) / n_batch
        t0 = time.perf_counter()
        for _ in range(n_batch):
            _run(scenario, stop, "c", RunLogWriter, folder)
        full = (time.perf_counter() - t0) / n_batch
        out["batch"] = {"runs": n_batch, "s_per_run_no_log": no_log, "s_per_run_full_log": full,
                        "realtime_factor_no_log": stop / no_log, "realtime_factor_full_log": stop / full}
    return out
