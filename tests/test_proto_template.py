"""Protobuf templates (cosim/proto_template.py): the numbers and timestamps written at the offsets a template
finds (as cosim/c/scene_rows.c writes them) decode to what the protobuf classes serialize."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from cosim.foxglove_scene import SceneTopics
from cosim.mcap_log import ChunkedWriter
from cosim.proto_template import Template, varints
from cosim.scenario import load_scenario


def test_varints_are_the_little_endian_groups_of_seven_bits():
    got = varints(np.array([0, 1, 300, 2**35 - 1]))
    assert got.tolist() == [[0x80, 0x80, 0x80, 0x80, 0], [0x81, 0x80, 0x80, 0x80, 0], [0xAC, 0x82, 0x80, 0x80, 0],
                            [0xFF, 0xFF, 0xFF, 0xFF, 0x7F]]


@pytest.fixture(scope="module")
def slots():
    import io

    scenario = load_scenario("paper")
    scene = SceneTopics(scenario.robot, scenario.obstacles, scenario.sample_time)
    scene.register(ChunkedWriter(io.BytesIO()))
    return scene, scene._slots()


def _filled(template: Template, values, ns: int) -> bytes:
    """The template with ``values`` and the time ``ns`` written at its offsets."""
    out = bytearray(template.template.tobytes())
    for at, v in zip(template.doubles, values, strict=True):
        struct.pack_into("<d", out, at, v)
    for at, part in zip(template.seconds + template.nanos, [ns // 10**9] * len(template.seconds)
                        + [ns % 10**9] * len(template.nanos), strict=True):
        out[at:at + 5] = varints([part])[0].tobytes()
    return bytes(out)


@pytest.mark.parametrize("key", [(False, False), (True, False), (False, True), (True, True)])
def test_contact_scene_filled_is_the_classes_message(slots, key):
    scene, all_slots = slots
    template = all_slots[3 + key[0] + 2 * key[1]].template
    rng = np.random.default_rng(1)
    for row, ns in enumerate([0, 1, 999_999_999, 12_345_678_901, 2**34]):
        values = rng.normal(size=6 * sum(key)) if row else np.zeros(6 * sum(key))  # explicit zeros: the default
        v = values.tolist()
        arrows = [v[:6] if key[0] else None, (v[6:] if key[0] else v[:6]) if key[1] else None]
        arrows = [None if a is None else (a[:4], a[4], a[5]) for a in arrows]
        want = SceneUpdate.FromString(scene._scene(scene._contact, *divmod(ns, 10**9), *arrows))
        got = SceneUpdate.FromString(_filled(template, v, ns))
        assert got == want, row
        assert [len(e.arrows) for e in got.entities] == [int(k) for k in key]


def test_transforms_filled_are_the_classes_message(slots):
    scene, all_slots = slots
    n = scene.robot.n
    values = np.random.default_rng(2).normal(size=(3, 4 * n))
    for row, ns in enumerate([0, 40_000_000_000, 5]):
        want = scene._transforms(scene._tf_measured, *divmod(ns, 10**9), values[row].reshape(n, 4).tolist())
        got = _filled(all_slots[1].template, values[row].tolist(), ns)
        assert FrameTransforms.FromString(got) == FrameTransforms.FromString(want)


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
