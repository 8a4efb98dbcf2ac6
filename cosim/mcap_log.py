"""Writing a run to MCAP incrementally, and reading one back into :class:`RunData`.

Messages are JSON with a ``jsonschema`` schema per topic (:mod:`cosim.run_data`), so
Foxglove's plot panel shows every field as it is. Log time is simulation time in ns. The
writer appends blocks of rows as the simulation produces them and zstd-compresses them in
chunks of :data:`CHUNK_SIZE`, so a killed run leaves every completed chunk readable. The
scenario and the versions of the build go into MCAP metadata records.
"""

from __future__ import annotations

import json
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from .run_data import TOPICS, RunData, json_schema

__all__ = ["CHUNK_SIZE", "RunLogWriter", "read_run"]

#: Bytes per chunk: small enough that a killed run loses little, large enough to compress.
CHUNK_SIZE = 256 * 1024


class RunLogWriter:
    """Incremental MCAP writer of a run.

    Parameters
    ----------
    path : Path
        Output file (opened now, so an unwritable place fails before the run starts).
    metadata : dict of str to dict of str
        Metadata records, e.g. ``{"scenario": {...}, "versions": {...}}``.
    """

    def __init__(self, path: Path, metadata: dict[str, dict[str, str]]):
        self.path = Path(path)
        self._fh = self.path.open("wb")
        self._w = Writer(self._fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="sensorless")
        self._channels = []
        for topic in TOPICS:
            sid = self._w.register_schema(topic.name.strip("/").replace("/", "."), "jsonschema",
                                          json.dumps(json_schema(topic)).encode())
            self._channels.append(self._w.register_channel(topic.name, "json", sid))
        for name, record in metadata.items():
            self._w.add_metadata(name, {k: str(v) for k, v in record.items()})
        self.rows_written = 0

    def write(self, data: RunData, stop: int) -> None:
        """Append rows ``rows_written:stop`` of ``data``."""
        start = self.rows_written
        if stop <= start:
            return
        times = (data["t"][start:stop] * 1e9).round().astype("int64").tolist()
        for channel, topic in zip(self._channels, TOPICS):
            add = self._w.add_message
            for seq, (ns, msg) in enumerate(zip(times, data.encode(topic, start, stop)), start=start):
                add(channel, ns, msg, ns, seq)
        self.rows_written = stop

    def add_metadata(self, name: str, record: dict) -> None:
        """Add a metadata record (e.g. the run's final status) before closing."""
        if not self._fh.closed:
            self._w.add_metadata(name, {k: str(v) for k, v in record.items()})

    def close(self) -> None:
        """Write the summary section and close the file (idempotent)."""
        if self._fh.closed:
            return
        self._w.finish()
        self._fh.close()


def _messages(reader):
    """Messages of a reader in file order; stops quietly at a truncated tail."""
    try:
        yield from reader.iter_messages(log_time_order=False)
    except (McapError, EOFError, ValueError):
        return


def _stream_metadata(fh) -> dict[str, dict[str, str]]:
    """Metadata records of a log read front to back (they precede the chunks)."""
    out = {}
    try:
        for record in StreamReader(fh).records:
            if isinstance(record, Metadata):
                out[record.name] = dict(record.metadata)
    except (McapError, EOFError, ValueError):
        pass
    return out


def read_run(path: Path) -> tuple[RunData, dict[str, dict[str, str]]]:
    """Read a run log into columns and its metadata.

    A log whose writer was killed (no summary section) is read up to its last complete
    chunk; rows missing on some topic at the cut are dropped so every column has the same
    length.
    """
    path = Path(path)
    with path.open("rb") as fh:
        metadata: dict[str, dict[str, str]] = {}
        try:
            reader = make_reader(fh)
            for rec in reader.iter_metadata():
                metadata[rec.name] = dict(rec.metadata)
            fh.seek(0)
            rows = list(_messages(make_reader(fh)))
        except (McapError, EOFError, ValueError):  # no summary section: a killed writer
            fh.seek(0)
            metadata = _stream_metadata(fh)
            fh.seek(0)
            rows = list(_messages(NonSeekingReader(fh)))
    per_topic: dict[str, list[tuple[int, dict]]] = {t.name: [] for t in TOPICS}
    for _schema, channel, message in rows:
        if channel.topic in per_topic:
            per_topic[channel.topic].append((message.log_time, json.loads(message.data)))
    count = min(len(v) for v in per_topic.values())
    times = [ns * 1e-9 for ns, _ in per_topic[TOPICS[0].name][:count]]
    msgs = {name: [m for _, m in v[:count]] for name, v in per_topic.items()}
    return RunData.from_messages(times, msgs), metadata
