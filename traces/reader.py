"""Reading MCAP traces into numpy arrays.

Channels of flat ``float64`` ros2msg / CDR messages (every trace the master writes)
are read fast, straight from the chunks.  Other channels, as other tools write
them (nested ROS 2 messages such as ``sensor_msgs/msg/Imu``, other field types,
protobuf, JSON), are decoded by the official decoders into one field per numeric leaf
(``traces.recording.decoded_channels``), named by its path.
Topics and fields come back under the names the writer was given: a channel's
``topic`` and ``field.<ros field>`` metadata (``traces.writer``) map the ROS 2
names back; traces written before that mapping have none and keep their names.
"""
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError

from traces._chunks import NotIndexed, Selection, payload_columns
from traces._integrity import TraceError, check_data_section, existing, open_mcap
from traces.files import note_input
from traces.naming import split_port
from traces._layout import layout, walk
from traces.recording import columns, decoder, decoded_columns


@dataclass
class Channel:
    """One topic: ``time_ns`` (N,) int64 [ns] as recorded, in log-time order (messages
    of equal times in file order), ``time`` = time_ns / 1e9 [s], and one (N,) float64
    array per field."""

    topic: str
    time_ns: np.ndarray
    fields: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)
    #: why the messages' fields are not read (an encoding no decoder reads), or None
    note: str = None
    #: the schema's name, e.g. "cosim_msgs/msg/PlantOutputs", "foxglove.SceneUpdate"
    schema: str = ""

    @property
    def drawn(self):
        """Whether this is a Foxglove message for its panels (the 3D scene, transforms:
        ``foxglove.*``), drawn there rather than plotted field by field."""
        return self.schema.startswith("foxglove.")

    def __post_init__(self):
        # in log-time order, as the official indexed reader gives them, whatever order
        # the file holds them in (the specification allows any)
        if len(self.time_ns) > 1 and np.any(np.diff(self.time_ns) < 0):
            order = np.argsort(self.time_ns, kind="stable")
            self.time_ns = self.time_ns[order]
            self.fields = {k: v[order] for k, v in self.fields.items()}

    @property
    def time(self):
        return self.time_ns / 1e9

    def __getitem__(self, name):
        try:
            return self.fields[name]
        except KeyError:
            why = f" ({self.note})" if self.note else ""
            raise KeyError(f"{self.topic} has no field '{name}'{why}; fields: "
                           f"{', '.join(self.fields) or 'none'}.") from None


@dataclass
class Trace:
    """The channels of a trace by topic, and its metadata records by name."""

    path: Path
    channels: dict
    metadata: dict
    #: the attachment records (``traces._layout.AttachmentInfo``: name, media type,
    #: times, size), in file order; ``attachment_data`` reads one's bytes
    attachments: list = field(default_factory=list)

    def __contains__(self, topic):
        return topic in self.channels

    def __getitem__(self, topic):
        try:
            return self.channels[topic]
        except KeyError:
            raise KeyError(f"{self.path} has no channel '{topic}'; channels: "
                           f"{', '.join(self.channels)}.") from None

    def attachment_data(self, name):
        """The bytes of the first attachment called ``name``, CRC checked."""
        from traces._layout import read_attachment
        for info in self.attachments:
            if info.name == name:
                return read_attachment(self.path, info)
        raise KeyError(f"{self.path} has no attachment '{name}'; attachments: "
                       f"{', '.join(a.name for a in self.attachments) or 'none'}.")

    def unit(self, name):
        """The unit of a field (as ``series`` names it), or '' if the trace does not say."""
        topic, field_name = self._locate(name)
        return self[topic].units.get(field_name, "")

    def label(self, name):
        """``"plant.X [m]"``, for axes."""
        unit = self.unit(name)
        return f"{name} [{unit}]" if unit else name

    def series(self, name):
        """``(time, values)`` of a field named ``"block.port"`` (topic ``/block/outputs``)
        or ``"/topic:field"``."""
        topic, field_name = self._locate(name)
        channel = self[topic]
        return channel.time, channel[field_name]

    def _locate(self, name):
        """``(topic, field)`` of a name (``split_field_name``); "block.port" of a String
        output is on ``/block/strings``."""
        topic, field_name = split_field_name(name)
        if ":" not in name and field_name not in getattr(self.channels.get(topic), "fields", {}):
            texts = f"{topic.rpartition('/')[0]}/strings"
            if field_name in getattr(self.channels.get(texts), "fields", {}):
                return texts, field_name
        return topic, field_name

    def field_names(self, drawn=True):
        """Every field, named as ``series`` takes it; ``drawn=False`` leaves out those of
        channels drawn by Foxglove's panels (``Channel.drawn``: the 3D scene)."""
        return [join_field_name(t, f) for t, c in self.channels.items() if drawn or not c.drawn
                for f in c.fields]


def split_field_name(name):
    """``(topic, field)`` of ``"/topic:field"``, or of ``"block.port"`` (topic
    ``/block/outputs``; split as the diagram does, ``traces.naming.split_port``)."""
    if ":" in name:
        topic, _, field_name = name.partition(":")
        return topic, field_name
    try:
        block, port = split_port(name)
    except ValueError:
        raise KeyError(f"'{name}' is not a field name; use 'block.port' or '/topic:field'.") \
            from None
    return f"/{block}/outputs", port


def join_field_name(topic, field_name):
    """The name ``series`` takes: "block.port" on ``/block/outputs`` and ``/block/strings``
    (a block's String outputs), else "/topic:field"."""
    parts = topic.strip("/").split("/")
    if len(parts) == 2 and parts[1] in ("outputs", "strings"):
        return f"{parts[0]}.{field_name}"
    return f"{topic}:{field_name}"


def float64_fields(schema):
    """Field names of a ros2msg schema made of float64 fields only."""
    if schema is None or schema.encoding != "ros2msg":
        raise TraceError(f"schema {getattr(schema, 'name', None)!r} is not ros2msg; only "
                         f"float64 ros2msg channels can be read.")
    names = []
    for line in schema.data.decode().splitlines():
        line = line.split("#")[0].strip()
        if not line:
            continue
        kind, _, name = line.partition(" ")
        if kind != "float64":
            raise TraceError(f"schema {schema.name}: field '{line}' is not float64; only "
                             f"float64 fields can be read.")
        names.append(name.strip())
    return names


def read(path, channels=None):
    """Read a finished trace, every CRC and index checked (``traces._integrity``).

    Parameters
    ----------
    path : str or Path
    channels : list of str, optional
        Topics to read (default: all).

    Returns
    -------
    Trace
        Per topic, the time vector [s] (from log_time) and one float64 array per field.

    Raises
    ------
    TraceError
        If the file is missing, unfinished (no summary: a killed run, use
        ``cosim trace recover``), damaged (a CRC or an index fails: the message
        names the chunk), or a channel is not float64 CDR.
    """
    path = existing(path)
    note_input(path)
    with open(path, "rb") as f:
        summary_start, reader, summary = open_mcap(path, f)
        found = layout(path, f, summary_start, summary)
        walked = None if found.indexed else walk(path, f, found)
        known = {c.metadata.get("topic", c.topic): c for c in found.topics().values()}
        wanted = list(known) if channels is None else list(channels)
        names, notes = _fields_of(path, found, known, wanted)
        flat = [t for t in wanted if names[t] is not None]
        if walked is not None:
            arrays = {t: _walked_flat(path, walked, t, known[t].id, names[t]) for t in flat}
            messages = {t: walked.messages(known[t].id) for t in wanted if t not in flat}
            times = {t: messages[t][0] for t in notes}
        else:
            try:
                arrays = _from_indexes(path, f, summary, {t: (known[t].id, len(names[t]))
                                                          for t in flat})
            except NotIndexed:
                arrays = _one_by_one(path, reader, {known[t].topic: t for t in flat}, names)
            times = _log_times(path, reader, {known[t].topic: t for t in notes})
            check_data_section(path, f, summary_start)  # last: a damaged chunk is named above
    out = {t: _channel(t, known[t].metadata, names[t], *arrays[t]) for t in flat}
    out.update({t: Channel(t, np.asarray(times[t], dtype=np.int64), note=notes[t])
                for t in notes})
    schemas = {t: getattr(found.schemas.get(known[t].schema_id), "name", "") for t in wanted}
    decoded = [t for t in wanted if names[t] is None and t not in notes]
    known_topic = {known[t].topic: t for t in decoded}
    got = ({known[t].topic: decoded_columns(path, found, known[t].topic, *messages[t])
            for t in decoded} if walked is not None
           else columns(path, [known[t].topic for t in decoded]) if decoded else {})
    for topic, (time_ns, fields) in got.items():
        name = known_topic[topic]
        out[name] = _named(name, known[name].metadata, time_ns, fields)
    for t in wanted:
        out[t].schema = schemas[t]
    return Trace(path, {t: out[t] for t in wanted}, dict(found.metadata), found.attachments)


def _walked_flat(path, walked, topic, channel_id, names):
    """(time_ns, values) of a flat float64 channel of a file without indexes: its whole
    payloads gathered as the indexed path gathers them."""
    got = walked.gathered(channel_id, lambda _, payload: Selection(
        np.arange(len(payload)), np.arange(0)))
    if got is None:  # no messages, or payloads of several sizes: the message says which
        return _payloads(path, topic, names, *walked.messages(channel_id))
    return _payloads_of_one_size(path, topic, names, got.time_ns, got.rows)


def _log_times(path, reader, wanted):
    """{name: log times [ns]} of the messages of the topics ``wanted`` ({topic: name})."""
    times = {name: [] for name in wanted.values()}
    if wanted:
        try:
            for _, channel, message in reader.iter_messages(topics=list(wanted)):
                times[wanted[channel.topic]].append(message.log_time)
        except (McapError, ValueError, EOFError, KeyError, struct.error) as e:
            raise TraceError(f"{path}: a chunk is damaged ({type(e).__name__}: {e}); "
                             f"`cosim trace recover {path} recovered.mcap` keeps the intact "
                             f"chunks.") from None
    return times


def _fields_of(path, found, known, wanted):
    """({topic: its flat float64 field names, or None for a channel the official
    decoders read}, {topic: why its fields are not read} for channels no decoder reads),
    after checking each wanted topic exists."""
    names, notes = {}, {}
    for topic in wanted:
        if topic not in known:
            raise TraceError(f"{path} has no channel '{topic}'; channels: "
                             f"{', '.join(known) or 'none'}.")
        channel = known[topic]
        schema = found.schemas.get(channel.schema_id)
        names[topic] = _flat_fields(schema, channel.message_encoding)
        if names[topic] is None:
            try:
                decoder(path, channel, schema)
            except TraceError as e:  # the specification allows any encoding: keep the times
                notes[topic] = str(e).removeprefix(f"{path}: ")
    return names, notes


def _flat_fields(schema, encoding):
    """The fields of a channel of flat float64 CDR messages (every trace the master
    writes), or None for any other channel."""
    if encoding != "cdr":
        return None
    try:
        return float64_fields(schema)
    except TraceError:
        return None


def _channel(topic, metadata, ros_fields, time_ns, values):
    """A Channel under the original field names and with their units."""
    return _named(topic, metadata, time_ns, dict(zip(ros_fields, values.T.copy())))


def _named(topic, metadata, time_ns, fields):
    """A Channel of ``fields`` ({ROS 2 name: values}) under their original names (the
    channel's ``field.`` metadata, ``traces.writer``) and with their units."""
    original = {f: metadata.get(f"field.{f}", f) for f in fields}
    units = {original[f]: metadata[f"unit.{f}"] for f in fields if f"unit.{f}" in metadata}
    return Channel(topic, time_ns, {original[f]: v for f, v in fields.items()}, units)


#: CDR encapsulation ids (the payload's first two bytes, big endian) this reader decodes:
#: plain CDR, big and little endian (OMG DDS-XTypes 7.6.3.1.2).
_CDR_BYTE_ORDER = {0x0000: ">f8", 0x0001: "<f8"}


def _from_indexes(path, f, summary, wanted):
    """{topic: (time_ns (N,), values (N, fields))} of channels of plain float64 messages,
    gathered through the message indexes (``traces._chunks``)."""
    payloads = payload_columns(path, f, summary, [channel_id for channel_id, _ in wanted.values()])
    out = {}
    for topic, (channel_id, n_fields) in wanted.items():
        time_ns, raw = payloads[channel_id][:2]
        if raw.shape[1] != 4 + 8 * n_fields and len(time_ns):
            raise NotIndexed()  # not plain float64 messages of one size
        out[topic] = (time_ns, _cdr_values(path, topic, raw) if len(time_ns)
                      else np.zeros((0, n_fields)))
    return out


def _cdr_values(path, topic, payloads):
    """(N, fields) float64 of CDR payloads (N, 4 + 8 fields) uint8, each decoded in the
    byte order its encapsulation header gives."""
    kinds = payloads[:, 0].astype(np.uint16) << 8 | payloads[:, 1]
    values = np.empty((len(payloads), (payloads.shape[1] - 4) // 8))
    for kind in np.unique(kinds):
        if int(kind) not in _CDR_BYTE_ORDER:
            raise TraceError(f"{path}: channel {topic} has a message with CDR encapsulation "
                             f"{int(kind):#06x}; only plain CDR (0x0000 big endian, 0x0001 "
                             f"little endian) can be read.")
        rows = kinds == kind
        values[rows] = payloads[rows, 4:].copy().view(_CDR_BYTE_ORDER[int(kind)])
    return values


def _one_by_one(path, reader, wanted, names):
    """The same arrays through the mcap library, message by message (any layout; chunk
    CRCs checked by the library).

    ``wanted`` maps the topics in the file to the names ``names`` and the result use.
    """
    data = {t: [] for t in wanted.values()}
    times = {t: [] for t in wanted.values()}
    try:
        for _, channel, message in reader.iter_messages(topics=list(wanted), log_time_order=True):
            data[wanted[channel.topic]].append(message.data)
            times[wanted[channel.topic]].append(message.log_time)
    except (McapError, ValueError, EOFError, KeyError, struct.error) as e:
        raise TraceError(f"{path}: a chunk is damaged ({type(e).__name__}: {e}); `cosim trace "
                         f"recover {path} recovered.mcap` keeps the intact chunks.") from None
    return {t: _payloads(path, t, names[t], times[t], data[t]) for t in wanted.values()}


def _payloads(path, topic, names, times, payloads):
    width = 4 + 8 * len(names)
    bad = [i for i, p in enumerate(payloads) if len(p) != width]
    if bad:
        raise TraceError(f"{path}: channel {topic}: message {bad[0]} has "
                         f"{len(payloads[bad[0]])} bytes, expected {width} (a CDR header and "
                         f"{len(names)} float64 fields).")
    raw = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(-1, width)
    return _payloads_of_one_size(path, topic, names, times, raw)


def _payloads_of_one_size(path, topic, names, times, raw):
    """(time_ns, values) of payloads (N, L) uint8, which must be a CDR header and the
    ``names``' float64s."""
    if raw.shape[1] != 4 + 8 * len(names) and len(raw):
        raise TraceError(f"{path}: channel {topic}: its messages have {raw.shape[1]} bytes, "
                         f"expected {4 + 8 * len(names)} (a CDR header and {len(names)} "
                         f"float64 fields).")
    return np.asarray(times, dtype=np.int64), _cdr_values(path, topic, raw)
