"""The columns of a run and the MCAP topics they are logged on: one table for writing and reading.

:data:`TOPICS` is the logging contract (what Foxglove and every reader of a log rely on):
for each topic, its fields with a JSON type and a width (1 = scalar, :data:`JOINTS` = one value
per joint of the run's robot, so one table serves every robot). A run's data in memory is a
:class:`RunData`, a mapping ``"<short>.<field>" -> numpy array`` (``"contact.force"``,
``"command.tau"`` ...) with one row per control step plus ``"t"`` (s). The JSON schemas that
Foxglove reads and the message encoding/decoding are derived from the same table, so the
log and the code cannot drift apart.
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__ = ["JOINTS", "MODE_NAMES", "TANGENT", "TOPICS", "RunData", "Topic", "json_schema"]

MODE_NAMES = ("free", "collision", "hybrid")
#: Width of a per-joint field: resolved to the robot's joint count where a run is laid out.
JOINTS = "joints"
#: Width of the tangential coordinates s of eq. (12): n - 1 (a scalar for a two-joint arm).
TANGENT = "tangent"


def _width(width, n: int) -> int:
    return {JOINTS: n, TANGENT: n - 1}.get(width, width)


class Topic:
    """One MCAP topic: ``name`` (e.g. ``/plant/state``), ``short`` column prefix, fields.

    ``fields`` is a tuple of ``(name, json_type, width, unit, description)``.
    """

    def __init__(self, name: str, short: str, title: str, fields: tuple):
        self.name, self.short, self.title, self.fields = name, short, title, fields

    def columns(self) -> list[str]:
        return [f"{self.short}.{f[0]}" for f in self.fields]


TOPICS = (
    Topic("/plant/state", "state", "Plant joint state (true) and encoder readings", (
        ("q", "number", JOINTS, "rad", "true joint angles"),
        ("dq", "number", JOINTS, "rad/s", "true joint velocities"),
        ("q_meas", "number", JOINTS, "rad", "quantised encoder readings"),
    )),
    Topic("/plant/contact", "contact", "True contact of the plant (unknown to the controller)", (
        ("active", "boolean", 1, "", "a link touches an obstacle"),
        ("link", "integer", 1, "", "link in contact (0 none)"),
        ("force", "number", 1, "N", "normal contact force"),
        ("x", "number", 1, "m", "contact point x"),
        ("y", "number", 1, "m", "contact point y"),
        ("z", "number", 1, "m", "contact point z (a spatial arm's plant; 0 for a planar arm)"),
        ("angle", "number", 1, "rad", "contact point angle on the obstacle contour"),
        ("tau_contact", "number", JOINTS, "N.m", "joint torque of the contact force, J_c^T F_c (eq. 2)"),
    )),
    Topic("/controller/residual", "residual", "Generalized-momentum residual, eq. (5)", (
        ("r", "number", JOINTS, "N.m", "residual"),
        ("threshold", "number", JOINTS, "N.m", "collision threshold of each joint at this sample"),
    )),
    Topic("/controller/command", "command", "Controller output and supervisor state", (
        ("tau", "number", JOINTS, "N.m", "commanded joint torque"),
        ("mode", "integer", 1, "", "0 free, 1 collision, 2 hybrid"),
        ("mode_name", "string", 1, "", "supervisor mode"),
        ("detected_link", "integer", 1, "", "isolated link, eq. (8)"),
        ("f", "number", 1, "N.m", "||r||"),
        ("f_d", "number", 1, "N.m", "desired f"),
        ("s", "number", TANGENT, "rad/s", "s = T^# dq_est, eq. (12)"),
        ("s_d", "number", TANGENT, "rad/s", "desired s"),
        ("dq_est", "number", JOINTS, "rad/s", "estimated joint velocity"),
    )),
    Topic("/controller/contact_estimate", "estimate", "Contact identified from the residual, Sect. III", (
        ("link", "integer", 1, "", "link (0 none)"),
        ("distance", "number", 1, "m", "contact distance from the link's joint"),
        ("force_normal", "number", 1, "N", "force along the link normal"),
        ("force_tangential", "number", 1, "N", "force along the link"),
        ("moment", "number", 1, "N.m", "d * F_normal (planar), r_k (spatial): the torque on the isolated link's "
         "own joint, always identifiable"),
        ("force_x", "number", 1, "N", "spatial arm: Cartesian force at the known contact point, root frame x"),
        ("force_y", "number", 1, "N", "spatial arm: same, y"),
        ("force_z", "number", 1, "N", "spatial arm: same, z"),
        ("identifiable", "boolean", 1, "", "distance and forces are observable from r"),
    )),
)


#: Fields of the contact estimate that are unknown when the contact is not identifiable (a
#: contact on link 1 of a planar arm, or none): they are left out of the message then, so a
#: schema can declare them plain numbers (Foxglove's JSON-schema parsers reject union types
#: such as ["number", "null"]) and a plot shows a gap, not a made-up value. A planar arm's
#: estimate has no Cartesian force vector, a spatial arm's no distance or link-frame components
#: (its contact point is given, not estimated): those are NaN, so left out too.
_NULLABLE = ("distance", "force_normal", "force_tangential", "force_x", "force_y", "force_z")
_ABSENT_NOTE = "; left out when identifiable is false"


#: Numbers are logged with 10 significant digits (relative error < 5e-11, far below any
#: signal's resolution here: the finest encoder step is 7.7e-4 rad); shortest-repr
#: formatting of full doubles costs 3-4x as much and dominated the logging time.
NUMBER_FORMAT = "%.10g"


def _num_or_null(v: float) -> str:
    return NUMBER_FORMAT % v if np.isfinite(v) else "null"


def _optional(topic: Topic, name: str) -> bool:
    """A field left out of the message when its value is unknown (not finite)."""
    return topic.short == "estimate" and name in _NULLABLE


def json_schema(topic: Topic, n: int) -> dict:
    """JSON Schema (draft 2020-12) of one topic's messages for a robot of ``n`` joints: one type per
    field, never a union."""
    props = {}
    for name, jtype, width, unit, desc in topic.fields:
        width = _width(width, n)
        item = {"type": jtype, "description": f"{desc}" + (f" [{unit}]" if unit else "")
                + (_ABSENT_NOTE if _optional(topic, name) else "")}
        props[name] = item if width == 1 else {"type": "array", "items": item, "minItems": width, "maxItems": width,
                                               "description": item["description"]}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": topic.title, "type": "object",
            "properties": props, "required": [f[0] for f in topic.fields if not _optional(topic, f[0])]}


_DTYPE = {"number": np.float64, "integer": np.int32, "boolean": np.bool_, "string": object}


class RunData(dict):
    """Columns of a run: ``"t"`` plus every ``"<short>.<field>"`` of :data:`TOPICS`."""

    @classmethod
    def allocate(cls, rows: int, n: int, zeros=np.zeros) -> RunData:
        """Zero-filled columns for ``rows`` control steps of a robot of ``n`` joints, each made by ``zeros(shape,
        dtype)`` (e.g. in memory shared with the processes drawing the figures, :mod:`cosim.figure_processes`)."""
        data = cls(t=zeros(rows, dtype=np.float64))
        for topic in TOPICS:
            for name, jtype, width, _, _ in topic.fields:
                if jtype == "string":
                    continue
                width = _width(width, n)
                shape = (rows,) if width == 1 else (rows, width)
                data[f"{topic.short}.{name}"] = zeros(shape, dtype=_DTYPE[jtype])
        return data

    def truncated(self, rows: int) -> RunData:
        """The first ``rows`` rows (a run that stopped early)."""
        return RunData({k: v[:rows] for k, v in self.items()})

    @property
    def rows(self) -> int:
        """Number of control steps."""
        return len(self["t"])

    @property
    def joints(self) -> int:
        """Number of joints of the run's robot."""
        return self["state.q"].shape[1]

    def encode(self, topic: Topic, start: int, stop: int) -> list[bytes]:
        """JSON messages of ``topic`` for rows ``start:stop``, built in one pass per block.

        Non-finite numbers become null, except the distance/forces of the contact estimate, which
        are left out (key and value) when unknown: not finite or not identifiable.
        The C encoder of the kernel library (``cosim/c/json_rows.c``) writes them; without a
        kernel, :meth:`encode_reference` does, byte for byte the same.
        """
        if stop <= start:
            return []
        encoded = _encode_c(self, topic, start, stop, sep=_SEP)
        if encoded is None:
            return self.encode_reference(topic, start, stop)
        out, size, _ = encoded
        return out[:size - 1].tobytes().split(_SEP_BYTE) if size else []  # no separator after the last row

    def encode_records(self, topic: Topic, start: int, stop: int, gap: int) -> tuple[np.ndarray, np.ndarray]:
        """The messages with ``gap`` free bytes before each (for a record header) in one uint8 array,
        and the end offset of each; the free bytes are zero."""
        if stop > start:
            encoded = _encode_c(self, topic, start, stop, sep=-1, gap=gap)
            if encoded is not None:
                out, size, ends = encoded
                out = out[:size]
                if not len(ends):
                    return out, ends
                starts = np.concatenate([[0], ends[:-1]])
                out[(starts[:, None] + np.arange(gap)).ravel()] = 0
                return out, ends
        msgs = self.encode_reference(topic, start, stop)
        out = np.frombuffer(b"".join(b"\0" * gap + m for m in msgs), dtype=np.uint8).copy()
        return out, np.cumsum([gap + len(m) for m in msgs], dtype=np.int64)

    def encode_reference(self, topic: Topic, start: int, stop: int) -> list[bytes]:
        """:meth:`encode` in pure Python: the reference of the C encoder, used when there is no kernel."""
        parts, cols = [], []
        unknown = ~self["estimate.identifiable"][start:stop] if topic.short == "estimate" else None
        for i, (name, jtype, width, _, _) in enumerate(topic.fields):
            key = ("," if i else "") + f'"{name}":'
            width = _width(width, self.joints)
            if name == "mode_name":
                parts.append(key + '"%s"')
                cols.append([MODE_NAMES[m] for m in self["command.mode"][start:stop].tolist()])
                continue
            arr = self[f"{topic.short}.{name}"][start:stop]
            if _optional(topic, name):  # key and value, or nothing
                parts.append("%s")
                known = np.isfinite(arr) & ~unknown
                cols.append([key + NUMBER_FORMAT % v if ok else "" for v, ok in zip(arr.tolist(), known.tolist(),
                                                                                    strict=True)])
            elif jtype == "number":
                bad = ~np.isfinite(arr)
                fmt = "%s" if np.any(bad) else NUMBER_FORMAT
                conv = arr.T.tolist() if width > 1 else [arr.tolist()]
                if fmt == "%s":
                    conv = [[_num_or_null(v) for v in c] for c in conv]
                parts.append(key + (fmt if width == 1 else "[" + ",".join([fmt] * width) + "]"))
                cols.extend(conv)
            elif jtype == "integer":
                parts.append(key + "%d")
                cols.append(arr.tolist())
            else:
                parts.append(key + "%s")
                cols.append(["true" if b else "false" for b in arr.tolist()])
        template = "{" + "".join(parts) + "}"
        return [(template % row).encode() for row in zip(*cols, strict=True)]

    @classmethod
    def from_messages(cls, times: list[float], messages: dict[str, list[dict]]) -> RunData:
        """Rebuild columns from decoded messages per topic name (all topics share ``times``)."""
        first = messages.get(TOPICS[0].name) or [{}]
        data = cls.allocate(len(times), len(first[0].get("q", [0])))
        data["t"] = np.asarray(times, dtype=float)
        for topic in TOPICS:
            msgs = messages.get(topic.name, [])
            if len(msgs) != len(times):
                raise ValueError(f"topic {topic.name} has {len(msgs)} messages, expected {len(times)}")
            for name, jtype, _, _, _ in topic.fields:
                if jtype == "string":
                    continue
                col = [np.nan if m.get(name) is None else m[name] for m in msgs]  # absent or null: unknown
                data[f"{topic.short}.{name}"] = np.asarray(col, dtype=_DTYPE[jtype])
        return data


# --- C encoder ------------------------------------------------------------------------------------

_SEP = 0x0A  # rows are written newline-separated and split in one call; JSON here never holds a newline
_SEP_BYTE = b"\n"
_KINDS = {"number": 0, "integer": 1, "boolean": 2}
_NAME = 3
_OPTIONAL = 4
_VALUE_BOUND = 24  # bytes of the longest number or integer, as json_rows.c's VALUE_BOUND
_PLANS: dict = {}


class _Plan:
    """How one topic's rows are laid out for ``json_rows``: literals, kinds and where each column comes from."""

    def __init__(self, topic: Topic, n: int):
        self.columns = []  # (key, nullable) per field in order; key "command.mode" for mode_name
        literals, text, kinds = [], "{", []
        for i, (name, jtype, width, _, _) in enumerate(topic.fields):
            width = _width(width, n)
            text += ("," if i else "") + f'"{name}":'
            if name == "mode_name":
                literals.append(text + '"')
                text = '"'
                kinds.append(_NAME)
                self.columns.append(("command.mode", False))
                continue
            kind = _OPTIONAL if _optional(topic, name) else _KINDS[jtype]
            if kind == _OPTIONAL and (width != 1 or text != f',"{name}":'):
                raise ValueError(f"optional field {name} must be a scalar after a scalar (its literal is left out)")
            if width > 1:
                text += "["
            for w in range(width):
                literals.append(text)
                text = "," if w < width - 1 else ""
                kinds.append(kind)
            if width > 1:
                text += "]"
            self.columns.append((f"{topic.short}.{name}", kind == _OPTIONAL))
        literals.append(text + "}")
        if any("\n" in t for t in literals) or any("\n" in m for m in MODE_NAMES):
            raise ValueError("a newline in a literal would break the row split")
        self.n = len(kinds)
        self._literals = [t.encode() for t in literals]  # kept alive: ctypes points into them
        self._names = [m.encode() for m in MODE_NAMES]
        self.literals = (ctypes.c_char_p * len(self._literals))(*self._literals)
        self.names = (ctypes.c_char_p * len(self._names))(*self._names)
        self.kinds = (ctypes.c_int * self.n)(*kinds)
        self.row_bound = 1 + sum(len(t) for t in self._literals) + sum(
            max(5, *map(len, self._names)) if k == _NAME else _VALUE_BOUND for k in kinds)

    def matrix(self, data: RunData, start: int, stop: int) -> np.ndarray:
        unknown = ~data["estimate.identifiable"][start:stop] if any(c[1] for c in self.columns) else None
        cols = []
        for key, nullable in self.columns:
            arr = data[key][start:stop]
            cols.append(np.where(unknown, np.nan, arr) if nullable else arr)
        out = np.column_stack(cols).astype(np.float64, copy=False)
        return np.ascontiguousarray(out)


def _json_lib():
    if "lib" not in _PLANS:
        from .kernel import load_kernel

        kernel = load_kernel()
        _PLANS["lib"] = kernel.lib if kernel is not None else None
    return _PLANS["lib"]


def _encode_c(data: RunData, topic: Topic, start: int, stop: int, sep: int, gap: int = 0):
    """Rows ``start:stop`` of ``topic`` by ``json_rows`` (each followed by byte ``sep`` unless it is -1): the
    output array, the bytes written and the end offset of each row; ``None`` when there is no kernel or it
    declines the values."""
    lib = _json_lib()
    if lib is None:
        return None
    key = (topic.name, data.joints)
    plan = _PLANS.get(key)
    if plan is None or plan[0] is not topic:
        plan = _PLANS[key] = (topic, _Plan(topic, data.joints))
    plan = plan[1]
    values = plan.matrix(data, start, stop)
    rows = values.shape[0]
    ends = np.empty(rows, dtype=np.int64)
    cap = rows * (plan.row_bound + gap)
    while True:
        out = np.empty(max(cap, 1), dtype=np.uint8)
        size = lib.json_rows(values.ctypes.data, rows, plan.n, plan.kinds, plan.literals, plan.names,
                             len(plan._names), sep, gap, out.ctypes.data, cap, ends.ctypes.data)
        if size != -1:
            break
        cap *= 2
    if size < 0:
        return None
    return out, size, ends
