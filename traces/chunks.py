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

from .integrity import (TraceError, at_offsets, check_message_index, chunk_records, even_step,
                        read_chunk)

#: Bytes of a Message record before its payload: opcode, length, channel, sequence,
#: log and publish time.
PAYLOAD_START = 1 + 8 + 2 + 4 + 8 + 8
#: Threads that decompress, check and gather chunks while the caller reads the next
#: ones; zstd, lz4, the CRC and numpy's copies release the GIL.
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


def payload_columns(path, f, summary, channel_ids, select=None, progress=None):
    """{channel id: ChannelPayloads} for channels whose messages all have one size.

    Parameters
    ----------
    select : callable, optional
        ``select(channel_id, payload) -> positions (K,) int``: keep only these bytes of
        each payload (the fields a caller reads), not the whole payload.  Called once
        per channel, with one of its payloads.
    progress : callable(done, total), optional
        Called after each chunk with the bytes of the file read so far and in all.
    """
    gathered = {channel_id: _Gathered(channel_id, select) for channel_id in channel_ids}
    total = os.fstat(f.fileno()).st_size
    for index, parts in _chunk_parts(path, f, summary, gathered):
        for channel_id, part in parts.items():
            gathered[channel_id].add(part)
        if progress is not None:
            progress(min(index.chunk_start_offset + index.chunk_length
                         + index.message_index_length, total), total)
    if progress is not None:
        progress(total, total)  # the summary after the chunks was read first
    return {channel_id: g.result() for channel_id, g in gathered.items()}


class _Part(NamedTuple):
    """One channel's messages in one chunk."""

    size: int            # [bytes] of each payload
    log_time: np.ndarray  # (n,) uint64 [ns]
    rows: np.ndarray     # (n, size) uint8 whole payloads, or (n, K) the kept bytes
    narrowed: bool       # whether ``rows`` holds only the kept bytes
    first: tuple         # (log time, whole payload) of the first message in time
    last: tuple          # and of the last


class _Gathered:
    """One channel's rows, chunk by chunk, on the caller's thread."""

    def __init__(self, channel_id, select):
        self.channel_id, self.select = channel_id, select
        self.times, self.rows, self.size, self.keep, self.runs = [], [], None, None, None
        self.first = self.last = (None, b"")

    def add(self, part):
        if self.size not in (None, part.size):
            raise NotIndexed()
        if self.size is None:
            self.size = part.size
            if self.select is not None:
                self.keep = np.asarray(self.select(self.channel_id, part.first[1]))
                self.runs = _runs(self.keep)
        # chunks sent to the workers before ``keep`` was known come back whole
        narrow = self.keep is not None and not part.narrowed
        self.rows.append(part.rows[:, self.keep] if narrow else part.rows)
        self.times.append(part.log_time)
        if self.first[0] is None or part.first[0] < self.first[0]:
            self.first = part.first
        if self.last[0] is None or part.last[0] >= self.last[0]:
            self.last = part.last

    def result(self):
        if not self.times:
            return ChannelPayloads(np.zeros(0, np.int64), np.zeros((0, 0), np.uint8), b"", b"")
        time_ns, rows = np.concatenate(self.times).astype(np.int64), np.concatenate(self.rows)
        if np.any(np.diff(time_ns) < 0):  # the indexes need not list messages in time order
            order = np.argsort(time_ns, kind="stable")
            time_ns, rows = time_ns[order], rows[order]
        return ChannelPayloads(time_ns, rows, self.first[1], self.last[1])


def _chunk_parts(path, f, summary, gathered):
    """(chunk index, {channel id: _Part} of the ``gathered`` channels) of every chunk, in
    time order.

    Each chunk is decompressed, CRC-checked, checked against its message indexes and
    gathered on one of ``WORKERS`` threads, a few chunks ahead; the file is read on
    the caller's thread, in order.
    """
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    with ThreadPoolExecutor(WORKERS) as pool:
        ahead = deque()
        for index in indexes:
            record, message_indexes = read_chunk(path, f, index), _message_indexes(path, f, index)
            runs = {channel_id: g.runs for channel_id, g in gathered.items()}
            ahead.append((index, pool.submit(_parts, path, index, record, message_indexes,
                                             runs)))
            if len(ahead) > 2 * WORKERS:
                index, job = ahead.popleft()
                yield index, job.result()
        while ahead:
            index, job = ahead.popleft()
            yield index, job.result()


def _parts(path, index, record, message_indexes, runs):
    """{channel id: _Part} of the channels in ``runs`` (their kept bytes' runs, or None
    for whole payloads) in one chunk, after checking it; on a worker thread."""
    records = chunk_records(path, index, record)
    steps = {c: even_step(offsets) for c, (_, offsets) in message_indexes.items()}
    lengths = {c: check_message_index(path, index, c, records, *pairs, steps[c])["length"]
               for c, pairs in message_indexes.items()}
    _check_covered(records, [pairs[1] for pairs in message_indexes.values()],
                   [pairs[1] + 9 + lengths[c].astype(np.int64)
                    for c, pairs in message_indexes.items()])
    return {c: _part(records, *message_indexes[c], steps[c], lengths[c], runs[c])
            for c in runs if c in message_indexes and message_indexes[c][1].size}


def _part(records, log_time, offsets, step, lengths, runs):
    size = int(lengths[0]) - (PAYLOAD_START - 9)
    if size < 0 or np.any(lengths != lengths[0]):  # too short for a Message record, or sizes
        raise NotIndexed()
    starts = offsets + PAYLOAD_START
    if runs is None:  # a copy: ``records`` is let go
        rows = at_offsets(records, starts, size, step).copy().view(np.uint8)
        rows = rows.reshape(len(starts), size)
    else:
        rows = np.empty((len(starts), sum(span for _, _, span in runs)), np.uint8)
        for at, first, span in runs:  # one copy of a span of bytes per run and message
            rows[:, at:at + span].view((np.void, span))[:, 0] = \
                at_offsets(records, starts + first, span, step)
    i, j = int(np.argmin(log_time)), len(log_time) - 1 - int(np.argmax(log_time[::-1]))
    whole = (lambda k: records[starts[k]:starts[k] + size].tobytes())
    return _Part(size, log_time, rows, runs is not None, (log_time[i], whole(i)),
                 (log_time[j], whole(j)))


#: [bytes] a caller keeping bytes closer than this had better keep those between too
#: (``cdr_columns.Layout.narrowed``'s fill): one copy per run of kept bytes costs more.
ROW_GAP = 32


def _runs(keep):
    """(column, first byte, length) of each run of consecutive byte positions in ``keep``."""
    breaks = np.flatnonzero(np.diff(keep) != 1) + 1
    starts = np.concatenate([[0], breaks])
    lengths = np.diff(np.concatenate([starts, [keep.size]]))
    return [(int(a), int(keep[a]), int(n)) for a, n in zip(starts, lengths)]


#: A MessageIndex record's head: opcode, record length, channel, the pairs' byte length.
_INDEX_HEAD = struct.Struct("<BQHI")


def _message_indexes(path, f, index):
    """{channel id: (log times (n,) uint64 [ns], offsets (n,) int64 [bytes])} of a chunk's
    message indexes, read in one piece from after the chunk, where they lie."""
    offsets = index.message_index_offsets
    if not offsets:
        return {}
    first = min(offsets.values())
    f.seek(first)
    block = memoryview(f.read(index.message_index_length))
    return {channel_id: _pairs(path, f, block[offset - first:], offset, index)
            for channel_id, offset in offsets.items()}


def _pairs(path, f, record, offset, index):
    """One message index's pairs from ``record`` (the bytes from it on), or from the file
    when it does not lie within them (a chunk index's length that is short)."""
    if len(record) < _INDEX_HEAD.size or \
            len(record) < _INDEX_HEAD.size + _INDEX_HEAD.unpack_from(record)[3]:
        f.seek(offset)
        record = f.read(_INDEX_HEAD.size)
        record += f.read(_INDEX_HEAD.unpack(record)[3]) if len(record) == _INDEX_HEAD.size else b""
    opcode, _, _, size = (_INDEX_HEAD.unpack_from(record) if len(record) >= _INDEX_HEAD.size
                          else (0, 0, 0, 0))
    data = record[_INDEX_HEAD.size:_INDEX_HEAD.size + size]
    if opcode != Opcode.MESSAGE_INDEX or size % 16 or len(data) != size:
        raise TraceError(f"{path}: the message index at byte {offset} of the chunk at byte "
                         f"{index.chunk_start_offset} is damaged; `cosim trace recover {path} "
                         f"recovered.mcap` rebuilds the indexes.")
    pairs = np.frombuffer(data, dtype="<u8").reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1].astype(np.int64)


def _check_covered(records, starts, ends):
    """The indexed messages and other records (schemas and channels, which other writers
    put in chunks) must tile the chunk: a message no index lists is only seen by a
    record-by-record read."""
    # sorted apart: where no two messages overlap, both orders agree, and an overlap
    # shows as an end past the next start
    start = np.sort(np.concatenate(starts)) if starts else np.zeros(0, np.int64)
    end = np.sort(np.concatenate(ends)) if ends else np.zeros(0, np.int64)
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
