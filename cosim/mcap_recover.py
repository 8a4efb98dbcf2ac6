"""Recovering the run log of a killed run: the same file as if the writer had closed it.

A writer killed by SIGKILL (or any crash of its process) leaves no summary, data end or footer: tools
that seek to the footer first (``mcap info``, Foxglove, Lichtblick) refuse the file. The
records before the cut are intact, though: the header, the metadata (written first), and
every chunk that was closed (each is flushed whole). :func:`recover` reads them front to
back, CRCs (or a CDR log's zstd checksums) checked, stops at the first incomplete record, and writes them again through
:class:`~cosim.mcap_log.ChunkedWriter` (the messages of a chunk as one block of records, as
the run's writer adds them) with the chunk size and compression of the run log's encoding, so the
result has every index, the statistics and the footer, byte for byte what the writer would
have written had it stopped there, plus a ``run`` metadata record saying the
run did not finish (unless the log has one). The file is replaced atomically.
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Header, Metadata, Schema
from mcap.writer import MCAP0_MAGIC

from .mcap_log import CHUNK_SIZE, COMPRESSION, ZSTD_LEVEL, ChunkedWriter, MessageBlock

__all__ = ["RecoveryResult", "has_summary", "recover"]

#: Status written into the ``run`` metadata record of a recovered log that has none.
RECOVERED_STATUS = "incomplete"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_FIELDS = struct.Struct("<HIQ")  # channel, sequence, log time (then publish time, data)


@dataclass
class RecoveryResult:
    """What :func:`recover` found and wrote.

    Attributes
    ----------
    path : Path
        The recovered log (the input itself unless an output was given).
    needed : bool
        False when the log had its summary already (nothing was written).
    messages : int
        Messages kept: those of every complete chunk.
    first_s, last_s : float
        Log time of the first and last message kept, s (NaN without messages).
    metadata : list of str
        Names of the metadata records kept, in file order.
    """

    path: Path
    needed: bool
    messages: int = 0
    first_s: float = float("nan")
    last_s: float = float("nan")
    metadata: list[str] = field(default_factory=list)


def has_summary(path: Path) -> bool:
    """The log ends with a valid footer and summary (it was closed)."""
    with Path(path).open("rb") as fh:
        try:
            return make_reader(fh).get_summary() is not None
        except (McapError, EOFError, ValueError, OSError, struct.error):
            return False


_KEPT = {Opcode.HEADER: Header, Opcode.METADATA: Metadata, Opcode.CHUNK: Chunk}


def _records(fh):
    """The header, metadata and chunk records of the file front to back, up to the first incomplete record
    or the data end (message indexes and the like are skipped unread: they are rebuilt)."""
    if fh.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
        return
    while True:
        head = fh.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            return
        opcode, length = _RECORD_HEAD.unpack(head)
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            return
        body = fh.read(length)
        if len(body) < length:
            return
        if opcode in _KEPT:
            try:
                yield _KEPT[opcode].read(ReadDataStream(io.BytesIO(body)))
            except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError):
                return


def _chunk_data(chunk: Chunk) -> bytes:
    """The records of a chunk, decompressed and checked against its CRC."""
    if chunk.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"chunk compression {chunk.compression!r} is not the run log's")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _message_block(data: bytes, spans: list[tuple[int, int]]) -> MessageBlock:
    """The Message records ``data[a:b]`` of consecutive ``spans`` as one block (headers parsed, bytes kept)."""
    first, last = spans[0][0], spans[-1][1]
    heads = [_MESSAGE_FIELDS.unpack_from(data, a + 9) for a, _ in spans]
    channels, sequences, log_times = (np.array(col) for col in zip(*heads, strict=True))
    ends = np.array([b for _, b in spans], dtype=np.int64) - first
    return MessageBlock(channels.astype(np.uint16), log_times.astype(np.int64), sequences.astype(np.uint32),
                        np.frombuffer(data[first:last], dtype=np.uint8).copy(), ends)


def recover(path: Path, out: Path | None = None) -> RecoveryResult:
    """Rewrite the log ``path`` of a killed run with its indexes, summary and footer.

    Parameters
    ----------
    path : Path
        A log written by :class:`~cosim.mcap_log.RunLogWriter`.
    out : Path, optional
        Where to write the recovered log (default: replace ``path``).

    Raises
    ------
    ValueError
        ``path`` does not start with an MCAP header.
    """
    path = Path(path)
    target = Path(out) if out else path
    if has_summary(path):
        return RecoveryResult(target, needed=False)
    tmp = target.with_name(f".{target.name}.recover")
    result = RecoveryResult(target, needed=True)
    try:
        with path.open("rb") as src, tmp.open("wb") as dst:
            writer = ChunkedWriter(dst, chunk_size=CHUNK_SIZE, level=ZSTD_LEVEL)
            _replay(_records(src), writer, result, path)
            if "run" not in result.metadata:
                writer.add_metadata("run", {"status": RECOVERED_STATUS, "recovered_messages": str(result.messages)})
            writer.finish()
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    return result


def _replay(records, writer: ChunkedWriter, result: RecoveryResult, path: Path) -> None:
    """Feed the records of a damaged log to ``writer`` in their order; fill ``result``.

    The Message records of each complete chunk go in as they are (one block per run of them);
    schemas and channels are registered where they were, so the chunks come out the same.
    """
    started = False
    for record in records:
        if isinstance(record, Header):
            writer.start(profile=record.profile, library=record.library)
            started = True
        elif not started:
            break
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
            result.metadata.append(record.name)
        elif isinstance(record, Chunk):
            try:
                data = _chunk_data(record)
            except (ValueError, zstandard.ZstdError):
                break  # a damaged chunk ends what can be kept
            _replay_chunk(data, writer, result, path)
    if not started:
        raise ValueError(f"{path}: not an MCAP file (no header)")


def _replay_chunk(data: bytes, writer: ChunkedWriter, result: RecoveryResult, path: Path) -> None:
    spans: list[tuple[int, int]] = []
    pos = 0
    while pos < len(data):
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        end = pos + 9 + length
        if opcode == Opcode.MESSAGE:
            spans.append((pos, end))
        else:
            if spans:
                _add_messages(writer, _message_block(data, spans), result)
                spans = []
            body = ReadDataStream(io.BytesIO(data[pos + 9:end]))
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(body)
                if writer.register_schema(schema.name, schema.encoding, schema.data) != schema.id:
                    raise ValueError(f"{path}: schema ids are not 1, 2, ... (not a log of cosim run)")
            elif opcode == Opcode.CHANNEL:
                channel = Channel.read(body)
                if writer.register_channel(channel.topic, channel.message_encoding, channel.schema_id) != channel.id:
                    raise ValueError(f"{path}: channel ids are not 1, 2, ... (not a log of cosim run)")
                if channel.message_encoding in COMPRESSION:  # the run's topics: their encoding's chunks
                    writer.set_compression(*COMPRESSION[channel.message_encoding])
        pos = end
    if spans:
        _add_messages(writer, _message_block(data, spans), result)


def _add_messages(writer: ChunkedWriter, block: MessageBlock, result: RecoveryResult) -> None:
    writer.add_block(block)
    if result.messages == 0:
        result.first_s = int(block.log_times[0]) * 1e-9
    result.last_s = int(block.log_times[-1]) * 1e-9
    result.messages += len(block.ends)
