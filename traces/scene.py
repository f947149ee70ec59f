"""The two-bar mechanism in 3D for Foxglove's 3D panel: ``foxglove.FrameTransforms`` for
the link frames and a ``foxglove.SceneUpdate`` with the links, joints, tip, the tip's
trail and the commanded path.

A trace records it at ``rate_hz`` (``SceneFrames``, channels ``TOPICS`` with the
Foxglove SDK's protobuf schemas); a live run sends it with every frame
(``traces.live``).  The geometry comes from the run's own ports and the plant's
parameters, named in the system file's ``[scene]`` table (``cosim.files.system``): two joint angles [rad], the
link lengths [m] (the FMU's parameters), optionally the tip's position ports and the
commands (offsets of the tip from where it started).  The frames are ``world`` (joint
O1 at the origin, x to the right, y up, as the plant's X and Y), ``link1`` (rotated by
theta1 about z) and ``link2`` (at the end of link 1, rotated by theta2).  The tip is
placed in ``world`` from the angles and lengths, a1 (cos th1, sin th1) + a2 (cos th12,
sin th12), so the 3D panel shows what the angles say, checkable against the plant's X, Y.
What ends at the tip is drawn in pixels or small (the sizes below), and a ring around
link 2's end marks the tip at a distance, so a view close to the tip shows its
millimetre paths without magnifying anything.
"""
import functools
import math
from dataclasses import dataclass

import numpy as np

from traces._protobuf import (WIRE_FIXED64, WIRE_LENGTH, WIRE_VARINT, FieldNumbers,
                              PointRecords, double, integer, submessage)

#: [s] how much of the tip's past the trail and the commanded path show
TRAIL_S = 2.0


#: The colours (r, g, b) of the links, their joints, the tip and its trail, the commands
LINK1_RGB, LINK2_RGB, JOINT_RGB = (0.2, 0.5, 0.9), (0.9, 0.5, 0.2), (0.2, 0.2, 0.2)
TIP_RGB, COMMAND_RGB = (0.9, 0.1, 0.1), (0.1, 0.7, 0.1)

#: The sizes of what is drawn: the commands move the tip by millimetres (the paper's by
#: +-1 and +-2 mm), so whatever ends at or near the tip is drawn small beside them, or
#: in pixels, and a view close to the tip (``traces.foxglove_layout``) shows its paths.
#: [m] the diameters of the joints' spheres and of the tip's: 0.3 mm, small beside the
#: commanded path's 2 by 4 mm, about twice the tracking error on the paper's loop (up
#: to 0.09 mm in X, 0.15 mm in Y).
JOINT_DIAMETER_M, TIP_DIAMETER_M = 0.08, 0.0003
#: [pixels] the thickness of the links, the tip's trail and the commanded path, drawn
#: scale-invariant: the same on the screen at any distance, so a link does not cover
#: the close view of the tip (4 cm wide in metres, it did), and a path is seen at
#: every zoom (1 cm wide in metres, the paths lay under the tip's 6 cm sphere).
LINK_PX, TRAIL_PX, COMMAND_PX = 8.0, 3.0, 2.0
#: The ring that marks the tip in a view of the whole mechanism, where 0.3 mm is less
#: than a pixel: [m] its radius, around link 2's end in link 2's frame (where the
#: transforms put the tip), too large to show in a view of the tip's millimetres;
#: [pixels] its thickness; the points of its polygon.
TIP_RING_RADIUS_M, TIP_RING_PX, TIP_RING_POINTS = 0.03, 2.0, 32

#: [Hz] frames of the scene a trace records, unless the [scene] table says ``rate``
DEFAULT_RATE_HZ = 60.0
#: The scene's topics, in a trace and live: (topic, the SDK's message class name)
TOPICS = (("/tf", "FrameTransforms"), ("/scene", "SceneUpdate"))


@dataclass(frozen=True)
class SceneSpec:
    """Which ports drive the scene: ``angles`` (two "block.port"), ``lengths`` [m] (two
    numbers), optional ``reference`` (two "block.port": the commanded tip offsets [m]),
    and ``rate_hz``, the frames a trace records."""

    angles: tuple
    lengths: tuple
    reference: tuple = ()
    rate_hz: float = DEFAULT_RATE_HZ


def every_steps(rate_hz, h, multiple=1, at_most=False):
    """Steps between two frames at ``rate_hz`` for a run at step ``h`` [s]: round(1 /
    (rate h)), at least 1, rounded to a multiple of ``multiple`` (a trace's ``every``, so
    each frame falls on a recorded step).  ``at_most``: rounded up instead, so the frames
    never come more often than ``rate_hz`` (a live stream's promise to its viewer)."""
    exact = 1.0 / (rate_hz * h)
    to_int = (lambda v: math.ceil(v - 1e-9)) if at_most else round
    steps = max(1, int(to_int(exact)))
    return max(multiple, int(to_int(steps / multiple)) * multiple)


def message_channels():
    """The trace's ``traces.writer.MessageChannel`` of each of ``TOPICS``: protobuf, with
    the Foxglove SDK's schemas (FileDescriptorSets), as Foxglove's 3D panel reads them."""
    from foxglove import messages

    from traces.writer import MessageChannel
    out = []
    for topic, name in TOPICS:
        schema = getattr(messages, name).get_schema()
        out.append(MessageChannel(topic, schema.name, schema.encoding, bytes(schema.data),
                                  "protobuf", {"topic": topic}))
    return out


class SceneFrames:
    """The scene's messages for a trace: a frame at every step k that is a multiple of
    ``every`` (``every_steps``), from the rows the trace records.

    Parameters
    ----------
    spec : SceneSpec
    channels : list of (topic, fields, units)
        The trace's float64 channels, whose rows ``messages`` takes.
    h : float
        The run's step [s].
    trace_every : int
        The trace records every trace_every-th step.
    """

    def __init__(self, spec, channels, h, trace_every=1):
        self.every = every_steps(spec.rate_hz, h, trace_every)
        self._scene = Scene(spec, channels, 1.0 / (self.every * h))
        self._trace_every = trace_every

    def messages(self, time_s, columns, k0):
        """[FrameTransforms, SceneUpdate] lists of (log time [ns], protobuf bytes) of the
        frames among recorded rows ``time_s`` [s] (one array per channel in ``columns``),
        the first of which is step k0."""
        # rows i are steps k0 + i trace_every, and every is a multiple of trace_every
        pick = slice(((-k0) % self.every) // self._trace_every, None,
                     self.every // self._trace_every)
        log_times = np.round(np.asarray(time_s[pick]) * 1e9).astype(np.int64).tolist()
        rows = [values[pick] for values in columns]
        out = [[], []]
        for log_time, frame in zip(log_times, self._scene.frames(rows, range(len(log_times)),
                                                                 log_times)):
            for messages, message in zip(out, frame()):
                messages.append((log_time, message))
        return out


class Scene:
    """Makes each frame's messages, as protobuf bytes, from the rows of the run's channels.

    What every frame draws the same (the links and their joints, the tip's sphere, the
    paths' style, the link frames' names and offsets) is encoded once by the Foxglove
    SDK; a frame adds its time, joint rotations, the tip's position and the paths, laid
    out in protobuf's wire format (``traces._protobuf``) with the field numbers of the
    SDK's own schemas.  The paths are slices of a buffer of fixed-size point records, so
    a frame costs about 10 us, not the 20 us of building it from SDK objects."""

    def __init__(self, spec, channels, rate_hz):
        from foxglove import messages  # the SDK's message classes, with their schemas

        self._angles = [_locate(channels, p) for p in spec.angles]
        self._reference = [_locate(channels, p) for p in spec.reference]
        self.a1, self.a2 = (float(v) for v in spec.lengths)
        n = FieldNumbers(messages.SceneUpdate.get_schema().data)
        tf = FieldNumbers(messages.FrameTransforms.get_schema().data)
        # the keys a frame writes, made once (the two schemas share Timestamp, Quaternion)
        self._keys = {**n.keys(WIRE_LENGTH, "SceneUpdate.entities", "SceneEntity.timestamp",
                               "SceneEntity.spheres", "SceneEntity.lines",
                               "SpherePrimitive.pose", "Pose.position", "Pose.orientation"),
                      **tf.keys(WIRE_LENGTH, "FrameTransforms.transforms",
                                "FrameTransform.timestamp", "FrameTransform.rotation"),
                      **n.keys(WIRE_VARINT, "Timestamp.seconds", "Timestamp.nanos"),
                      **n.keys(WIRE_FIXED64, "Vector3.x", "Vector3.y"),
                      **tf.keys(WIRE_FIXED64, "Quaternion.z", "Quaternion.w")}
        size = max(2, int(TRAIL_S * rate_hz))
        self._trail, self._command = (PointRecords(size, n["LinePrimitive", "points"],
                                                   n["Point3", "x"], n["Point3", "y"])
                                      for _ in range(2))
        self._start = None
        self._parts = self._constant_parts(messages)

    def _constant_parts(self, m):
        """The SDK's encoding of what every frame draws the same."""
        def line(pixels, rgb, points=(), kind=m.LinePrimitiveLineType.LineStrip):
            return m.LinePrimitive(type=kind, thickness=pixels, scale_invariant=True,
                                   points=[m.Point3(x=x, y=y) for x, y in points],
                                   color=_color(m, rgb))

        def sphere(size, rgb, **pose):
            return m.SpherePrimitive(size=m.Vector3(x=size, y=size, z=size),
                                     color=_color(m, rgb), **pose)
        ring = line(TIP_RING_PX, TIP_RGB, tip_ring(self.a2), m.LinePrimitiveLineType.LineLoop)
        links = [m.SceneEntity(frame_id=frame, id=frame, frame_locked=True,
                               lines=[line(LINK_PX, rgb, [(0.0, 0.0), (length, 0.0)])] + rings,
                               spheres=[sphere(JOINT_DIAMETER_M, JOINT_RGB, pose=m.Pose(
                                   position=m.Vector3(), orientation=m.Quaternion(w=1.0)))])
                 for frame, length, rgb, rings in (("link1", self.a1, LINK1_RGB, []),
                                                   ("link2", self.a2, LINK2_RGB, [ring]))]
        return {
            "links": [link.encode() for link in links],
            "tip": m.SceneEntity(frame_id="world", id="tip").encode(),
            "tip sphere": sphere(TIP_DIAMETER_M, TIP_RGB).encode(),
            "orientation": m.Quaternion(w=1.0).encode(),
            "paths": {name: (m.SceneEntity(frame_id="world", id=name).encode(),
                             line(pixels, rgb).encode())
                      for name, pixels, rgb in (("trail", TRAIL_PX, TIP_RGB),
                                                ("command", COMMAND_PX, COMMAND_RGB))},
            "frames": [m.FrameTransform(parent_frame_id=parent, child_frame_id=child,
                                        translation=m.Vector3(x=x, y=0.0, z=0.0)).encode()
                       for parent, child, x in (("world", "link1", 0.0),
                                                ("link1", "link2", self.a1))],
        }

    def tip(self, theta1, theta2):
        """The tip [m] in ``world`` from the joint angles [rad]."""
        return (self.a1 * np.cos(theta1) + self.a2 * np.cos(theta1 + theta2),
                self.a1 * np.sin(theta1) + self.a2 * np.sin(theta1 + theta2))

    def frames(self, rows, frames, log_times):
        """For each frame, a function that lays it out: () -> (FrameTransforms,
        SceneUpdate) protobuf bytes, to be called before the next chunk's (a live frame
        no client sees is never laid out).  The frames are rows ``frames`` (ascending) of
        the chunk ``rows`` (one array per channel), at ``log_times`` [ns].  Every row of
        the chunk extends the trail (and the commanded path), each up to the frame that
        shows it: a trace's frame rows, a live run's grid rows between its frames too, so
        the trail spans its ``TRAIL_S`` whatever the frames.  The tips are computed in
        one numpy pass over the chunk."""
        th1, th2 = (rows[c][:, f] for c, f in self._angles)
        x, y = self.tip(th1, th2)
        if self._start is None and len(x):
            self._start = (float(x[0]), float(y[0]))
        paths = [(self._trail, self._trail.add(x, y))]
        if self._reference:
            r1, r2 = (rows[c][:, f] for c, f in self._reference)
            paths.append((self._command, self._command.add(self._start[0] + r1,
                                                           self._start[1] + r2)))
        return [functools.partial(self._frame, float(th1[i]), float(th2[i]), float(x[i]),
                                  float(y[i]), [(path, first + i + 1) for path, first in paths],
                                  log_time)
                for i, log_time in zip(frames, log_times)]

    def _frame(self, th1, th2, x, y, path_ends, log_time):
        """(FrameTransforms, SceneUpdate) bytes: joint angles th1, th2 [rad], the tip at
        x, y [m], each path up to its buffer position, at ``log_time`` [ns]."""
        seconds, nanos = divmod(log_time, 10**9)
        stamp = (integer(self._keys["Timestamp.seconds"], seconds) +
                 integer(self._keys["Timestamp.nanos"], nanos))
        return (self._transforms(th1, th2, stamp),
                self._update(x, y, [path.before(end) for path, end in path_ends], stamp))

    def _transforms(self, th1, th2, stamp):
        """FrameTransforms: world -> link1 rotated by th1, link1 -> link2 by th2 [rad], at
        ``stamp`` (a Timestamp's bytes)."""
        k = self._keys
        stamp = submessage(k["FrameTransform.timestamp"], stamp)
        return b"".join(submessage(k["FrameTransforms.transforms"], constant + stamp + submessage(
            k["FrameTransform.rotation"], double(k["Quaternion.z"], float(np.sin(angle / 2))) +
            double(k["Quaternion.w"], float(np.cos(angle / 2)))))
            for angle, constant in zip((th1, th2), self._parts["frames"]))

    def _update(self, x, y, paths, stamp):
        """SceneUpdate: the links, the tip at x, y [m], and the paths' point fields
        (the trail's, and the commanded path's if there is one), at ``stamp``."""
        k, parts = self._keys, self._parts
        stamp = submessage(k["SceneEntity.timestamp"], stamp)
        position = double(k["Vector3.x"], x) + double(k["Vector3.y"], y)
        pose = (submessage(k["Pose.position"], position) +
                submessage(k["Pose.orientation"], parts["orientation"]))
        tip = stamp + parts["tip"] + submessage(k["SceneEntity.spheres"], submessage(
            k["SpherePrimitive.pose"], pose) + parts["tip sphere"])
        entities = [stamp + link for link in parts["links"]] + [tip]
        for name, points in zip(("trail", "command"), paths):
            entity, line = parts["paths"][name]
            entities.append(stamp + entity + submessage(k["SceneEntity.lines"], line + points))
        return b"".join(submessage(k["SceneUpdate.entities"], e) for e in entities)


def tip_ring(a2):
    """The points (x, y) [m] of the ring around the tip in link 2's frame: a polygon of
    ``TIP_RING_POINTS`` corners, radius ``TIP_RING_RADIUS_M``, centred on link 2's end
    (a2, 0)."""
    angles = 2 * np.pi * np.arange(TIP_RING_POINTS) / TIP_RING_POINTS
    return [(float(a2 + TIP_RING_RADIUS_M * np.cos(a)), float(TIP_RING_RADIUS_M * np.sin(a)))
            for a in angles]


def _color(m, rgb):
    return m.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)


def _locate(channels, port):
    """(channel index, field index) of "block.port" among (topic, fields, units)."""
    block, _, name = port.partition(".")
    for i, (topic, fields, _) in enumerate(channels):
        if topic == f"/{block}/outputs" and name in fields:
            return i, list(fields).index(name)
    raise ValueError(f"[scene]: {port!r} is not an output the run records; give block.port "
                     f"of a recorded block.")
