"""Template-filled protobuf messages (cosim/proto_template.py) decode to what the protobuf classes serialize."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from cosim.foxglove_scene import SceneTopics, _frames_function, link_frames
from cosim.proto_template import Template, stamps, varints
from cosim.scenario import load_scenario


def test_varints_are_the_little_endian_groups_of_seven_bits():
    got = varints(np.array([0, 1, 300, 2**35 - 1]))
    assert got.tolist() == [[0x80, 0x80, 0x80, 0x80, 0], [0x81, 0x80, 0x80, 0x80, 0], [0xAC, 0x82, 0x80, 0x80, 0],
                            [0xFF, 0xFF, 0xFF, 0xFF, 0x7F]]


@pytest.fixture(scope="module")
def scene():
    scenario = load_scenario("paper")
    return SceneTopics(scenario.robot, scenario.obstacles, scenario.sample_time)


@pytest.mark.parametrize("key", [(False, False), (True, False), (False, True), (True, True)])
def test_contact_scene_filled_is_the_classes_message(scene, key):
    rng = np.random.default_rng(1)
    rows = 9
    values = rng.normal(size=(rows, 6 * sum(key)))
    values[0] = 0.0  # explicit zeros read as the default
    ns = np.array([0, 1, 999_999_999, 1_000_000_000, 20_000_000, 12_345_678_901, 3 * 10**10, 7, 2**34])
    filled = scene._template(key).fill(values, ns)
    for row in range(rows):
        v = values[row].tolist()
        arrows = [v[:6] if key[0] else None, None]
        if key[1]:
            arrows[1] = v[6:] if key[0] else v[:6]
        arrows = [None if a is None else (a[:4], a[4], a[5]) for a in arrows]
        want = SceneUpdate.FromString(scene._scene(scene._contact, *divmod(int(ns[row]), 10**9), *arrows))
        got = SceneUpdate.FromString(filled[row].tobytes())
        assert got == want, row
        assert [len(e.arrows) for e in got.entities] == [int(k) for k in key]


def test_transforms_filled_are_the_classes_message(scene):
    n = scene.robot.n
    values = np.random.default_rng(2).normal(size=(5, 4 * n))
    ns = np.array([0, 20_000_000, 40_000_000_000, 5, 10**9])
    filled = scene._template("/tf/measured").fill(values, ns)
    for row in range(5):
        want = scene._transforms(scene._tf_measured, *divmod(int(ns[row]), 10**9),
                                 values[row].reshape(n, 4).tolist())
        assert FrameTransforms.FromString(filled[row].tobytes()) == FrameTransforms.FromString(want)


def test_times_encoded_once_fill_every_template_as_the_times_do(scene):
    """The block's :func:`stamps`, shared by the transforms and the contact templates, give the same bytes as
    each template encoding the times itself, and the classes read the times back."""
    ns = np.array([0, 999_999_999, 12_345_678_901, 2**34 + 5])
    shared = stamps(ns)
    for key in ("/tf/true", (True, True), (False, False)):
        template = scene._template(key)
        values = np.random.default_rng(3).normal(size=(len(ns), len(template.doubles)))
        assert np.array_equal(template.fill(values, shared), template.fill(values, ns))
    got = [SceneUpdate.FromString(m.tobytes()).entities[1].timestamp for m in scene._template((True, True)).fill(
        np.ones((len(ns), 12)), shared)]
    assert [(t.seconds, t.nanos) for t in got] == [divmod(int(x), 10**9) for x in ns]


def test_link_frames_of_the_numpy_evaluation_are_casadis(scene):
    """The frames evaluated over all rows with numpy equal CasADi's own evaluation of the same function."""
    q = np.random.default_rng(4).uniform(-3, 3, size=(7, scene.robot.n))
    theta = np.array(scene.robot.vector())
    got = link_frames(scene.robot, q)
    for row in range(len(q)):
        want = [np.array(o) for o in _frames_function(scene.robot.n)(q[row], theta)]  # each 2 x n
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g[row], w.T, rtol=0, atol=1e-14)


def test_a_message_that_does_not_hold_the_numbers_is_refused():
    with pytest.raises(ValueError, match="number 1 of the message is not one double"):
        Template(lambda v, sec, nanos: scene_of(v[:1], sec, nanos), 2)
    with pytest.raises(ValueError, match="no timestamp"):
        Template(lambda v, sec, nanos: FrameTransforms().SerializeToString(), 0)


def scene_of(values, sec, nanos) -> bytes:
    msg = FrameTransforms()
    tf = msg.transforms.add()
    tf.timestamp.seconds, tf.timestamp.nanos = sec, nanos
    tf.translation.x = values[0]
    return msg.SerializeToString()
