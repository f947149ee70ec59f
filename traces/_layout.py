"""What an MCAP file holds, whatever its layout, and its messages without indexes.

The MCAP specification (https://mcap.dev/spec) leaves every index optional: a
summary section, its offsets, statistics, chunk and message indexes, metadata and
attachment indexes; messages in chunks or loose in the data section; schemas and
channels in the data section, in chunks or repeated in the summary.  ``layout``
walks the data section's record heads (a seek per record, no decompression) and
says whether the summary's indexes cover every message, the condition of the fast
indexed reads (``traces._chunks``).  Where they do not, ``walk`` goes over every
record once, chunks decompressed with their CRCs checked and the data section's
CRC too, and keeps where each message's payload lies: ``Walked.gathered`` makes the
same columns the indexed path does, ``Walked.messages`` the payloads one by one for
the official decoders.  A file with messages never reads as empty.
"""
import ctypes
import io
import mmap
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Metadata, Schema

from traces._integrity import TraceError, unpack_chunk
from traces.writer import MAGIC

_RECORD_HEAD = struct.Struct("<BQ")
#: Attachment: log time, create time [ns], then the name (u32 length and bytes).
_ATTACHMENT_TIMES = struct.Struct("<QQ")


@dataclass
class AttachmentInfo:
    """An attachment record: ``size`` bytes of data at byte ``offset`` of the file
    (``read_attachment`` reads them, CRC checked)."""

    name: str
    media_type: str
    log_time_ns: int
    create_time_ns: int
    size: int
    offset: int = None  # of the record; None when it was read in a stream


@dataclass
class Layout:
    """The schemas and channels by id, the metadata records ([(name, {key: value})]) and
    attachments in file order, and ``indexed``: the summary's chunk and message indexes
    cover every message and its channels (the fast path may read through them)."""

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    metadata: list = field(default_factory=list)
    attachments: list = field(default_factory=list)
    indexed: bool = False

    def topics(self):
        """{topic: Channel}; a topic written on two channels keeps the first."""
        out = {}
        for channel in self.channels.values():
            out.setdefault(channel.topic, channel)
        return out


def layout(path, f, summary_start, summary):
    """The Layout of the MCAP file open as ``f`` (checked by ``open_mcap``)."""
    found = Layout()
    if summary is not None:
        found.schemas.update(summary.schemas)
        found.channels.update(summary.channels)
    chunks, loose = _walk_data_section(path, f, summary_start, found)
    if summary is None or loose or not summary.chunk_indexes:
        return found  # messages only a stream can reach (or none at all)
    indexed = {c.chunk_start_offset for c in summary.chunk_indexes}
    channel_ids = {i for c in summary.chunk_indexes for i in c.message_index_offsets}
    found.indexed = (chunks <= indexed
                     and all(c.message_index_offsets or not c.chunk_length
                             for c in summary.chunk_indexes)
                     and channel_ids <= set(summary.channels)
                     and all(summary.channels[i].schema_id in summary.schemas
                             or summary.channels[i].schema_id == 0 for i in channel_ids))
    return found


def _walk_data_section(path, f, summary_start, found):
    """({start offset of each Chunk record}, whether a Message lies outside chunks),
    adding the data section's schemas, channels, metadata and attachments to ``found``.
    Stops at the first loose message: a stream reads those files anyway."""
    size = f.seek(0, io.SEEK_END)
    end = summary_start or size
    position, chunks = 8, set()  # after the magic
    while position + _RECORD_HEAD.size <= end:
        f.seek(position)
        opcode, length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
        body = position + _RECORD_HEAD.size
        if body + length > size:
            raise TraceError(f"{path}: the record at byte {position} (opcode {opcode:#x}) "
                             f"claims {length} bytes, past the end of the file.")
        if opcode == Opcode.DATA_END:
            break
        if opcode == Opcode.MESSAGE:
            return chunks, True
        if opcode == Opcode.CHUNK:
            chunks.add(position)
        elif opcode in _PARSED:
            _parse(path, opcode, found, _record(path, f, position, length), position, position)
        position = body + length
    return chunks, False


def _record(path, f, position, length):
    data = f.read(length)
    if len(data) != length:
        raise TraceError(f"{path}: the record at byte {position} is cut short.")
    return ReadDataStream(io.BytesIO(data))


def _attachment(found, stream, position):
    log_time, create_time = _ATTACHMENT_TIMES.unpack(stream.read(_ATTACHMENT_TIMES.size))
    name, media_type = stream.read_prefixed_string(), stream.read_prefixed_string()
    found.attachments.append(AttachmentInfo(name, media_type, log_time, create_time,
                                            stream.read8(), position))


def _add_schema(found, stream, position):
    schema = Schema.read(stream)
    found.schemas.setdefault(schema.id, schema)


def _add_channel(found, stream, position):
    channel = Channel.read(stream)
    found.channels.setdefault(channel.id, channel)


def _add_metadata(found, stream, position):
    record = Metadata.read(stream)
    found.metadata.append((record.name, dict(record.metadata)))


#: The data-section records ``layout`` reads, by opcode.
_PARSED = {Opcode.SCHEMA: _add_schema, Opcode.CHANNEL: _add_channel,
           Opcode.METADATA: _add_metadata, Opcode.ATTACHMENT: _attachment}


def _parse(path, opcode, found, stream, offset, where):
    """Parse one schema, channel, metadata or attachment record into ``found`` (``offset``:
    its position in the file, None inside a chunk); a damaged one is a TraceError naming
    where it is (``where``: its byte, or its chunk's)."""
    try:
        _PARSED[opcode](found, stream, offset)
    except (McapError, ValueError, EOFError, KeyError, struct.error) as e:
        raise TraceError(f"{path}: the {Opcode(opcode).name.lower()} record at byte {where} is "
                         f"damaged ({type(e).__name__}: {e}); `cosim trace recover {path} "
                         f"recovered.mcap` keeps the intact chunks.") from None


def read_attachment(path, info):
    """The data of the attachment ``info`` (from ``layout`` or ``walk``) in the file
    ``path``, its CRC checked (a zero CRC means "not computed", as the specification
    says)."""
    with open(path, "rb") as f:
        f.seek(info.offset)
        _, length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
        body = f.read(length)
    try:
        fields = ReadDataStream(io.BytesIO(body))
        record = Attachment.read(fields)
        covered = fields.count - 4  # the CRC covers the fields before it
        stored = struct.unpack_from("<I", body, covered)[0]
    except (McapError, ValueError, EOFError, struct.error) as e:
        raise TraceError(f"{path}: attachment {info.name!r} is damaged ({e}).") from None
    if stored and zlib.crc32(body[:covered]) != stored:
        raise TraceError(f"{path}: attachment {info.name!r} fails its CRC.")
    return record.data


#: A Message record, after its 9-byte head: channel id (u16), sequence (u32), log time
#: (u64), publish time (u64), then the payload.
_CHANNEL_AT, _LOG_TIME_AT, _PAYLOAD_AT = 9, 15, 31
_DATA_END = struct.Struct("<BQI")
#: Records the C walker hands back per call.
_BATCH = 1 << 20


def walk(path, f, found):
    """Every record of the MCAP file open as ``f``, once, in file order: the schemas,
    channels, metadata and attachments into ``found`` (all of them, also those inside
    chunks or after the first message), and a Walked of where each message lies.
    Chunks are decompressed and CRC-checked, and the data section's CRC is checked."""
    found.metadata, found.attachments = [], []
    whole = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    walked = Walked(path, [memoryview(whole)], [])
    end = walked.records(0, len(MAGIC), len(whole), found, top=True)
    if end is not None:
        _check_data_crc(path, whole, end)
    return walked


def _check_data_crc(path, whole, end):
    """The data section's CRC (in the DataEnd record at byte ``end``), where one is set."""
    from isal.isal_zlib import crc32
    (_, _, stored) = _DATA_END.unpack_from(whole, end)
    if stored and crc32(memoryview(whole)[:end]) != stored:
        raise TraceError(f"{path}: the data section (bytes 0 to {end}) fails its CRC; `cosim "
                         f"trace recover {path} recovered.mcap` keeps the intact chunks.")


@dataclass
class Walked:
    """Where each message's payload lies.  ``buffers[0]`` is the file, the others are
    decompressed chunks; ``messages_in`` holds, per buffer with messages, (buffer,
    file position of the buffer's records [bytes], channel ids, payload starts,
    payload lengths, log times [ns], positions in the buffer): numpy arrays, one entry
    per message."""

    path: object
    buffers: list
    messages_in: list

    def records(self, b, start, stop, found, top, at=0):
        """Walk ``buffers[b][start:stop]`` (at file position ``at`` for a chunk); the
        position of the DataEnd record, if met."""
        opcodes, starts, lengths = _record_table(self.path, self.buffers[b], start, stop, top)
        data = np.frombuffer(self.buffers[b], np.uint8)
        message = (opcodes == Opcode.MESSAGE) & (lengths >= _PAYLOAD_AT - _RECORD_HEAD.size)
        where = starts[message].astype(np.int64)
        if len(where):
            channels = data[where + _CHANNEL_AT].astype(np.int64) | (
                data[where + _CHANNEL_AT + 1].astype(np.int64) << 8)
            times = data[where[:, None] + _LOG_TIME_AT + np.arange(8)].copy().view("<u8")[:, 0]
            self.messages_in.append((b, at if not top else where, channels, where + _PAYLOAD_AT,
                                     lengths[message].astype(np.int64) + _RECORD_HEAD.size
                                     - _PAYLOAD_AT, times.astype(np.int64), where))
        for i in np.flatnonzero(~message & (opcodes != Opcode.MESSAGE)):
            opcode, position = int(opcodes[i]), int(starts[i])
            end = position + _RECORD_HEAD.size + int(lengths[i])
            if opcode == Opcode.CHUNK and top:
                self._chunk(self.buffers[b][position:end], position, found)
            elif opcode in _PARSED:
                _parse(self.path, opcode, found, ReadDataStream(io.BytesIO(
                    self.buffers[b][position + _RECORD_HEAD.size:end])),
                    position if top else None, position if top else at)
            elif opcode == Opcode.DATA_END and top:
                return position
        return None

    def _chunk(self, record, position, found):
        try:
            records = unpack_chunk(record)
        except TraceError as e:
            raise TraceError(f"{self.path}: the chunk at byte {position}: {e}; `cosim trace "
                             f"recover {self.path} recovered.mcap` keeps the intact "
                             f"chunks.") from None
        self.buffers.append(memoryview(records))
        self.records(len(self.buffers) - 1, 0, len(records), found, top=False, at=position)

    def _spans(self, channel):
        """[(buffer, payload starts, payload lengths, log times)] of one channel's
        messages, and the order that sorts them all by log time (ties in file order)."""
        parts, keys = [], []
        for b, filed, channels, starts, lengths, times, inside in self.messages_in:
            mine = channels == channel
            if mine.any():
                parts.append((b, starts[mine], lengths[mine], times[mine]))
                file_position = filed[mine] if isinstance(filed, np.ndarray) else np.full(
                    int(mine.sum()), filed)
                keys.append((times[mine], file_position, inside[mine]))
        if not parts:
            return [], np.zeros(0, np.int64)
        time, position, inside = (np.concatenate([k[i] for k in keys]) for i in range(3))
        return parts, np.lexsort((inside, position, time))

    def messages(self, channel):
        """(log times [ns] list, payloads list) of one channel, in log-time order."""
        parts, order = self._spans(channel)
        payloads = [bytes(self.buffers[b][s:s + n]) for b, starts, lengths, _ in parts
                    for s, n in zip(starts.tolist(), lengths.tolist())]
        times = np.concatenate([p[3] for p in parts]) if parts else np.zeros(0, np.int64)
        return times[order].tolist(), [payloads[i] for i in order.tolist()]

    def gathered(self, channel, select):
        """``traces._chunks.ChannelPayloads`` of one channel, the bytes ``select(channel,
        payload)`` keeps, as the indexed path gathers them; None when its payloads are
        not all of one size (or it has none)."""
        from traces._chunks import ChannelPayloads
        parts, order = self._spans(channel)
        sizes = {int(n) for _, _, lengths, _ in parts for n in np.unique(lengths)}
        if len(sizes) != 1:
            return None
        size, bounds = sizes.pop(), np.cumsum([0] + [len(p[1]) for p in parts])

        def payload(i):  # the whole payload of message i (in walk order)
            part = int(np.searchsorted(bounds, i, side="right")) - 1
            b, starts = parts[part][0], parts[part][1]
            start = int(starts[i - bounds[part]])
            return bytes(self.buffers[b][start:start + size])
        first, last = payload(int(order[0])), payload(int(order[-1]))
        keep, fixed = select(channel, first)
        rows = self._bytes(parts, keep, bounds)
        differing = int(np.any(self._bytes(parts, fixed, bounds) != np.frombuffer(
            first, np.uint8)[fixed], axis=1).sum()) if len(fixed) else 0
        times = np.concatenate([p[3] for p in parts])
        if np.any(np.diff(order) != 1):  # not already in log-time order
            rows, times = rows[order], times[order]
        return ChannelPayloads(times, rows, first, last, differing)

    def _bytes(self, parts, positions, bounds):
        """(N, len(positions)) uint8: those byte positions of every payload of ``parts``
        (by runs of consecutive bytes, in C where the library is built)."""
        from traces import _scan
        out = np.empty((bounds[-1], len(positions)), np.uint8)
        runs = _scan.runs(np.asarray(positions))
        for (b, starts, _, _), lo, hi in zip(parts, bounds[:-1], bounds[1:]):
            data = np.frombuffer(self.buffers[b], np.uint8)
            if _scan.NATIVE is None or not runs:
                out[lo:hi] = data[starts[:, None] + positions]
                continue
            table = (_scan._Run * len(runs))(*runs)
            starts = np.ascontiguousarray(starts, np.int64)
            _scan.NATIVE.gather_payloads(
                ctypes.c_void_p(data.ctypes.data), ctypes.c_void_p(starts.ctypes.data),
                ctypes.c_int64(hi - lo), table, ctypes.c_int64(len(runs)),
                ctypes.c_void_p(out[lo:].ctypes.data), ctypes.c_int64(out.shape[1]))
        return out


def _record_table(path, buffer, start, stop, top):
    """(opcodes u8, starts u64, lengths u64) of the records of ``buffer[start:stop]`` back
    to back, up to and with a DataEnd record; by the C walker where it is built."""
    native = _native_walker()
    if native is None:
        return _record_table_python(path, buffer, start, stop, top)
    base = np.frombuffer(buffer, np.uint8).ctypes.data
    position, tables = ctypes.c_uint64(start), []
    while position.value < stop:
        table = (np.empty(_BATCH, np.uint8), np.empty(_BATCH, np.uint64),
                 np.empty(_BATCH, np.uint64))
        n = native(base, stop, ctypes.byref(position), *(t.ctypes.data for t in table), _BATCH)
        if n < 0:
            _past_end(path, buffer, position.value, top)
        tables.append([t[:n] for t in table])
        if n == 0 or table[0][n - 1] == Opcode.DATA_END:
            break
    if not tables:
        return np.zeros(0, np.uint8), np.zeros(0, np.uint64), np.zeros(0, np.uint64)
    return tuple(np.concatenate([t[i] for t in tables]) for i in range(3))


def _record_table_python(path, buffer, start, stop, top):
    opcodes, starts, lengths, position = [], [], [], start
    while position + _RECORD_HEAD.size <= stop:
        opcode, length = _RECORD_HEAD.unpack_from(buffer, position)
        if length > stop - position - _RECORD_HEAD.size:
            _past_end(path, buffer, position, top)
        opcodes.append(opcode), starts.append(position), lengths.append(length)
        position += _RECORD_HEAD.size + length
        if opcode == Opcode.DATA_END:
            break
    return (np.array(opcodes, np.uint8), np.array(starts, np.uint64),
            np.array(lengths, np.uint64))


def _past_end(path, buffer, position, top):
    opcode = buffer[position]
    raise TraceError(f"{path}: the record at byte {position} (opcode {opcode:#x}) runs past "
                     f"the end of its {'file' if top else 'chunk'}.")


def _native_walker():
    """scan.c's ``walk_records`` (ctypes), or None where the library is not built."""
    from traces import _scan
    if _scan.NATIVE is None:
        return None
    walker = _scan.NATIVE.walk_records
    walker.argtypes = [ctypes.c_void_p, ctypes.c_uint64, ctypes.POINTER(ctypes.c_uint64),
                       ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64]
    walker.restype = ctypes.c_int64
    return walker
