"""The records of the log's 3D topics written in C: the plan of ``scene_records`` and the call per block.

Computing the arm's frames and the contact arrows in NumPy and filling the protobuf templates in Python
held the GIL for about 35 us per message beside the C loop (the log sink runs on a second thread); the
kernel library's ``scene_records`` (``cosim/c/scene_rows.c``) does the same per sample from the robot's
generated kinematics (``<name>_scene.c``, :mod:`symbolic.scene_kinematics`) in a few hundred ns. This
module lays out its plan once per run: the templates of :mod:`cosim.proto_template` (where each number
and each timestamp goes), which of the kinematics' numbers each slot takes, and the run's columns it reads
(which differ between a planar and a spatial arm: :class:`Columns`).
"""

from __future__ import annotations

import ctypes as C
from typing import NamedTuple

import numpy as np

from .mcap_log import HEADER_SIZE, MessageBlock
from .proto_template import Template

__all__ = ["Columns", "SceneRecords", "TemplateSlots"]

#: Values per link pose (position, quaternion x y z w) and per arrow (pose, shaft length, head length).
POSE, ARROW = 7, 9


class Columns(NamedTuple):
    """The run's columns ``scene_records`` reads: the plant's contact point in world x, y, z (``None``: 0), and
    the three numbers of the controller's estimate that ``<name>_estimate_arrow`` takes."""

    contact: tuple
    estimate: tuple


class TemplateSlots(NamedTuple):
    """A message template and, for each of its doubles, the index of the value it takes in its message's
    value vector (the 7 n poses of a transforms message, the 2 x 9 arrow values of a contact message)."""

    template: Template
    picks: list[int]
    channel: int


class _Template(C.Structure):
    _fields_ = [("bytes", C.c_void_p), ("size", C.c_int32), ("n_doubles", C.c_int32), ("double_at", C.c_void_p),
                ("picks", C.c_void_p), ("n_stamps", C.c_int32), ("channel", C.c_int32), ("stamp_at", C.c_void_p)]


class _Plan(C.Structure):
    _fields_ = [("q", C.c_void_p), ("q_meas", C.c_void_p), ("contact", C.c_void_p * 3), ("contact_force", C.c_void_p),
                ("contact_active", C.c_void_p), ("estimate_link", C.c_void_p), ("estimate_known", C.c_void_p),
                ("estimate", C.c_void_p * 3), ("theta", C.c_void_p), ("contact_point", C.c_void_p),
                ("centers", C.c_void_p), ("n_obstacles", C.c_int32), ("pad", C.c_int32), ("stride", C.c_int64),
                ("bodies_stride", C.c_int64), ("arrow_m_per_n", C.c_double), ("head_fraction", C.c_double),
                ("head_max", C.c_double), ("templates", _Template * 7)]


_P = C.c_void_p
_ARGTYPES = [C.POINTER(_Plan), C.c_long, C.c_long, _P, C.c_uint32, _P, C.c_long, _P, _P, _P, _P, C.c_long,
             C.POINTER(C.c_long)]


class SceneRecords:
    """``scene_records`` of ``robot``'s kernel library bound to one run's templates and constants.

    Parameters
    ----------
    robot : ArmParameters or SpatialParameters
        The robot (its kernel library, its parameter vector θ for the kinematics).
    slots : list of TemplateSlots
        /tf/true, /tf/measured, /scene/bodies, then /scene/contact with no arrow, the true arrow, the
        estimated arrow, both.
    columns : Columns
        Where the arm's kind keeps the contact point and the estimate.
    centers : array (obstacles, 3)
        The obstacles' centres in world coordinates, m.
    contact_point : array (n, 3)
        The controller's contact point of each link in its frame, m (zeros for a planar arm).
    stride, bodies_stride : int
        Rows between two samples of the moving topics and of the bodies.
    arrow : tuple of float
        Arrow length per newton (m/N), head length as a fraction of the length, largest head (m).
    """

    def __init__(self, robot, slots: list[TemplateSlots], columns: Columns, centers, contact_point, stride: int,
                 bodies_stride: int, arrow: tuple[float, float, float]):
        from .kernel import build_error, load_kernel

        kernel = load_kernel(robot.name)
        if kernel is None:
            raise RuntimeError(f"the 3D topics are written by the kernel library, which could not be built: "
                               f"{build_error()}")
        self._fn = kernel.lib.scene_records
        self._fn.restype, self._fn.argtypes = C.c_long, _ARGTYPES
        self.n, self.columns, self.stride, self.bodies_stride = robot.n, columns, stride, bodies_stride
        self._keep = [np.ascontiguousarray(robot.vector(), dtype=float),
                      np.ascontiguousarray(contact_point, dtype=float).reshape(-1),
                      np.ascontiguousarray(centers, dtype=float).reshape(-1)]
        plan = _Plan(theta=self._keep[0].ctypes.data, contact_point=self._keep[1].ctypes.data,
                     centers=self._keep[2].ctypes.data, n_obstacles=len(self._keep[2]) // 3, stride=stride,
                     bodies_stride=bodies_stride, arrow_m_per_n=arrow[0], head_fraction=arrow[1], head_max=arrow[2])
        self.bound = 0  # bytes of the messages of one sample at most, headers included
        for i, slot in enumerate(slots):
            t = slot.template
            parts = [np.ascontiguousarray(t.template, dtype=np.uint8), np.array(t.doubles, dtype=np.int32),
                     np.array(slot.picks, dtype=np.int32),
                     np.ascontiguousarray(np.column_stack([t.seconds, t.nanos]), dtype=np.int32)]
            self._keep += parts
            plan.templates[i] = _Template(parts[0].ctypes.data, len(parts[0]), len(t.doubles), parts[1].ctypes.data,
                                          parts[2].ctypes.data, len(t.seconds), slot.channel, parts[3].ctypes.data)
            self.bound += HEADER_SIZE + len(parts[0]) if i < 3 else 0
        self.bound += HEADER_SIZE + max(len(s.template.template) for s in slots[3:])
        self._plan, self._given = plan, None

    def _point(self, data) -> None:
        """Point the plan at the run's columns (once per set of arrays: a live run's stay the same)."""
        names = ["state.q", "state.q_meas", "contact.force", "contact.active", "estimate.link",
                 "estimate.identifiable", *[c for c in self.columns.contact if c], *self.columns.estimate]
        given = [data[c] for c in names]
        if self._given is not None and all(a is b for a, b in zip(given, self._given, strict=True)):
            return
        kinds = {"contact.active": np.bool_, "estimate.identifiable": np.bool_, "estimate.link": np.int32}
        arrays = {c: np.ascontiguousarray(a, dtype=kinds.get(c, np.float64)) for c, a in zip(names, given,
                                                                                           strict=True)}
        p = self._plan
        p.q, p.q_meas = arrays["state.q"].ctypes.data, arrays["state.q_meas"].ctypes.data
        p.contact_force, p.contact_active = arrays["contact.force"].ctypes.data, arrays["contact.active"].ctypes.data
        p.estimate_link = arrays["estimate.link"].ctypes.data
        p.estimate_known = arrays["estimate.identifiable"].ctypes.data
        for i, c in enumerate(self.columns.contact):
            p.contact[i] = arrays[c].ctypes.data if c else None
        for i, c in enumerate(self.columns.estimate):
            p.estimate[i] = arrays[c].ctypes.data
        self._given, self._arrays = given, arrays

    def block(self, data, start: int, stop: int, first_sequence: int) -> tuple[MessageBlock, int]:
        """The records of rows ``start:stop`` on the topics' grid, in log-time order, with a hole for each
        header; and how many samples they cover (the next block's sequence numbers count on from there)."""
        samples = len(range(-(-start // self.stride) * self.stride, stop, self.stride))
        if samples == 0:
            return MessageBlock.of_payloads(0, [], [], []), 0
        self._point(data)
        times = np.round(data["t"][start:stop] * 1e9).astype(np.int64)
        cap, most = samples * self.bound, samples * 4
        out = np.empty(cap, dtype=np.uint8)
        channels, log_times, sequences, ends = (np.empty(most, dtype=t) for t in (np.uint16, np.int64, np.uint32,
                                                                                   np.int64))
        count = C.c_long(0)
        size = self._fn(C.byref(self._plan), start, stop, times.ctypes.data, first_sequence, out.ctypes.data, cap,
                        channels.ctypes.data, log_times.ctypes.data, sequences.ctypes.data, ends.ctypes.data, most,
                        C.byref(count))
        if size < 0:
            raise RuntimeError(f"scene_records refused the block of rows {start}:{stop} (code {size})")
        m = count.value
        return MessageBlock(channels[:m], log_times[:m], sequences[:m], out[:size], ends[:m]), samples
