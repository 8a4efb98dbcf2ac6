"""Protobuf messages of one fixed structure serialized for many samples at once, by filling a template.

Building a Foxglove ``FrameTransforms`` or ``SceneUpdate`` through the protobuf classes costs tens of
microseconds a message in Python: at 50 Hz, about as much as the CDR log of the five 1 kHz topics.
Their structure never changes
within a run (the same links, frames and entities), only numbers do: doubles, which protobuf writes as
8 fixed bytes, and timestamps, which it writes as varints of varying length. :class:`Template` serializes
the message once through the caller's own code with sentinel numbers and finds where each one landed;
the numbers of every sample are then written there in C (``cosim/c/scene_rows.c``). Timestamps are 5-byte varints
(values below 2^35; protobuf parsers read a varint of any length up to 10 bytes, so every message has
the same layout), and every double is written, zeros included (an explicit zero reads as the default).
The result decodes to the message the classes would have serialized; a test compares them.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["Template", "varints"]

#: Varint width of the timestamps' seconds and nanoseconds, bytes.
VARINT_BYTES = 5
_SECONDS, _NANOS = 2**34 + 12345, 2**28 + 4321  # sentinels that protobuf writes in exactly 5 bytes


def varints(values: np.ndarray) -> np.ndarray:
    """Non-negative integers below 2^35 as :data:`VARINT_BYTES`-byte varints: (rows, 5) uint8."""
    v = np.asarray(values, dtype=np.uint64)[:, None] >> (7 * np.arange(VARINT_BYTES, dtype=np.uint64))
    out = (v & np.uint64(0x7F)).astype(np.uint8)
    out[:, :-1] |= 0x80
    return out


def _where(blob: bytes, pattern: bytes) -> list[int]:
    found, at = [], blob.find(pattern)
    while at >= 0:
        found.append(at)
        at = blob.find(pattern, at + 1)
    return found


class Template:
    """The serialization of ``serialize(values, seconds, nanos)`` for any ``values`` (``count`` doubles) and time.

    Parameters
    ----------
    serialize : callable(list of float, int, int) -> bytes
        The caller's protobuf path: the message with these numbers and this timestamp (every timestamp of the
        message), serialized.
    count : int
        Doubles per message.

    Attributes
    ----------
    template : numpy.ndarray of uint8
        The message serialized with the sentinel numbers.
    doubles : list of int
        Byte offset of each number (8 bytes, little endian) in ``template``, in the order of ``values``.
    seconds, nanos : list of int
        Byte offsets of every timestamp's seconds and nanoseconds (:data:`VARINT_BYTES`-byte varints).

    Raises
    ------
    ValueError
        When the message does not hold each number once as a double, or holds no timestamp.
    """

    def __init__(self, serialize, count: int):
        probe = (1.0 + np.random.default_rng(count).random(count)).tolist()  # distinct, none 0
        blob = serialize(probe, _SECONDS, _NANOS)
        self.doubles = []
        for k, value in enumerate(probe):
            at = _where(blob, struct.pack("<d", value))
            if len(at) != 1:
                raise ValueError(f"number {k} of the message is not one double in it ({len(at)} found)")
            self.doubles.append(at[0])
        self.seconds = _where(blob, varints([_SECONDS])[0].tobytes())
        self.nanos = _where(blob, varints([_NANOS])[0].tobytes())
        if not self.seconds or len(self.seconds) != len(self.nanos):
            raise ValueError("the message has no timestamp of 5-byte varints")
        self.template = np.frombuffer(blob, dtype=np.uint8)
