"""Fields of any MCAP recording, by topic and field path, with their time stamps.

A rig's recording is not our trace: typically a ROS 2 bag in MCAP with
``sensor_msgs/msg/Imu`` and ``sensor_msgs/msg/JointState``.  ``read_fields``
decodes its channels with the official decoders (ros2msg/CDR through
``mcap-ros2-support``, protobuf through ``mcap-protobuf-support``; JSON channels
with the standard library) and returns, per
requested field, the time stamps [s] and the values.

A field is ``TOPIC:PATH``, the path reaching into nested messages and arrays as
Foxglove writes it: ``/imu:linear_acceleration.x``, ``/joint_states:effort[0]``.
``decoded_channels`` flattens whole channels so, for ``traces.read`` (and so
``cosim trace info|plot|export|compare``) on recordings that are not our traces.
A message's time is its ``header.stamp`` when it has one (the sensor's clock),
else the MCAP log time.
"""
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from traces.cdr_columns import Layout, LayoutError
from traces._chunks import ROW_GAP, NotIndexed, Selection, payload_columns
from traces._integrity import TraceError, existing, open_mcap
from traces._layout import layout, walk
from traces.files import note_input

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
        return value[step] if _is_sequence(value) and step < len(value) else _MISSING
    if isinstance(value, dict):
        return value.get(step, _MISSING)
    return getattr(value, step, _MISSING)


def _is_sequence(value):
    """A list, tuple or a protobuf repeated field (indexable, sized, not text)."""
    return (not isinstance(value, (str, bytes, dict)) and hasattr(value, "__len__")
            and hasattr(value, "__getitem__") and not hasattr(value, "DESCRIPTOR"))


class _JsonDecoders:
    """MCAP decoder factory for JSON channels (message_encoding "json")."""

    def decoder_for(self, message_encoding, schema):
        return (lambda data: json.loads(data)) if message_encoding == "json" else None


def _decoders():
    """The official decoders: ROS 2 (ros2msg / CDR) and protobuf, and JSON."""
    from mcap_protobuf.decoder import DecoderFactory as Protobuf
    from mcap_ros2.decoder import DecoderFactory as Ros2
    return [Ros2(), Protobuf(), _JsonDecoders()]


#: The leaves that time a message (``_stamps``), read whenever a channel has them.
_STAMP = ("header.stamp.sec", "header.stamp.nanosec")


def columns(path, topics, keep=None, progress=None):
    """{topic: (log time (N,) int64 [ns], {leaf path: values (N,)})} of whole channels.

    A channel whose messages share one CDR layout is read in whole columns through
    the message indexes (``traces._chunks``, ``traces.cdr_columns``), and its first and
    last messages are checked against the official decoder; any other goes through the
    official decoder message by message (``decoded_channels``).  ``keep`` ({topic: leaf paths}, optional)
    reads only those leaves of a channel and its header stamp: the fast path then
    gathers only their bytes.  A path that is not in the messages is left out.
    ``progress(done, total)`` (optional) receives the bytes of the file read, for
    each pass over it.  A topic the file's summary does not list is a TraceError
    that names the topics it does.
    """
    path = existing(path)
    note_input(path)
    with open(path, "rb") as f:
        summary_start, _, summary = open_mcap(path, f)
        found = layout(path, f, summary_start, summary)
        if found.indexed:
            _check_topics(path, topics, found)
            out = _cdr_columns(found, topics, keep or {}, lambda ids, select: payload_columns(
                path, f, summary, ids, select, progress))
            slow = [t for t in topics if t not in out]
            out.update(decoded_channels(path, slow, progress) if slow else {})
        else:  # one walk over every record reads any layout
            walked = walk(path, f, found)
            _check_topics(path, topics, found)
            out = _cdr_columns(found, topics, keep or {}, lambda ids, select: {
                i: got for i in ids if (got := walked.gathered(i, select)) is not None})
            by_topic = found.topics()
            out.update({t: decoded_columns(path, found, t, *walked.messages(by_topic[t].id))
                        for t in topics if t not in out})
    if keep:
        out = {t: (time_ns, {p: v for p, v in leaves.items() if p in keep.get(t, leaves)
                             or p in _STAMP}) for t, (time_ns, leaves) in out.items()}
    return out


def _check_topics(path, topics, found):
    present = sorted(found.topics())
    missing = [t for t in topics if t not in present]
    if missing:
        raise TraceError(f"{path}: no topic {', '.join(missing)}; its topics: "
                         f"{', '.join(present) or 'none'}.")


def _cdr_columns(found, topics, keep, gather):
    """``columns`` of the CDR channels whose messages share one layout, from the bytes
    ``gather(channel ids, select)`` returns ({id: ChannelPayloads}: the indexed path,
    or a walk of a file without indexes); the other topics are left out."""
    from mcap_ros2.decoder import DecoderFactory
    by_topic = found.topics()
    wanted = {by_topic[t].id: t for t in topics
              if t in by_topic and by_topic[t].message_encoding == "cdr"
              and by_topic[t].schema_id in found.schemas}
    schemas = {c: found.schemas[by_topic[t].schema_id] for c, t in wanted.items()}
    layouts = {}

    def select(channel_id, payload):
        layouts[channel_id] = _narrowed(schemas[channel_id], payload, keep.get(wanted[channel_id]))
        return layouts[channel_id][0]
    try:
        payloads = gather(list(wanted), select)
    except NotIndexed:
        return {}
    factory, out = DecoderFactory(), {}
    for channel_id, topic in wanted.items():
        got = payloads.get(channel_id)
        if got is None or not len(got.time_ns) or layouts[channel_id][1] is None or got.differing:
            continue  # no messages, no layout, or not one layout: message by message
        try:
            out[topic] = _layout_columns(layouts[channel_id][1], got,
                                         factory.decoder_for("cdr", schemas[channel_id]))
        except LayoutError:
            pass  # read message by message
    return out


def _narrowed(schema, payload, paths):
    """(Selection of the bytes to gather and those that fix the layout, Layout of the
    gathered bytes) of a channel's payloads, for its leaves ``paths`` (all when None)
    and stamp; (all positions, None) if the messages have no layout
    ``traces.cdr_columns`` reads."""
    try:
        layout = Layout.of(schema.data.decode(), schema.name.split("/")[0], payload)
    except LayoutError:
        return Selection(np.arange(len(payload)), ()), None
    kept = [p for p in layout.leaves if paths is None or p in paths or p in _STAMP]
    keep, fixed, narrowed = layout.narrowed(kept, fill=ROW_GAP)
    return Selection(keep, fixed), narrowed


def _layout_columns(layout, payloads, decode):
    """One channel's leaves from its gathered bytes, the first and last message checked
    against the official decoder."""
    leaves = layout.columns(payloads.rows)
    for row, whole in ((0, payloads.first), (-1, payloads.last)):
        try:
            decoded = decode(whole)
        except UnicodeDecodeError as e:  # text that is not UTF-8: the slow path names it
            raise LayoutError(str(e)) from None
        for path, values in leaves.items():
            official = FieldPath.parse(f"t:{path}").value(decoded)
            text = values.dtype.kind == "U"
            if official is _MISSING or (official != values[row] if text
                                        else float(official) != float(values[row])):
                raise LayoutError(f"{path} differs from the official decoder")
    return payloads.time_ns, leaves


def read_fields(path, fields, progress=None):
    """{field text: (time [s] (N,), values (N,))} of each ``TOPIC:PATH`` in ``fields``, the
    times from the recording's first stamp among these topics.  ``progress(done,
    total)`` (optional) receives the bytes of the file read, for each pass over it.

    Raises
    ------
    TraceError
        Naming the file and the field: a topic that is not in the file (with the
        topics that are), a path that does not exist in its messages (with the
        message's fields), a path to a message rather than a number.
    """
    path = Path(path)
    parsed = [FieldPath.parse(f) for f in fields]
    topics = sorted({p.topic for p in parsed})
    channels = columns(path, topics, keep={t: {p.text.partition(":")[2] for p in parsed
                                               if p.topic == t} for t in topics},
                       progress=progress)
    empty = [t for t in topics if not len(channels[t][0])]
    if empty:
        raise TraceError(f"{path}: topic {', '.join(empty)} holds no messages.")
    stamps = {t: _stamps(*channels[t]) for t in topics}
    # from the first stamp, in integer ns: epoch seconds as doubles keep only ~0.2 us
    start = min(int(s[0]) for s in stamps.values())
    times = {t: (s - start) * 1e-9 for t, s in stamps.items()}  # one array per topic
    out = {}
    for p in parsed:
        leaves = channels[p.topic][1]
        key = p.text.partition(":")[2]
        if key not in leaves:
            leaves = columns(path, [p.topic])[p.topic][1]  # all of them, for the message
            inside = [k for k in leaves if k.startswith((key + ".", key + "["))]
            if inside:
                raise TraceError(f"{path}: field {p.text} is a message, not a number; reach "
                                 f"into it, e.g. {p.topic}:{inside[0]}.")
            raise TraceError(f"{path}: field {p.text}: {key} is not in the messages of "
                             f"{p.topic}; their fields: {', '.join(leaves)}.")
        if leaves[key].dtype.kind == "U":
            raise TraceError(f"{path}: field {p.text} is text, not a number; give a numeric "
                             f"field of {p.topic}.")
        out[p.text] = (times[p.topic], np.asarray(leaves[key], float))
    return out


def _stamps(log_time_ns, leaves):
    """The messages' times [ns]: header.stamp (sec, nanosec) when they have one."""
    if "header.stamp.sec" in leaves and "header.stamp.nanosec" in leaves:
        stamp = leaves["header.stamp.sec"].astype(np.int64)
        stamp *= 1_000_000_000  # in place: a 10 kHz bag's columns are 8 MB each
        stamp += leaves["header.stamp.nanosec"].astype(np.int64)
        return stamp
    return log_time_ns


def decoded_channels(path, topics, progress=None):
    """{topic: (log time [ns] (N,), {field path: values (N,)})} of channels the flat
    float64 reader cannot take (nested ROS 2 messages, other field types, protobuf,
    JSON), through the official decoders and the summary's indexes (``columns`` streams
    files without them).  The fields are every numeric leaf of the first message,
    named as ``TOPIC:PATH`` takes them (``linear_acceleration.x``, ``effort[0]``); a
    later message without one gives NaN there.  ``progress(done, total)`` (optional)
    receives the bytes of the file read."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    flat = _Flattened(topics)
    progress = progress or (lambda done, total: None)
    note_input(path)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        reader = make_reader(f, decoder_factories=_decoders())
        messages = reader.iter_decoded_messages(topics=list(topics))
        try:
            for _, channel, message, decoded in messages:
                progress(min(f.tell(), size), size)
                flat.add(channel.topic, message.log_time, decoded)
        except McapError as e:
            raise TraceError(f"{path}: {e}") from None
        except UnicodeDecodeError as e:  # the decoder's, on a string that is not UTF-8
            raise TraceError(f"{path}: a message of {', '.join(topics)} does not decode: a "
                             f"string field is not UTF-8 ({e}).") from None
    progress(size, size)
    return flat.columns()


def decoded_columns(path, found, topic, log_times, payloads):
    """(log time [ns] (N,), {field path: values (N,)}) of one topic's messages (their log
    times and payloads, e.g. ``traces._layout.Walked.messages``), decoded one by one by
    the official decoders."""
    channel = found.topics()[topic]
    schema = found.schemas.get(channel.schema_id)
    decode = decoder(path, channel, schema)
    flat = _Flattened([topic])
    for log_time, payload in zip(log_times, payloads):
        try:
            flat.add(topic, log_time, decode(payload))
        except Exception as e:  # noqa: BLE001 - a decoder's own error, whatever its class
            raise TraceError(f"{path}: a message of {topic} at log time {log_time} ns does "
                             f"not decode ({type(e).__name__}: {e}).") from None
    return flat.columns()[topic]


def decoder(path, channel, schema):
    """The official decoder of ``channel``'s messages, or TraceError naming the encoding
    when none reads it (the specification lets a writer name any encoding)."""
    for factory in _decoders():
        found = factory.decoder_for(channel.message_encoding, schema)
        if found is not None:
            return found
    schema_text = f"schema encoding {schema.encoding!r}" if schema else "no schema"
    raise TraceError(f"{path}: channel {channel.topic} is encoded as "
                     f"{channel.message_encoding!r} ({schema_text}); no decoder reads it: "
                     f"'cdr' (ros2msg), 'protobuf' and 'json' can be read.")


class _Flattened:
    """Decoded messages, per topic, as one column per leaf of its first message: float64
    for a numeric leaf (NaN where a later message lacks it), str for a text one (a
    String output, a ``header.frame_id``; '' where missing)."""

    def __init__(self, topics):
        self.times, self.rows = {t: [] for t in topics}, {t: [] for t in topics}
        self.leaves = {}

    def add(self, topic, log_time, decoded):
        if topic not in self.leaves:
            self.leaves[topic] = [(FieldPath(f"{topic}:{p}", topic, steps), text)
                                  for p, steps, text in _leaves(decoded)]
        self.times[topic].append(log_time)
        self.rows[topic].append([_leaf(field.value(decoded), text)
                                 for field, text in self.leaves[topic]])

    def columns(self):
        out = {}
        for t, rows in self.rows.items():
            leaves = self.leaves.get(t, [])
            table = list(zip(*rows)) if rows else [() for _ in leaves]
            out[t] = (np.asarray(self.times[t], dtype=np.int64),
                      {f.text.partition(":")[2]: np.array(values, dtype=str if text else float)
                       for (f, text), values in zip(leaves, table)})
        return out


def _leaves(value, prefix="", steps=()):
    """(path text, steps, is text) of every numeric or text leaf of a decoded message."""
    if isinstance(value, bool) or isinstance(value, (int, float)):
        yield prefix, steps, False
    elif isinstance(value, str):
        yield prefix, steps, True
    elif _is_sequence(value):
        for i, item in enumerate(value):
            yield from _leaves(item, f"{prefix}[{i}]", steps + (i,))
    elif not isinstance(value, bytes):
        for name in _fields(value):
            yield from _leaves(_step(value, name), f"{prefix}.{name}" if prefix else name,
                               steps + (name,))


def _leaf(value, text):
    if text:
        return value if isinstance(value, str) else ""
    return float(value) if isinstance(value, (bool, int, float)) else np.nan


def _fields(decoded):
    if isinstance(decoded, dict):
        return list(decoded)
    if hasattr(decoded, "DESCRIPTOR"):  # a protobuf message
        return [f.name for f in decoded.DESCRIPTOR.fields]
    return list(getattr(decoded, "__slots__", None) or vars(decoded))
