"""Whole columns of ROS 2 CDR messages at once, for channels whose messages share one layout.

A rig's bag holds millions of small messages (``sensor_msgs/msg/JointState`` at 10
kHz).  Decoding them one by one in Python costs ~100 us each; but when every message
of a channel has the same size and the same counts and string lengths (the same
joint names, the same frame id), every numeric field sits at the same byte offset,
and numpy can read it for all messages at once.

``Layout.of(schema_text, payload)`` walks one payload along its ros2msg schema
(plain CDR, either byte order, alignment relative to the 4-byte encapsulation
header): the offset and type of every numeric leaf and of every string's text (its
bytes, of the length this layout fixes), named by its path (``position[0]``,
``header.stamp.sec``, ``header.frame_id``), and the bytes that fix the layout (sequence
counts, string lengths).  The reader checks that every payload has those bytes
while it gathers the leaves' bytes; ``columns`` reads the leaves from them.  The
caller compares a few messages with the official decoder.
"""
import re
from dataclasses import dataclass

import numpy as np

_PRIMITIVES = {"bool": "u1", "byte": "u1", "char": "u1", "octet": "u1", "int8": "i1",
               "uint8": "u1", "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4",
               "int64": "i8", "uint64": "u8", "float32": "f4", "float64": "f8"}
#: Encapsulation kinds of plain CDR: 0x0000 big endian, 0x0001 little endian.
_BYTE_ORDER = {0: ">", 1: "<"}
_FIELD = re.compile(r"^([\w/]+)(\[(<=)?(\d*)\])?$")


class LayoutError(ValueError):
    """The messages do not share a layout this module reads (then decode one by one)."""


def _definitions(text):
    """{type name: [(type, array, name)]} of a ros2msg schema with its MSG: sections; the
    first section under the key ""."""
    types, current = {}, ""
    types[current] = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        if not line or line.startswith("==="):
            continue
        if line.startswith("MSG:"):
            current = _canonical(line[4:].strip())
            types[current] = []
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue  # a constant, not a field
        match = _FIELD.match(parts[0])
        if not match:
            raise LayoutError(f"field {line!r}: a type this module does not read")
        kind, array, bounded, size = match.groups()
        types[current].append((kind, None if array is None else
                               ("sequence" if bounded or not size else int(size)), parts[1]))
    return types


def _canonical(name):
    return name.replace("/msg/", "/")


@dataclass
class Layout:
    """Byte offsets (from the payload's start) of a channel's numeric leaves."""

    order: str
    leaves: dict      # path -> (offset, numpy type)
    fixed: list       # (offset, bytes) that every payload must repeat

    @classmethod
    def of(cls, schema_text, package, payload):
        kind = int.from_bytes(payload[:2], "big")
        if kind not in _BYTE_ORDER:
            raise LayoutError(f"CDR encapsulation {kind:#06x}")
        layout = cls(_BYTE_ORDER[kind], {}, [(0, bytes(payload[:2]))])
        types = _definitions(schema_text)
        _Walker(layout, types, package, bytes(payload)).message("", "", 4)
        return layout

    def narrowed(self, paths, fill=0):
        """(byte positions to gather (K,), the byte positions that fix the layout (F,),
        the Layout of payloads cut to the K bytes): the leaves ``paths``, with gaps of
        at most ``fill`` bytes between them kept too (fewer, longer runs to copy).  The
        reader checks the F bytes in every payload as it gathers (``traces._chunks``)."""
        spans = [(self.leaves[p][0], np.dtype(self.leaves[p][1]).itemsize) for p in paths]
        positions = _spanned(spans)
        empty = {p for p, (_, kind) in self.leaves.items() if kind == "S0"}
        gaps = np.flatnonzero((np.diff(positions) > 1) & (np.diff(positions) <= fill + 1))
        positions = np.union1d(positions, np.concatenate(
            [np.arange(positions[i] + 1, positions[i + 1]) for i in gaps] or [[]]).astype(int))
        at = {int(p): i for i, p in enumerate(positions)}  # kept in payload order
        fixed = _spanned([(offset, len(expected)) for offset, expected in self.fixed])
        return positions, fixed, Layout(self.order, {
            p: (0 if p in empty else at[self.leaves[p][0]], self.leaves[p][1]) for p in paths}, [])

    def columns(self, payloads):
        """{path: values (N,)} of (N, L) uint8 payloads of this layout, whose fixed bytes
        the caller has checked."""
        payloads = np.ascontiguousarray(payloads)
        rows, width = payloads.shape
        # each numeric leaf is a strided view into the payloads: no copy per field
        return {path: _text(payloads, offset, kind) if kind.startswith("S") else
                np.ndarray((rows,), self.order + kind, payloads, offset, (width,))
                for path, (offset, kind) in self.leaves.items()}


def _text(payloads, offset, kind):
    """A string leaf's column (str, UTF-8 decoded) from its fixed-length bytes."""
    rows, width = payloads.shape
    if kind == "S0":
        return np.full(rows, "", dtype="<U1")
    return np.char.decode(np.ndarray((rows,), kind, payloads, offset, (width,)), "utf-8",
                          "replace")


def _spanned(spans):
    """The byte positions (rising, int) of (offset, length) spans."""
    return np.unique(np.concatenate([np.arange(o, o + n) for o, n in spans] or [[]])).astype(int)


class _Walker:
    """Walks one payload along the schema, filling a Layout."""

    def __init__(self, layout, types, package, payload):
        self.layout, self.types, self.package, self.payload = layout, types, package, payload

    def _align(self, pos, size):
        rel = pos - 4  # CDR aligns relative to the end of the encapsulation header
        return pos + (-rel) % size

    def _count(self, pos):
        pos = self._align(pos, 4)
        if pos + 4 > len(self.payload):
            raise LayoutError("the payload ends inside a count")
        raw = self.payload[pos:pos + 4]
        self.layout.fixed.append((pos, raw))
        return int.from_bytes(raw, "big" if self.layout.order == ">" else "little"), pos + 4

    def _resolve(self, kind, within):
        for name in (_canonical(kind), f"{within.split('/')[0]}/{kind}" if within else "",
                     f"{self.package}/{kind}"):
            if name and name in self.types:
                return name
        raise LayoutError(f"type {kind} is not defined in the schema")

    def message(self, kind, prefix, pos):
        for field_kind, array, name in self.types[kind]:
            path = f"{prefix}.{name}" if prefix else name
            if array is None:
                pos = self.value(field_kind, kind, path, pos)
                continue
            count = array
            if array == "sequence":
                count, pos = self._count(pos)
            for i in range(count):
                pos = self.value(field_kind, kind, f"{path}[{i}]", pos)
        return pos

    def value(self, kind, within, path, pos):
        if kind in _PRIMITIVES:
            size = np.dtype(_PRIMITIVES[kind]).itemsize
            pos = self._align(pos, size)
            if pos + size > len(self.payload):
                raise LayoutError("the payload ends inside a field")
            self.layout.leaves[path] = (pos, _PRIMITIVES[kind])
            return pos + size
        if kind == "string":  # its length is fixed by the layout, its text is a leaf
            length, pos = self._count(pos)
            if length < 1 or pos + length > len(self.payload):
                raise LayoutError("a string without its terminating NUL")
            self.layout.leaves[path] = (pos, f"S{length - 1}")
            return pos + length
        if kind == "wstring":
            raise LayoutError("wstring fields")
        return self.message(self._resolve(kind, within), path, pos)
