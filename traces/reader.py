"""Reading MCAP traces into numpy arrays.

Any MCAP file whose channels carry CDR messages with a ``ros2msg`` schema of
``float64`` fields can be read, which covers every trace the master writes.
Topics and fields come back under the names the writer was given: a channel's
``topic`` and ``field.<ros field>`` metadata (``traces.writer``) map the ROS 2
names back; traces written before that mapping have none and keep their names.
"""
from dataclasses import dataclass, field
from pathlib import Path

import struct

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader

from .writer import MAGIC


class TraceError(ValueError):
    """A trace file that cannot be read as asked; the message says what to do."""


@dataclass
class Channel:
    """One topic: ``time_ns`` (N,) int64 [ns] as recorded, ``time`` = time_ns / 1e9 [s],
    and one (N,) float64 array per field."""

    topic: str
    time_ns: np.ndarray
    fields: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)

    @property
    def time(self):
        return self.time_ns / 1e9

    def __getitem__(self, name):
        try:
            return self.fields[name]
        except KeyError:
            raise KeyError(f"{self.topic} has no field '{name}'; fields: "
                           f"{', '.join(self.fields)}.") from None


@dataclass
class Trace:
    """The channels of a trace by topic, and its metadata records by name."""

    path: Path
    channels: dict
    metadata: dict

    def __getitem__(self, topic):
        try:
            return self.channels[topic]
        except KeyError:
            raise KeyError(f"{self.path} has no channel '{topic}'; channels: "
                           f"{', '.join(self.channels)}.") from None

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
        """``(topic, field)`` of a name; ports may contain dots (``plant.tipAccel.n``), so
        the first block whose channel has the rest as a field wins."""
        for i, char in enumerate(name):
            topic = f"/{name[:i]}/outputs"
            if char == "." and topic in self.channels and name[i + 1:] in self[topic].fields:
                return topic, name[i + 1:]
        return split_field_name(name)

    def field_names(self):
        """Every field, named as ``series`` takes it."""
        return [join_field_name(t, f) for t, c in self.channels.items() for f in c.fields]


def split_field_name(name):
    if ":" in name:
        topic, _, field_name = name.partition(":")
        return topic, field_name
    block, dot, port = name.rpartition(".")
    if not dot:
        raise KeyError(f"'{name}' is not a field name; use 'block.port' or '/topic:field'.")
    return f"/{block}/outputs", port


def join_field_name(topic, field_name):
    parts = topic.strip("/").split("/")
    if len(parts) == 2 and parts[1] == "outputs":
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
    """Read a finished trace.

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
        ``cosim trace recover``), or a channel is not float64 CDR.
    """
    path = Path(path)
    if not path.is_file():
        raise TraceError(f"Trace file not found: {path}")
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise TraceError(f"{path} is not an MCAP file (it does not start with the MCAP magic).")
        f.seek(max(0, path.stat().st_size - len(MAGIC)))
        if f.read() != MAGIC:
            raise TraceError(f"{path} is unfinished (it does not end with the MCAP footer: the "
                             f"writer was killed or the file was cut). Run `cosim trace recover "
                             f"{path} recovered.mcap` to rebuild it from its complete chunks.")
        f.seek(0)
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
        except (McapError, ValueError, EOFError) as e:
            raise TraceError(f"{path} is not a readable MCAP file ({e}).") from None
        if summary is None:
            raise TraceError(f"{path} has no summary section; run `cosim trace recover {path} "
                             f"recovered.mcap` to index it.")
        known = {c.metadata.get("topic", c.topic): c for c in summary.channels.values()}
        wanted = list(known) if channels is None else list(channels)
        for topic in wanted:
            if topic not in known:
                raise TraceError(f"{path} has no channel '{topic}'; channels: "
                                 f"{', '.join(known)}.")
        names = {t: float64_fields(summary.schemas.get(known[t].schema_id)) for t in wanted}
        try:
            arrays = _from_indexes(f, summary, {t: (known[t].id, len(names[t])) for t in wanted})
        except _NotIndexed:
            arrays = _one_by_one(reader, {known[t].topic: t for t in wanted}, names)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return Trace(path, {t: _channel(t, known[t].metadata, names[t], *arrays[t]) for t in wanted},
                 metadata)


def _channel(topic, metadata, ros_fields, time_ns, values):
    """A Channel under the original field names and with their units."""
    original = {f: metadata.get(f"field.{f}", f) for f in ros_fields}
    units = {original[f]: metadata[f"unit.{f}"] for f in ros_fields if f"unit.{f}" in metadata}
    return Channel(topic, time_ns, {original[f]: v for f, v in zip(ros_fields, values.T.copy())},
                   units)


class _NotIndexed(Exception):
    """The file's chunks cannot be read through their message indexes; read message by message."""


#: Bytes of a Message record before its CDR payload's values: opcode, length,
#: channel, sequence, log and publish time, then the 4-byte CDR header.
_HEAD = 1 + 8 + 2 + 4 + 8 + 8 + 4


def _from_indexes(f, summary, wanted):
    """{topic: (time_ns (N,), values (N, fields))} gathered with numpy through the
    message indexes; every message of a channel has the same size."""
    parts = {t: ([], []) for t in wanted}
    for index in sorted(summary.chunk_indexes, key=lambda c: c.message_start_time):
        records = _chunk_records(f, index)
        for topic, (channel_id, n_fields) in wanted.items():
            if channel_id not in index.message_index_offsets:
                continue
            log_time, offsets = _message_index(f, index.message_index_offsets[channel_id])
            gather = offsets[:, None] + np.arange(_HEAD + 8 * n_fields)
            if gather.size and gather.max() >= records.size:
                raise _NotIndexed()
            raw = records[gather]
            length = raw[:, 1:9].copy().view("<u8")[:, 0]
            if np.any(raw[:, 0] != 0x05) or np.any(length != _HEAD - 9 + 8 * n_fields):
                raise _NotIndexed()  # not plain float64 messages of one size
            parts[topic][0].append(log_time)
            parts[topic][1].append(raw[:, _HEAD:].copy().view("<f8"))
    out = {}
    for topic, (times, values) in parts.items():
        time_ns = np.concatenate(times) if times else np.zeros(0, np.uint64)
        values = np.vstack(values) if values else np.zeros((0, wanted[topic][1]))
        order = np.argsort(time_ns, kind="stable")
        out[topic] = (time_ns[order].astype(np.int64), values[order])
    return out


def _chunk_records(f, index):
    """The decompressed records of the chunk at ``index`` (uint8 array)."""
    f.seek(index.chunk_start_offset)
    head = f.read(9 + 8 * 3 + 4 + 4)
    (name_length,) = struct.unpack_from("<I", head, 9 + 8 * 3 + 4)
    compression = f.read(name_length).decode()
    (size,) = struct.unpack("<Q", f.read(8))
    data = f.read(size)
    if compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(data,
                                                       max_output_size=index.uncompressed_size)
    elif compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(data)
    elif compression != "":
        raise _NotIndexed()
    return np.frombuffer(data, dtype=np.uint8)


def _message_index(f, offset):
    f.seek(offset)
    opcode, _, _, size = struct.unpack("<BQHI", f.read(1 + 8 + 2 + 4))
    if opcode != 0x07:
        raise _NotIndexed()
    pairs = np.frombuffer(f.read(size), dtype="<u8").reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1].astype(np.int64)


def _one_by_one(reader, wanted, names):
    """The same arrays through the mcap library, message by message (any layout).

    ``wanted`` maps the topics in the file to the names ``names`` and the result use.
    """
    data = {t: [] for t in wanted.values()}
    times = {t: [] for t in wanted.values()}
    for _, channel, message in reader.iter_messages(topics=list(wanted), log_time_order=True):
        data[wanted[channel.topic]].append(message.data[4:])
        times[wanted[channel.topic]].append(message.log_time)
    return {t: _payloads(t, names[t], times[t], data[t]) for t in wanted.values()}


def _payloads(topic, names, times, payloads):
    width = 8 * len(names)
    bad = [i for i, p in enumerate(payloads) if len(p) != width]
    if bad:
        raise TraceError(f"channel {topic}: message {bad[0]} has {len(payloads[bad[0]])} bytes "
                         f"of data, expected {width} for {len(names)} float64 fields.")
    values = np.frombuffer(b"".join(payloads), dtype="<f8").reshape(-1, len(names))
    return np.array(times, dtype=np.int64), values
