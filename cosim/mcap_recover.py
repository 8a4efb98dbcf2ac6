"""Recovering the run log of a killed run: the same file as if the writer had closed it.

A writer killed by SIGKILL (or a power cut) leaves no summary, data end or footer: tools
that seek to the footer first (``mcap info``, Foxglove, Lichtblick) refuse the file. The
records before the cut are intact, though: the header, the metadata (written first), and
every chunk that was closed (each is flushed whole). :func:`recover` reads them front to
back, CRCs checked, stops at the first incomplete record, and writes them again through
:class:`~cosim.mcap_log.ChunkedWriter` with the chunk size and compression of the run log,
so the result has every index, the statistics and the footer, byte for byte what the
writer would have written had it stopped there, plus a ``run`` metadata record saying the
run did not finish (unless the log has one). The file is replaced atomically.
"""

from __future__ import annotations

import contextlib
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .mcap_log import CHUNK_SIZE, ZSTD_LEVEL, ChunkedWriter

__all__ = ["RecoveryResult", "has_summary", "recover"]

#: Status written into the ``run`` metadata record of a recovered log that has none.
RECOVERED_STATUS = "incomplete"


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


def _records(fh):
    """Records of the file front to back (inside chunks), CRCs checked, up to the first damaged one."""
    with contextlib.suppress(McapError, EOFError, ValueError, struct.error):
        yield from StreamReader(fh, validate_crcs=True).records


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
    """Feed the records of a damaged log to ``writer`` in their order; fill ``result``."""
    started = False
    first = last = None
    for record in records:
        if isinstance(record, Header):
            writer.start(profile=record.profile, library=record.library)
            started = True
        elif not started:
            break
        elif isinstance(record, Schema):
            if writer.register_schema(record.name, record.encoding, record.data) != record.id:
                raise ValueError(f"{path}: schema ids are not 1, 2, ... (not a log of cosim run)")
        elif isinstance(record, Channel):
            if writer.register_channel(record.topic, record.message_encoding, record.schema_id) != record.id:
                raise ValueError(f"{path}: channel ids are not 1, 2, ... (not a log of cosim run)")
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
            result.metadata.append(record.name)
        elif isinstance(record, Message):
            writer.add_messages(record.channel_id, [record.log_time], [record.data], record.sequence)
            first = record.log_time if first is None else first
            last = record.log_time
            result.messages += 1
    if not started:
        raise ValueError(f"{path}: not an MCAP file (no header)")
    if first is not None:
        result.first_s, result.last_s = first * 1e-9, last * 1e-9
