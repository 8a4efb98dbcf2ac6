"""A spatial arm in Foxglove's 3D panel: the same four topics as a planar arm's, in full 3-D.

:mod:`cosim.foxglove_scene` draws a planar arm in its plane; an arm from a URDF moves in space,
so its bodies are built here from the derived kinematics (:mod:`cosim.spatial_kinematics`) and its
frames and arrows written in C from the robot's generated kinematics (:mod:`symbolic.scene_kinematics`,
every link frame's origin and rotation, from the robot file through CasADi), on the same topics and
schemas (:data:`cosim.foxglove_scene.SCENE_TOPICS`):

* ``/tf/true``, ``/tf/measured`` -- world -> ``link<k>`` from the true joint angles and from the
  encoder readings;
* ``/scene/bodies`` -- each link as a cylinder from its joint to the next (a sphere at each joint),
  locked to its frame, true arm opaque, measured arm translucent; the obstacles as spheres;
* ``/scene/contact`` -- the plant's contact force as a red arrow from the contact point along the
  obstacle's outward normal, and the force the controller estimates (Sect. III, the Cartesian F at
  the contact point it was given) as a green arrow from that point on the measured arm.
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from scipy.spatial.transform import Rotation

from . import foxglove_scene as planar
from .scene_records import Columns
from .spatial_kinematics import chain_points, link_rotations

__all__ = ["LINK_DIAMETER", "SpatialSceneTopics"]

#: Diameter of a drawn link, m (the URDF has no collision geometry to draw).
LINK_DIAMETER = 0.06


def _along_x(directions: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of the rotations taking the x axis to each of ``directions`` (rows, 3)."""
    unit = directions / np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-300)
    half = unit + np.array([1.0, 0.0, 0.0])
    norm = np.linalg.norm(half, axis=1, keepdims=True)
    half = np.where(norm > 1e-12, half / np.maximum(norm, 1e-300), np.array([0.0, 0.0, 1.0]))  # -x: about z
    # q = (x cross h, x . h) for the half-way vector h
    return np.column_stack([np.zeros(len(half)), -half[:, 2], half[:, 1], half[:, 0]])


def _set_pose(pose: Pose, position, quaternion) -> None:
    pose.position.x, pose.position.y, pose.position.z = map(float, position)
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = map(float, quaternion)


class SpatialSceneTopics(planar.SceneTopics):
    """The 3D topics of a spatial arm's run (same interface as :class:`cosim.foxglove_scene.SceneTopics`).

    Parameters
    ----------
    robot : SpatialParameters
        The robot of the scenario.
    obstacles : list of dict
        The scenario's obstacles (``center`` (m, 3), ``radius`` (m)).
    sample_time : float
        Control period of the run's rows, s.
    contact_point : sequence of float
        The controller's contact point of each link (m, 3 per link, in the link's frame).
    """

    def __init__(self, robot, obstacles: list[dict], sample_time: float, contact_point,
                 rate_hz: float = planar.SCENE_RATE_HZ):
        self._points = np.asarray(contact_point, dtype=float).reshape(robot.n, 3)
        self._centers = np.array([ob["center"] for ob in obstacles], dtype=float).reshape(-1, 3)
        super().__init__(robot, obstacles, sample_time, rate_hz)

    POSE_PICKS = tuple(range(7))  # every value of a pose and of an arrow
    ARROW_PICKS = tuple(range(9))

    def _columns(self) -> Columns:
        return Columns(("contact.x", "contact.y", "contact.z"),
                       ("estimate.force_x", "estimate.force_y", "estimate.force_z"))

    def _world_centers(self) -> np.ndarray:
        return self._centers

    def _contact_points(self) -> np.ndarray:
        return self._points

    @staticmethod
    def _pose(values) -> tuple:
        return values[:3], values[3:]

    @staticmethod
    def _arrow(values) -> tuple:
        return values[:3], values[3:7], values[7], values[8]

    @staticmethod
    def _transforms(frames: tuple, sec: int, nanos: int, poses) -> bytes:
        msg, parts = frames
        for (stamp, position, rotation), (origin, quaternion) in zip(parts, poses, strict=True):
            stamp.seconds, stamp.nanos = sec, nanos
            position.x, position.y, position.z = map(float, origin)
            rotation.x, rotation.y, rotation.z, rotation.w = map(float, quaternion)
        return msg.SerializeToString()

    def _frames_message(self, prefix: str) -> tuple:
        msg = FrameTransforms(transforms=[FrameTransform(parent_frame_id=planar.WORLD,
                                                         child_frame_id=self.frame(k, prefix))
                                          for k in range(1, self.robot.n + 1)])
        return msg, [(tf.timestamp, tf.translation, tf.rotation) for tf in msg.transforms]

    def _links(self, prefix: str, color) -> list[SceneEntity]:
        """Each link in its frame: a cylinder from its joint to the next joint, a sphere at the joint."""
        n = self.robot.n
        q0 = np.zeros((1, n))
        origins, rotations = chain_points(self.robot, q0)[0], link_rotations(self.robot, q0)[0]
        out = []
        for k in range(1, n + 1):
            end = rotations[k - 1].T @ (origins[k + 1] - origins[k])  # the next joint in link k's frame
            joint = Vector3(x=LINK_DIAMETER, y=LINK_DIAMETER, z=LINK_DIAMETER)
            entity = SceneEntity(frame_id=self.frame(k, prefix), id=f"{prefix}link{k}", frame_locked=True,
                                 spheres=[SpherePrimitive(pose=Pose(orientation=Quaternion(w=1.0)), size=joint,
                                                          color=color)])
            length = float(np.linalg.norm(end))
            if length > 1e-9:  # along local z: the rotation taking z to the link
                cylinder = CylinderPrimitive(size=Vector3(x=LINK_DIAMETER, y=LINK_DIAMETER, z=length), color=color)
                z_to_x = Rotation.from_euler("y", 90, degrees=True)
                turn = Rotation.from_quat(_along_x(end[None, :])[0]) * z_to_x
                _set_pose(cylinder.pose, end / 2, turn.as_quat())
                entity.cylinders.append(cylinder)
            out.append(entity)
        return out

    def _bodies_message(self) -> SceneUpdate:
        obstacles = SceneEntity(frame_id=planar.WORLD, id="obstacles")
        for ob in self.obstacles:
            d = 2 * ob["radius"]
            sphere = obstacles.spheres.add(size=Vector3(x=d, y=d, z=d), color=planar._OBSTACLE)
            _set_pose(sphere.pose, ob["center"], (0.0, 0.0, 0.0, 1.0))
        return SceneUpdate(entities=[*self._links("", planar._TRUE), *self._links("measured/", planar._MEASURED),
                                     obstacles])

    @staticmethod
    def _scene(msg: SceneUpdate, sec: int, nanos: int, *arrows) -> bytes:
        for entity in msg.entities:
            entity.timestamp.seconds, entity.timestamp.nanos = sec, nanos
        for entity, arrow, color in zip(msg.entities, arrows, (planar._FORCE_TRUE, planar._FORCE_ESTIMATE),
                                        strict=False):
            del entity.arrows[:]
            if arrow is not None:
                position, quaternion, shaft, head = arrow
                a = entity.arrows.add(shaft_length=float(shaft), shaft_diameter=0.006, head_length=float(head),
                                      head_diameter=0.016, color=color)
                _set_pose(a.pose, position, quaternion)
        return msg.SerializeToString()
