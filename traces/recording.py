"""Fields of any MCAP recording, by topic and field path, with their time stamps.

A rig's recording is not our trace: typically a ROS 2 bag in MCAP with
``sensor_msgs/msg/Imu`` and ``sensor_msgs/msg/JointState``.  ``read_fields``
decodes its channels with the official decoders (ros2msg/CDR through
``mcap-ros2-support``; JSON channels with the standard library) and returns, per
requested field, the time stamps [s] and the values.

A field is ``TOPIC:PATH``, the path reaching into nested messages and arrays as
Foxglove writes it: ``/imu:linear_acceleration.x``, ``/joint_states:effort[0]``.
``decoded_channels`` flattens whole channels so, for ``traces.read`` (and so
``cosim trace info|plot|export|compare``) on recordings that are not our traces.
A message's time is its ``header.stamp`` when it has one (the sensor's clock),
else the MCAP log time.
"""
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .integrity import TraceError

_PATH = re.compile(r"^[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)*$")
_STEP = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


@dataclass(frozen=True)
class FieldPath:
    """``TOPIC:PATH`` parsed: the topic and the path's steps (names and list indices)."""

    text: str
    topic: str
    steps: tuple

    @classmethod
    def parse(cls, text):
        topic, colon, path = str(text).partition(":")
        if not colon or not topic or not _PATH.match(path):
            raise ValueError(f"field {text!r}: give TOPIC:PATH, e.g. /imu:linear_acceleration.x "
                             f"or /joint_states:effort[0].")
        steps = tuple(name or int(index) for name, index in _STEP.findall(path))
        return cls(str(text), topic, steps)

    def value(self, message):
        """This path's value in a decoded message (attributes, dict keys, list items)."""
        value = message
        for step in self.steps:
            value = _step(value, step)
        return value


_MISSING = object()


def _step(value, step):
    if isinstance(step, int):
        return value[step] if isinstance(value, (list, tuple)) and step < len(value) else _MISSING
    if isinstance(value, dict):
        return value.get(step, _MISSING)
    return getattr(value, step, _MISSING)


class _JsonDecoders:
    """MCAP decoder factory for JSON channels (message_encoding "json")."""

    def decoder_for(self, message_encoding, schema):
        return (lambda data: json.loads(data)) if message_encoding == "json" else None


def read_fields(path, fields):
    """{field text: (time [s] (N,), values (N,))} of each ``TOPIC:PATH`` in ``fields``, the
    times from the recording's first stamp among these topics.

    Raises
    ------
    TraceError
        Naming the file and the field: a topic that is not in the file (with the
        topics that are), a path that does not exist in its messages (with the
        message's fields), a value that is not a number.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = Path(path)
    parsed = [FieldPath.parse(f) for f in fields]
    topics = sorted({p.topic for p in parsed})
    times = {t: [] for t in topics}
    values = {p.text: [] for p in parsed}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), _JsonDecoders()])
        present = {c.topic for c in reader.get_summary().channels.values()} \
            if reader.get_summary() else None
        missing = [t for t in topics if present is not None and t not in present]
        if missing:
            raise TraceError(f"{path}: no topic {', '.join(missing)}; its topics: "
                             f"{', '.join(sorted(present))}.")
        by_topic = {t: [p for p in parsed if p.topic == t] for t in topics}
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
            times[channel.topic].append(_stamp(decoded, message.log_time))
            for p in by_topic[channel.topic]:
                values[p.text].append(_number(path, p, decoded))
    empty = [t for t in topics if not times[t]]
    if empty:
        raise TraceError(f"{path}: topic {', '.join(empty)} holds no messages.")
    # from the first stamp, in integer ns: epoch seconds as doubles keep only ~0.2 us
    start = min(min(t) for t in times.values())
    stamps = {t: (np.asarray(v, dtype=np.int64) - start) * 1e-9 for t, v in times.items()}
    return {p.text: (stamps[p.topic], np.asarray(values[p.text], float)) for p in parsed}


def decoded_channels(path, topics):
    """{topic: (log time [ns] (N,), {field path: values (N,)})} of channels the flat
    float64 reader cannot take (nested ROS 2 messages, other field types, JSON), through
    the official decoders.  The fields are every numeric leaf of the first message,
    named as ``TOPIC:PATH`` takes them (``linear_acceleration.x``, ``effort[0]``); a
    later message without one gives NaN there."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    times, rows, leaves = {t: [] for t in topics}, {t: [] for t in topics}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), _JsonDecoders()])
        try:
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(topics)):
                topic = channel.topic
                if topic not in leaves:
                    leaves[topic] = [FieldPath(f"{topic}:{p}", topic, steps)
                                     for p, steps in _leaves(decoded)]
                times[topic].append(message.log_time)
                rows[topic].append([_leaf(field.value(decoded)) for field in leaves[topic]])
        except McapError as e:
            raise TraceError(f"{path}: {e}") from None
    return {t: (np.asarray(times[t], dtype=np.int64),
                dict(zip((f.text.partition(":")[2] for f in leaves.get(t, [])),
                         np.asarray(rows[t], float).reshape(len(rows[t]), -1).T)))
            for t in topics}


def _leaves(value, prefix="", steps=()):
    """(path text, steps) of every numeric leaf of a decoded message."""
    if isinstance(value, bool) or isinstance(value, (int, float)):
        yield prefix, steps
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            yield from _leaves(item, f"{prefix}[{i}]", steps + (i,))
    elif not isinstance(value, (str, bytes)):
        for name in _fields(value):
            yield from _leaves(_step(value, name), f"{prefix}.{name}" if prefix else name,
                               steps + (name,))


def _leaf(value):
    return float(value) if isinstance(value, (bool, int, float)) else np.nan


def _stamp(decoded, log_time_ns):
    """The message's time [ns]: header.stamp (sec, nanosec) when it has one."""
    stamp = _step(_step(decoded, "header"), "stamp")
    if stamp is _MISSING:
        return log_time_ns
    sec, nanosec = _step(stamp, "sec"), _step(stamp, "nanosec")
    return log_time_ns if _MISSING in (sec, nanosec) else int(sec) * 1_000_000_000 + int(nanosec)


def _number(path, field, decoded):
    value = field.value(decoded)
    if value is _MISSING:
        raise TraceError(f"{path}: field {field.text}: {'.'.join(map(str, field.steps))} is not "
                         f"in the messages of {field.topic}; their fields: "
                         f"{', '.join(_fields(decoded))}.")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TraceError(f"{path}: field {field.text} is {type(value).__name__}, not a number; "
                         f"reach into it, e.g. {field.text}.x or {field.text}[0].")
    return float(value)


def _fields(decoded):
    if isinstance(decoded, dict):
        return list(decoded)
    return list(getattr(decoded, "__slots__", None) or vars(decoded))
