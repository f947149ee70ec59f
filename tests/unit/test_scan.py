"""traces._scan: the checks of a chunk against its message indexes and the gather of
the kept bytes, in one walk in C (native/scan.c) and in numpy (the ``implementation`` fixture of
conftest.py runs each test on both).  Each case is a chunk built here byte by byte,
so its answer is known."""
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from traces import _scan as scan
from traces._integrity import TraceError

INDEX = SimpleNamespace(chunk_start_offset=1234, message_start_time=0)


def _message(channel, log_time, payload):
    body = struct.pack("<HIQQ", channel, 7, log_time, log_time) + payload
    return struct.pack("<BQ", 0x05, len(body)) + body


def _other(opcode=0x03, body=b"\x01\x00schema"):
    return struct.pack("<BQ", opcode, len(body)) + body


def _chunk(records):
    """(records uint8 array, {channel: pairs (n, 2) uint64}) of records back to back;
    each message is (channel, log time, payload), anything else raw bytes."""
    data, pairs = b"", {}
    for r in records:
        if isinstance(r, tuple):
            pairs.setdefault(r[0], []).append((r[1], len(data)))
            r = _message(*r)
        data += r
    return (np.frombuffer(data, np.uint8),
            {c: np.array(p, dtype=np.uint64).reshape(-1, 2) for c, p in pairs.items()})


def _interleaved(n=50):
    """Two channels interleaved (6- and 40-byte payloads), a schema record first and a
    channel record between them, as other writers put them in chunks."""
    rng = np.random.default_rng(4)
    records = [_other()]
    for k in range(n):
        records.append((1, 10 * k, rng.bytes(6)))
        records.append((2, 10 * k + 5, rng.bytes(40)))
        if k == n // 2:
            records.append(_other(0x04, b"\x02\x00chan"))
    return _chunk(records)


def _lengths(records, pairs):
    """{channel: common record length} that scan finds, gathering nothing."""
    return {c: found.length for c, found in scan.scan("f.mcap", INDEX, records, pairs, {}).items()}


def test_a_well_formed_chunk_gives_each_channels_record_length(implementation):
    records, pairs = _interleaved()
    assert _lengths(records, pairs) == {1: 22 + 6, 2: 22 + 40}


def test_an_index_listed_out_of_order_is_still_checked_whole(implementation):
    records, pairs = _interleaved()
    pairs = {c: p[::-1].copy() for c, p in pairs.items()}
    assert _lengths(records, pairs) == {1: 28, 2: 62}


def test_messages_of_two_sizes_in_a_channel_give_no_length(implementation):
    records, pairs = _chunk([(1, 0, b"ab"), (1, 1, b"abc"), (2, 2, b"xy")])
    assert _lengths(records, pairs) == {1: -1, 2: 24}


@pytest.mark.parametrize("field, change", [("offset", 1), ("log_time", 1), ("channel", 0),
                                           ("offset", 10**6)])
def test_an_entry_that_misses_its_message_names_the_index(implementation, field, change):
    records, pairs = _interleaved()
    pairs = {c: p.copy() for c, p in pairs.items()}
    if field == "channel":  # channel 2's index lists one of channel 1's messages
        pairs[2][3] = pairs[1][3]
    else:
        pairs[2][3, 1 if field == "offset" else 0] += change
    with pytest.raises(TraceError, match=r"f.mcap: the message index of channel 2 for the "
                                         r"chunk at byte 1234"):
        _lengths(records, pairs)


def _evenly_spaced(n=5):
    """One channel alone: its messages evenly spaced, as numpy takes them in one view."""
    return _chunk([(1, k, bytes(range(16))) for k in range(n)])


@pytest.mark.parametrize("offsets", [
    [0, 2**62, 2**63, 3 * 2**62, 0],              # evenly spaced mod 2**64, back to the first
    [0, 2**63 - 23, 2 * (2**63 - 23), 0, 0],      # steps that wrap a signed sum
    [2**63 - 23, 2**63 - 1, 2**63, 2**64 - 9, 2**64 - 1],
    "reversed, one entry moved"])
def test_offsets_that_wrap_or_lie_far_past_the_chunk_name_the_index(implementation, offsets):
    records, pairs = _evenly_spaced()
    pairs = {1: pairs[1][::-1].copy() if isinstance(offsets, str) else pairs[1].copy()}
    if isinstance(offsets, str):  # the reversed index is checked entry by entry too
        pairs[1][2, 1] += 1
    else:
        pairs[1][:, 1] = np.array(offsets, dtype=np.uint64) + pairs[1][0, 1]
    with pytest.raises(TraceError, match="the message index of channel 1"):
        _lengths(records, pairs)


@pytest.mark.parametrize("case", ["unindexed message", "overlap", "past the end",
                                  "length near 2**64", "cut record between",
                                  "trailing bytes"])
def test_a_chunk_its_indexes_do_not_tile_is_not_indexed(implementation, case):
    records, pairs = _interleaved()
    data = records.tobytes()
    if case == "unindexed message":  # the middle channel record replaced by a message
        records, pairs = _chunk([(1, 0, b"ab"), _message(1, 1, b"cd"), (1, 2, b"ef")])
    elif case == "overlap":  # a second entry for the same message
        pairs = {**pairs, 1: np.vstack([pairs[1], pairs[1][-1:]])}
    elif case in ("past the end", "length near 2**64"):  # the last message runs past
        last = int(pairs[2][-1, 1])
        length = len(data) if case == "past the end" else 2**64 - 1
        data = data[:last + 1] + struct.pack("<Q", length) + data[last + 9:]
    elif case == "cut record between":  # the schema record's length one byte short
        data = data[:1] + struct.pack("<Q", 7) + data[9:]
    else:
        data += b"\x00" * 5
    if case in ("past the end", "length near 2**64", "cut record between", "trailing bytes"):
        records = np.frombuffer(data, np.uint8)
    with pytest.raises(scan.NotIndexed):
        _lengths(records, pairs)


@pytest.mark.parametrize("case", ["tiled", "overlap", "unindexed message"])
def test_a_chunk_of_many_channels_is_checked_as_one_of_few(implementation, case):
    """Past scan.c's MERGED_AT_MOST (8) indexes the spans are sorted together rather
    than merged: the same answers."""
    records = [(c, 10 * k + c, bytes(c + 1)) for k in range(5) for c in range(1, 13)]
    if case == "unindexed message":
        records[30] = _message(*records[30])
    chunk, pairs = _chunk(records)
    if case == "overlap":
        pairs[12] = np.vstack([pairs[12], pairs[12][-1:]])
    if case == "tiled":
        assert _lengths(chunk, pairs) == {c: 22 + c + 1 for c in range(1, 13)}
    else:
        with pytest.raises(scan.NotIndexed):
            _lengths(chunk, pairs)


def test_rows_past_the_destination_are_refused_before_any_copy(implementation):
    records, pairs = _interleaved()
    destination = scan.Destination(bytes(40), [0], [], len(pairs[2]) + 1)
    for row in (-1, 2):
        with pytest.raises(ValueError, match="the destination has 51"):
            scan.scan("f.mcap", INDEX, records, pairs, {2: (destination, row)})


def _payloads(records, pairs, size):
    starts = pairs[:, 1].astype(np.int64) + scan.PAYLOAD_START
    return records[starts[:, None] + np.arange(size)]


def test_the_walk_gathers_the_kept_bytes_and_times_and_counts_changed_fixed_bytes(
        implementation):
    records, pairs = _interleaved()
    n, keep, fixed = len(pairs[2]), [0, 1, 2, 7, 8, 39], [3, 4, 30]
    payloads = _payloads(records, pairs[2], 40)
    # as the reader takes it, the template is one of the payloads
    destination = scan.Destination(payloads[7].tobytes(), keep, fixed, n + 3)
    destination.rows[:], destination.times[:] = 0xAA, -1
    found = scan.scan("f.mcap", INDEX, records, pairs, {2: (destination, 3)})
    np.testing.assert_array_equal(destination.rows[3:], payloads[:, keep])
    np.testing.assert_array_equal(destination.times[3:], 10 * np.arange(n) + 5)
    assert np.all(destination.rows[:3] == 0xAA) and np.all(destination.times[:3] == -1)
    same = np.all(payloads[:, fixed] == payloads[7, fixed], axis=1)
    assert found[2].differing == np.count_nonzero(~same) == n - 1  # random bytes: all but one
    assert found[1].differing == 0 and found[2].length == 62  # channel 1 is only checked


def test_a_fixed_byte_changed_anywhere_in_its_span_is_counted(implementation):
    """The C walk compares the fixed bytes a word at a time under a mask: a change in
    each of them counts, in whole words and in the tail, and one outside them not."""
    base = bytes(range(40))
    fixed = [2, 9, 10, 11, 20, 29]  # a 28-byte span: three words and four bytes
    records, pairs = _chunk([(1, t, bytes(b ^ (k == t) for k, b in enumerate(base)))
                             for t in range(40)])  # message t changes byte t
    destination = scan.Destination(base, [0], fixed, 40)
    found = scan.scan("f.mcap", INDEX, records, pairs, {1: (destination, 0)})
    assert found[1].differing == len(fixed)


@pytest.mark.parametrize("keep, fixed", [([0, 40], []), ([0], [-1]), ([3, 2], []), ([0], [5, 5])])
def test_a_destination_takes_only_rising_bytes_inside_the_payload(keep, fixed):
    with pytest.raises(ValueError, match="a 40-byte payload .* must rise within it"):
        scan.Destination(bytes(40), keep, fixed, 1)


def test_first_and_last_are_the_entries_of_the_earliest_and_latest_time(implementation):
    records, pairs = _chunk([(1, 5, b"a"), (1, 2, b"b"), (1, 9, b"c"), (1, 2, b"d"),
                             (1, 9, b"e")])
    found = scan.scan("f.mcap", INDEX, records, pairs, {})[1]
    assert (found.first, found.last) == (1, 4)  # the first of the earliest, the last of the latest


@pytest.mark.parametrize("size", [39, 41])
def test_a_destination_of_another_size_is_not_indexed(implementation, size):
    records, pairs = _interleaved()
    destination = scan.Destination(bytes(size), [0], [], len(pairs[2]))
    with pytest.raises(scan.NotIndexed):
        scan.scan("f.mcap", INDEX, records, pairs, {2: (destination, 0)})


def test_runs_of_kept_positions():
    assert scan.runs([0, 1, 2, 7, 8, 39]) == [(0, 0, 3), (3, 7, 2), (5, 39, 1)]
    assert scan.runs([]) == []


def _outcome(records, pairs, channel, destination):
    """What scan answers: what it found, or the kind of error and its message."""
    try:
        return scan.scan("f.mcap", INDEX, records, pairs, {channel: (destination, 0)})
    except (TraceError, scan.NotIndexed) as e:
        return type(e).__name__, str(e)


#: Values a damaged or crafted index entry may hold, past what a flipped bit gives.
_HOSTILE = [0, 2**62, 2**63 - 23, 2**63 - 1, 2**63, 2**64 - 9, 2**64 - 1]


@pytest.mark.parametrize("clean, channel, size", [(_interleaved(30), 2, 40),
                                                  (_evenly_spaced(30), 1, 16)],
                         ids=["interleaved", "evenly spaced"])
def test_c_and_numpy_agree_on_damaged_chunks(monkeypatch, clean, channel, size):
    """Property over 600 seeds: a well-formed chunk with a byte of its records or of
    an index entry changed, or an entry set to a hostile value.  Both implementations
    give the same answer, and where the chunk passes, both gather the same bytes.
    (Interleaved channels take numpy's gather of any offsets, a channel alone its
    strided view.)"""
    native = scan.NATIVE
    if native is None:
        pytest.skip("no scan library here (see the implementation fixture)")
    rng = np.random.default_rng(21)
    clean, clean_pairs = clean
    passed = 0
    for _ in range(600):
        data, pairs = bytearray(clean.tobytes()), {c: p.copy() for c, p in clean_pairs.items()}
        entry = pairs[channel][int(rng.integers(len(pairs[channel])))]
        kind = rng.random()
        if kind < 0.6:
            data[int(rng.integers(len(data)))] ^= int(rng.integers(1, 256))
        elif kind < 0.85:
            entry[int(rng.integers(2))] ^= np.uint64(1) << np.uint64(rng.integers(64))
        else:
            entry[int(rng.integers(2))] = np.uint64(_HOSTILE[int(rng.integers(len(_HOSTILE)))])
        records = np.frombuffer(bytes(data), np.uint8)
        answers = []
        for implementation in (native, None):
            monkeypatch.setattr(scan, "NATIVE", implementation)
            destination = scan.Destination(bytes(size), [0, 1, 2, size - 4, size - 3, size - 2,
                                                         size - 1], [5, 6], len(pairs[channel]))
            answers.append((_outcome(records, pairs, channel, destination), destination))
        (first, into_c), (second, into_numpy) = answers
        assert first == second
        if isinstance(first, dict):
            passed += 1
            np.testing.assert_array_equal(into_c.rows, into_numpy.rows)
            np.testing.assert_array_equal(into_c.times, into_numpy.times)
    assert 50 < passed < 550  # both kinds of outcome were exercised
