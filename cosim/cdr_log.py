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

import numpy as np

from .run_data import _DTYPE, MODE_NAMES, TOPICS, RunData, Topic, _optional, _width

__all__ = ["ENCAPSULATION", "Layout", "decode", "joints_of", "layouts", "records", "register_cdr_topics", "schema_name"]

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

class _Field(ctypes.Structure):
    _fields_ = [("src", ctypes.c_void_p), ("stride", ctypes.c_int64), ("size", ctypes.c_int32),
                ("offset", ctypes.c_int32), ("names", ctypes.c_void_p), ("n_names", ctypes.c_int32),
                ("pad", ctypes.c_int32)]


class _Topic(ctypes.Structure):
    _fields_ = [("channel", ctypes.c_int32), ("fixed", ctypes.c_int32), ("first_field", ctypes.c_int32),
                ("n_fields", ctypes.c_int32)]


_NAMES = [m.encode() for m in MODE_NAMES]
_NAME_TABLE = (ctypes.c_char_p * len(_NAMES))(*_NAMES)
_P = ctypes.c_void_p
_ARGTYPES = [ctypes.c_long, _P, ctypes.c_uint32, ctypes.c_int, _P, _P, ctypes.c_long, _P, ctypes.c_long, _P, _P, _P,
             _P, _P, _P, ctypes.c_long, _P, _P, _P]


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


def _columns(data: RunData, layout: Layout, start: int, stop: int) -> list[np.ndarray]:
    """Rows ``start:stop`` of the fixed fields' columns, each C-contiguous in its CDR type (NaN for an unknown
    estimate value, as JSON leaves it out)."""
    unknown = ~data["estimate.identifiable"][start:stop] if layout.topic.short == "estimate" else None
    out = []
    for column, cdr, _, _ in layout.fields:
        arr = data[column][start:stop]
        if unknown is not None and _optional(layout.topic, column.split(".", 1)[1]):
            arr = np.where(unknown, np.nan, arr)
        out.append(np.ascontiguousarray(arr, dtype=_DTYPE[_json_type(cdr)]))
    return out


def records(data: RunData, channels: list[int], start: int, stop: int, extra=None):
    """The MCAP Message records of rows ``start:stop`` of every topic, with the records of ``extra`` (a
    :class:`~cosim.mcap_log.MessageBlock` of other topics, any log times) between them in log-time order:
    ``(channels, log_times, records, ends)`` of the records written, headers filled."""
    rows = stop - start
    n = data.joints
    times = np.ascontiguousarray((data["t"][start:stop] * 1e9).round().astype(np.int64))
    keep, fields, topics = [times], [], []
    mode = np.ascontiguousarray(data["command.mode"][start:stop], dtype=np.int32)
    keep.append(mode)
    bound = 0
    for channel, layout in zip(channels, layouts(n), strict=True):
        first = len(fields)
        for (_, _, width, offset), col in zip(layout.fields, _columns(data, layout, start, stop), strict=True):
            keep.append(col)
            fields.append(_Field(col.ctypes.data, col.strides[0] if col.ndim else 0, col.itemsize * width, offset,
                                 None, 0, 0))
        for _ in layout.strings:
            fields.append(_Field(mode.ctypes.data, mode.strides[0], 4, layout.fixed, ctypes.addressof(_NAME_TABLE),
                                 len(_NAMES), 0))
        topics.append(_Topic(channel, layout.fixed, first, len(fields) - first))
        bound += _HEADER + 4 + layout.fixed + sum(8 + max(map(len, _NAMES)) for _ in layout.strings)
    field_table = (_Field * max(len(fields), 1))(*fields)
    topic_table = (_Topic * len(topics))(*topics)
    if extra is not None and len(extra.ends):
        ex_records, ex_ends = np.ascontiguousarray(extra.records), np.ascontiguousarray(extra.ends, dtype=np.int64)
        ex_rows = np.searchsorted(times, extra.log_times, side="right").astype(np.int64)
        ex_channels = np.ascontiguousarray(extra.channels, dtype=np.uint16)
        ex_seq = np.ascontiguousarray(extra.sequences, dtype=np.uint32)
        ex_times = np.ascontiguousarray(extra.log_times, dtype=np.int64)
        keep += [ex_records, ex_ends, ex_rows, ex_channels, ex_seq, ex_times]
        n_extra, extra_len = len(ex_ends), len(ex_records)
        ptrs = [a.ctypes.data for a in (ex_records, ex_ends, ex_rows, ex_channels, ex_seq, ex_times)]
    else:
        n_extra, extra_len, ptrs = 0, 0, [None] * 6
    messages = rows * len(topics) + n_extra
    cap = rows * bound + extra_len
    out = np.empty(max(cap, 1), dtype=np.uint8)
    out_channels = np.empty(messages, dtype=np.uint16)
    out_times = np.empty(messages, dtype=np.int64)
    out_ends = np.empty(messages, dtype=np.int64)
    size = _lib()(rows, times.ctypes.data, start, len(topics), ctypes.addressof(topic_table),
                  ctypes.addressof(field_table), n_extra, ptrs[0], extra_len, *ptrs[1:], out.ctypes.data, cap,
                  out_channels.ctypes.data, out_times.ctypes.data, out_ends.ctypes.data)
    if size < 0:
        raise RuntimeError(f"cdr_records refused the block of rows {start}:{stop} (code {size})")
    return out_channels, out_times, out[:size], out_ends


# --- decoding ----------------------------------------------------------------------------------------

def joints_of(schema: str) -> int:
    """The joint count a ``/plant/state`` schema was written for (its ``q`` field's width)."""
    found = re.search(r"^float64(?:\[(\d+)\])? q\b", schema, flags=re.MULTILINE)
    if found is None:
        raise ValueError("the /plant/state schema has no float64 q field: not a log of cosim run")
    return int(found.group(1) or 1)


def decode(layout: Layout, payloads: list[bytes]) -> dict[str, np.ndarray]:
    """Columns of one topic from its CDR messages (in order): one numpy view over their fixed parts."""
    size = 4 + layout.fixed
    bad = next((i for i, p in enumerate(payloads) if len(p) < size or p[:4] != ENCAPSULATION), None)
    if bad is not None:
        raise ValueError(f"topic {layout.topic.name}: message {bad} is not a little-endian CDR message of "
                         f"{size} bytes or more")
    blob = b"".join(p[4:size] for p in payloads)
    view = np.frombuffer(blob, dtype=layout.dtype, count=len(payloads))
    return {column: np.array(view[column]) for column, *_ in layout.fields}

