"""Messages gathered with numpy through the MCAP message indexes, checked against the
chunks' records: the fast path of ``traces.reader`` and ``traces.recording``.

Each channel's messages must have one size; the indexed messages must tile every
chunk.  Otherwise ``NotIndexed`` says to read record by record instead.
"""
import os
import struct
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
from mcap.opcode import Opcode

from .integrity import TraceError, check_message_index, chunk_records, read_chunk, windows

#: Bytes of a Message record before its payload: opcode, length, channel, sequence,
#: log and publish time.
PAYLOAD_START = 1 + 8 + 2 + 4 + 8 + 8
#: Threads that decompress and CRC-check chunks while the caller gathers the previous
#: one; zstd, lz4 and zlib.crc32 release the GIL.
WORKERS = min(4, os.cpu_count() or 1)


class NotIndexed(Exception):
    """The chunks hold more than messages of one size per channel, each in a message
    index; read them message by message."""


class ChannelPayloads(NamedTuple):
    """One channel's messages, in time order."""

    time_ns: np.ndarray  # (N,) int64, log times [ns]
    rows: np.ndarray     # (N, L) uint8: the whole payloads, or the bytes ``select`` kept
    first: bytes         # the whole payload of the first message in time (b"" if none)
    last: bytes          # and of the last


def payload_columns(path, f, summary, channel_ids, select=None):
    """{channel id: ChannelPayloads} for channels whose messages all have one size.

    Parameters
    ----------
    select : callable, optional
        ``select(channel_id, payload) -> positions (K,) int``: keep only these bytes of
        each payload (the fields a caller reads), not the whole payload.  Called once
        per channel, with one of its payloads.
    """
    gathered = {channel_id: _Gathered() for channel_id in channel_ids}
    for index, records in _decompressed(path, f, summary):
        starts, ends = [], []
        for channel_id, offset in index.message_index_offsets.items():
            log_time, offsets = _message_index(path, f, offset, index)
            head = check_message_index(path, index, channel_id, records, log_time, offsets)
            length = head["length"].astype(np.int64)
            starts.append(offsets)
            ends.append(offsets + 9 + length)
            if channel_id in gathered and offsets.size:
                gathered[channel_id].add(channel_id, records, log_time, offsets + PAYLOAD_START,
                                         length - (PAYLOAD_START - 9), select)
        _check_covered(records, starts, ends)
    return {channel_id: g.result() for channel_id, g in gathered.items()}


class _Gathered:
    """One channel's rows, chunk by chunk."""

    def __init__(self):
        self.times, self.rows, self.size, self.keep, self.runs = [], [], None, None, None
        self.first = self.last = (None, b"")

    def add(self, channel_id, records, log_time, starts, sizes, select):
        size = int(sizes[0])
        if np.any(sizes != size) or self.size not in (None, size):
            raise NotIndexed()
        if self.size is None:
            self.size = size
            if select is not None:
                self.keep = np.asarray(select(channel_id, records[starts[0]:starts[0] + size]
                                              .tobytes()))
                self.runs = _runs(self.keep)
        payloads = windows(records, size)
        self.rows.append(payloads[starts] if self.keep is None else self._kept(records, starts))
        self.times.append(log_time)
        # the first and last in time, whole, for the caller's check with the official decoder
        i, j = int(np.argmin(log_time)), len(log_time) - 1 - int(np.argmax(log_time[::-1]))
        if self.first[0] is None or log_time[i] < self.first[0]:
            self.first = (log_time[i], payloads[starts[i]].tobytes())
        if self.last[0] is None or log_time[j] >= self.last[0]:
            self.last = (log_time[j], payloads[starts[j]].tobytes())

    def _kept(self, records, starts):
        """(N, K) uint8: the kept bytes of each payload, each run of consecutive kept bytes
        copied row by row from a windowed view of the chunk (no index per byte)."""
        out = np.empty((len(starts), self.keep.size), np.uint8)
        for at, first, span in self.runs:
            out[:, at:at + span] = windows(records, span)[starts + first]
        return out

    def result(self):
        if not self.times:
            return ChannelPayloads(np.zeros(0, np.int64), np.zeros((0, 0), np.uint8), b"", b"")
        time_ns, rows = np.concatenate(self.times).astype(np.int64), np.vstack(self.rows)
        if np.any(np.diff(time_ns) < 0):  # the indexes need not list messages in time order
            order = np.argsort(time_ns, kind="stable")
            time_ns, rows = time_ns[order], rows[order]
        return ChannelPayloads(time_ns, rows, self.first[1], self.last[1])


#: [bytes] a caller keeping bytes closer than this had better keep those between too
#: (``cdr_columns.Layout.narrowed``'s fill): one copy per run of kept bytes costs more.
ROW_GAP = 32


def _runs(keep):
    """(column, first byte, length) of each run of consecutive byte positions in ``keep``."""
    breaks = np.flatnonzero(np.diff(keep) != 1) + 1
    starts = np.concatenate([[0], breaks])
    lengths = np.diff(np.concatenate([starts, [keep.size]]))
    return [(int(a), int(keep[a]), int(n)) for a, n in zip(starts, lengths)]


def _decompressed(path, f, summary):
    """(chunk index, records (uint8 array)) of every chunk, in time order.  A few chunks
    ahead are decompressed and CRC-checked on ``WORKERS`` threads; the file is read on
    the caller's thread, in order."""
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    with ThreadPoolExecutor(WORKERS) as pool:
        ahead = deque()
        for index in indexes:
            ahead.append((index, pool.submit(chunk_records, path, index,
                                             read_chunk(path, f, index))))
            if len(ahead) > 2 * WORKERS:
                index, job = ahead.popleft()
                yield index, job.result()
        while ahead:
            index, job = ahead.popleft()
            yield index, job.result()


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
