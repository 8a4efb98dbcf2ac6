"""Benchmark of whole co-simulation runs: real-time factor with and without the MCAP log, batches.

Besides the current code path (C inner loop, block MCAP writer) the same session measures
the former path (the Python per-step loop, one ``mcap.Writer.add_message`` per
message) so that every speed-up is a ratio measured side by side. The current run log is the one
``cosim run`` writes, the 3D topics for Foxglove included (the former path wrote the JSON topics only),
in each encoding (CDR, the default, and JSON), and the CDR log without the 3D topics; the cases take
turns, repeat after repeat, so that a change of the machine's load hits them alike.
"""

from __future__ import annotations

import io
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from ..cdr_log import Encoder
from ..master import simulate
from ..mcap_log import CHUNK_SIZE, ChunkedWriter, RunLogWriter, register_topics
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


def _run(scenario, stop, loop: str, log, folder: Path):
    """Wall time (s) of one run and its data, with the log ``log``: None, :class:`MessageWriter`, or the
    run log's ``(encoding, with the 3D topics)``."""
    t0 = time.perf_counter()
    writer = None
    if isinstance(log, tuple):
        writer = RunLogWriter(folder / "run.mcap", {"bench": {"loop": loop}}, scenario.robot.n,
                              extra=scene_topics(scenario) if log[1] else (), encoding=log[0])
    elif log is not None:
        writer = log(folder / "run.mcap", scenario.robot.n)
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
            "full_log": ("c", ("cdr", True), reps),
            "full_log_json": ("c", ("json", True), reps),
            "full_log_no_3d": ("c", ("cdr", False), reps),
            "before_no_log": ("python", None, 1 if quick else 2),
            "before_full_log": ("python", MessageWriter, 1),
        }
        data, walls, infos, sizes = None, {name: [] for name in cases}, {}, {}
        for repeat in range(reps):
            for name, (loop, log, n) in cases.items():
                if repeat >= n:
                    continue
                wall, d, infos[name] = _run(scenario, stop, loop, log, folder)
                walls[name].append(wall)
                data = data or d
                if log is not None:
                    sizes[name] = (folder / "run.mcap").stat().st_size
        for name, (loop, log, n) in cases.items():
            w = median(walls[name])
            label = "none" if log is None else (f"RunLogWriter {log[0]}" + ("" if log[1] else ", no 3D topics")
                                                if isinstance(log, tuple) else log.__name__)
            out[name] = {"loop": loop, "log": label, "wall_s": w, "realtime_factor": stop / w,
                         "rows": infos[name].rows, "repeats": n}
            if name in sizes:
                out[name]["mcap_bytes"] = sizes[name]
        out["speedup_full_log"] = out["before_full_log"]["wall_s"] / out["full_log"]["wall_s"]
        out["speedup_no_log"] = out["before_no_log"]["wall_s"] / out["no_log"]["wall_s"]

        out["logging"] = _logging_parts(data, scenario, folder)

        # a batch of runs in one process: the cost per run of a campaign
        n_batch = 3 if quick else 10
        t0 = time.perf_counter()
        for _ in range(n_batch):
            simulate(scenario, stop_time=stop)
        no_log = (time.perf_counter() - t0) / n_batch
        t0 = time.perf_counter()
        for _ in range(n_batch):
            _run(scenario, stop, "c", ("cdr", True), folder)
        full = (time.perf_counter() - t0) / n_batch
        out["batch"] = {"runs": n_batch, "s_per_run_no_log": no_log, "s_per_run_full_log": full,
                        "realtime_factor_no_log": stop / no_log, "realtime_factor_full_log": stop / full}
    return out


def _timed(fn, repeats: int = 3) -> float:
    """Median wall time of ``fn()``, s."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return median(walls)


def _logging_parts(data, scenario, folder: Path) -> dict:
    """Where the logging time goes, on the finished data of one run, per part (s for the whole run)."""
    rows = data.rows
    blocks = [(s, min(s + 1000, rows)) for s in range(0, rows, 1000)]
    encoder = Encoder(data.joints, list(range(1, len(TOPICS) + 1)))
    scene = scene_topics(scenario)[0]
    scene.register(ChunkedWriter(io.BytesIO()))  # channel ids only

    def write(encoding, cls=RunLogWriter):
        w = cls(folder / "x.mcap", {}, data.joints, encoding=encoding) if cls is RunLogWriter else cls(
            folder / "x.mcap", data.joints)
        for _, b in blocks:
            w.write(data, b)
        w.close()

    def scene_blocks():
        scene._sequence = 0
        for a, b in blocks:
            scene.blocks(data, a, b)

    messages = rows * len(TOPICS)
    parts = {"encode_json_s": _timed(lambda: [data.encode(t, a, b) for t in TOPICS for a, b in blocks]),
             "encode_cdr_s": _timed(lambda: [encoder.records(data, a, b) for a, b in blocks]),
             "write_cdr_s": _timed(lambda: write("cdr")), "write_json_s": _timed(lambda: write("json")),
             "write_per_message_writer_s": _timed(lambda: write("json", MessageWriter), 1),
             "scene_3d_s": _timed(scene_blocks)}
    per = {f"{k.removesuffix('_s')}_ns_per_message": v / messages * 1e9 for k, v in parts.items()}
    return {"messages": messages, "rows": rows, **parts, **per,
            "mcap_ns_per_message_add_message": (parts["write_per_message_writer_s"] - parts["encode_json_s"])
            / messages * 1e9}
