"""Checking an MCAP file before trusting a byte of it.

Every CRC the file carries is verified, and a mismatch is a ``TraceError``
that names the file and the part of it that is wrong:

- the footer's summary CRC (schemas, channels, chunk and message indexes);
- the DataEnd record's data-section CRC, where the writer set one (non-zero);
- each chunk's CRC of its decompressed records, after checking that the
  chunk index points at a chunk record with the same time range;
- each message index entry, which must point at a Message record of its
  channel and log time inside the chunk (a flipped index byte would move a
  sample in time, and the MCAP CRCs do not cover the indexes' meaning).

MCAP layout: https://mcap.dev/spec.  A zero CRC means "not computed" there.
"""
import os
import struct

import lz4.frame
import numpy as np
import zstandard
from isal.isal_zlib import crc32
from mcap.opcode import Opcode

from traces.writer import MAGIC

#: Footer: opcode, length, summary start, summary offset start, summary CRC.
_FOOTER = struct.Struct("<BQQQI")
#: DataEnd: opcode, length, data section CRC.
_DATA_END = struct.Struct("<BQI")
#: A chunk's fixed head: opcode, length, start, end, uncompressed size and CRC, then the
#: compression's name length.
_CHUNK_HEAD = struct.Struct("<BQQQQII")


class TraceError(ValueError):
    """A trace file that cannot be read as asked; the message says what to do."""


def _recover_hint(path):
    return f"`cosim trace recover {path} recovered.mcap` keeps the intact chunks"


def existing(path):
    """``path`` as a Path, or TraceError when it is no file (missing, or a folder)."""
    from pathlib import Path
    path = Path(path)
    if path.is_dir():
        raise TraceError(f"{path} is a folder; give a trace file (.mcap).")
    if not path.is_file():
        raise TraceError(f"Trace file not found: {path}")
    return path


def open_mcap(path, f):
    """(summary start [bytes], reader, summary or None) of the MCAP file open as ``f``,
    checked first: TraceError if it does not start with the MCAP magic, is unfinished
    (no footer: a killed writer or a cut file), or its summary does not parse.  Every
    reader of an MCAP file starts here, so every command says the same of a bad file."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    size = os.fstat(f.fileno()).st_size
    f.seek(0)
    if f.read(len(MAGIC)) != MAGIC:
        raise TraceError(f"{path} is not an MCAP file (it does not start with the MCAP magic).")
    f.seek(max(0, size - len(MAGIC)))
    if f.read() != MAGIC:
        raise TraceError(f"{path} is unfinished (it does not end with the MCAP footer: the "
                         f"writer was killed or the file was cut). Run `cosim trace recover "
                         f"{path} recovered.mcap` to rebuild it from its complete chunks.")
    summary_start = check_footer(path, f, size)
    f.seek(0)
    try:
        reader = make_reader(f, validate_crcs=True)
        return summary_start, reader, reader.get_summary()
    except (McapError, ValueError, EOFError, KeyError, struct.error) as e:
        raise TraceError(f"{path} is not a readable MCAP file ({e}).") from None


def check_footer(path, f, size):
    """The summary start [bytes] of a finished file, after checking the summary CRC."""
    if size < len(MAGIC) * 2 + _FOOTER.size:
        raise TraceError(f"{path} is too short ({size} bytes) to be a finished MCAP file.")
    f.seek(size - len(MAGIC) - _FOOTER.size)
    opcode, length, summary_start, offset_start, crc = _FOOTER.unpack(f.read(_FOOTER.size))
    # 0 is "none" for both offsets: a file may have a summary without summary offsets
    if opcode != Opcode.FOOTER or length != 20 or summary_start > size or (
            offset_start and not summary_start <= offset_start <= size):
        raise TraceError(f"{path}: the footer is damaged (opcode {opcode:#x}, summary at "
                         f"{summary_start}); {_recover_hint(path)}.")
    if summary_start and crc:
        f.seek(summary_start)
        covered = f.read(size - len(MAGIC) - 4 - summary_start)  # up to the CRC field itself
        if crc32(covered) != crc:
            raise TraceError(f"{path}: the summary section (bytes {summary_start} to "
                             f"{size - len(MAGIC)}) fails its CRC: its indexes cannot be "
                             f"trusted; {_recover_hint(path)}.")
    return summary_start


def check_data_section(path, f, summary_start):
    """Verify the data section's CRC when the DataEnd record before the summary has one."""
    if summary_start < len(MAGIC) + _DATA_END.size:
        return
    f.seek(summary_start - _DATA_END.size)
    opcode, length, crc = _DATA_END.unpack(f.read(_DATA_END.size))
    if opcode != Opcode.DATA_END or length != 4 or crc == 0:
        return  # no DataEnd just before the summary, or no CRC written
    f.seek(0)
    end, value = summary_start - _DATA_END.size, 0
    while f.tell() < end:
        value = crc32(f.read(min(1 << 24, end - f.tell())), value)
    if value != crc:
        raise TraceError(f"{path}: the data section (bytes 0 to {end}) fails its CRC; a "
                         f"chunk CRC may still hold, so {_recover_hint(path)}.")


def read_chunk(path, f, index, into=None):
    """The whole Chunk record ``index`` points at, its head checked against the index:
    bytes, or a memoryview of ``into`` (a writable buffer of at least its length) when
    given.  A reader reusing buffers saves the kernel a page fault per 4 KiB read."""
    f.seek(index.chunk_start_offset)
    if into is None:
        record = f.read(index.chunk_length)
    else:
        into = memoryview(into).cast("B")[:index.chunk_length]
        record = into[:f.readinto(into)]
    if len(record) < _CHUNK_HEAD.size:
        raise TraceError(f"{path}: the {_where(index)} lies past the end of the file.")
    opcode, length, start, end, size = _CHUNK_HEAD.unpack_from(record)[:5]
    if (opcode, start, end) != (Opcode.CHUNK, index.message_start_time, index.message_end_time) or \
            length != index.chunk_length - 9 or size != index.uncompressed_size:
        raise TraceError(f"{path}: the {_where(index)} does not match its chunk index (opcode "
                         f"{opcode:#x}, t = {start} to {end} ns); {_recover_hint(path)}.")
    return record


def chunk_records(path, index, record):
    """The decompressed records (uint8 array) of the Chunk ``record`` from ``read_chunk``,
    CRC-checked.  Thread-safe: the decompression and the CRC release the GIL."""
    try:
        return np.frombuffer(unpack_chunk(record), dtype=np.uint8)
    except (TraceError, struct.error) as e:
        raise TraceError(f"{path}: the {_where(index)}: {e}; {_recover_hint(path)}.") from None


def _where(index):
    return (f"chunk at byte {index.chunk_start_offset} (t = {index.message_start_time * 1e-9:.6g}"
            f" to {index.message_end_time * 1e-9:.6g} s)")


def unpack_chunk(record):
    """The records (bytes) of a whole Chunk record, decompressed and CRC-checked; a
    TraceError says what is wrong (the reader and ``recover`` both use this)."""
    _, _, _, _, size, crc, name_length = _CHUNK_HEAD.unpack_from(record)
    at = _CHUNK_HEAD.size
    compression = bytes(record[at:at + name_length]).decode("utf-8", "replace")
    (stored,) = struct.unpack_from("<Q", record, at + name_length)
    records = decompress(compression, memoryview(record)[at + name_length + 8:][:stored], size)
    if len(records) != size or (crc and crc32(records) != crc):
        raise TraceError("its data fails its CRC (it is damaged)")
    return records


def decompress(compression, data, size):
    """Chunk records by MCAP's compressions ("", "lz4", "zstd"), with their official decoders."""
    try:
        if compression == "zstd":
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if compression == "lz4":
            return lz4.frame.decompress(data)
    except (zstandard.ZstdError, RuntimeError, ValueError) as e:
        raise TraceError(f"{compression} data does not decompress ({e})") from None
    if compression == "":
        return data
    raise TraceError(f"compression {compression!r} is not one MCAP defines ('', 'lz4', 'zstd')")


def even_step(offsets):
    """[bytes] the spacing of evenly spaced, rising ``offsets`` (a channel alone in its
    chunks, or channels interleaved at one rate, are), or 0."""
    if offsets.size < 2 or offsets[1] <= offsets[0]:
        return 0
    # in Python ints: a damaged offset may be huge, and numpy's differences wrap around
    # 2**64 (offsets k * 2**62 apart look evenly spaced to them, yet the last is the
    # first); with the first-to-last distance exact, no step wrapped
    step = int(offsets[1]) - int(offsets[0])
    exact = int(offsets[-1]) - int(offsets[0]) == step * (offsets.size - 1)
    return step if exact and np.all(np.diff(offsets) == step) else 0


def at_offsets(records, offsets, width, step):
    """(N,) items of ``width`` bytes (numpy void), item i ``records[offsets[i]:][:width]``.

    With ``step = even_step(offsets)`` non-zero, a strided view (no copy); else a copy
    gathered through a windowed view, with no index per byte.  An item outside
    ``records`` raises ValueError or IndexError.
    """
    item = np.dtype((np.void, width))
    if step:  # bounded here: numpy's own check of a view's extent can overflow
        if int(offsets[0]) < 0 or int(offsets[-1]) > records.size - width:
            raise ValueError(f"items at bytes {int(offsets[0])} to {int(offsets[-1])} lie "
                             f"outside the {records.size} bytes")
        return np.ndarray(offsets.shape, item, records, int(offsets[0]), (step,))
    # row i of this view is records[i:i + width] (numpy's sliding_window_view gives the
    # same view at 30 times the cost of a call, which counts once per channel and chunk)
    windows = np.ndarray((max(records.size - width + 1, 0),), item, records, 0, (1,))
    return windows[offsets]


#: The head of a Message record, packed: opcode, record length, channel, sequence, log time.
MESSAGE_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                         ("sequence", "<u4"), ("log_time", "<u8")])


def check_message_index(path, index, channel_id, records, log_time, offsets, step):
    """Each (log_time, offset) of a channel's message index must land on a Message record
    of that channel and time, wholly inside ``records``; ``step`` is
    ``even_step(offsets)``.

    Returns
    -------
    ndarray (N,) of MESSAGE_HEAD
        The records' heads, for the caller.
    """
    ends = offsets[[0, -1]] if step else offsets  # evenly spaced: the first and last bound all
    # compared without adding to the offsets, which may be near 2**63 and wrap
    ok = bool(np.all((ends >= 0) & (ends <= records.size - MESSAGE_HEAD.itemsize)))
    head = np.zeros(0, MESSAGE_HEAD)
    if ok and offsets.size:
        head = at_offsets(records, offsets, MESSAGE_HEAD.itemsize, step).view(MESSAGE_HEAD)
        ok = bool(np.all(head["opcode"] == Opcode.MESSAGE) and np.all(head["channel"] == channel_id)
                  and np.array_equal(head["log_time"], log_time))
    if not ok:
        raise index_mismatch(path, index, channel_id)
    return head


def index_mismatch(path, index, channel_id):
    """The TraceError for a message index of ``channel_id`` that does not match its chunk."""
    return TraceError(f"{path}: the message index of channel {channel_id} for the chunk at "
                      f"byte {index.chunk_start_offset} (t = "
                      f"{index.message_start_time * 1e-9:.6g} s on) does not match the "
                      f"chunk's records; `cosim trace recover {path} recovered.mcap` "
                      f"rebuilds the indexes from the records.")
