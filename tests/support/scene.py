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


def sdk_frame(lengths, angles, tip, trail, command, log_time):
    """A frame's (FrameTransforms, SceneUpdate) bytes built the plain way, from the
    Foxglove SDK's message objects, encoded by the SDK: the second implementation that
    ``traces.scene.Scene``'s wire-format layout is checked against.  ``lengths`` a1,
    a2 [m]; ``angles`` theta1, theta2 [rad]; ``tip`` x, y [m]; ``trail`` and
    ``command``: lists of (x, y) [m] (``command`` empty: none drawn)."""
    from foxglove import messages as m

    from traces.scene import (COMMAND_PX, COMMAND_RGB, JOINT_DIAMETER_M, JOINT_RGB, LINK1_RGB,
                              LINK2_RGB, LINK_PX, TIP_DIAMETER_M, TIP_RGB, TIP_RING_POINTS,
                              TIP_RING_PX, TIP_RING_RADIUS_M, TRAIL_PX)

    def color(rgb):
        return m.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)

    def sphere(x, y, size, rgb):
        return m.SpherePrimitive(pose=m.Pose(position=m.Vector3(x=x, y=y, z=0.0),
                                             orientation=m.Quaternion(w=1.0)),
                                 size=m.Vector3(x=size, y=size, z=size), color=color(rgb))

    def line(pixels, points, rgb, kind=m.LinePrimitiveLineType.LineStrip):
        return m.LinePrimitive(type=kind, thickness=pixels, scale_invariant=True,
                               color=color(rgb),
                               points=[m.Point3(x=x, y=y, z=0.0) for x, y in points])
    stamp = m.Timestamp(log_time // 10**9, log_time % 10**9)
    a1, a2 = lengths
    transforms = m.FrameTransforms(transforms=[
        m.FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                         translation=m.Vector3(x=x, y=0.0, z=0.0),
                         rotation=m.Quaternion(x=0.0, y=0.0, z=float(np.sin(angle / 2)),
                                               w=float(np.cos(angle / 2))))
        for parent, child, x, angle in (("world", "link1", 0.0, angles[0]),
                                        ("link1", "link2", a1, angles[1]))])
    # the ring that marks the tip: a closed polygon around link 2's end, in link 2's frame
    ring = [(a2 + TIP_RING_RADIUS_M * np.cos(2 * np.pi * k / TIP_RING_POINTS),
             TIP_RING_RADIUS_M * np.sin(2 * np.pi * k / TIP_RING_POINTS))
            for k in range(TIP_RING_POINTS)]
    rings = {"link1": [], "link2": [line(TIP_RING_PX, ring, TIP_RGB,
                                         m.LinePrimitiveLineType.LineLoop)]}
    entities = [m.SceneEntity(timestamp=stamp, frame_id=frame, id=frame, frame_locked=True,
                              lines=[line(LINK_PX, [(0.0, 0.0), (length, 0.0)], rgb)] + rings[frame],
                              spheres=[sphere(0.0, 0.0, JOINT_DIAMETER_M, JOINT_RGB)])
                for frame, length, rgb in (("link1", a1, LINK1_RGB), ("link2", a2, LINK2_RGB))]
    entities.append(m.SceneEntity(timestamp=stamp, frame_id="world", id="tip",
                                  spheres=[sphere(*tip, TIP_DIAMETER_M, TIP_RGB)]))
    for name, points, pixels, rgb in (("trail", trail, TRAIL_PX, TIP_RGB),
                                      ("command", command, COMMAND_PX, COMMAND_RGB)):
        if points:
            entities.append(m.SceneEntity(timestamp=stamp, frame_id="world", id=name,
                                          lines=[line(pixels, points, rgb)]))
    return transforms.encode(), m.SceneUpdate(entities=entities).encode()
