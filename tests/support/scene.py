"""The 3D scene's geometry, recomputed from decoded Foxglove messages: the independent
truth the live stream's and the trace's /tf and /scene are checked against."""
import numpy as np


def rotation_z(quaternion):
    """The angle [rad] of a rotation about z, from its quaternion (x = y = 0)."""
    assert quaternion.x == 0.0 and quaternion.y == 0.0
    return 2.0 * np.arctan2(quaternion.z, quaternion.w)


def tip_of_transforms(transforms, a2):
    """The tip [m] in ``world`` from a decoded FrameTransforms: the chain world -> link1
    (rotation theta1) -> link2 (translation a1, rotation theta2), then a2 along link 2."""
    assert [(t.parent_frame_id, t.child_frame_id) for t in transforms] == [
        ("world", "link1"), ("link1", "link2")]
    th1, th2 = rotation_z(transforms[0].rotation), rotation_z(transforms[1].rotation)
    a1 = transforms[1].translation.x
    return a1 * np.cos(th1) + a2 * np.cos(th1 + th2), a1 * np.sin(th1) + a2 * np.sin(th1 + th2)


def tip_of(topic, payload, a1, a2):
    """The tip [m] a /tf or /scene payload puts in ``world``, decoded with Foxglove's
    official protobuf schemas; the links' lengths checked against a1, a2 [m]."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    if topic == "/tf":
        transforms = FrameTransforms.FromString(payload).transforms
        assert transforms[1].translation.x == a1
        return tip_of_transforms(transforms, a2)
    entities = {e.id: e for e in SceneUpdate.FromString(payload).entities}
    assert {"link1", "link2", "tip", "trail", "command"} <= set(entities)
    assert [p.x for p in entities["link2"].lines[0].points] == [0.0, a2]
    tip = entities["tip"].spheres[0].pose.position
    trail = entities["trail"].lines[0].points[-1]
    assert (trail.x, trail.y) == (tip.x, tip.y)  # the trail ends at the tip
    return tip.x, tip.y
