"""Messages gathered through the MCAP message indexes, checked against the chunks'
records: the fast path of ``traces.reader`` and ``traces.recording``.

Each channel's messages must have one size; the indexed messages must tile every
chunk.  Otherwise ``NotIndexed`` says to read record by record instead.  The
message indexes are read first: they give each channel's number of messages, so its
columns are allocated once and every chunk's rows are written in place, by
``WORKERS`` threads, with the per-message work in ``traces._scan``.
"""
import os
import struct
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
from mcap.opcode import Opcode

from traces import _scan as scan
from traces._integrity import TraceError, chunk_records, read_chunk
from traces._scan import PAYLOAD_START, RECORD_HEAD, NotIndexed

#: Threads that decompress, check and gather chunks while the caller reads the next
#: ones; zstd, lz4, the CRC and the C scan release the GIL.
WORKERS = min(4, os.cpu_count() or 1)
#: Chunks read and handed to the workers ahead of the one the caller waits for.
AHEAD = 2 * WORKERS
#: [bytes] a caller keeping bytes closer than this had better keep those between too
#: (``cdr_columns.Layout.narrowed``'s fill): each run of kept bytes is one more copy
#: per message (a loop in C, a whole pass over the chunk in numpy).
ROW_GAP = 32


class ChannelPayloads(NamedTuple):
    """One channel's messages, in time order."""

    time_ns: np.ndarray  # (N,) int64, log times [ns]
    rows: np.ndarray     # (N, L) uint8: the whole payloads, or the bytes ``select`` kept
    first: bytes         # the whole payload of the first message in time (b"" if none)
    last: bytes          # and of the last
    differing: int       # messages whose ``Selection.fixed`` bytes differ from the
                         # channel's first indexed payload's (0: they all repeat them)


class Selection(NamedTuple):
    """What ``select`` keeps of a channel's payloads, from one of them."""

    keep: np.ndarray   # (K,) int, rising: the byte positions gathered into the rows
    fixed: np.ndarray  # (F,) int, rising: positions compared in every payload
                       # (``ChannelPayloads.differing``)


def payload_columns(path, f, summary, channel_ids, select=None, progress=None):
    """{channel id: ChannelPayloads} for channels whose messages all have one size.

    Parameters
    ----------
    select : callable, optional
        ``select(channel_id, payload) -> Selection``: keep only some bytes of each
        payload (the fields a caller reads), not the whole payload, and count the
        messages that do not repeat the bytes that fix the layout.  Called once per
        channel, with one of its payloads.
    progress : callable(done, total), optional
        Called after each chunk with the bytes of the file read so far and in all.
    """
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    total = os.fstat(f.fileno()).st_size
    pairs = [_message_indexes(path, f, index, block) for index, block in
             zip(indexes, _index_blocks(path, indexes, total))]
    counts = {c: sum(len(p.get(c, ())) for p in pairs) for c in channel_ids}
    columns = {c: _Columns(c, counts[c], select) for c in channel_ids}
    for index, ends in _scanned(path, f, indexes, pairs, columns, total):
        for channel_id, (first, last, differing) in ends.items():
            columns[channel_id].saw(first, last, differing)
        if progress is not None:
            progress(min(index.chunk_start_offset + index.chunk_length
                         + index.message_index_length, total), total)
    if progress is not None:
        progress(total, total)  # the summary after the chunks was read first
    return {channel_id: c.result() for channel_id, c in columns.items()}


class _Columns:
    """One channel's log times and rows, allocated once its payloads' size is known."""

    def __init__(self, channel_id, count, select):
        self.channel_id, self.count, self.select = channel_id, count, select
        self.destination, self.differing = None, 0
        self.first = self.last = (None, b"")

    def open(self, payload):
        """Size the rows from one payload (on the caller's thread: ``select`` is its)."""
        selection = (Selection(np.arange(len(payload)), ()) if self.select is None
                     else self.select(self.channel_id, payload))
        self.destination = scan.Destination(payload, *selection, self.count)

    def saw(self, first, last, differing):
        """Take a chunk's first and last (log time, whole payload), and its number of
        messages that differ in their fixed bytes."""
        if self.first[0] is None or first[0] < self.first[0]:
            self.first = first
        if self.last[0] is None or last[0] >= self.last[0]:
            self.last = last
        self.differing += differing

    def result(self):
        if self.destination is None:
            return ChannelPayloads(np.zeros(0, np.int64), np.zeros((0, 0), np.uint8), b"", b"",
                                   0)
        time_ns, rows = self.destination.times, self.destination.rows
        if np.any(np.diff(time_ns) < 0):  # the indexes need not list messages in time order
            order = np.argsort(time_ns, kind="stable")
            time_ns, rows = time_ns[order], rows[order]
        return ChannelPayloads(time_ns, rows, self.first[1], self.last[1], self.differing)


def _scanned(path, f, indexes, pairs, columns, size):
    """(chunk index, {channel id: (first, last, differing)}) of every chunk, in time
    order, once its rows are in ``columns`` (``_scan``).

    Each chunk is decompressed, CRC-checked, checked against its message indexes and
    gathered on one of ``WORKERS`` threads, a few chunks ahead; the file is read on
    the caller's thread, in order.  A chunk that holds a channel whose rows are not
    sized yet is done on the caller's thread, which sizes them.
    """
    row = dict.fromkeys(columns, 0)
    # chunk k is read into buffer k % (AHEAD + 1): chunk k - AHEAD - 1 is done by then;
    # no longer than the file (``size`` bytes), whatever a damaged summary says
    longest = max((min(index.chunk_length, size) for index in indexes), default=0)
    buffers = [np.empty(longest, np.uint8) for _ in range(AHEAD + 1)]
    with ThreadPoolExecutor(WORKERS) as pool:
        ahead = deque()
        for k, (index, chunk_pairs) in enumerate(zip(indexes, pairs)):
            record = read_chunk(path, f, index, buffers[k % len(buffers)])
            targets = {c: (columns[c], row[c]) for c in columns if len(chunk_pairs.get(c, ()))}
            for c in targets:
                row[c] += len(chunk_pairs[c])
            if all(column.destination is not None for column, _ in targets.values()):
                ahead.append((index, pool.submit(_scan, path, index, record, chunk_pairs,
                                                 targets)))
            else:
                ahead.append((index, _Done(_scan(path, index, record, chunk_pairs, targets))))
            if len(ahead) > AHEAD:
                index, job = ahead.popleft()
                yield index, job.result()
        while ahead:
            index, job = ahead.popleft()
            yield index, job.result()


class _Done(NamedTuple):
    """A chunk done on the caller's thread, answering as a pool's job does."""

    value: dict

    def result(self):
        return self.value


def _scan(path, index, record, pairs, targets):
    """{channel id: (first, last, differing)} of the chunk ``record`` for the ``targets``
    ({channel id: (its _Columns, its first row in this chunk)}), after checking the
    chunk and writing their rows."""
    records = chunk_records(path, index, record)
    closed = [c for c, (column, _) in targets.items() if column.destination is None]
    if closed:  # the channels' first chunk: it sizes their rows
        found = scan.scan(path, index, records, pairs, {})
        for c in closed:
            size = found[c].length - (PAYLOAD_START - RECORD_HEAD)
            if found[c].length < 0 or size < 0:  # sizes differ, or too short for a Message
                raise NotIndexed()
            targets[c][0].open(_payload(records, pairs[c], 0, size))
    found = scan.scan(path, index, records, pairs,
                      {c: (column.destination, row) for c, (column, row) in targets.items()})
    ends = {}
    for c, (column, _) in targets.items():
        first, last = ((pairs[c][k, 0], _payload(records, pairs[c], k, column.destination.size))
                       for k in (found[c].first, found[c].last))
        ends[c] = (first, last, found[c].differing)
    return ends


def _payload(records, pairs, k, size):
    """The whole payload (bytes) of message ``k`` of a channel's index ``pairs``."""
    return records[int(pairs[k, 1]) + PAYLOAD_START:][:size].tobytes()


#: A MessageIndex record's head: opcode, record length, channel, the pairs' byte length.
_INDEX_HEAD = struct.Struct("<BQHI")


def _index_blocks(path, indexes, size):
    """A buffer for each chunk's message indexes (``message_index_length`` bytes), all
    in one array: they are kept to the end, and one allocation is one set of pages.
    They lie apart in the file, so all of them fit in its ``size`` bytes."""
    total = sum(index.message_index_length for index in indexes)
    if total > size:
        raise TraceError(f"{path}: its chunk indexes give {total} bytes of message indexes, "
                         f"more than the file's {size}; `cosim trace recover {path} "
                         f"recovered.mcap` rebuilds the indexes.")
    lengths = np.array([index.message_index_length for index in indexes], dtype=np.int64)
    whole = memoryview(np.empty(int(lengths.sum()), np.uint8)).cast("B")
    starts = np.concatenate([[0], np.cumsum(lengths)])
    return [whole[int(a):int(b)] for a, b in zip(starts[:-1], starts[1:])]


def _message_indexes(path, f, index, block):
    """{channel id: (n, 2) uint64 pairs (log time [ns], offset [bytes])} of a chunk's
    message indexes, read in one piece from after the chunk, where they lie, into the
    writable ``block`` of ``message_index_length`` bytes (``_index_blocks``)."""
    offsets = index.message_index_offsets
    if not offsets:
        return {}
    first = min(offsets.values())
    f.seek(first)
    block = block[:f.readinto(block)]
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
    return np.frombuffer(data, dtype="<u8").reshape(-1, 2)

