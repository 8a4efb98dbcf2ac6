"""Writing a run to MCAP incrementally, and reading one back into :class:`RunData`.

The run's topics (:mod:`cosim.run_data`) are ROS 2 CDR with ``ros2msg`` schemas by default
(:mod:`cosim.cdr_log`, written in C) or JSON with a ``jsonschema`` schema per topic; Foxglove's
plot panel shows every field as it is either way, and :func:`read_run` reads both (a closed
CDR log chunk by chunk through its indexes). Log time is simulation time in ns. The
writer appends blocks of rows as the simulation produces them, the messages of all topics
interleaved in log-time order (streaming readers and ``mcap doctor --strict-message-order``
expect that), and zstd-compresses them in chunks of :data:`CHUNK_SIZE`, each flushed to the
file when it closes, so a killed run loses at most the chunk being filled. The scenario and
the versions of the build go into MCAP metadata records right after the header, so they
survive a kill too.

:class:`ChunkedWriter` is the part of ``mcap.writer.Writer`` this log uses (chunked, zstd,
all indexes, statistics, summary offsets, CRCs), built from the same library's record
classes but taking a whole block of messages per call (records already laid out, as the
CDR encoder writes them, or payloads whose headers it fills in one numpy pass): the library's
``add_message`` costs about 4 us per message in Python objects, this well under 1 us with
compression. With the CRC kept, its output is byte for byte what ``Writer`` writes for the same
messages in the same order (a test compares them).
"""

from __future__ import annotations

import ctypes
import json
import struct
import zlib
from collections import defaultdict
from pathlib import Path
from typing import NamedTuple

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC

from . import cdr_log
from .defaults import LOG_ENCODING, LOG_ENCODINGS
from .run_data import TOPICS, RunData, _json_lib, json_schema

__all__ = ["CHUNK_SIZE", "COMPRESSION", "HEADER_SIZE", "ZSTD_LEVEL", "ChunkedWriter", "Compression", "MessageBlock",
           "RunLogWriter", "interleave", "read_run", "register_topics"]

#: Bytes per chunk: small enough that a killed run loses little, large enough to compress.
CHUNK_SIZE = 256 * 1024
#: zstd level of the run log: on these JSON messages level 1 is both faster and smaller than
#: mcap.Writer's 3 (measured on the paper run: 1.1 MB against 1.3 MB per 6 MB of messages).
ZSTD_LEVEL = 1


class Compression(NamedTuple):
    """How a log's chunks are compressed: zstd ``level``, and whether each chunk carries the CRC-32 of its
    records (else the zstd frame's own checksum guards it, :meth:`ChunkedWriter.set_compression`)."""

    level: int
    crc: bool


#: Compression of each log encoding. CDR messages are written so fast that compression is most of the
#: logging time: zstd's fast level -3 with the frame checksum costs about a third of level 1 with the
#: CRC, for files 6 % larger (paper run, README, Speed).
COMPRESSION = {"json": Compression(ZSTD_LEVEL, True), "cdr": Compression(-3, False)}
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time
HEADER_SIZE = _MESSAGE_HEAD.size
_MESSAGE_DTYPE = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                           ("log_time", "<u8"), ("publish_time", "<u8")])  # packed: the same 31 bytes


class MessageBlock(NamedTuple):
    """Message records of any channels laid out in one buffer, in the order they are to be written.

    ``records`` holds each record as a :data:`HEADER_SIZE`-byte hole (filled by the writer) then the
    payload; ``ends`` is the end offset of each record. ``channels``, ``log_times`` (ns, also the
    publish times) and ``sequences`` have one entry per record.
    """

    channels: np.ndarray
    log_times: np.ndarray
    sequences: np.ndarray
    records: np.ndarray
    ends: np.ndarray

    @classmethod
    def of_channel(cls, channel_id: int, log_times, records: np.ndarray, ends: np.ndarray,
                   first_sequence: int) -> MessageBlock:
        """A block of one channel, sequence numbers counting from ``first_sequence``."""
        n = len(ends)
        return cls(np.full(n, channel_id, dtype=np.uint16), np.asarray(log_times, dtype=np.int64),
                   np.arange(first_sequence, first_sequence + n, dtype=np.uint32), records,
                   np.asarray(ends, dtype=np.int64))

    @classmethod
    def of_rows(cls, channel_id: int, log_times, payloads: np.ndarray, sequences) -> MessageBlock:
        """A block of one channel from payloads of one size, one per row of a (rows, size) uint8 array."""
        rows, size = payloads.shape
        records = np.zeros((rows, HEADER_SIZE + size), dtype=np.uint8)
        records[:, HEADER_SIZE:] = payloads
        return cls(np.full(rows, channel_id, dtype=np.uint16), np.asarray(log_times, dtype=np.int64),
                   np.asarray(sequences, dtype=np.uint32), records.ravel(),
                   np.arange(1, rows + 1, dtype=np.int64) * (HEADER_SIZE + size))

    @classmethod
    def of_payloads(cls, channel_id: int, log_times, payloads: list[bytes], sequences) -> MessageBlock:
        """A block of one channel from separate payloads (e.g. serialized protobuf messages)."""
        blob = b"".join(b"\0" * HEADER_SIZE + p for p in payloads)
        ends = np.cumsum([HEADER_SIZE + len(p) for p in payloads], dtype=np.int64)
        return cls(np.full(len(payloads), channel_id, dtype=np.uint16), np.asarray(log_times, dtype=np.int64),
                   np.asarray(sequences, dtype=np.uint32), np.frombuffer(blob, dtype=np.uint8).copy(), ends)


def interleave(blocks: list[MessageBlock]) -> MessageBlock:
    """One block of all records of ``blocks`` in log-time order; equal times keep the order of ``blocks``.

    MCAP readers that stream a file (and ``mcap doctor --strict-message-order``) expect the messages of
    all channels in log-time order, so a chunk holds a span of time, not a span of one channel.
    """
    blocks = [b for b in blocks if len(b.ends)]
    if len(blocks) <= 1:
        return blocks[0] if blocks else MessageBlock.of_payloads(0, [], [], [])
    base = np.cumsum([0] + [len(b.records) for b in blocks[:-1]])
    ends = np.concatenate([b.ends + o for b, o in zip(blocks, base, strict=True)])
    starts = np.concatenate([np.concatenate([[o], b.ends[:-1] + o]) for b, o in zip(blocks, base, strict=True)])
    log_times = np.concatenate([b.log_times for b in blocks])
    order = np.argsort(log_times, kind="stable")
    src = np.concatenate([b.records for b in blocks])
    lengths = (ends - starts)[order]
    return MessageBlock(np.concatenate([b.channels for b in blocks])[order], log_times[order],
                        np.concatenate([b.sequences for b in blocks])[order],
                        _gather(src, starts.astype(np.int64), ends, order.astype(np.int64), int(lengths.sum())),
                        np.cumsum(lengths))


def _gather(src: np.ndarray, starts: np.ndarray, ends: np.ndarray, order: np.ndarray, size: int) -> np.ndarray:
    """``src[starts[k]:ends[k]]`` for each ``k`` of ``order``, concatenated: by the kernel library's
    ``json_gather`` (a memcpy per record), else by slicing."""
    lib = _gather_lib()
    out = np.empty(size, dtype=np.uint8)
    if lib is not None:
        got = lib.json_gather(src.ctypes.data, len(src), starts.ctypes.data, ends.ctypes.data, order.ctypes.data,
                              len(order), out.ctypes.data, size)
        if got == size:
            return out
    mv = memoryview(src)
    out[:] = np.frombuffer(b"".join([mv[a:b] for a, b in zip(starts[order].tolist(), ends[order].tolist(),
                                                               strict=True)]), dtype=np.uint8)
    return out


def _gather_lib():
    lib = _json_lib()
    if lib is not None and lib.json_gather.restype is not ctypes.c_long:
        lib.json_gather.restype = ctypes.c_long
        lib.json_gather.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p,
                                    ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p, ctypes.c_long]
    return lib


class ChunkedWriter:
    """MCAP writer of zstd chunks with every index and the summary, messages added in blocks.

    Same calls and output as ``mcap.writer.Writer(stream, chunk_size, CompressionType.ZSTD)``
    with its defaults, plus :meth:`add_messages`.
    """

    def __init__(self, stream, chunk_size: int = CHUNK_SIZE, level: int = 3, crc: bool = True):
        self._out, self._chunk_size = stream, chunk_size
        self.set_compression(level, crc)  # level 3 is mcap.Writer's
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._messages, self._metadata_count, self._start, self._end = 0, 0, 0, 0
        self._reset_chunk()

    def set_compression(self, level: int, crc: bool = True) -> None:
        """zstd ``level`` of the chunks from now on, and whether each carries the CRC-32 of its records; without
        it (MCAP's CRC 0: none) the zstd frame carries its own checksum (xxhash, verified on decompression),
        about 5x cheaper to compute."""
        self._compress = zstandard.ZstdCompressor(level=level, write_checksum=not crc).compress
        self._crc = crc

    def _reset_chunk(self) -> None:
        self._parts: list = []  # bytes and uint8 arrays, joined when the chunk closes
        self._size = 0
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # channels, log times, offsets
        self._n, self._c_start, self._c_end = 0, 0, 0

    @staticmethod
    def _record(record) -> bytes:
        rb = RecordBuilder()
        record.write(rb)
        return rb.end()

    @property
    def schemas(self) -> list[Schema]:
        """The schemas registered so far, in id order."""
        return list(self._schemas)

    @property
    def channels(self) -> list[Channel]:
        """The channels registered so far, in id order."""
        return list(self._channels)

    def start(self, profile: str = "", library: str = "") -> None:
        self._out.write(MCAP0_MAGIC + self._record(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._into_chunk(self._record(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata={})
        self._channels.append(channel)
        self._into_chunk(self._record(channel))
        return channel.id

    def _into_chunk(self, rec: bytes) -> None:
        self._parts.append(rec)
        self._size += len(rec)
        if self._size > self._chunk_size:
            self._finalize_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._out.tell()
        rec = self._record(Metadata(name=name, metadata=data))
        self._out.write(rec)
        self._metadata_count += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))

    def add_messages(self, channel_id: int, log_times: list[int], payloads: list[bytes], first_sequence: int) -> None:
        """Messages of one channel, ``log_times`` (ns, also the publish times) with sequence numbers from
        ``first_sequence``; the same as one ``Writer.add_message`` per message."""
        self.add_block(MessageBlock.of_payloads(channel_id, log_times, payloads,
                                                range(first_sequence, first_sequence + len(payloads))))

    def add_block(self, block: MessageBlock) -> None:
        """Messages laid out in one buffer already (:class:`MessageBlock`), in the order given.

        The headers are filled in one numpy pass and the block is cut at chunk boundaries by slicing,
        so there is no per-message Python work; the bytes are those of one :meth:`add_messages` call
        per message in the same order.
        """
        ends = block.ends
        n = len(ends)
        if n == 0:
            return
        starts = np.concatenate([[0], ends[:-1]]).astype(np.int64)
        head = np.zeros(n, dtype=_MESSAGE_DTYPE)
        head["opcode"], head["channel"] = Opcode.MESSAGE, block.channels
        head["length"] = ends - starts - 9  # record length excludes opcode and the length field
        head["sequence"] = block.sequences
        head["log_time"] = head["publish_time"] = block.log_times
        block.records[(starts[:, None] + np.arange(HEADER_SIZE)).ravel()] = head.view(np.uint8)
        self.add_records(block.channels, block.log_times, block.records, ends)

    def add_records(self, channels: np.ndarray, log_times: np.ndarray, records: np.ndarray, ends: np.ndarray) -> None:
        """Message records laid out in one buffer with their headers filled in, in the order given (``ends``:
        the end offset of each): the part of :meth:`add_block` after the headers."""
        n = len(ends)
        if n == 0:
            return
        starts = np.concatenate([[0], ends[:-1]]).astype(np.int64)
        if self._messages == 0:
            self._start = int(log_times[0])
        self._start, self._end = min(self._start, int(log_times.min())), max(self._end, int(log_times.max()))
        counts = np.bincount(channels)  # channel ids are small: one pass, where np.unique sorted the block
        for channel_id in np.flatnonzero(counts).tolist():
            self._counts[channel_id] += int(counts[channel_id])
        self._messages += n
        a = 0
        while a < n:
            # the chunk closes after the first record that takes it past the limit, as in add_messages
            over = np.flatnonzero(self._size + ends[a:] - starts[a] > self._chunk_size)
            b = a + int(over[0]) + 1 if over.size else n
            if self._n == 0:
                self._c_start = self._c_end = int(log_times[a])
            self._c_start = min(self._c_start, int(log_times[a:b].min()))
            self._c_end = max(self._c_end, int(log_times[a:b].max()))
            self._pending.append((channels[a:b], log_times[a:b], starts[a:b] - starts[a] + self._size))
            self._n += b - a
            self._parts.append(records[starts[a]:ends[b - 1]])  # a view: the caller hands over the buffer
            self._size += int(ends[b - 1] - starts[a])
            if over.size:
                self._finalize_chunk()
            a = b

    def _finalize_chunk(self) -> None:
        if self._n == 0:
            return
        data = b"".join(self._parts)
        compressed = self._compress(data)
        start = self._out.tell()
        crc = zlib.crc32(data) if self._crc else 0
        head = struct.pack("<BQQQQII4sQ", Opcode.CHUNK, 44 + len(compressed), self._c_start, self._c_end, len(data),
                           crc, 4, b"zstd", len(compressed))  # the bytes of mcap's Chunk record
        offsets, index_bytes = _message_indexes(self._pending, start + len(head) + len(compressed))
        self._out.write(b"".join((head, compressed, index_bytes)))
        self._out.flush()  # a complete chunk reaches the file now: a kill loses only the open one
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._c_start, message_end_time=self._c_end, chunk_start_offset=start,
            chunk_length=len(head) + len(compressed), message_index_offsets=offsets,
            message_index_length=len(index_bytes), compression="zstd", compressed_size=len(compressed),
            uncompressed_size=len(data)))
        self._reset_chunk()

    def finish(self) -> None:
        """Last chunk, data end, summary (schemas, channels, statistics, indexes, offsets) and footer."""
        self._finalize_chunk()
        self._out.write(self._record(DataEnd(0)))
        summary_start = self._out.tell()
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                  (Opcode.STATISTICS, [Statistics(
                      message_count=self._messages, schema_count=len(self._schemas),
                      channel_count=len(self._channels), attachment_count=0, metadata_count=self._metadata_count,
                      chunk_count=len(self._chunk_indexes), message_start_time=self._start,
                      message_end_time=self._end, channel_message_counts=dict(self._counts))]),
                  (Opcode.CHUNK_INDEX, self._chunk_indexes), (Opcode.ATTACHMENT_INDEX, []),
                  (Opcode.METADATA_INDEX, self._metadata_indexes)]
        body, offsets = b"", []
        for opcode, records in groups:
            group = b"".join(self._record(r) for r in records)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + len(body),
                                         group_length=len(group)))
            body += group
        offset_start = summary_start + len(body)
        summary = body + b"".join(self._record(o) for o in offsets)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(summary))
        self._out.write(summary)
        self._out.write(self._record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                            summary_crc=crc)))
        self._out.write(MCAP0_MAGIC)


def _message_indexes(pending: list, at: int) -> tuple[dict[int, int], bytes]:
    """A chunk's Message Index records, to be written at file offset ``at``: one per channel, in order
    of first appearance (the order of ``mcap.Writer``'s), and the offset of each."""
    channels, times, offsets = (np.concatenate(c) if len(c) > 1 else c[0] for c in zip(*pending, strict=True))
    order = np.argsort(channels, kind="stable")  # by channel, each in record order (a radix sort of uint16)
    by_channel = channels[order]
    bounds = np.flatnonzero(np.diff(by_channel)) + 1
    lo, hi = np.concatenate([[0], bounds]), np.concatenate([bounds, [len(order)]])
    pairs = np.empty((len(order), 2), dtype="<u8")
    pairs[:, 0], pairs[:, 1] = times[order], offsets[order]
    flat = pairs.tobytes()
    found, parts = {}, []
    for k in np.argsort(order[lo]).tolist():  # a group's first record (stable sort) is the channel's first
        a, b, channel = int(lo[k]) * 16, int(hi[k]) * 16, int(by_channel[lo[k]])
        found[channel] = at
        parts.append(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + b - a, channel, b - a) + flat[a:b])
        at += len(parts[-1])
    return found, b"".join(parts)


def register_topics(writer, n: int) -> list[int]:
    """Register every topic of :data:`TOPICS` for a robot of ``n`` joints (jsonschema schema, JSON
    channel); channel ids in order.

    ``writer`` is a :class:`ChunkedWriter` or an ``mcap.writer.Writer``.
    """
    channels = []
    for topic in TOPICS:
        sid = writer.register_schema(topic.name.strip("/").replace("/", "."), "jsonschema",
                                     json.dumps(json_schema(topic, n)).encode())
        channels.append(writer.register_channel(topic.name, "json", sid))
    return channels


class RunLogWriter:
    """Incremental MCAP writer of a run.

    Parameters
    ----------
    path : Path
        Output file (opened now, so an unwritable place fails before the run starts).
    metadata : dict of str to dict of str
        Metadata records, e.g. ``{"scenario": {...}, "versions": {...}}``.
    n : int
        Joints of the run's robot (the width of the per-joint fields).
    extra : list
        More topics derived from the rows (e.g. :class:`cosim.foxglove_scene.SceneTopics`): objects with
        ``register(writer)`` and ``blocks(data, start, stop) -> list[MessageBlock]``.
    live : cosim.live.LiveView, optional
        Also publishes every message as it is written (``register(schemas, channels)``, ``send(block)``).
    encoding : {"cdr", "json"}
        Encoding of the run's topics (:data:`~cosim.defaults.LOG_ENCODINGS`): ROS 2 CDR written in C
        (:mod:`cosim.cdr_log`) or JSON with jsonschema schemas; the 3D topics are protobuf either way.
    """

    def __init__(self, path: Path, metadata: dict[str, dict[str, str]], n: int, extra: tuple = (), live=None,
                 encoding: str = LOG_ENCODING):
        if encoding not in LOG_ENCODINGS:
            raise ValueError(f"log encoding must be one of {', '.join(LOG_ENCODINGS)}, got {encoding!r}")
        self.path = Path(path)
        self.encoding = encoding
        self._fh = self.path.open("wb")
        self._w = ChunkedWriter(self._fh, chunk_size=CHUNK_SIZE, level=COMPRESSION[encoding].level,
                                crc=COMPRESSION[encoding].crc)
        self._w.start(profile="", library="sensorless")
        register = cdr_log.register_cdr_topics if encoding == "cdr" else register_topics
        self._channels = register(self._w, n)
        self._cdr = cdr_log.Encoder(n, self._channels) if encoding == "cdr" else None
        self._extra = list(extra)
        for source in self._extra:
            source.register(self._w)
        self._live = live
        if live is not None:
            live.register(self._w.schemas, self._w.channels)
        for name, record in metadata.items():
            self._w.add_metadata(name, {k: str(v) for k, v in record.items()})
        self._fh.flush()  # the metadata reach the file before the run starts: a kill keeps them
        self.rows_written = 0

    def write(self, data: RunData, stop: int) -> None:
        """Append rows ``rows_written:stop`` of ``data``."""
        start = self.rows_written
        if stop <= start:
            return
        extra = [b for source in self._extra for b in source.blocks(data, start, stop)]
        if self._cdr is not None:
            extra = interleave(extra) if extra else None
            channels, log_times, records, ends = self._cdr.records(data, start, stop, extra)
            self._w.add_records(channels, log_times, records, ends)
            block = MessageBlock(channels, log_times, None, records, ends)
        else:
            times = (data["t"][start:stop] * 1e9).round().astype(np.int64)
            block = interleave([MessageBlock.of_channel(channel, times, *data.encode_records(topic, start, stop,
                                                                                              HEADER_SIZE), start)
                                for channel, topic in zip(self._channels, TOPICS, strict=True)] + extra)
            self._w.add_block(block)
        if self._live is not None:
            self._live.send(block)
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


#: What the mcap readers raise at a file's cut (a record or field cut short: struct's error too).
_CUT = (McapError, EOFError, ValueError, struct.error)


def _messages(reader):
    """Messages of a reader in file order; stops quietly at a truncated tail."""
    try:
        yield from reader.iter_messages(log_time_order=False)
    except _CUT:
        return


def _stream_metadata(fh) -> dict[str, dict[str, str]]:
    """Metadata records of a log read front to back (they precede the chunks)."""
    out = {}
    try:
        for record in StreamReader(fh).records:
            if isinstance(record, Metadata):
                out[record.name] = dict(record.metadata)
    except _CUT:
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
        head = fh.read(len(MCAP0_MAGIC))  # a cut header is a prefix of the magic; anything else is no MCAP file
        if head and head != MCAP0_MAGIC[:len(head)]:
            raise McapError(f"{path}: does not begin with the MCAP magic")
        fh.seek(0)
        metadata: dict[str, dict[str, str]] = {}
        try:
            reader = make_reader(fh)
            for rec in reader.iter_metadata():
                metadata[rec.name] = dict(rec.metadata)
            summary = reader.get_summary()
        except _CUT:  # no summary section: a killed writer
            summary = None
        if summary is not None:
            data = _indexed_cdr(path, fh, summary)
            if data is not None:
                return data, metadata
            fh.seek(0)
            rows = list(_messages(make_reader(fh)))
        else:
            fh.seek(0)
            metadata = _stream_metadata(fh)
            fh.seek(0)
            rows = list(_messages(NonSeekingReader(fh)))
    per_topic: dict[str, list[tuple[int, bytes]]] = {t.name: [] for t in TOPICS}
    schemas = {}
    for schema, channel, message in rows:
        if channel.topic in per_topic:
            per_topic[channel.topic].append((message.log_time, message.data))
            schemas[channel.topic] = (channel.message_encoding, schema)
    count = min(len(v) for v in per_topic.values())
    times = [ns * 1e-9 for ns, _ in per_topic[TOPICS[0].name][:count]]
    payloads = {name: [m for _, m in v[:count]] for name, v in per_topic.items()}
    encodings = {encoding for encoding, _ in schemas.values()}
    if encodings == {"cdr"}:
        return _from_cdr(path, times, payloads, schemas), metadata
    if encodings - {"json"}:
        raise ValueError(f"{path}: the run's topics are in {', '.join(sorted(encodings))}, not one of "
                         f"{', '.join(LOG_ENCODINGS)}")
    msgs = {name: [json.loads(m) for m in v] for name, v in payloads.items()}
    return RunData.from_messages(times, msgs), metadata


def _indexed_cdr(path: Path, fh, summary) -> RunData | None:
    """A closed CDR log read chunk by chunk through its indexes (:func:`cosim.cdr_log.indexed_payloads`);
    ``None`` for any other log."""
    by_topic = {c.topic: c for c in summary.channels.values()}
    if any(t.name not in by_topic or by_topic[t.name].message_encoding != "cdr" for t in TOPICS):
        return None
    schemas = {t.name: ("cdr", summary.schemas[by_topic[t.name].schema_id]) for t in TOPICS}
    n = cdr_log.joints_of(schemas[TOPICS[0].name][1].data.decode())
    size = {layout.topic.name: 4 + layout.fixed for layout in cdr_log.layouts(n)}
    got = cdr_log.indexed_payloads(fh, summary, {t.name: by_topic[t.name].id for t in TOPICS}, size)
    if got is None:
        return None
    times, heads = got
    count = min(len(v) for v in times.values())
    return _from_cdr(path, (times[TOPICS[0].name][:count] * 1e-9).tolist(),
                     {t: v[:count] for t, v in heads.items()}, schemas)


def _from_cdr(path: Path, times: list[float], payloads: dict, schemas: dict) -> RunData:
    """Columns of a CDR log, each topic decoded in one numpy pass; its schemas must be the ones this version
    writes (for the joint count of its ``/plant/state`` schema)."""
    n = cdr_log.joints_of(schemas[TOPICS[0].name][1].data.decode())
    data = RunData.allocate(len(times), n)
    data["t"] = np.asarray(times, dtype=float)
    for layout in cdr_log.layouts(n):
        schema = schemas[layout.topic.name][1]
        if schema.data.decode() != layout.schema:
            raise ValueError(f"{path}: the schema {schema.name} of {layout.topic.name} is not the one this version "
                             "of cosim writes")
        data.update(cdr_log.decode(layout, payloads[layout.topic.name]))
    return data
