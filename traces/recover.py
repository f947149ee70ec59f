"""Rebuilding a finished trace from a file cut short or damaged (a killed run, a
full disk, a flipped byte).

The file is walked record by record from the start.  Each chunk is checked
(``traces._integrity``: it must decompress to its size and match its CRC); a
chunk that fails is skipped and listed, and the walk goes on with the next
record.  Where a record's framing itself is damaged (a length pointing past the
file), the walk resumes at the next chunk that checks out, so every intact
chunk after the damage is kept.  Schemas, channels, metadata, attachments and the
messages of the intact chunks are parsed by the ``mcap`` library's stream reader and
written anew with its writer, which adds the summary and the indexes.  The
output is written beside the target and renamed into place only when complete.
"""
import contextlib
import io
import struct
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from traces.files import atomic_output, refuse_inputs
from traces._integrity import TraceError, unpack_chunk
from traces.writer import MAGIC

_RECORD_HEAD = struct.Struct("<BQ")
_OPCODES = set(Opcode)
#: Bytes read at a time when searching for the next intact chunk.
_SCAN = 1 << 20


def recover(source, target):
    """Write the recoverable part of ``source`` to ``target``.

    Returns
    -------
    dict
        ``messages`` and ``attachments`` recovered, ``end_time_s`` of the last
        message, ``stopped``, why
        reading stopped (``"end of file"`` for a whole file), and ``lost``, one line
        per skipped part (``"chunk at byte 1234 (t = 0.1 to 0.2 s): CRC fails"``).
    """
    source, target = Path(source), Path(target)
    if not source.is_file():
        raise TraceError(f"Trace file not found: {source}")
    refuse_inputs(target, [source], "recover's target")
    with open(source, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise TraceError(f"{source} is not an MCAP file (it does not start with the MCAP "
                             f"magic); there is nothing to recover.")
    with atomic_output(target) as tmp, open(source, "rb") as f, open(tmp, "wb") as out:
        rebuild = _Rebuild(out)
        stopped, lost = _walk(f, source.stat().st_size, rebuild)
        rebuild.writer.finish()
    return {"messages": rebuild.count, "attachments": rebuild.attachments,
            "end_time_s": rebuild.end * 1e-9, "stopped": stopped, "lost": lost}


class _Rebuild:
    """The new file: records parsed by the mcap library, added to its writer."""

    def __init__(self, out):
        self.writer = Writer(out, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2", library="linkage-cosim recover")
        self.schemas, self.channels, self.count, self.end = {}, {}, 0, 0
        self.attachments = 0

    def add(self, records):
        """Add the records in ``records`` (bytes of whole records, no magic)."""
        with contextlib.suppress(EndOfFile):  # the stream reader wants a footer at the end
            for record in StreamReader(io.BytesIO(records), skip_magic=True,
                                       validate_crcs=True).records:
                self._add(record)

    def _add(self, record):
        if isinstance(record, Schema) and record.id not in self.schemas:
            self.schemas[record.id] = self.writer.register_schema(
                record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.id not in self.channels:
            self.channels[record.id] = self.writer.register_channel(
                record.topic, record.message_encoding, self.schemas.get(record.schema_id, 0),
                dict(record.metadata))
        elif isinstance(record, Metadata):
            self.writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            self.writer.add_attachment(record.create_time, record.log_time, record.name,
                                       record.media_type, record.data)
            self.attachments += 1
        elif isinstance(record, Message) and record.channel_id in self.channels:
            self.writer.add_message(self.channels[record.channel_id], record.log_time,
                                    record.data, record.publish_time, record.sequence)
            # max: the string and scene chunks follow the rows' with earlier times
            self.count, self.end = self.count + 1, max(self.end, record.log_time)


def _walk(f, size, rebuild):
    """Add every intact record of the data section to ``rebuild``; (stopped, lost)."""
    position, lost = len(MAGIC), []
    while position < size:
        f.seek(position)
        head = f.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            return f"the file ends inside a record's head at byte {position}", lost
        opcode, length = _RECORD_HEAD.unpack(head)
        end = position + _RECORD_HEAD.size + length
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            return "end of file", lost
        if opcode not in _OPCODES or end > size:
            resume = _next_chunk(f, position + 1, size)
            where = f"bytes {position} to {resume if resume is not None else size}"
            if resume is None:
                return (f"a damaged or cut record at byte {position} (opcode {opcode:#x}, "
                        f"length {length}), no intact chunk after it"), lost + [where]
            lost.append(f"{where}: damaged record framing, skipped to the next intact chunk")
            position = resume
            continue
        body = f.read(length)
        problem = _add_record(rebuild, opcode, head + body)
        if problem:
            lost.append(f"{_describe(opcode, position, body)}: {problem}")
        position = end
    return "the file ends without a DataEnd record (cut short)", lost


def _add_record(rebuild, opcode, record):
    """Add one top-level record; what is wrong with it, or None."""
    try:
        if opcode == Opcode.CHUNK:
            rebuild.add(unpack_chunk(record))
        else:
            rebuild.add(record)
    except (TraceError, McapError, ValueError, EOFError, KeyError, struct.error) as e:
        return str(e) or type(e).__name__
    return None


def _describe(opcode, position, body):
    if opcode == Opcode.CHUNK and len(body) >= 16:
        start, end = struct.unpack_from("<QQ", body)
        return f"chunk at byte {position} (t = {start * 1e-9:.6g} to {end * 1e-9:.6g} s)"
    return f"record {opcode:#x} at byte {position}"


def _next_chunk(f, start, size):
    """The offset of the first chunk record at or after ``start`` that checks out, or None."""
    position = start
    while position < size:
        f.seek(position)
        block = f.read(_SCAN)
        at = block.find(bytes([Opcode.CHUNK]))
        while at >= 0:
            if _intact_chunk_at(f, position + at, size):
                return position + at
            at = block.find(bytes([Opcode.CHUNK]), at + 1)
        position += len(block)
    return None


def _intact_chunk_at(f, offset, size):
    f.seek(offset)
    head = f.read(_RECORD_HEAD.size)
    if len(head) < _RECORD_HEAD.size:
        return False
    opcode, length = _RECORD_HEAD.unpack(head)
    if opcode != Opcode.CHUNK or offset + _RECORD_HEAD.size + length > size or length < 40:
        return False
    record = head + f.read(length)
    try:
        unpack_chunk(record)
    except (TraceError, ValueError, struct.error):
        return False
    return struct.unpack_from("<I", record, _RECORD_HEAD.size + 24)[0] != 0  # a CRC to trust
