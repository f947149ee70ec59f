"""The per-message work on one decompressed chunk: checking it against its message
indexes, and gathering the kept bytes of each message into rows.

Two implementations give the same answers (the tests hold them to it): the C library
``native/scan.c``, which ``pip install .`` builds into this package and which runs
with the GIL let go (so the reader's worker threads scan chunks side by side), and
numpy, used where the library is not built (a run from the source tree).  The
environment variable ``LINKAGE_COSIM_TRACES_LIB`` names a library to use instead,
e.g. one built by hand::

    cc -O2 -shared -fPIC traces/native/scan.c -o /tmp/traces_native.so
    export LINKAGE_COSIM_TRACES_LIB=/tmp/traces_native.so
"""
import ctypes
import sys
from typing import NamedTuple

import numpy as np
from mcap.opcode import Opcode

from traces import libraries
from traces._integrity import at_offsets, check_message_index, even_step, index_mismatch

LIBRARY_ENV = "LINKAGE_COSIM_TRACES_LIB"
#: Bytes of a record before its body: opcode, length (which counts the body).
RECORD_HEAD = 1 + 8
#: Bytes of a Message record before its payload: the record's head, channel,
#: sequence, log and publish time.
PAYLOAD_START = RECORD_HEAD + 2 + 4 + 8 + 8


class NotIndexed(Exception):
    """The chunks hold more than messages of one size per channel, each in a message
    index; read them message by message."""


class Destination:
    """Where one channel's messages go, in every chunk: the ``keep`` bytes of each
    payload into a row of ``rows`` (count, K) uint8, its log time into ``times``
    (count,) int64 [ns].  The ``fixed`` bytes of each payload (rising positions) are
    compared with ``template``'s, one of the payloads: ``Scanned.differing`` counts
    the messages that do not repeat them."""

    def __init__(self, template, keep, fixed, count):
        self.template, self.size = bytes(template), len(template)
        keep, self.fixed = (self._positions(p) for p in (keep, fixed))
        self.kept_runs, self.fixed_runs = runs(keep), runs(self.fixed)
        self.rows = np.empty((count, len(keep)), np.uint8)
        self.times = np.empty(count, np.int64)
        self._native = self._keep_alive = None  # scan.c's Gather, and what it points at

    def _positions(self, positions):
        """The byte positions as an array, checked: the C walk reads the payloads there."""
        positions = np.asarray(positions, dtype=np.int64)
        if positions.size and (positions.min() < 0 or positions.max() >= self.size
                               or np.any(np.diff(positions) <= 0)):
            raise ValueError(f"bytes {positions.tolist()} of a {self.size}-byte payload were "
                             f"chosen to gather or compare: they must rise within it")
        return positions

    def native(self):
        """A pointer to this destination as scan.c's ``Gather``."""
        if self._native is None:
            start = int(self.fixed[0]) if self.fixed.size else 0
            span = int(self.fixed[-1]) + 1 - start if self.fixed.size else 0
            mask = np.zeros(span, np.uint8)
            mask[self.fixed - start] = 0xFF
            kept = (_Run * len(self.kept_runs))(*self.kept_runs)
            self._keep_alive = (kept, self.template[start:start + span], mask.tobytes())
            self._native = ctypes.pointer(_Gather(
                self.size, kept, len(self.kept_runs), self.rows.ctypes.data, self.rows.shape[1],
                self.times.ctypes.data, start, span, *self._keep_alive[1:]))
        return self._native


class Scanned(NamedTuple):
    """What ``scan`` found of one channel's messages in a chunk."""

    length: int     # [bytes] their common record length, or -1 where they differ
    first: int      # the entry of the index with the earliest log time (the first such)
    last: int       # and the entry with the latest (the last such)
    differing: int  # messages gathered whose fixed bytes differ from the template's


def scan(path, index, records, pairs, into):
    """{channel id: Scanned} of a chunk's ``records`` (uint8 array), after checking every
    entry of its message indexes ``pairs`` ({channel id: (n, 2) uint64 (log time [ns],
    offset [bytes])}) and that the messages tile the chunk; the messages of the
    channels in ``into`` ({channel id: (Destination, the row of the chunk's first
    message)}) are gathered.

    Raises TraceError where an index does not match the records (``index`` is the
    chunk's index, named in the message), NotIndexed where the messages do not tile
    the chunk or a gathered message's payload is not the destination's size.
    """
    records = np.ascontiguousarray(records, dtype=np.uint8)  # as the C walk reads them
    pairs = {c: np.ascontiguousarray(p, dtype="<u8").reshape(-1, 2) for c, p in pairs.items()}
    for c, (destination, row) in into.items():
        if not 0 <= row <= len(destination.rows) - len(pairs.get(c, ())):
            raise ValueError(f"rows {row} on for the {len(pairs.get(c, ()))} messages of "
                             f"channel {c}: the destination has {len(destination.rows)}")
    return (_scan_native if NATIVE is not None else _scan_numpy)(path, index, records, pairs,
                                                                 into)


class _Run(ctypes.Structure):
    """``Run`` of scan.c: (column in a row, first byte in the payload, length)."""

    _fields_ = [("column", ctypes.c_int64), ("first", ctypes.c_int64), ("length", ctypes.c_int64)]


class _Gather(ctypes.Structure):
    """``Gather`` of scan.c: a Destination."""

    _fields_ = [("size", ctypes.c_int64), ("runs", ctypes.POINTER(_Run)),
                ("run_count", ctypes.c_int64), ("rows", ctypes.c_void_p),
                ("width", ctypes.c_int64), ("times", ctypes.c_void_p),
                ("fixed_start", ctypes.c_int64), ("fixed_span", ctypes.c_int64),
                ("template", ctypes.c_char_p), ("mask", ctypes.c_char_p)]


class _Index(ctypes.Structure):
    """``Index`` of scan.c: one channel's message index in a chunk."""

    _fields_ = [("pairs", ctypes.c_void_p), ("n", ctypes.c_int64), ("channel", ctypes.c_int64),
                ("gather", ctypes.POINTER(_Gather)), ("row", ctypes.c_int64),
                ("length", ctypes.c_int64), ("first", ctypes.c_int64), ("last", ctypes.c_int64),
                ("differing", ctypes.c_int64)]


#: scan_chunk's answers, as scan.c numbers them.
_OK, _INDEX_MISMATCH, _NOT_TILED, _OTHER_SIZE, _NO_MEMORY = range(5)


def _load():
    """The scan library (``ctypes.CDLL``), or None where it is not built."""
    path = libraries.find(LIBRARY_ENV, __file__, "traces_native")
    if path is None or sys.byteorder != "little":  # scan.c reads MCAP's little endian natively
        return None
    lib = ctypes.CDLL(str(path))
    sizes = (ctypes.c_int64 * 3)()
    lib.scan_sizes(sizes)
    if list(sizes) != [ctypes.sizeof(s) for s in (_Run, _Gather, _Index)]:
        raise RuntimeError(f"{path}: its Run, Gather and Index have {list(sizes)} bytes, this "
                           f"module's {[ctypes.sizeof(s) for s in (_Run, _Gather, _Index)]}; "
                           f"rebuild the library (pip install .).")
    lib.scan_chunk.argtypes = [ctypes.c_void_p, ctypes.c_uint64, ctypes.POINTER(_Index),
                               ctypes.c_int64, ctypes.POINTER(ctypes.c_int64)]
    lib.scan_chunk.restype = ctypes.c_int
    return lib


#: The C library, or None: then numpy does the work (tests set it to None to compare).
NATIVE = _load()


def runs(keep):
    """(column, first byte, length) of each run of consecutive byte positions in ``keep``."""
    if not len(keep):
        return []
    breaks = np.flatnonzero(np.diff(keep) != 1) + 1
    starts = np.concatenate([[0], breaks])
    lengths = np.diff(np.concatenate([starts, [len(keep)]]))
    return [(int(a), int(keep[a]), int(n)) for a, n in zip(starts, lengths)]


def _scan_native(path, index, records, pairs, into):
    channels = list(pairs)
    table = (_Index * len(channels))(*[
        (pairs[c].ctypes.data, len(pairs[c]), c) + ((into[c][0].native(), into[c][1])
                                                    if c in into else (None, 0))
        for c in channels])
    bad = ctypes.c_int64(0)
    status = NATIVE.scan_chunk(records.ctypes.data, records.size, table, len(channels),
                               ctypes.byref(bad))
    if status == _INDEX_MISMATCH:
        raise index_mismatch(path, index, channels[bad.value])
    if status in (_NOT_TILED, _OTHER_SIZE):
        raise NotIndexed()
    if status != _OK:
        raise MemoryError(f"{path}: no memory to check the chunk at byte "
                          f"{index.chunk_start_offset}")
    return {c: Scanned(e.length, e.first, e.last, e.differing) for c, e in zip(channels, table)}


def _scan_numpy(path, index, records, pairs, into):
    lengths, found = _check_numpy(path, index, records, pairs), {}
    for c, p in pairs.items():
        log_time, differing = p[:, 0], 0
        if c in into and len(p):
            destination, row = into[c]
            if lengths[c] != destination.size + PAYLOAD_START - RECORD_HEAD:
                raise NotIndexed()
            differing = _gather_numpy(records, p, destination, row)
        first, last = ((int(np.argmin(log_time)), len(p) - 1 - int(np.argmax(log_time[::-1])))
                       if len(p) else (0, 0))
        found[c] = Scanned(lengths[c], first, last, differing)
    return found


def _gather_numpy(records, pairs, destination, row):
    """The number of the messages whose fixed bytes differ, after writing their kept
    bytes and log times into ``destination`` from ``row`` on."""
    rows, template = destination.rows[row:row + len(pairs)], destination.template
    starts, step = pairs[:, 1].astype(np.int64) + PAYLOAD_START, even_step(pairs[:, 1])
    for column, first, length in destination.kept_runs:  # a copy of a run per message
        rows[:, column:column + length].view((np.void, length))[:, 0] = \
            at_offsets(records, starts + first, length, step)
    destination.times[row:row + len(pairs)] = pairs[:, 0]
    differ = np.zeros(len(pairs), bool)
    for _, first, length in destination.fixed_runs:
        got = np.ascontiguousarray(at_offsets(records, starts + first, length, step))
        differ |= np.any(got.view(np.uint8).reshape(-1, length)
                         != np.frombuffer(template, np.uint8, length, first), axis=1)
    return int(np.count_nonzero(differ))


def _check_numpy(path, index, records, pairs):
    lengths, starts, ends = {}, [], []
    for c, p in pairs.items():
        offsets = p[:, 1].astype(np.int64)
        length = check_message_index(path, index, c, records, p[:, 0], offsets,
                                     even_step(offsets))["length"]
        same = not length.size or np.all(length == length[0])
        # read as C's int64 reads it: a length field past 2**63 is negative there too
        lengths[c] = -1 if not same else int(length[0].astype(np.int64)) if length.size else 0
        starts.append(offsets)
        # a length past the chunk's end ends the message past it (untiled), as in C
        ends.append(offsets + RECORD_HEAD + np.minimum(length, records.size).astype(np.int64))
    _check_tiled(records, starts, ends)
    return lengths


def _check_tiled(records, starts, ends):
    """The indexed messages and other records (schemas and channels, which other writers
    put in chunks) must tile the chunk: a message no index lists is only seen by a
    record-by-record read."""
    # sorted apart: where no two messages overlap, both orders agree, and an overlap
    # shows as an end past the next start
    start = np.sort(np.concatenate(starts)) if starts else np.zeros(0, np.int64)
    end = np.sort(np.concatenate(ends)) if ends else np.zeros(0, np.int64)
    gap_start, gap_end = np.concatenate([[0], end]), np.concatenate([start, [records.size]])
    if np.any(gap_end < gap_start):  # overlapping messages, or one past the chunk's end
        raise NotIndexed()
    for i in np.flatnonzero(gap_end > gap_start):  # messages are mostly back to back
        if not _other_records(records, int(gap_start[i]), int(gap_end[i])):
            raise NotIndexed()


def _other_records(records, position, stop):
    """Whether bytes position..stop of a chunk are whole records, none a Message."""
    while position < stop:
        if position + RECORD_HEAD > stop or records[position] == Opcode.MESSAGE:
            return False
        length = int(records[position + 1:position + RECORD_HEAD].copy().view("<u8")[0])
        position += RECORD_HEAD + length
    return position == stop

