"""Protobuf's wire format, for messages laid out from parts: the 3D scene's
(``traces.scene``), whose trail and commanded path change by a point per frame and
would cost the SDK's constructors about 20 us per frame to rebuild (19 us of them for
the paths' 240 Point3).

Field numbers come from the schema's own FileDescriptorSet (``FieldNumbers``), never
from a table here; constant parts are encoded once by the Foxglove SDK.  Scalars are
written even where they are zero (proto3 omits them): a decoder reads both the same.
"""
import struct

import numpy as np

WIRE_VARINT, WIRE_FIXED64, WIRE_LENGTH = 0, 1, 2


#: the varints of 0 .. 127: one byte each (most lengths and keys)
_SMALL = [bytes([n]) for n in range(0x80)]


def varint(n):
    """A non-negative integer as a protobuf varint."""
    if 0 <= n < 0x80:
        return _SMALL[n]
    if n < 0:
        raise ValueError(f"varint of {n}: only non-negative integers are written here.")
    out = bytearray()
    while n >= 0x80:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def key(field, wire):
    """A field's key (its number and wire type), made once per field by the caller."""
    return varint(field << 3 | wire)


def submessage(field_key, payload):
    """A length-delimited field (a sub-message's or a string's bytes), after its key."""
    return field_key + varint(len(payload)) + payload


_DOUBLE = struct.Struct("<d")


def double(field_key, value):
    return field_key + _DOUBLE.pack(value)


def integer(field_key, value):
    return field_key + varint(value)


class FieldNumbers:
    """The field numbers of a FileDescriptorSet's messages: ``numbers["SceneEntity",
    "lines"]`` (message names without their package); ``keys`` makes the keys of some."""

    def __init__(self, descriptor_set):
        from google.protobuf import descriptor_pb2  # protobuf: mcap-protobuf-support's
        files = descriptor_pb2.FileDescriptorSet.FromString(bytes(descriptor_set)).file
        self._numbers = {(message.name, f.name): f.number
                         for file in files for message in file.message_type
                         for f in message.field}

    def __getitem__(self, message_field):
        try:
            return self._numbers[message_field]
        except KeyError:
            raise KeyError(f"the schema has no field {'.'.join(message_field)}") from None

    def keys(self, wire, *message_fields):
        """The keys of ``message_fields`` ("Message.field" names) of one wire type, as a
        dict by those names."""
        return {name: key(self[tuple(name.split("."))], wire) for name in message_fields}


class PointRecords:
    """The last ``size`` points of a path as the bytes of a repeated ``Point3`` field,
    each a fixed 20-byte record (its key, length 18, then x and y as doubles), in one
    numpy buffer whose keys are set once: a frame's path is a slice of it, and adding a
    point writes its x and y.

    ``add`` appends a chunk's points and returns where they start; ``before(end)`` is
    the path a frame shows, the last ``size`` points before buffer position ``end``
    (positions hold until the next ``add``)."""

    DTYPE = np.dtype([("key", "u1"), ("length", "u1"), ("x_key", "u1"), ("x", "<f8"),
                      ("y_key", "u1"), ("y", "<f8")])

    def __init__(self, size, field, x_field, y_field):
        if max(field, x_field, y_field) > 15:
            raise ValueError(f"fields {field}, {x_field}, {y_field}: a one-byte key needs "
                             f"field numbers up to 15.")
        self.size = size
        self._keys = (field << 3 | WIRE_LENGTH, self.DTYPE.itemsize - 2,
                      x_field << 3 | WIRE_FIXED64, y_field << 3 | WIRE_FIXED64)
        self._buffer, self._end = self._blank(4 * size), 0

    def _blank(self, n):
        records = np.zeros(n, dtype=self.DTYPE)
        records["key"], records["length"], records["x_key"], records["y_key"] = self._keys
        return records

    def add(self, x, y):
        """Points x, y [m] (arrays of one length) after the last; returns the buffer
        position of the first of them."""
        n, kept = len(x), min(self._end, self.size)
        if self._end + n > len(self._buffer):  # the last size points to the front first
            if kept + n > len(self._buffer):
                self._buffer = np.concatenate([self._buffer, self._blank(kept + n)])
            self._buffer[:kept] = self._buffer[self._end - kept:self._end]
            self._end = kept
        first, self._end = self._end, self._end + n
        self._buffer["x"][first:self._end], self._buffer["y"][first:self._end] = x, y
        return first

    def before(self, end):
        """The field bytes of the last ``size`` points before buffer position ``end``."""
        return self._buffer[max(0, end - self.size):end].tobytes()
