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

The schemas and classes come from Foxglove's ``foxglove-schemas-protobuf`` package: each message is
built once through them as a template (:mod:`cosim.proto_template`); the messages of a run are written
in C (:mod:`cosim.scene_records`), the frames from the robot's generated kinematics
(:mod:`symbolic.scene_kinematics`). The arm's plane is drawn upright: plane x -> world x, plane y (up,
against gravity) -> world z, so the arm hangs down in 3D.
"""

from __future__ import annotations

import math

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

from .mcap_log import MessageBlock
from .proto_template import Template
from .scene_records import ARROW, POSE, Columns, SceneRecords, TemplateSlots

__all__ = ["ARROW_M_PER_N", "BODIES_RATE_HZ", "HEAD_FRACTION", "HEAD_MAX", "SCENE_RATE_HZ", "SCENE_TOPICS", "WORLD",
           "SceneTopics", "descriptor_set"]

#: Rate of the moving parts of the 3D topics (transforms, contact arrows), Hz.
SCENE_RATE_HZ = 50.0
#: Rate of the unchanging bodies (links in their frames, obstacles), Hz: they are frame-locked, so
#: they move with the transforms; repeating them lets a reader that seeks find them in the last second.
BODIES_RATE_HZ = 1.0
#: Length of a force arrow per newton, m.
ARROW_M_PER_N = 0.2
#: Head of a force arrow: this fraction of its length, at most :data:`HEAD_MAX` (m).
HEAD_FRACTION, HEAD_MAX = 0.3, 0.03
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


def _set_world(v: Vector3, p) -> None:
    """``v`` = the plane point ``p`` in world coordinates (plane y is world z)."""
    v.x, v.y, v.z = float(p[0]), 0.0, float(p[1])


def _set_pose(position: Vector3, orientation: Quaternion, pose) -> None:
    position.x, position.z = pose[0], pose[1]
    orientation.w, orientation.y = pose[2], pose[3]


_UPRIGHT = Quaternion(w=math.cos(math.pi / 4), x=math.sin(math.pi / 4), y=0.0, z=0.0)  # local z -> world -y


def _arrow(values) -> tuple:
    """An arrow's values (its pose's x, z, w, y, shaft and head length, m) as :func:`_set_arrow` takes them."""
    return list(values[:4]), values[4], values[5]


def _set_arrow(entity: SceneEntity, arrow, color: Color) -> None:
    """``entity`` holds ``arrow`` (from :func:`_arrow`) or no arrow."""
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
        self._records = None

    def register(self, writer) -> None:
        """Schemas and channels of :data:`SCENE_TOPICS` on a :class:`~cosim.mcap_log.ChunkedWriter`."""
        ids = {}
        for cls in (FrameTransforms, SceneUpdate):
            ids[cls.DESCRIPTOR.full_name] = writer.register_schema(cls.DESCRIPTOR.full_name, "protobuf",
                                                                   descriptor_set(cls))
        for topic, schema in SCENE_TOPICS.items():
            self.channels[topic] = writer.register_channel(topic, "protobuf", ids[schema])
        self._records = self._records_plan()

    def blocks(self, data, start: int, stop: int) -> list[MessageBlock]:
        """Messages of rows ``start:stop`` of ``data`` (those on the rate's grid), in log-time order, one
        block: written in C (:class:`~cosim.scene_records.SceneRecords`, after :meth:`register`)."""
        block, samples = self._records.block(data, start, stop, self._sequence)
        self._sequence += samples  # sequence number: the sample's, counted at the rate of the transforms
        return [block] if samples else []

    # --- what the C writer fills: templates, the values each slot takes, the columns it reads ------------

    #: The values of a link's pose (position x y z, quaternion x y z w: ``<name>_link_poses``) that a
    #: planar transform holds, in the order :meth:`_transforms` takes them: the plane's two coordinates and
    #: the rotation about world -y (the others are zero).
    POSE_PICKS = (0, 2, 6, 4)
    #: The values of an arrow (pose, shaft, head) a planar arrow holds, in the order of :func:`_arrow`.
    ARROW_PICKS = (0, 2, 6, 4, 7, 8)

    def _records_plan(self) -> SceneRecords:
        return SceneRecords(self.robot, self._slots(), self._columns(), self._world_centers(),
                            self._contact_points(), self.stride, self.bodies_stride,
                            (ARROW_M_PER_N, HEAD_FRACTION, HEAD_MAX))

    def _columns(self) -> Columns:
        return Columns(("contact.x", None, "contact.y"),
                       ("estimate.distance", "estimate.force_normal", "estimate.force_tangential"))

    def _world_centers(self) -> np.ndarray:
        c = np.array([ob["center"] for ob in self.obstacles], dtype=float).reshape(-1, 2)
        return np.column_stack([c[:, 0], np.zeros(len(c)), c[:, 1]])

    def _contact_points(self) -> np.ndarray:
        return np.zeros((self.robot.n, 3))  # the planar estimate gives its distance along the link

    @staticmethod
    def _pose(values) -> list:
        """A link's picked values as :meth:`_transforms` takes them."""
        return list(values)

    @staticmethod
    def _arrow(values) -> tuple:
        """An arrow's picked values as :meth:`_scene` takes them."""
        return _arrow(values)

    def _slots(self) -> list[TemplateSlots]:
        """The templates of ``scene_records``, in its order, each with the values its doubles take."""
        n, per, m = self.robot.n, len(self.POSE_PICKS), len(self.ARROW_PICKS)
        slots = []
        for topic, frames in (("/tf/true", self._tf_true), ("/tf/measured", self._tf_measured)):
            def transforms(v, sec, nanos, frames=frames):
                return self._transforms(frames, sec, nanos, [self._pose(v[i * per:(i + 1) * per]) for i in range(n)])

            slots.append(TemplateSlots(Template(transforms, per * n),
                                       [POSE * k + j for k in range(n) for j in self.POSE_PICKS], self.channels[topic]))
        slots.append(TemplateSlots(Template(lambda v, sec, nanos: self._scene(self._bodies, sec, nanos), 0), [],
                                   self.channels["/scene/bodies"]))
        for true, estimate in ((False, False), (True, False), (False, True), (True, True)):
            def contact(v, sec, nanos, true=true, estimate=estimate):
                return self._scene(self._contact, sec, nanos, self._arrow(v[:m]) if true else None,
                                   self._arrow(v[m * true:]) if estimate else None)

            picks = [ARROW * side + j for side, on in ((0, true), (1, estimate)) if on for j in self.ARROW_PICKS]
            slots.append(TemplateSlots(Template(contact, m * (true + estimate)), picks,
                                       self.channels["/scene/contact"]))
        return slots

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
