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
"""
from collections import deque
from dataclasses import dataclass

import numpy as np

#: [s] how much of the tip's past the trail and the commanded path show
TRAIL_S = 2.0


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


def every_steps(rate_hz, h, multiple=1):
    """Steps between two frames at ``rate_hz`` for a run at step ``h`` [s]: round(1 /
    (rate h)), at least 1, rounded to a multiple of ``multiple`` (a trace's ``every``, so
    each frame falls on a recorded step)."""
    steps = max(1, int(round(1.0 / (rate_hz * h))))
    return max(multiple, int(round(steps / multiple)) * multiple)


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
        out = [[], []]
        for i in range(len(time_s)):
            if (k0 + i * self._trace_every) % self.every:
                continue
            log_time = int(round(float(time_s[i]) * 1e9))
            self._scene.follow(columns, i, i + 1)
            for frames, message in zip(out, self._scene.messages(columns, i, log_time)):
                frames.append((log_time, message.encode()))
        return out


class Scene:
    """Makes each frame's messages from the rows of the live stream's channels."""

    def __init__(self, spec, channels, rate_hz):
        from foxglove import messages  # the SDK's message classes, with their schemas
        self._m = messages
        self._angles = [_locate(channels, p) for p in spec.angles]
        self._reference = [_locate(channels, p) for p in spec.reference]
        self.a1, self.a2 = (float(v) for v in spec.lengths)
        self._trail, self._command = (deque(maxlen=max(2, int(TRAIL_S * rate_hz)))
                                      for _ in range(2))
        self._start = None

    def tip(self, theta1, theta2):
        """The tip [m] in ``world`` from the joint angles [rad]."""
        return (self.a1 * np.cos(theta1) + self.a2 * np.cos(theta1 + theta2),
                self.a1 * np.sin(theta1) + self.a2 * np.sin(theta1 + theta2))

    def follow(self, rows, start, stop):
        """Extend the trail (and the commanded path) with the tip of rows start .. stop - 1
        of the chunk ``rows`` (one array per channel): every frame's row, and a live
        run's grid rows between its frames, so the trail spans its ``TRAIL_S`` whatever the
        frames.  In one numpy pass: the sending thread holds the GIL for no longer."""
        if stop <= start:
            return
        (c1, f1), (c2, f2) = self._angles
        x, y = self.tip(rows[c1][start:stop, f1], rows[c2][start:stop, f2])
        self._start = self._start or (float(x[0]), float(y[0]))
        self._trail.extend(zip(x.tolist(), y.tolist()))
        if self._reference:
            (c1, f1), (c2, f2) = self._reference
            self._command.extend(zip((self._start[0] + rows[c1][start:stop, f1]).tolist(),
                                     (self._start[1] + rows[c2][start:stop, f2]).tolist()))

    def messages(self, rows, i, log_time):
        """(FrameTransforms, SceneUpdate) of frame i of the chunk ``rows`` (one array per
        channel) at ``log_time`` [ns]; ``follow`` has taken the rows up to i."""
        m = self._m
        th1, th2 = (float(rows[c][i, f]) for c, f in self._angles)
        x, y = self._trail[-1]
        stamp = m.Timestamp(log_time // 10**9, log_time % 10**9)
        transforms = m.FrameTransforms(transforms=[
            self._transform(stamp, "world", "link1", 0.0, th1),
            self._transform(stamp, "link1", "link2", self.a1, th2)])
        entities = [self._link(stamp, "link1", self.a1, (0.2, 0.5, 0.9)),
                    self._link(stamp, "link2", self.a2, (0.9, 0.5, 0.2)),
                    m.SceneEntity(timestamp=stamp, frame_id="world", id="tip",
                                  spheres=[self._sphere(x, y, 0.06, (0.9, 0.1, 0.1))]),
                    self._path(stamp, "trail", self._trail, (0.9, 0.1, 0.1))]
        if self._reference:
            entities.append(self._path(stamp, "command", self._command, (0.1, 0.7, 0.1)))
        return transforms, m.SceneUpdate(entities=entities)

    def _transform(self, stamp, parent, child, x, angle):
        m = self._m
        return m.FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                                translation=m.Vector3(x=x, y=0.0, z=0.0),
                                rotation=m.Quaternion(x=0.0, y=0.0, z=float(np.sin(angle / 2)),
                                                      w=float(np.cos(angle / 2))))

    def _link(self, stamp, frame, length, rgb):
        """A link along its frame's x axis, with its joint at the frame's origin."""
        m = self._m
        line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=0.04,
                               points=[m.Point3(), m.Point3(x=length)], color=_color(m, rgb))
        return m.SceneEntity(timestamp=stamp, frame_id=frame, id=frame, frame_locked=True,
                             lines=[line], spheres=[self._sphere(0.0, 0.0, 0.08, (0.2, 0.2, 0.2))])

    def _sphere(self, x, y, size, rgb):
        m = self._m
        return m.SpherePrimitive(pose=m.Pose(position=m.Vector3(x=x, y=y, z=0.0),
                                             orientation=m.Quaternion(w=1.0)),
                                 size=m.Vector3(x=size, y=size, z=size), color=_color(m, rgb))

    def _path(self, stamp, name, points, rgb):
        m = self._m
        line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=0.01,
                               scale_invariant=False, color=_color(m, rgb),
                               points=[m.Point3(x=x, y=y, z=0.0) for x, y in points])
        return m.SceneEntity(timestamp=stamp, frame_id="world", id=name, lines=[line])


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
