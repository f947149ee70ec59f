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
import os
import sys
from pathlib import Path

import numpy as np
from mcap.opcode import Opcode

from .integrity import at_offsets, check_message_index, even_step, index_mismatch

LIBRARY_ENV = "LINKAGE_COSIM_TRACES_LIB"
#: Bytes of a Message record before its payload: opcode, length, channel, sequence,
#: log and publish time.
PAYLOAD_START = 1 + 8 + 2 + 4 + 8 + 8


class NotIndexed(Exception):
    """The chunks hold more than messages of one size per channel, each in a message
    index; read them message by message."""


class _Index(ctypes.Structure):
    """``Index`` of scan.c: one channel's message index in a chunk."""

    _fields_ = [("pairs", ctypes.c_void_p), ("n", ctypes.c_int64), ("channel", ctypes.c_int64),
                ("length", ctypes.c_int64)]


class _Run(ctypes.Structure):
    """``Run`` of scan.c: (column in a row, first byte in the payload, length)."""

    _fields_ = [("column", ctypes.c_int64), ("first", ctypes.c_int64), ("length", ctypes.c_int64)]


#: scan_check's answers, as scan.c numbers them.
_OK, _INDEX_MISMATCH, _NOT_TILED, _NO_MEMORY = range(4)


def _load():
    """The scan library (``ctypes.CDLL``), or None where it is not built."""
    here = Path(__file__).resolve().parent
    path = os.environ.get(LIBRARY_ENV) or next(
        (p for p in (here / f"traces_native{s}" for s in (".so", ".dylib", ".dll")) if p.is_file()),
        None)
    if path is None or sys.byteorder != "little":  # scan.c reads MCAP's little endian natively
        return None
    lib = ctypes.CDLL(str(path))
    lib.scan_check.argtypes = [ctypes.c_void_p, ctypes.c_uint64, ctypes.POINTER(_Index),
                               ctypes.c_int64, ctypes.POINTER(ctypes.c_int64)]
    lib.scan_check.restype = ctypes.c_int
    lib.scan_gather.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64,
                                ctypes.POINTER(_Run), ctypes.c_int64, ctypes.c_void_p,
                                ctypes.c_int64, ctypes.c_void_p, ctypes.POINTER(_Run),
                                ctypes.c_int64, ctypes.c_char_p]
    lib.scan_gather.restype = ctypes.c_int64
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


def check(path, index, records, pairs):
    """{channel id: the common record length [bytes] of its messages, or -1 where they
    differ} of a chunk's ``records`` (uint8 array), after checking every entry of its
    message indexes ``pairs`` ({channel id: (n, 2) uint64 (log time [ns], offset)})
    and that the messages tile the chunk.

    Raises TraceError where an index does not match the records (``index`` is the
    chunk's index, named in the message), NotIndexed where the messages do not tile
    the chunk.
    """
    return (_check_native if NATIVE is not None else _check_numpy)(path, index, records, pairs)


def gather(records, pairs, kept_runs, rows, times, fixed_runs=(), template=b""):
    """Row i of ``rows`` (n, K) uint8 gets the ``kept_runs`` of message i's payload
    (``runs``, each inside the payloads), and ``times`` (n,) int64 its log time [ns];
    ``pairs`` (n, 2) uint64 is the channel's message index, already ``check``-ed.

    Returns the number of messages whose ``fixed_runs`` (column: where the run starts
    in ``template``) do not repeat ``template``'s bytes.
    """
    if NATIVE is not None:
        kept, fixed = (_Run * len(kept_runs))(*kept_runs), (_Run * len(fixed_runs))(*fixed_runs)
        return NATIVE.scan_gather(records.ctypes.data, pairs.ctypes.data, len(pairs), kept,
                                  len(kept_runs), rows.ctypes.data, rows.shape[1],
                                  times.ctypes.data, fixed, len(fixed_runs), template)
    starts, step = pairs[:, 1].astype(np.int64) + PAYLOAD_START, even_step(pairs[:, 1])
    for column, first, length in kept_runs:  # one copy of a run of bytes per message
        rows[:, column:column + length].view((np.void, length))[:, 0] = \
            at_offsets(records, starts + first, length, step)
    times[:] = pairs[:, 0]
    differ = np.zeros(len(pairs), bool)
    for column, first, length in fixed_runs:
        got = np.ascontiguousarray(at_offsets(records, starts + first, length, step))
        differ |= np.any(got.view(np.uint8).reshape(-1, length)
                         != np.frombuffer(template, np.uint8, length, column), axis=1)
    return int(np.count_nonzero(differ))


def _check_native(path, index, records, pairs):
    channels = list(pairs)
    table = (_Index * len(channels))(*[(pairs[c].ctypes.data, len(pairs[c]), c, 0)
                                       for c in channels])
    bad = ctypes.c_int64(0)
    status = NATIVE.scan_check(records.ctypes.data, records.size, table, len(channels),
                               ctypes.byref(bad))
    if status == _INDEX_MISMATCH:
        raise index_mismatch(path, index, channels[bad.value])
    if status == _NOT_TILED:
        raise NotIndexed()
    if status != _OK:
        raise MemoryError(f"{path}: no memory to check the chunk at byte "
                          f"{index.chunk_start_offset}")
    return {c: entry.length for c, entry in zip(channels, table)}


def _check_numpy(path, index, records, pairs):
    lengths, starts, ends = {}, [], []
    for c, p in pairs.items():
        offsets = p[:, 1].astype(np.int64)
        length = check_message_index(path, index, c, records, p[:, 0], offsets,
                                     even_step(offsets))["length"]
        lengths[c] = int(length[0].astype(np.int64)) if length.size and \
            np.all(length == length[0]) else (0 if not length.size else -1)
        starts.append(offsets)
        # a length past the chunk's end ends the message past it (untiled), as in C
        ends.append(offsets + 9 + np.minimum(length, records.size).astype(np.int64))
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
        if position + 9 > stop or records[position] == Opcode.MESSAGE:
            return False
        length = int(records[position + 1:position + 9].copy().view("<u8")[0])
        position += 9 + length
    return position == stop

