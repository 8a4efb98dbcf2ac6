"""The 3D topics written in C (cosim/c/scene_rows.c, cosim/scene_records.py) decode to the poses and arrows of
independent references: a closed form for the planar arms, Pinocchio for the spatial arm from its URDF."""

from __future__ import annotations

import io

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from codegen.robot_file import load_robot
from cosim.foxglove_scene import ARROW_M_PER_N, SceneTopics
from cosim.mcap_log import HEADER_SIZE, ChunkedWriter
from cosim.run_data import RunData

ROWS = 40
TOL = 1e-12


def _rotation(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion message (x, y, z, w), written out."""
    x, y, z, w = q.x, q.y, q.z, q.w
    assert abs(x * x + y * y + z * z + w * w - 1) < TOL
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _vec(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _messages(scene, data: RunData) -> list[tuple[str, int, int, object]]:
    """(topic, log time ns, sequence, decoded message) of every record of the block of all rows."""
    writer = ChunkedWriter(io.BytesIO())
    scene.register(writer)
    topics = {c.id: c.topic for c in writer.channels}
    (block,) = scene.blocks(data, 0, data.rows)
    starts = np.concatenate([[0], block.ends[:-1]])
    out = []
    for channel, t, seq, a, b in zip(block.channels, block.log_times, block.sequences, starts, block.ends, strict=True):
        topic = topics[int(channel)]
        cls = FrameTransforms if topic.startswith("/tf") else SceneUpdate
        out.append((topic, int(t), int(seq), cls.FromString(block.records[a + HEADER_SIZE:b].tobytes())))
    return out


def _data(robot, rng, contact_axes: str, estimate: dict) -> RunData:
    data = RunData.allocate(ROWS, robot.n)
    data["t"][:] = np.arange(ROWS) * 1e-3
    data["state.q"][:] = rng.uniform(-3, 3, (ROWS, robot.n))
    data["state.q_meas"][:] = rng.uniform(-3, 3, (ROWS, robot.n))
    for axis in contact_axes:
        data[f"contact.{axis}"][:] = rng.uniform(-1, 1, ROWS)
    data["contact.force"][:] = rng.uniform(-1, 20, ROWS)
    data["contact.active"][:] = rng.random(ROWS) < 0.7
    data["estimate.link"][:] = rng.integers(-1, robot.n + 2, ROWS)
    data["estimate.identifiable"][:] = rng.random(ROWS) < 0.7
    for name, (lo, hi) in estimate.items():
        data[f"estimate.{name}"][:] = rng.uniform(lo, hi, ROWS)
    return data


def _check_arrow(arrow, point, force) -> None:
    np.testing.assert_allclose(_vec(arrow.pose.position), point, rtol=0, atol=TOL)
    length = ARROW_M_PER_N * np.linalg.norm(force)
    assert arrow.shaft_length + arrow.head_length == pytest.approx(length, rel=0, abs=TOL)
    assert arrow.head_length == pytest.approx(min(0.3 * length, 0.03), rel=0, abs=TOL)
    np.testing.assert_allclose(_rotation(arrow.pose.orientation)[:, 0], force / np.linalg.norm(force), rtol=0,
                               atol=TOL)


def _check_topics(msgs, data, stride_rows) -> dict:
    """Order, log times and sequence numbers; the messages of each row by topic."""
    by_row: dict = {}
    for topic, t, seq, m in msgs:
        row = round(t * 1e-6)
        assert t == row * 1_000_000 and seq == row // stride_rows  # counted at the rate of the topics
        by_row.setdefault(row, {})[topic] = m
    assert sorted(by_row) == list(range(0, ROWS, stride_rows))
    assert [t for _, t, _, _ in msgs] == sorted(t for _, t, _, _ in msgs)
    for row, topics in by_row.items():
        want = ["/tf/true", "/tf/measured", *(["/scene/bodies"] if row == 0 else []), "/scene/contact"]
        assert list(topics) == want
    return by_row


def _nearest_outward(point, centers):
    gaps = point - centers
    g = gaps[np.argmin(np.linalg.norm(gaps, axis=1))]
    return g / np.linalg.norm(g)


@pytest.mark.parametrize("name", ["arm2r", "arm3r"])
def test_planar_messages_are_the_closed_form_poses_and_arrows(name):
    """World -> link k is the plane's chain drawn upright (plane y is world z): origin at joint k, x along
    the link, y the world's; the arrows start at the contact points and point along the forces."""
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    obstacles = [{"center": [0.3, -0.4], "radius": 0.05}, {"center": [-0.2, -0.6], "radius": 0.1}]
    data = _data(robot, rng, "xy", {"distance": (0, 0.5), "force_normal": (-5, 5), "force_tangential": (-2, 2)})
    scene = SceneTopics(robot, obstacles, 1e-3, rate_hz=1000.0)
    by_row = _check_topics(_messages(scene, data), data, 1)
    lengths = np.array([link.l for link in robot.links])
    world = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])  # plane -> world
    centers = np.array([ob["center"] for ob in obstacles]) @ world.T
    arrows = {"true": 0, "estimate": 0}
    for row, topics in by_row.items():
        for topic, key, prefix in (("/tf/true", "state.q", ""), ("/tf/measured", "state.q_meas", "measured/")):
            phi = np.cumsum(data[key][row])  # from hanging down
            axes = world @ np.array([np.sin(phi), -np.cos(phi)])  # 3 x n
            normals = world @ np.array([np.cos(phi), np.sin(phi)])
            joints = np.concatenate([np.zeros((3, 1)), np.cumsum(lengths * axes, axis=1)[:, :-1]], axis=1)
            for k, tf in enumerate(topics[topic].transforms):
                assert (tf.parent_frame_id, tf.child_frame_id) == ("world", f"{prefix}link{k + 1}")
                np.testing.assert_allclose(_vec(tf.translation), joints[:, k], rtol=0, atol=TOL)
                R = _rotation(tf.rotation)
                np.testing.assert_allclose(R, np.column_stack([axes[:, k], [0, 1, 0], normals[:, k]]), rtol=0,
                                           atol=TOL)
        true, estimate = (e.arrows for e in topics["/scene/contact"].entities)
        point = world @ np.array([data["contact.x"][row], data["contact.y"][row]])
        on = data["contact.active"][row] and data["contact.force"][row] > 0
        assert len(true) == on
        if on:
            _check_arrow(true[0], point, data["contact.force"][row] * _nearest_outward(point, centers))
            arrows["true"] += 1
        k = data["estimate.link"][row]
        on = data["estimate.identifiable"][row] and 1 <= k <= robot.n
        assert len(estimate) == on
        if on:
            d, fn, ft = (data[f"estimate.{f}"][row] for f in ("distance", "force_normal", "force_tangential"))
            j = k - 1
            _check_arrow(estimate[0], joints[:, j] + d * axes[:, j], fn * normals[:, j] + ft * axes[:, j])
            arrows["estimate"] += 1
    assert min(arrows.values()) > 5


def test_spatial_messages_are_pinocchios_placements_and_points():
    """World -> link k is Pinocchio's placement of the URDF frame at the logged angles; the estimated arrow
    starts at the controller's contact point of the link, placed by Pinocchio."""
    pin = pytest.importorskip("pinocchio")
    from pinocchio_oracle import pinocchio_model

    from cosim.foxglove_spatial import SpatialSceneTopics

    robot = load_robot("panda")
    rng = np.random.default_rng(8)
    points = rng.uniform(-0.1, 0.1, (robot.n, 3))
    obstacles = [{"center": [0.4, 0.1, 0.5], "radius": 0.05}, {"center": [0.3, -0.2, 0.3], "radius": 0.05}]
    data = _data(robot, rng, "xyz", {f"force_{a}": (-5, 5) for a in "xyz"})
    scene = SpatialSceneTopics(robot, obstacles, 1e-3, points.ravel().tolist(), rate_hz=500.0)
    by_row = _check_topics(_messages(scene, data), data, 2)
    model, pdata = pinocchio_model(robot)
    frames = [model.getFrameId(name) for name in robot.link_names]
    centers = np.array([ob["center"] for ob in obstacles])
    arrows = 0
    for row, topics in by_row.items():
        for topic, key in (("/tf/true", "state.q"), ("/tf/measured", "state.q_meas")):
            pin.framesForwardKinematics(model, pdata, data[key][row])
            for tf, f in zip(topics[topic].transforms, frames, strict=True):
                np.testing.assert_allclose(_vec(tf.translation), pdata.oMf[f].translation, rtol=0, atol=TOL)
                np.testing.assert_allclose(_rotation(tf.rotation), pdata.oMf[f].rotation, rtol=0, atol=TOL)
        # pdata now holds the measured arm
        true, estimate = (e.arrows for e in topics["/scene/contact"].entities)
        point = np.array([data[f"contact.{a}"][row] for a in "xyz"])
        on = data["contact.active"][row] and data["contact.force"][row] > 0
        assert len(true) == on
        if on:
            _check_arrow(true[0], point, data["contact.force"][row] * _nearest_outward(point, centers))
        k = data["estimate.link"][row]
        on = data["estimate.identifiable"][row] and 1 <= k <= robot.n
        assert len(estimate) == on
        if on:
            _check_arrow(estimate[0], pdata.oMf[frames[k - 1]].act(points[k - 1]),
                         np.array([data[f"estimate.force_{a}"][row] for a in "xyz"]))
            arrows += 1
    assert arrows > 3


def test_a_plan_pointing_outside_its_template_is_refused_with_its_code():
    """scene_records checks every template offset and pick before it writes: code -2, nothing written."""
    robot = load_robot("arm2r")
    data = _data(robot, np.random.default_rng(9), "xy", {"distance": (0, 0.5), "force_normal": (-5, 5),
                                                         "force_tangential": (-2, 2)})
    scene = SceneTopics(robot, [], 1e-3)
    scene.register(ChunkedWriter(io.BytesIO()))
    records = scene._records
    for field, value in (("picks", 7 * robot.n), ("double_at", 10**6)):
        keep = getattr(records._plan.templates[0], field)
        array = next(a for a in records._keep if a.ctypes.data == keep)
        saved = array[0]
        array[0] = value
        try:
            with pytest.raises(RuntimeError, match=r"scene_records refused the block of rows 0:40 \(code -2\)"):
                scene.blocks(data, 0, ROWS)
        finally:
            array[0] = saved
    assert len(scene.blocks(data, 0, ROWS)[0].ends) == 4 + 3  # rows 0 (tf, tf, bodies, contact) and 20
