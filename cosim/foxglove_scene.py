"""The arm in Foxglove's 3D panel: frame transforms and a scene, logged beside the run's JSON topics.

Foxglove draws only messages of its own schemas in 3D, so the run log carries, at
:data:`SCENE_RATE_HZ` (a fraction of the 1 kHz control rate: it costs little and looks smooth):

* ``/tf/true`` -- ``foxglove.FrameTransforms``: world -> ``link<k>`` from the true joint angles;
* ``/tf/measured`` -- the same from the encoder readings, frames ``measured/link<k>``;
* ``/scene/bodies`` -- ``foxglove.SceneUpdate``: each link as a box with a sphere at its joint
  (true arm opaque blue, measured arm translucent orange), locked to its frame, and the
  obstacles as cylinders; they never change, so they are repeated at :data:`BODIES_RATE_HZ`;
* ``/scene/contact`` -- ``foxglove.SceneUpdate``: the true contact force as a red arrow from the
  contact point and the contact force the controller estimates from the residual (Sect. III)
  as a green arrow from the estimated point on the measured arm (what the controller knows).
  An arrow's length is the force times :data:`ARROW_M_PER_N`; no arrow while there is none.

The schemas and classes come from Foxglove's ``foxglove-schemas-protobuf`` package; the
frames from the symbolic model's kinematics (:class:`symbolic.PlanarArm`) through one CasADi
function evaluated for all samples of a block at once. The arm's plane is drawn upright:
plane x -> world x, plane y (up, against gravity) -> world z, so the arm hangs down in 3D.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.descriptor_pb2 import FileDescriptorSet

from symbolic.arm import PlanarArm
from symbolic.vectorized import evaluate

from .mcap_log import MessageBlock
from .proto_template import Template, stamps

__all__ = ["ARROW_M_PER_N", "BODIES_RATE_HZ", "SCENE_RATE_HZ", "SCENE_TOPICS", "WORLD", "SceneTopics", "descriptor_set",
           "link_frames"]

#: Rate of the moving parts of the 3D topics (transforms, contact arrows), Hz.
SCENE_RATE_HZ = 50.0
#: Rate of the unchanging bodies (links in their frames, obstacles), Hz: they are frame-locked, so
#: they move with the transforms; repeating them lets a reader that seeks find them in the last second.
BODIES_RATE_HZ = 1.0
#: Length of a force arrow per newton, m.
ARROW_M_PER_N = 0.2
#: Thickness of a drawn link (the robot file gives lengths only), m.
LINK_THICKNESS = 0.02
#: Root frame of every transform.
WORLD = "world"
#: Topic -> schema name of the 3D topics.
SCENE_TOPICS = {"/tf/true": "foxglove.FrameTransforms", "/tf/measured": "foxglove.FrameTransforms",
                "/scene/bodies": "foxglove.SceneUpdate", "/scene/contact": "foxglove.SceneUpdate"}

_TRUE, _MEASURED, _OBSTACLE = Color(r=0.2, g=0.4, b=0.8, a=1.0), Color(r=1.0, g=0.6, b=0.1, a=0.45), \
    Color(r=0.5, g=0.5, b=0.5, a=0.6)
_FORCE_TRUE, _FORCE_ESTIMATE = Color(r=0.9, g=0.1, b=0.1, a=1.0), Color(r=0.1, g=0.8, b=0.2, a=1.0)


def descriptor_set(message_class) -> bytes:
    """Serialized ``FileDescriptorSet`` of a protobuf class with every file it imports: the MCAP schema
    data of a ``protobuf`` channel."""
    fds, seen = FileDescriptorSet(), set()

    def add(fd):
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


@functools.cache
def _frames_function(n: int) -> ca.Function:
    """(q, theta) -> (joint positions 2 x n, link directions 2 x n, link normals 2 x n) in the plane."""
    arm = PlanarArm(n)
    cols = range(1, n + 1)
    return ca.Function("link_frames", [arm.q, arm.theta],
                       [ca.horzcat(*[arm.joint(k) for k in cols]), ca.horzcat(*[arm.direction(k) for k in cols]),
                        ca.horzcat(*[arm.normal(k) for k in cols])])


def link_frames(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin (at its joint), axis and normal of each link for rows of ``q``, in the plane: three arrays
    (rows, n, 2); m for the origins. The CasADi function's instructions run once over all rows
    (:func:`symbolic.vectorized.evaluate`)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    rows, n = q.shape
    outs = evaluate(_frames_function(n), q.T, np.array(robot.vector()))  # each (2 n) x rows, column-major
    return tuple(o.reshape(n, 2, rows).transpose(2, 0, 1) for o in outs)


def _set_world(v: Vector3, p) -> None:
    """``v`` = the plane point ``p`` in world coordinates (plane y is world z)."""
    v.x, v.y, v.z = float(p[0]), 0.0, float(p[1])


def _poses(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """World poses of plane points facing plane directions, as (x, z, w, y) along the last axis: position
    (x, 0, z) and the rotation taking world x to the direction (a rotation about world -y, quaternion
    (w, 0, y, 0))."""
    a = np.arctan2(directions[..., 1], directions[..., 0])
    return np.stack([points[..., 0], points[..., 1], np.cos(a / 2), -np.sin(a / 2)], axis=-1)


def _set_pose(position: Vector3, orientation: Quaternion, pose) -> None:
    position.x, position.z = pose[0], pose[1]
    orientation.w, orientation.y = pose[2], pose[3]


_UPRIGHT = Quaternion(w=math.cos(math.pi / 4), x=math.sin(math.pi / 4), y=0.0, z=0.0)  # local z -> world -y


def _arrows(points: np.ndarray, forces: np.ndarray, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the arrow from the point along the force (N): pose (x, z, w, y), shaft length and head
    length (rows, 6), and whether there is one (rows,)."""
    length = ARROW_M_PER_N * np.hypot(forces[:, 0], forces[:, 1])
    head = np.minimum(0.3 * length, 0.03)
    return np.column_stack([_poses(points, forces), length - head, head]), present


def _arrow(values) -> tuple:
    """An arrow of :func:`_arrows` as :func:`_set_arrow` takes it."""
    return list(values[:4]), values[4], values[5]


def _set_arrow(entity: SceneEntity, arrow, color: Color) -> None:
    """``entity`` holds ``arrow`` (from :func:`_arrows`) or no arrow."""
    del entity.arrows[:]
    if arrow is None:
        return
    pose, shaft, head = arrow
    a = entity.arrows.add(shaft_length=shaft, shaft_diameter=0.006, head_length=head, head_diameter=0.016,
                          color=color)
    _set_pose(a.pose.position, a.pose.orientation, pose)


class SceneTopics:
    """The 3D topics of a run: registers their channels and encodes their messages block by block.

    Parameters
    ----------
    robot : ArmParameters
        The robot of the scenario (its kinematics and link lengths).
    obstacles : list of dict
        The scenario's obstacles (``center`` (m), ``radius`` (m)).
    sample_time : float
        Control period of the run's rows, s.
    rate_hz : float
        Rate of the 3D topics, Hz (at most the control rate).
    """

    def __init__(self, robot, obstacles: list[dict], sample_time: float, rate_hz: float = SCENE_RATE_HZ):
        self.robot, self.obstacles = robot, obstacles
        self.stride = max(1, round(1.0 / (rate_hz * sample_time)))
        self.bodies_stride = self.stride * max(1, round(rate_hz / BODIES_RATE_HZ))
        self.channels: dict[str, int] = {}
        self._sequence = 0
        self._tf_true, self._tf_measured = self._frames_message(""), self._frames_message("measured/")
        self._bodies, self._contact = self._bodies_message(), self._contact_message()
        self._centers = np.array([ob["center"] for ob in obstacles], dtype=float).reshape(-1, 2)
        self._templates: dict = {}

    def register(self, writer) -> None:
        """Schemas and channels of :data:`SCENE_TOPICS` on a :class:`~cosim.mcap_log.ChunkedWriter`."""
        ids = {}
        for cls in (FrameTransforms, SceneUpdate):
            ids[cls.DESCRIPTOR.full_name] = writer.register_schema(cls.DESCRIPTOR.full_name, "protobuf",
                                                                   descriptor_set(cls))
        for topic, schema in SCENE_TOPICS.items():
            self.channels[topic] = writer.register_channel(topic, "protobuf", ids[schema])

    def blocks(self, data, start: int, stop: int) -> list[MessageBlock]:
        """Messages of rows ``start:stop`` of ``data`` (those on the rate's grid), one block per topic."""
        rows = np.arange(-(-start // self.stride) * self.stride, stop, self.stride)
        if rows.size == 0:
            return []
        times = (data["t"][rows] * 1e9).round().astype(np.int64)
        stamp = stamps(times)
        both = link_frames(self.robot, np.concatenate([data["state.q"][rows], data["state.q_meas"][rows]]))
        meas = tuple(f[rows.size:] for f in both)
        poses = _poses(both[0], both[1]).reshape(2, rows.size, -1)  # true arm, measured arm
        seq = np.arange(self._sequence, self._sequence + rows.size)
        self._sequence += rows.size
        # sequence number: the sample's, counted at the rate of the transforms since the start
        out = [MessageBlock.of_rows(self.channels[topic], times, self._template(topic).fill(arm, stamp), seq)
               for topic, arm in zip(("/tf/true", "/tf/measured"), poses, strict=True)]
        bodies = np.flatnonzero(rows % self.bodies_stride == 0)  # once a second: through the classes
        if bodies.size:
            out.append(MessageBlock.of_payloads(self.channels["/scene/bodies"], times[bodies],
                                                [self._scene(self._bodies, *divmod(ns, 1_000_000_000))
                                                 for ns in times[bodies].tolist()], seq[bodies]))
        return out + self._contact_blocks(times, stamp, seq, self._true_arrows(data, rows),
                                          self._estimated_arrows(data, rows, meas))

    def _template(self, key) -> Template:
        """The :class:`~cosim.proto_template.Template` of a transforms topic, or of the contact scene with
        ``key = (true arrow, estimated arrow)`` present, made on first use."""
        if key not in self._templates:
            if key in ("/tf/true", "/tf/measured"):
                frames = self._tf_true if key == "/tf/true" else self._tf_measured
                self._templates[key] = Template(lambda v, sec, nanos: self._transforms(
                    frames, sec, nanos, np.reshape(v, (self.robot.n, 4)).tolist()), 4 * self.robot.n)
            else:
                def contact(v, sec, nanos, true=key[0], estimate=key[1]):
                    arrows = [_arrow(v[:6]) if true else None, None]
                    if estimate:
                        arrows[1] = _arrow(v[6:] if true else v[:6])
                    return self._scene(self._contact, sec, nanos, *arrows)

                self._templates[key] = Template(contact, 6 * (key[0] + key[1]))
        return self._templates[key]

    def _contact_blocks(self, times: np.ndarray, stamp, seq: np.ndarray, true, estimate) -> list[MessageBlock]:
        """``/scene/contact`` at ``times`` with the arrows (values, present) of :func:`_arrows`: one block per
        combination of arrows present, filled from its template (the writer puts them in log-time order)."""
        out = []
        for key in ((False, False), (True, False), (False, True), (True, True)):
            sel = np.flatnonzero((true[1] == key[0]) & (estimate[1] == key[1]))
            if sel.size:
                values = np.hstack([a[0][sel] for a, on in zip((true, estimate), key, strict=True) if on]
                                   or [np.zeros((sel.size, 0))])
                out.append(MessageBlock.of_rows(self.channels["/scene/contact"], times[sel],
                                                self._template(key).fill(values, stamp[sel]), seq[sel]))
        return out

    def _true_arrows(self, data, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plant's contact force on the arm: normal to the obstacle touched (the nearest centre)."""
        if not self.obstacles:
            return np.zeros((rows.size, 6)), np.zeros(rows.size, dtype=bool)
        points = np.column_stack([data["contact.x"][rows], data["contact.y"][rows]])
        force = data["contact.force"][rows]
        present = data["contact.active"][rows] & (force > 0)
        gaps = points[:, None, :] - self._centers[None, :, :]
        outward = gaps[np.arange(rows.size), np.argmin(np.linalg.norm(gaps, axis=2), axis=1)]
        norm = np.linalg.norm(outward, axis=1)
        present &= norm > 0
        unit = outward / np.where(norm > 0, norm, 1.0)[:, None]
        return _arrows(points, force[:, None] * unit, present)

    def _estimated_arrows(self, data, rows: np.ndarray, frames) -> tuple[np.ndarray, np.ndarray]:
        """The contact force identified from the residual (Sect. III) at its point on the measured arm."""
        origins, axes, normals = frames
        k = data["estimate.link"][rows].astype(int)
        present = data["estimate.identifiable"][rows] & (k >= 1) & (k <= self.robot.n)
        d, fn, ft = (np.where(present, data[f"estimate.{f}"][rows], 0.0)
                     for f in ("distance", "force_normal", "force_tangential"))
        i, j = np.arange(rows.size), np.clip(k - 1, 0, self.robot.n - 1)
        points = origins[i, j] + d[:, None] * axes[i, j]
        forces = fn[:, None] * normals[i, j] + ft[:, None] * axes[i, j]
        return _arrows(points, forces, present)

    @staticmethod
    def frame(k: int, prefix: str = "") -> str:
        """Frame id of link ``k`` (1-based): ``link<k>``, ``measured/link<k>``."""
        return f"{prefix}link{k}"

    def _frames_message(self, prefix: str) -> tuple:
        """World -> each link frame: the message and its (timestamp, translation, rotation) parts."""
        msg = FrameTransforms(transforms=[FrameTransform(parent_frame_id=WORLD, child_frame_id=self.frame(k, prefix))
                                          for k in range(1, self.robot.n + 1)])
        return msg, [(tf.timestamp, tf.translation, tf.rotation) for tf in msg.transforms]

    @staticmethod
    def _transforms(frames: tuple, sec: int, nanos: int, poses) -> bytes:
        """The transforms message ``frames[0]`` (kept between samples: only its numbers change, through the
        parts listed in ``frames[1]``) at this time with these link poses."""
        msg, parts = frames
        for (stamp, position, rotation), pose in zip(parts, poses, strict=True):
            stamp.seconds, stamp.nanos = sec, nanos
            position.x, position.z, rotation.w, rotation.y = pose
        return msg.SerializeToString()

    def _links(self, prefix: str, color: Color) -> list[SceneEntity]:
        out = []
        joint = Vector3(x=1.6 * LINK_THICKNESS, y=1.6 * LINK_THICKNESS, z=1.6 * LINK_THICKNESS)
        for k, link in enumerate(self.robot.links, start=1):
            box = CubePrimitive(pose=Pose(position=Vector3(x=link.l / 2), orientation=Quaternion(w=1.0)),
                                size=Vector3(x=link.l, y=LINK_THICKNESS, z=LINK_THICKNESS), color=color)
            sphere = SpherePrimitive(pose=Pose(orientation=Quaternion(w=1.0)), size=joint, color=color)
            out.append(SceneEntity(frame_id=self.frame(k, prefix), id=f"{prefix}link{k}", frame_locked=True,
                                   cubes=[box], spheres=[sphere]))
        return out

    def _bodies_message(self) -> SceneUpdate:
        """The links of both arms in their frames and the obstacles: only the timestamps change."""
        obstacles = SceneEntity(frame_id=WORLD, id="obstacles", cylinders=[
            CylinderPrimitive(pose=Pose(orientation=_UPRIGHT), size=Vector3(x=2 * ob["radius"], y=2 * ob["radius"],
                                                                            z=0.01), color=_OBSTACLE)
            for ob in self.obstacles])
        for cyl, ob in zip(obstacles.cylinders, self.obstacles, strict=True):
            _set_world(cyl.pose.position, ob["center"])
        return SceneUpdate(entities=[*self._links("", _TRUE), *self._links("measured/", _MEASURED), obstacles])

    @staticmethod
    def _contact_message() -> SceneUpdate:
        """The true and the estimated contact force: an arrow each while there is one."""
        return SceneUpdate(entities=[SceneEntity(frame_id=WORLD, id="contact/true"),
                                     SceneEntity(frame_id=WORLD, id="contact/estimate")])

    @staticmethod
    def _scene(msg: SceneUpdate, sec: int, nanos: int, *arrows) -> bytes:
        """``msg`` at this time, its entities holding ``arrows`` (one per entity, in order) if given."""
        for entity in msg.entities:
            entity.timestamp.seconds, entity.timestamp.nanos = sec, nanos
        for entity, arrow, color in zip(msg.entities, arrows, (_FORCE_TRUE, _FORCE_ESTIMATE), strict=False):
            _set_arrow(entity, arrow, color)
        return msg.SerializeToString()
