"""A streaming MCAP writer for fixed-step traces, vectorized per chunk.

Each channel is a group of named float64 fields (a block's output ports) and
gets one message per step, with log_time = publish_time = t_k in ns and
sequence = k.  The encoding is CDR with a ``ros2msg`` schema of ``float64``
fields, which Foxglove plots field by field.

Two more kinds of channel ride along, each ``write`` call's messages in a chunk of their
own after the rows': string channels (a block's String outputs, ``string`` fields, one
message per row) and message channels (``MessageChannel``: messages of any size and
encoding that the caller lays out, e.g. the protobuf 3D scene).

Why not ``mcap.writer.Writer``: it adds messages one by one in Python, about
3 us each, i.e. 13 us per step for four channels, more than the whole 10 kHz
step budget.  Here a chunk of steps is laid out at once with numpy record
arrays, compressed (lz4 or zstd), and written with its message indexes; the file
layout is plain MCAP (v0) and the tests read it back with the ``mcap``
library.

Compression and writing run on a second thread (lz4, zstandard and file
writes release the GIL), behind a queue of at most ``QUEUE_CHUNKS`` chunks; the
writer thread also lays the records out, so the stepping thread only copies a
chunk's rows into the queue, and waits when the queue is full.

The file is written as ``run.mcap.partial`` beside ``run.mcap``, under an
exclusive ``fcntl`` lock (a second writer of the same path fails at once), and
renamed to ``run.mcap`` by ``close``, so an existing trace is replaced only by
a finished one; ``discard`` (a run refused before its first step) deletes the
partial file and leaves ``run.mcap`` as it was.

Every chunk is flushed to the OS when written, so a SIGKILL loses the rows
not yet handed to ``write`` plus at most ``QUEUE_CHUNKS + 1`` chunks (queued
and in flight), and ``traces.recover`` rebuilds a finished file from the
complete chunks of the partial file it leaves.  A chunk never spans two
``write`` calls, and the simulator calls ``write`` at least every ``CHUNK_TIME`` = 0.1 s
of simulated time, so a killed run loses at most 0.1 s + (QUEUE_CHUNKS + 1) x 0.1 s = 0.6 s of
simulated time (0.2 s when the writer thread keeps up and the queue is empty).
``close`` writes the queued chunks before the summary.  An error on the writer
thread (a full disk) is raised as ``TraceWriteError`` by the next ``write`` or
``close``; the partial file then keeps the chunks written before it.

Names follow the ROS 2 rules (``traces.naming``), so Foxglove and ``mcap_ros2``
decode every trace: a channel's topic, message type and fields are mapped from
the block's topic and port names, and the channel's metadata keeps the
originals, which ``traces.read`` gives back:

- ``topic``: the topic as the caller named it, e.g. ``/plant/outputs``;
- ``field.<ros field>``: the port's name, e.g. ``field.x_2 = X``;
- ``unit.<ros field>``: the port's unit, e.g. ``unit.x_2 = m``.

MCAP record layout: https://mcap.dev/spec (opcode u8, length u64, fields
little-endian; strings u32 length + UTF-8; maps u32 byte length + entries).
"""
import contextlib
import os
import queue
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import numpy as np
import zstandard
from isal.isal_zlib import crc32
from mcap.opcode import Opcode

from traces.files import OutputError, check_folder, exclusive_lock, refuse_inputs
from traces.naming import field_names, message_names, topic_names

MAGIC = b"\x89MCAP0\r\n"
PROFILE = "ros2"
LIBRARY = "linkage-cosim traces"
CDR_HEADER = b"\x00\x01\x00\x00"  # CDR, little endian
#: Size a chunk aims at before compression [bytes]; Foxglove reads 64-256 KiB well.
CHUNK_BYTES = 192 * 1024
#: Chunks of rows not yet laid out and compressed that may wait for the writer thread
#: [chunks]; enough to ride out a slow write, small enough to bound what a kill loses.
QUEUE_CHUNKS = 4
#: Chunk compressions, by their MCAP names, the default first.  lz4 (frame format, level
#: 0): 0.64 us per linkage step on this project's 2-core machine, files 0.50 of raw;
#: zstd level 1: 2.2 us per step, 0.44 of raw.  The writer thread must outpace the
#: stepping thread (about 2.5 us per step there), or the run waits on the queue.
COMPRESSORS = {"lz4": lambda: lz4.frame, "zstd": lambda: zstandard.ZstdCompressor(level=1)}

def _string(s):
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _map(pairs, key_fmt=None, value_fmt=None):
    body = b"".join((struct.pack(key_fmt, k) if key_fmt else _string(k)) +
                    (struct.pack(value_fmt, v) if value_fmt else _string(v))
                    for k, v in pairs)
    return struct.pack("<I", len(body)) + body


#: A Message record's opcode, length, and its fields before the data: channel id,
#: sequence, log time and publish time [ns] (22 bytes)
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")


def _record(op, body):
    """An MCAP record: ``op`` names its opcode (``mcap.opcode.Opcode``), e.g. "chunk"."""
    return struct.pack("<BQ", Opcode[op.upper()], len(body)) + body


class TraceWriteError(RuntimeError):
    """Compressing or writing a chunk failed on the writer thread; the message names the file."""


def partial_path(path):
    """Where the trace ``path`` is written until it is finished: ``run.mcap.partial``
    beside ``run.mcap``, renamed over it by ``close``."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def schema_text(fields, kind="float64"):
    """The ros2msg schema of a group of fields of one type (``float64`` or ``string``)."""
    return "".join(f"{kind} {f}\n" for f in fields)


def cdr_strings(texts):
    """The CDR message of a row of ``string`` fields: each a u32 length (with the
    terminating NUL) aligned to 4 bytes from the payload's start, then the UTF-8 bytes."""
    body = bytearray()
    for text in texts:
        body += bytes(-len(body) % 4)
        data = text.encode() + b"\0"
        body += struct.pack("<I", len(data)) + data
    return CDR_HEADER + bytes(body)


def ros_channels(channels):
    """(ROS 2 topic, message type, {port: ROS 2 field}) of each (topic, fields, units)."""
    ros_topics = topic_names([topic for topic, _, _ in channels])
    types = message_names(list(ros_topics.values()))
    return [(ros_topics[topic], types[ros_topics[topic]], field_names(fields))
            for topic, fields, _ in channels]


def channel_metadata(channel, ros_fields):
    """A channel's metadata, which keeps the original topic, port names and units
    (module docstring): [(key, value)], sorted."""
    topic, fields, units = channel
    meta = [("topic", topic)] + [(f"field.{ros_fields[f]}", f) for f in fields]
    meta += [(f"unit.{ros_fields[f]}", str(units[f])) for f in fields if units.get(f)]
    return sorted(meta)


@dataclass(frozen=True)
class MessageChannel:
    """A channel of messages of any size, laid out by the caller: the 3D scene
    (protobuf ``foxglove.SceneUpdate``) or a block's String outputs (CDR of ``string``
    fields).  ``schema_data`` is the schema record's data (e.g. a protobuf
    FileDescriptorSet); ``metadata`` is the channel's, as ``channel_metadata`` gives it."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    metadata: dict = field(default_factory=dict)


def _message_dtype(n_fields):
    """A packed numpy record laying out one Message record with its CDR payload."""
    return np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                     ("log_time", "<u8"), ("publish_time", "<u8"), ("cdr", "V4"),
                     ("values", "<f8", (n_fields,))])


def step_bytes(field_counts):
    """Bytes of one step's Message records, for channels of these many float64 fields."""
    return sum(_message_dtype(n).itemsize for n in field_counts)


class TraceWriter:
    """Write channels of float64 fields, one message per step, to an MCAP file.

    Parameters
    ----------
    path : str or Path
    channels : list of (str, list of str) or (str, list of str, dict)
        ``(topic, field names[, units])``, e.g. ``("/plant/outputs", ["theta1", "X"],
        {"theta1": "rad", "X": "m"})``; any names, mapped to ROS 2 names as the
        module docstring says.
    metadata : dict of str
        The ``cosim`` metadata record (system file, parameters, GUIDs, versions);
        values are converted with ``str``.
    background : bool
        Compress and write on the writer thread (default); False does it in
        ``write`` itself (for measuring what the thread saves).
    compression : str
        ``"lz4"`` (default, fast) or ``"zstd"`` (smaller files); see ``COMPRESSORS``.
    string_channels : list of (str, list of str)
        ``(topic, field names)`` of channels of ``string`` fields (a block's String
        outputs), one message per row, named as the float64 ones; ``write`` takes their
        rows as ``strings``.
    message_channels : list of MessageChannel
        Channels of messages of any size, after the float64 and string ones (their ids
        follow); ``write`` takes their messages beside the rows.

    Attributes
    ----------
    rows_written : int
        Rows handed to ``write`` so far (on disk once ``close`` returns).
    """

    def __init__(self, path, channels, metadata, background=True, compression="lz4",
                 string_channels=(), message_channels=()):
        self.path = Path(path)
        if compression not in COMPRESSORS:
            raise ValueError(f"trace {self.path}: compression {compression!r}; valid: "
                             f"{', '.join(map(repr, COMPRESSORS))}.")
        self.channels = [(c[0], list(c[1]), dict(c[2]) if len(c) > 2 else {}) for c in channels]
        strings = [(c[0], list(c[1]), {}) for c in string_channels]
        self.message_channels = list(message_channels)
        self._check_unique(self.channels + strings)
        self._names = ros_channels(self.channels + strings)
        self._strings = len(strings)
        self.message_channels[:0] = [self._string_channel(c, names) for c, names in
                                     zip(strings, self._names[len(self.channels):])]
        # One step's records, a message per channel, packed; its constant fields are set
        # once, in a buffer the writer thread reuses for every chunk.
        self._step = np.dtype([(f"m{i}", _message_dtype(len(f)))
                               for i, (_, f, _) in enumerate(self.channels)])
        self._step_bytes = self._step.itemsize
        # Where each channel's message starts within a step's records [bytes].
        positions = [self._step.fields[f"m{i}"][1] for i in range(len(self.channels))]
        self._chunk = np.zeros(self.chunk_rows(), dtype=self._step)
        # Each channel's message index of a full chunk, (log_time, offset) pairs [ns, bytes];
        # a chunk sets the times of its first rows.
        self._indexes = np.zeros((len(self.channels), len(self._chunk), 2), dtype="<u8")
        self._indexes[:, :, 1] = (np.array(positions, dtype=np.uint64)[:, None] +
                                  np.arange(len(self._chunk), dtype=np.uint64) * self._step_bytes)
        for i in range(len(self.channels)):
            message = self._chunk[f"m{i}"]
            message["op"], message["channel"], message["cdr"] = Opcode.MESSAGE, i + 1, CDR_HEADER
            message["length"] = message.dtype.itemsize - 9
        self.partial_path = partial_path(self.path)
        self._file = self._open_partial()
        self.compression, self._compressor = compression, COMPRESSORS[compression]()
        self._chunk_indexes = []
        self._counts = np.zeros(len(self.channels) + len(self.message_channels), dtype=np.int64)
        self._start_ns = self._end_ns = None
        self.rows_written = 0
        #: log time [s] of the last row flushed to the OS with the strings and messages of
        #: its write (None before the first chunk): what a killed run keeps, for progress
        #: reports that promise no more than that
        self.stored_time_s = None
        self._data_crc = 0  # of every byte before the DataEnd record, for readers to check
        self._emit(MAGIC)
        self._emit(_record("header", _string(PROFILE) + _string(LIBRARY)))
        for i in range(self._channel_count()):  # in the data section too, for recovery
            self._emit(self._schema_record(i) + self._channel_record(i))
        self._metadata = _record("metadata", _string("cosim") +
                                 _map(sorted((k, str(v)) for k, v in metadata.items())))
        self._metadata_offset = self._file.tell()
        self._emit(self._metadata)
        self._file.flush()
        self._queue, self._error, self._thread = queue.Queue(maxsize=QUEUE_CHUNKS), None, None
        if background:  # a daemon, so a program that never calls close() can still exit
            self._thread = threading.Thread(target=self._drain, daemon=True,
                                            name=f"trace writer {self.path.name}")
            self._thread.start()

    def _open_partial(self):
        """The locked, empty partial file; a second writer of the path, or a killed run's
        partial file not yet recovered, is refused before anything is written."""
        refuse_inputs(self.path, option="trace")
        check_folder(self.path, "trace")
        file = os.fdopen(os.open(self.partial_path, os.O_RDWR | os.O_CREAT, 0o644), "r+b")
        try:
            exclusive_lock(file, self.path)
            if file.seek(0, os.SEEK_END):
                raise OutputError(
                    f"{self.partial_path} holds the unfinished trace of a run that was killed; "
                    f"`cosim trace recover {self.partial_path} {self.path}` rebuilds it, or "
                    f"delete it to start over.")
        except BaseException:
            file.close()
            raise
        return file

    @staticmethod
    def _string_channel(channel, names):
        ros_topic, name, ros_fields = names
        return MessageChannel(ros_topic, name, "ros2msg",
                              schema_text(ros_fields.values(), "string").encode(), "cdr",
                              dict(channel_metadata(channel, ros_fields)))

    def _check_unique(self, channels):
        """Topics, and fields within a channel, must be distinct to be told apart on reading."""
        topics = ([topic for topic, _, _ in channels] +
                  [c.topic for c in self.message_channels])
        twice = sorted({t for t in topics if topics.count(t) > 1})
        if twice:
            raise ValueError(f"trace {self.path}: topics {twice} appear more than once; give "
                             f"each channel its own topic.")
        for topic, fields, _ in channels:
            twice = sorted({f for f in fields if fields.count(f) > 1})
            if twice:
                raise ValueError(f"trace {self.path}: channel {topic} has the fields {twice} "
                                 f"more than once; field names must be distinct in a channel.")

    def _channel_count(self):
        return len(self.channels) + len(self.message_channels)

    def _schema_record(self, i):
        """Schema i + 1: channel i's (float64 channels first, then the message channels)."""
        if i >= len(self.channels):
            c = self.message_channels[i - len(self.channels)]
            name, encoding, data = c.schema_name, c.schema_encoding, c.schema_data
        else:
            _, name, fields = self._names[i]
            encoding, data = "ros2msg", schema_text(fields.values()).encode()
        return _record("schema", struct.pack("<H", i + 1) + _string(name) + _string(encoding) +
                       struct.pack("<I", len(data)) + data)

    def _channel_record(self, i):
        if i >= len(self.channels):
            c = self.message_channels[i - len(self.channels)]
            topic, encoding, metadata = c.topic, c.message_encoding, sorted(c.metadata.items())
        else:
            topic, _, ros_fields = self._names[i]
            encoding, metadata = "cdr", channel_metadata(self.channels[i], ros_fields)
        return _record("channel", struct.pack("<HH", i + 1, i + 1) + _string(topic) +
                       _string(encoding) + _map(metadata))

    def chunk_rows(self):
        """Rows per chunk that keep a chunk near ``CHUNK_BYTES`` uncompressed."""
        return max(1, CHUNK_BYTES // max(1, self._step_bytes))

    def write(self, time_s, columns, strings=None, messages=None):
        """Append rows: ``time_s`` (n,) [s] and one (n, fields) array per channel.

        Large blocks are split into chunks of about ``CHUNK_BYTES``.  The rows are
        copied before this returns, so the caller may reuse its arrays.  ``strings``,
        one entry per string channel, each n tuples of str (a row's fields), and
        ``messages``, one entry per message channel, each a list of (log time [ns],
        payload bytes), go into a chunk of their own after the rows' (one per call).

        Raises
        ------
        TraceWriteError
            If the writer thread failed on an earlier chunk.
        """
        self._raise_thread_error()
        if self._file.closed:
            raise ValueError(f"trace {self.path} is closed; write before close().")
        if strings is None and self._strings:
            raise ValueError(f"trace {self.path}: no strings for the {self._strings} string "
                             f"channels; give one list of rows per string channel.")
        # laid out (and checked) before any row is queued, so a wrong call writes nothing
        messages = (self._string_messages(time_s, strings) +
                    self._listed(messages, len(self.message_channels) - self._strings,
                                 "lists of messages", "message"))
        n = len(time_s)
        step = self.chunk_rows()
        for start in range(0, n, step):
            stop = min(n, start + step)
            self._write_chunk(time_s[start:stop], [c[start:stop] for c in columns])
        if any(messages):
            self._queue_work((self._store_messages, messages))
        if self.message_channels and n:
            self._queue_work((self._stored, float(time_s[-1])))

    def _string_messages(self, time_s, strings):
        """The string channels' rows as (log time [ns], CDR payload) lists."""
        t_ns = np.rint(np.asarray(time_s, dtype=np.float64) * 1e9).astype(np.int64).tolist()
        rows = self._listed(strings, self._strings, "string row lists", "string")
        if any(len(r) != len(t_ns) for r in rows):
            raise ValueError(f"trace {self.path}: string rows for {[len(r) for r in rows]} "
                             f"steps with {len(t_ns)} times; give one tuple per time.")
        return [[(t, cdr_strings(row)) for t, row in zip(t_ns, channel)] for channel in rows]

    def _listed(self, given, count, what, kind):
        """One list per channel of a kind (none given: empty ones)."""
        if given is None:
            return [[] for _ in range(count)]
        if len(given) != count:
            raise ValueError(f"trace {self.path}: {len(given)} {what} for {count} {kind} "
                             f"channels; give one per channel, in order.")
        return [list(g) for g in given]

    def _write_chunk(self, time_s, columns):
        """Queue a copy of a chunk's rows for the writer thread (or store it here)."""
        n = len(time_s)
        if n == 0 or not self.channels:  # no float64 channel: the rows hold nothing to write
            self.rows_written += n
            return
        # Copies, so the caller may reuse its arrays; laying out, compressing and writing
        # happen on the writer thread while the stepping thread runs C without the GIL.
        self._queue_work((self._store, np.array(time_s, dtype=np.float64),
                          [np.array(c, dtype=np.float64) for c in columns], self.rows_written))
        self.rows_written += n

    def _queue_work(self, work):
        """(function, *arguments) for the writer thread, or done here without one."""
        if self._thread is not None:
            self._queue.put(work)  # blocks while QUEUE_CHUNKS chunks wait
            return
        try:
            work[0](*work[1:])
        except Exception as e:  # reported like the thread's errors, naming the file
            self._error = e
            self._raise_thread_error()

    def _records(self, t_ns, columns, first_sequence):
        """The Message records of a chunk, step-major (time-ordered), as a buffer that
        the next chunk overwrites."""
        n = len(t_ns)
        chunk = self._chunk[:n]
        sequence = np.arange(first_sequence, first_sequence + n, dtype=np.uint32)
        for i, values in enumerate(columns):
            message = chunk[f"m{i}"]
            message["sequence"] = sequence
            message["log_time"] = message["publish_time"] = t_ns
            message["values"] = values
        return memoryview(chunk.view(np.uint8))

    def _drain(self):
        """The writer thread: store queued chunks until ``None``; after a failure keep
        taking them (so ``write`` never blocks on a full queue) but store none."""
        for work in iter(self._queue.get, None):
            if self._error is None:
                try:
                    work[0](*work[1:])
                except BaseException as e:  # noqa: B036 -- handed to the main thread
                    self._error = e

    def _store(self, time_s, columns, first_sequence):
        """Lay out a chunk, compress it, write it with its message indexes and flush it to
        the OS."""
        n = len(time_s)
        t_ns = np.rint(time_s * 1e9).astype(np.uint64)
        indexes = self._indexes[:, :n]
        indexes[:, :, 0] = t_ns
        self._store_chunk(self._records(t_ns, columns, first_sequence), int(t_ns[0]),
                          int(t_ns[-1]), {i + 1: pairs for i, pairs in enumerate(indexes)})
        self._counts[:len(self.channels)] += n
        if not self.message_channels:  # else once the write's messages follow (_stored)
            self.stored_time_s = int(t_ns[-1]) * 1e-9  # read by the stepping thread: set once

    def _store_messages(self, messages):
        """A chunk of the message channels' messages, in log-time order (ties in channel
        order), with a message index per channel."""
        first = len(self.channels)
        entries = sorted(((int(t), j, payload) for j, channel in enumerate(messages)
                          for t, payload in channel), key=lambda e: e[:2])  # stable in ties
        parts, pairs, offset = [], {}, 0
        for t, j, payload in entries:
            i = first + j
            sequence = int(self._counts[i]) & 0xFFFFFFFF
            self._counts[i] += 1
            parts.append(_MESSAGE_HEADER.pack(Opcode.MESSAGE, len(payload) + 22, i + 1, sequence,
                                              t, t))
            parts.append(payload)
            pairs.setdefault(i + 1, []).append((t, offset))
            offset += _MESSAGE_HEADER.size + len(payload)
        self._store_chunk(memoryview(b"".join(parts)), entries[0][0],
                          max(t for t, _, _ in entries),
                          {c: np.array(p, dtype="<u8") for c, p in pairs.items()})

    def _stored(self, end_s):
        """A write's rows and messages are on disk up to ``end_s`` [s]: what a killed run
        keeps of every channel, for progress reports that promise no more than that."""
        self.stored_time_s = end_s

    def _store_chunk(self, records, start, end, indexes):
        """Compress ``records`` (Message records, bytes) into a chunk from ``start`` to
        ``end`` [ns], write it with its message indexes ({channel id: (n, 2) uint64 of
        (log time, offset)}) and flush it to the OS."""
        compressed = self._compressor.compress(records)
        chunk_offset = self._file.tell()
        chunk = _record("chunk", struct.pack("<QQQI", start, end, len(records),
                                             crc32(records)) +
                        _string(self.compression) + struct.pack("<Q", len(compressed)) +
                        compressed)
        self._emit(chunk)
        index_offsets, index_start = [], self._file.tell()
        for channel_id, pairs in indexes.items():
            index_offsets.append((channel_id, self._file.tell()))
            self._emit(_record("message_index", struct.pack("<HI", channel_id, pairs.nbytes) +
                               pairs.tobytes()))
        self._chunk_indexes.append(_record(
            "chunk_index", struct.pack("<QQQQ", start, end, chunk_offset, len(chunk)) +
            _map(index_offsets, "<H", "<Q") +
            struct.pack("<Q", self._file.tell() - index_start) + _string(self.compression) +
            struct.pack("<QQ", len(compressed), len(records))))
        self._file.flush()
        self._start_ns = start if self._start_ns is None else min(self._start_ns, start)
        self._end_ns = end if self._end_ns is None else max(self._end_ns, end)

    def _emit(self, data):
        """Write data-section bytes, keeping their CRC."""
        self._file.write(data)
        self._data_crc = crc32(data, self._data_crc)

    def _raise_thread_error(self):
        if self._error is not None:
            e = self._error
            raise TraceWriteError(f"trace {self.path}: writing a chunk failed on the writer "
                                  f"thread ({type(e).__name__}: {e}); the chunks before it are "
                                  f"in {self.partial_path}, `cosim trace recover "
                                  f"{self.partial_path} {self.path}` rebuilds them.") from e

    def close(self):
        """Write the queued chunks, the summary and the footer; safe to call twice.

        Raises
        ------
        TraceWriteError
            If the writer thread failed; the file is then closed without a summary.
        """
        if self._file.closed:
            return
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
        if self._error is not None:
            with contextlib.suppress(OSError):  # the thread's error is the one to report
                self._file.close()
            self._raise_thread_error()
        f = self._file
        f.write(_record("data_end", struct.pack("<I", self._data_crc)))
        summary_start = f.tell()
        groups = []

        def group(op, records):
            if records:
                groups.append((Opcode[op.upper()], f.tell(), len(records)))
                f.write(records)
        group("schema", b"".join(self._schema_record(i) for i in range(self._channel_count())))
        group("channel", b"".join(self._channel_record(i) for i in range(self._channel_count())))
        group("statistics", self._statistics())
        group("metadata_index", _record("metadata_index", struct.pack(
            "<QQ", self._metadata_offset, len(self._metadata)) + _string("cosim")))
        group("chunk_index", b"".join(self._chunk_indexes))
        offset_start = f.tell()
        for op, start, length in groups:
            f.write(_record("summary_offset", struct.pack("<BQQ", op, start, length)))
        f.flush()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
        with open(self.partial_path, "rb") as r:
            r.seek(summary_start)
            crc = crc32(footer_head, crc32(r.read()))
        f.write(footer_head + struct.pack("<I", crc) + MAGIC)
        f.flush()
        try:  # an input read since the trace was opened is still never replaced
            refuse_inputs(self.path, option="trace")
        except OutputError as e:
            raise OutputError(f"{e} The finished trace is in {self.partial_path}.") from None
        os.replace(self.partial_path, self.path)  # still locked: a finished file or none
        f.close()

    def discard(self):
        """Close and delete the partial file, leaving ``path`` as it was (for a run refused
        before its first step)."""
        if self._file.closed:
            return
        if self._thread is not None:
            self._error = self._error or TraceWriteError("discarded")  # store no more chunks
            self._queue.put(None)
            self._thread.join()
        self.partial_path.unlink(missing_ok=True)
        self._file.close()

    def _statistics(self):
        counts = [(i + 1, int(c)) for i, c in enumerate(self._counts)]
        return _record("statistics", struct.pack(
            "<QHIIII", int(self._counts.sum()), self._channel_count(), self._channel_count(), 0, 1,
            len(self._chunk_indexes)) + struct.pack("<QQ", self._start_ns or 0, self._end_ns or 0) +
            _map(counts, "<H", "<Q"))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
