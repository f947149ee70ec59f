"""Messages gathered with numpy through the MCAP message indexes, checked against the
chunks' records: the fast path of ``traces.reader`` and ``traces.recording``.

Each channel's messages must have one size; the indexed messages must tile every
chunk.  Otherwise ``NotIndexed`` says to read record by record instead.
"""
import struct

import numpy as np
from mcap.opcode import Opcode

from .integrity import TraceError, check_message_index, chunk_records

#: Bytes of a Message record before its payload: opcode, length, channel, sequence,
#: log and publish time.
PAYLOAD_START = 1 + 8 + 2 + 4 + 8 + 8


class NotIndexed(Exception):
    """The chunks hold more than messages of one size per channel, each in a message
    index; read them message by message."""


def payload_columns(path, f, summary, channel_ids):
    """{channel id: (log time (N,) int64 [ns], payloads (N, L) uint8)}, in time order,
    for channels whose messages all have L bytes."""
    parts = {channel_id: ([], []) for channel_id in channel_ids}
    for index in sorted(summary.chunk_indexes, key=lambda c: c.message_start_time):
        records = chunk_records(path, f, index)
        starts, ends = [], []
        for channel_id, offset in index.message_index_offsets.items():
            log_time, offsets = _message_index(path, f, offset, index)
            head = check_message_index(path, index, channel_id, records, log_time, offsets)
            length = head[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64)
            starts.append(offsets)
            ends.append(offsets + 9 + length)
            if channel_id in parts and offsets.size:
                size = length - (PAYLOAD_START - 9)
                if np.any(size != size[0]):
                    raise NotIndexed()
                parts[channel_id][0].append(log_time)
                # a row per message, copied from a windowed view of the chunk: no index
                # matrix of N x L offsets
                windows = np.lib.stride_tricks.sliding_window_view(records, int(size[0]))
                parts[channel_id][1].append(windows[offsets + PAYLOAD_START])
        _check_covered(records, starts, ends)
    out = {}
    for channel_id, (times, payloads) in parts.items():
        if len({p.shape[1] for p in payloads}) > 1:
            raise NotIndexed()
        time_ns = np.concatenate(times) if times else np.zeros(0, np.uint64)
        payloads = np.vstack(payloads) if payloads else np.zeros((0, 0), np.uint8)
        order = np.argsort(time_ns, kind="stable")
        out[channel_id] = (time_ns[order].astype(np.int64), payloads[order])
    return out


def _message_index(path, f, offset, index):
    f.seek(offset)
    head = f.read(1 + 8 + 2 + 4)
    opcode, _, _, size = struct.unpack("<BQHI", head) if len(head) == 15 else (0, 0, 0, 0)
    if opcode != Opcode.MESSAGE_INDEX or size % 16:
        raise TraceError(f"{path}: the message index at byte {offset} of the chunk at byte "
                         f"{index.chunk_start_offset} is damaged; `cosim trace recover {path} "
                         f"recovered.mcap` rebuilds the indexes.")
    pairs = np.frombuffer(f.read(size), dtype="<u8").reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1].astype(np.int64)


def _check_covered(records, starts, ends):
    """The indexed messages and other records (schemas and channels, which other writers
    put in chunks) must tile the chunk: a message no index lists is only seen by a
    record-by-record read."""
    start = np.concatenate(starts) if starts else np.zeros(0, np.int64)
    end = np.concatenate(ends) if ends else np.zeros(0, np.int64)
    order = np.argsort(start)
    start, end = start[order], end[order]
    gap_start, gap_end = np.concatenate([[0], end]), np.concatenate([start, [records.size]])
    if np.any(gap_end < gap_start):  # overlapping messages
        raise NotIndexed()
    for i in np.flatnonzero(gap_end > gap_start):  # messages are mostly back to back
        if not _other_records(records, int(gap_start[i]), int(gap_end[i])):
            raise NotIndexed()


def _other_records(records, position, stop):
    """Whether bytes position..stop of a chunk are whole records, none a Message."""
    while position < stop:
        if position + 9 > stop or records[position] == Opcode.MESSAGE:
            return False
        length = int(records[position + 1:position + 9].copy().view("<u8")[0])
        position += 9 + length
    return position == stop
