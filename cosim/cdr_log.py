"""The run log's binary encoding: ROS 2 CDR messages with ``ros2msg`` schemas, written in C, read with numpy.

Foxglove decodes CDR with ``ros2msg`` schemas natively (message encoding ``cdr``, schema encoding
``ros2msg``), so the plot panel shows every field as with the JSON encoding; a message is the
topic's fields of :data:`cosim.run_data.TOPICS` in order, numbers as ``float64`` (fixed arrays
``float64[n]`` for the per-joint fields), integers ``int32``, flags ``bool``, and the supervisor's
mode name a ``string`` (moved to the end, so every other field sits at a fixed offset). The numbers are
the doubles of the run bit for bit (JSON keeps 10 significant digits); an unknown contact-estimate
value is NaN where JSON leaves the key out.

Why this layout: every message but the command's (whose string varies) has one size, so
:func:`records` lays the MCAP Message records of a whole block of rows, all topics interleaved in
log-time order with the 3D topics' records between them, in one call of the kernel library's
``cdr_records`` (``cosim/c/cdr_rows.c``), a memcpy per field; and :func:`decode` turns a topic's
messages back into columns with one numpy view of a structured dtype. Measured on the ``paper``
run (README, Speed): encoding costs a few tens of ns per message against ~280 ns for the C JSON
encoder, and the messages are a third of the JSON bytes before compression.
"""

from __future__ import annotations

import ctypes
import re
import struct
import zlib

import numpy as np
import zstandard

from .run_data import _DTYPE, MODE_NAMES, TOPICS, RunData, Topic, _optional, _width

__all__ = ["ENCAPSULATION", "Encoder", "Layout", "decode", "joints_of", "layouts", "records", "register_cdr_topics",
           "schema_name"]

#: CDR encapsulation header of every message: little-endian plain CDR (CDR_LE), no options.
ENCAPSULATION = b"\x00\x01\x00\x00"
#: Package of the schemas' names (``sensorless/msg/PlantState`` ...).
PACKAGE = "sensorless"
_CDR_TYPE = {"number": ("float64", 8), "integer": ("int32", 4), "boolean": ("bool", 1)}
_HEADER = 31  # bytes of an MCAP Message record before its data (mcap_log.HEADER_SIZE)


def schema_name(topic: Topic) -> str:
    """``sensorless/msg/<Type>`` of a topic: its name in CamelCase (``/plant/state`` -> ``PlantState``)."""
    parts = re.split(r"[/_]", topic.name.strip("/"))
    return f"{PACKAGE}/msg/" + "".join(p[:1].upper() + p[1:] for p in parts)


class Layout:
    """One topic's CDR message for a robot of ``n`` joints: its fields' offsets, its schema, its dtype.

    ``fields`` holds ``(column, cdr_type, width, offset)`` of the fixed part, in order; offsets count
    from the end of the encapsulation header (CDR aligns each primitive to its size from there);
    ``fixed`` is the bytes up to the strings; ``strings`` the string fields, ``(name, schema line)``, which
    come after all others (``mode_name``: the name of ``command.mode`` in :data:`MODE_NAMES`).
    """

    def __init__(self, topic: Topic, n: int):
        self.topic, self.n = topic, n
        self.fields, self.strings, lines = [], [], [f"# {topic.title}"]
        at = 0
        for name, jtype, width, unit, desc in topic.fields:
            width = _width(width, n)
            note = f"  # {desc}" + (f" [{unit}]" if unit else "") + ("; NaN when unknown" if _optional(topic, name)
                                                                    else "")
            if jtype == "string":  # moved to the end: what follows a string would move with its length
                self.strings.append((name, f"string {name}{note}"))
                continue
            cdr, size = _CDR_TYPE[jtype]
            if name == "mode":
                lines += [f"int32 {m.upper()}={k}" for k, m in enumerate(MODE_NAMES)]
            at = -(-at // size) * size
            self.fields.append((f"{topic.short}.{name}", cdr, width, at))
            lines.append(f"{cdr}{f'[{width}]' if width > 1 else ''} {name}{note}")
            at += size * width
        self.fixed = at
        self.schema = "\n".join(lines + [line for _, line in self.strings]) + "\n"
        self.dtype = np.dtype({"names": [f[0] for f in self.fields],
                               "formats": [(_DTYPE[_json_type(c)], (w,)) if w > 1 else _DTYPE[_json_type(c)]
                                           for _, c, w, _ in self.fields],
                               "offsets": [f[3] for f in self.fields], "itemsize": max(self.fixed, 1)})


def _json_type(cdr: str) -> str:
    return {v[0]: k for k, v in _CDR_TYPE.items()}[cdr]


_LAYOUTS: dict = {}


def layouts(n: int) -> list[Layout]:
    """The :class:`Layout` of every topic of :data:`TOPICS` for ``n`` joints, in order."""
    if n not in _LAYOUTS:
        _LAYOUTS[n] = [Layout(topic, n) for topic in TOPICS]
    return _LAYOUTS[n]


def register_cdr_topics(writer, n: int) -> list[int]:
    """Register every topic of :data:`TOPICS` (``ros2msg`` schema, ``cdr`` channel); channel ids in order."""
    channels = []
    for layout in layouts(n):
        sid = writer.register_schema(schema_name(layout.topic), "ros2msg", layout.schema.encode())
        channels.append(writer.register_channel(layout.topic.name, "cdr", sid))
    return channels


# --- encoding: the kernel library's cdr_records ------------------------------------------------------

#: cdr_field of cosim/c/cdr_rows.c (pointers as uint64).
_FIELD = np.dtype([("src", "<u8"), ("stride", "<i8"), ("size", "<i4"), ("offset", "<i4"), ("names", "<u8"),
                   ("n_names", "<i4"), ("pad", "<i4"), ("known", "<u8"), ("known_stride", "<i8")])
#: cdr_topic of cosim/c/cdr_rows.c.
_TOPIC = np.dtype([("channel", "<i4"), ("fixed", "<i4"), ("first_field", "<i4"), ("n_fields", "<i4")])
_NAMES = [m.encode() for m in MODE_NAMES]
_NAME_TABLE = (ctypes.c_char_p * len(_NAMES))(*_NAMES)
_P = ctypes.c_void_p
_ARGTYPES = [ctypes.c_long, _P, ctypes.c_uint32, ctypes.c_int, _P, _P, ctypes.c_long, _P, ctypes.c_long, _P, _P, _P,
             _P, _P, _P, ctypes.c_long, _P, _P, _P, ctypes.c_long]


def _lib():
    from .kernel import build_error, load_kernel

    kernel = load_kernel()
    if kernel is None:
        raise RuntimeError(f"the CDR log is written by the kernel library, which could not be built: {build_error()}"
                           " (use --log-encoding json)")
    fn = kernel.lib.cdr_records
    if fn.restype is not ctypes.c_long:
        fn.restype, fn.argtypes = ctypes.c_long, _ARGTYPES
    return fn


def _address(arr: np.ndarray) -> int:
    return arr.__array_interface__["data"][0]


class Encoder:
    """The MCAP Message records of the run's topics on ``channels`` for a robot of ``n`` joints, block by block.

    The field and topic tables of ``cdr_records`` are laid out once; a block only points them at its rows.
    """

    def __init__(self, n: int, channels: list[int]):
        self._lib = _lib()
        fields, topics, self._columns, self.bound = [], [], [], 0
        for channel, layout in zip(channels, layouts(n), strict=True):
            first = len(fields)
            for column, cdr, width, offset in layout.fields:
                dtype = np.dtype(_DTYPE[_json_type(cdr)])
                known = "estimate.identifiable" if _optional(layout.topic, column.split(".", 1)[1]) else None
                self._columns.append((column, dtype, known))
                fields.append((0, 0, dtype.itemsize * width, offset, 0, 0, 0, 0, 0))
            for _ in layout.strings:
                self._columns.append(("command.mode", np.dtype(np.int32), None))
                fields.append((0, 0, 4, layout.fixed, ctypes.addressof(_NAME_TABLE), len(_NAMES), 0, 0, 0))
            topics.append((channel, layout.fixed, first, len(fields) - first))
            self.bound += _HEADER + 4 + layout.fixed + len(layout.strings) * (8 + max(map(len, _NAMES)))
        self._fields = np.array(fields, dtype=_FIELD)
        self._topics = np.array(topics, dtype=_TOPIC)
        self._bound = None  # the columns the table was last pointed at, with their addresses

    def _point(self, data: RunData, start: int) -> list[np.ndarray]:
        """Point the field table at row ``start`` of ``data``'s columns; the arrays it points into (a column
        that is not C-contiguous in its CDR type is copied, e.g. the mode of a decoded log). The addresses of
        the run's columns are taken once: a block of the same columns only moves them by its rows."""
        given = [data[column] for column, _, _ in self._columns] + [data["estimate.identifiable"]]
        if self._bound is None or any(a is not b for a, b in zip(given, self._bound[0], strict=True)):
            self._bound = (given, *self._addresses(given))
        _, keep, src, known = self._bound
        self._fields["src"] = src + start * self._fields["stride"]
        self._fields["known"] = np.where(known > 0, known + start, 0)
        return keep

    def _addresses(self, given: list[np.ndarray]):
        """The arrays the table points into, the address of each field's row 0 and of its known-flag's (0:
        none); the table's strides set."""
        keep, src, stride, known = [], [], [], []
        mask = given[-1]
        if mask.dtype != np.bool_ or not mask.flags.c_contiguous:
            mask = np.ascontiguousarray(mask, dtype=np.bool_)
        for arr, (_, dtype, flag) in zip(given, self._columns, strict=False):
            if arr.dtype != dtype or not arr.flags.c_contiguous:
                arr = np.ascontiguousarray(arr, dtype=dtype)
            keep.append(arr)
            src.append(_address(arr))
            stride.append(arr.strides[0] if arr.ndim else 0)
            known.append(0 if flag is None else _address(mask))
        keep.append(mask)
        self._fields["stride"] = stride
        self._fields["known_stride"] = [0 if a == 0 else 1 for a in known]
        return keep, np.array(src, dtype=np.int64), np.array(known, dtype=np.int64)  # int64: + start * stride stays int

    def records(self, data: RunData, start: int, stop: int, extra=None):
        """The records of rows ``start:stop`` of every topic, with the records of ``extra`` (a
        :class:`~cosim.mcap_log.MessageBlock` of other topics, any log times, header holes) between them in
        log-time order: ``(channels, log_times, records, ends)`` of the records written, headers filled."""
        rows = stop - start
        if not 0 <= start <= stop <= data.rows:
            raise ValueError(f"rows {start}:{stop} outside the {data.rows} rows of the run")
        keep = self._point(data, start)
        times = np.round(data["t"][start:stop] * 1e9).astype(np.int64)
        if extra is not None and len(extra.ends):
            ex = [np.ascontiguousarray(extra.records, dtype=np.uint8), np.ascontiguousarray(extra.ends, dtype=np.int64),
                  np.searchsorted(times, extra.log_times, side="right").astype(np.int64),
                  np.ascontiguousarray(extra.channels, dtype=np.uint16),
                  np.ascontiguousarray(extra.sequences, dtype=np.uint32),
                  np.ascontiguousarray(extra.log_times, dtype=np.int64)]
            keep += ex
            n_extra, extra_len, ptrs = len(ex[1]), len(ex[0]), [a.ctypes.data for a in ex]
        else:
            n_extra, extra_len, ptrs = 0, 0, [None] * 6
        messages = rows * len(self._topics) + n_extra
        cap = rows * self.bound + extra_len
        out = np.zeros(max(cap, 1), dtype=np.uint8)  # the padding between fields stays zero
        channels, log_times, ends = (np.empty(messages, dtype=t) for t in (np.uint16, np.int64, np.int64))
        size = self._lib(rows, times.ctypes.data, start, len(self._topics), self._topics.ctypes.data,
                         self._fields.ctypes.data, n_extra, ptrs[0], extra_len, *ptrs[1:], out.ctypes.data, cap,
                         channels.ctypes.data, log_times.ctypes.data, ends.ctypes.data, messages)
        del keep
        if size < 0:
            raise RuntimeError(f"cdr_records refused the block of rows {start}:{stop} (code {size})")
        return channels, log_times, out[:size], ends


def records(data: RunData, channels: list[int], start: int, stop: int, extra=None):
    """:meth:`Encoder.records` of a one-off encoder."""
    return Encoder(data.joints, channels).records(data, start, stop, extra)


# --- decoding ----------------------------------------------------------------------------------------

def joints_of(schema: str) -> int:
    """The joint count a ``/plant/state`` schema was written for (its ``q`` field's width)."""
    found = re.search(r"^float64(?:\[(\d+)\])? q\b", schema, flags=re.MULTILINE)
    if found is None:
        raise ValueError("the /plant/state schema has no float64 q field: not a log of cosim run")
    return int(found.group(1) or 1)


def decode(layout: Layout, payloads: list[bytes] | np.ndarray) -> dict[str, np.ndarray]:
    """Columns of one topic from its CDR messages in order (a list of messages, or their first
    ``4 + layout.fixed`` bytes as the rows of a uint8 array): one numpy view over their fixed parts."""
    size = 4 + layout.fixed
    if isinstance(payloads, np.ndarray):
        heads = payloads[:, :4]
        bad = np.flatnonzero(np.any(heads != np.frombuffer(ENCAPSULATION, dtype=np.uint8), axis=1))
        bad = int(bad[0]) if bad.size else None
        blob = np.ascontiguousarray(payloads[:, 4:size]).tobytes()
    else:
        bad = next((i for i, p in enumerate(payloads) if len(p) < size or p[:4] != ENCAPSULATION), None)
        blob = b"".join(p[4:size] for p in payloads)
    if bad is not None:
        raise ValueError(f"topic {layout.topic.name}: message {bad} is not a little-endian CDR message of "
                         f"{size} bytes or more")
    view = np.frombuffer(blob, dtype=layout.dtype, count=len(payloads))
    return {column: np.array(view[column]) for column, *_ in layout.fields}


_RECORD = struct.Struct("<BQ")  # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start and end time, uncompressed size, CRC, compression name length


def indexed_payloads(fh, summary, channels: dict[str, int], size: dict[str, int]):
    """Log times (ns) and the first ``size[topic]`` bytes of every message of each topic, read chunk by chunk
    through the message indexes and gathered with numpy (no per-message Python); ``None`` when a chunk has
    no message index or a compression other than zstd (the caller reads message by message then).

    ``channels`` maps topic -> channel id, ``size`` topic -> bytes of the payload wanted.
    """
    times: dict[str, list] = {t: [] for t in channels}
    heads: dict[str, list] = {t: [] for t in channels}
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if index.compression not in ("zstd", "") or not index.message_index_offsets:
            return None
        fh.seek(index.chunk_start_offset)
        record = fh.read(index.chunk_length)
        _, _, raw_size, crc, name = _CHUNK_HEAD.unpack_from(record, _RECORD.size)
        body = record[_RECORD.size + _CHUNK_HEAD.size + name + 8:]
        data = zstandard.ZstdDecompressor().decompress(body, max_output_size=raw_size) if index.compression else body
        if crc and zlib.crc32(data) != crc:
            raise ValueError(f"chunk at {index.chunk_start_offset}: CRC mismatch")
        chunk = np.frombuffer(data, dtype=np.uint8)
        fh.seek(index.chunk_start_offset + index.chunk_length)
        indexes = fh.read(index.message_index_length)
        base = index.chunk_start_offset + index.chunk_length
        for topic, channel in channels.items():
            at = index.message_index_offsets.get(channel)
            if at is None:
                continue
            length = struct.unpack_from("<I", indexes, at - base + 11)[0]
            pairs = np.frombuffer(indexes, dtype="<u8", count=length // 8, offset=at - base + 15).reshape(-1, 2)
            offsets = pairs[:, 1].astype(np.int64)
            if np.any(chunk[offsets[:, None] + [9, 10]].view("<u2").ravel() != channel):
                raise ValueError(f"chunk at {index.chunk_start_offset}: a message index of {topic} points elsewhere")
            times[topic].append(pairs[:, 0].astype(np.int64))
            heads[topic].append(chunk[offsets[:, None] + _HEADER + np.arange(size[topic])])
    return ({t: np.concatenate(v) if v else np.zeros(0, np.int64) for t, v in times.items()},
            {t: np.concatenate(v) if v else np.zeros((0, size[t]), np.uint8) for t, v in heads.items()})

