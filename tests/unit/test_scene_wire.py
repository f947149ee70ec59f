"""The 3D scene's messages, laid out in protobuf's wire format by ``traces.scene.Scene``,
decode (with Foxglove's official ``foxglove-schemas-protobuf``) to the same messages as
the plain build from the Foxglove SDK's objects (``support.scene.sdk_frame``), frame by
frame, while the trail fills and then slides; and the wire helpers against protobuf's own
encoder."""
import numpy as np
import pytest

from traces._protobuf import WIRE_VARINT, PointRecords, integer, key, varint
from traces.scene import TRAIL_S, Scene, SceneSpec

from support.scene import sdk_frame

pb = pytest.importorskip("foxglove_schemas_protobuf")
CHANNELS = [("/plant/outputs", ["theta1", "theta2"], {}), ("/reference/outputs", ["r1", "r2"], {})]
RATE_HZ = 20.0  # a trail of 40 points: filled within the test's chunks


def chunks(seed, count=6, rows=17):
    """Joint angles [rad] and command offsets [m] of ``count`` chunks of ``rows`` rows."""
    rng = np.random.default_rng(seed)
    return [[rng.uniform(-3, 3, (rows, 2)), rng.uniform(-0.01, 0.01, (rows, 2))]
            for _ in range(count)]


@pytest.mark.parametrize("reference", [("reference.r1", "reference.r2"), ()])
def test_each_frame_decodes_as_the_sdk_builds_it(reference):
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    spec = SceneSpec(("plant.theta1", "plant.theta2"), (0.3, 0.25), reference)
    scene = Scene(spec, CHANNELS, RATE_HZ)
    trail, command, start, checked = [], [], None, 0
    size = int(TRAIL_S * RATE_HZ)
    for c, rows in enumerate(chunks(1)):
        frames = [0, 3, 4, 16]  # a live run's frames among its grid rows
        log_times = [int(c * 17e8 + i * 1e8) + 7 for i in frames]
        made = [lay_out() for lay_out in scene.frames(rows, frames, log_times)]
        done = 0
        for i, log_time, (tf, update) in zip(frames, log_times, made):
            for th1, th2, r1, r2 in np.hstack(rows)[done:i + 1]:
                x, y = scene.tip(th1, th2)
                start = start or (x, y)
                trail = (trail + [(x, y)])[-size:]
                command = (command + [(start[0] + r1, start[1] + r2)])[-size:]
            done = i + 1
            th1, th2 = rows[0][i]
            want = sdk_frame((0.3, 0.25), (th1, th2), trail[-1], trail,
                             command if reference else [], log_time)
            assert FrameTransforms.FromString(tf) == FrameTransforms.FromString(want[0])
            assert SceneUpdate.FromString(update) == SceneUpdate.FromString(want[1])
            checked += 1
        for th1, th2, r1, r2 in np.hstack(rows)[done:]:  # rows after the last frame
            x, y = scene.tip(th1, th2)
            trail = (trail + [(x, y)])[-size:]
            command = (command + [(start[0] + r1, start[1] + r2)])[-size:]
    assert checked == 24 and len(trail) == size


def test_varints_and_keys_match_protobuf_s_encoder():
    from google.protobuf import descriptor_pb2
    message = descriptor_pb2.FieldDescriptorProto  # a message with an int32 field: number
    for n in (0, 1, 127, 128, 300, 2**21, 2**31 - 1):
        assert integer(key(3, WIRE_VARINT), n) == message(number=n).SerializeToString()
    assert varint(2**63) == bytes.fromhex("80808080808080808001")
    with pytest.raises(ValueError, match="non-negative"):
        varint(-1)


def test_point_records_keep_the_last_size_points():
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    records = PointRecords(3, 5, 1, 2)
    first = records.add(np.array([1.0, 2.0]), np.array([-1.0, 0.0]))
    assert LinePrimitive.FromString(records.before(first + 1)).points[0].x == 1.0
    first = records.add(np.arange(3.0, 7.0), np.zeros(4))
    points = LinePrimitive.FromString(records.before(first + 2)).points
    assert [p.x for p in points] == [2.0, 3.0, 4.0]
    with pytest.raises(ValueError, match="up to 15"):
        PointRecords(3, 16, 1, 2)


def test_point_records_move_and_grow_and_keep_the_same_points():
    """Chunks of every length, longer than the buffer too: each frame's slice holds the
    last points added, as a plain list of them says."""
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    rng = np.random.default_rng(3)
    records, added = PointRecords(5, 5, 1, 2), []
    for n in [1, 3, 7, 2, 19, 4, 55, 1, 1, 6]:
        x, y = rng.normal(size=n), rng.normal(size=n)
        first = records.add(x, y)
        for i in range(n):
            added.append((x[i], y[i]))
            points = LinePrimitive.FromString(records.before(first + i + 1)).points
            assert [(p.x, p.y) for p in points] == added[-5:]
