"""MCAP traces: write -> read bit-exact, recovery of cut and killed files, compare,
replay, and the trace CLI.  The files are read back with the ``mcap`` library,
an implementation independent of our writer."""
import errno
import json
import re
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time

import lz4.frame
import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader

from controllers.controller_file import Controller
from cosim.cli import main
from cosim.master.simulator import SimulationStopped, simulate
from cosim.files.system import load_system_file
from support.loops import AC, BC, CC
from traces.reader import TraceError, read
from traces.recover import recover
from traces.writer import QUEUE_CHUNKS, TraceWriteError, TraceWriter, partial_path

H = 1e-4


def two_mass_system(folder, gain=1.0, stop_time=1.0):
    """A TwoMass closed loop as a system file with a controller file; returns its path."""
    Controller(H, AC, BC, gain * CC, np.zeros((2, 5)), inputs=["x1", "x2", "acc1", "acc2", "r"],
               outputs=["u1", "u2"]).save(folder / f"controller_{gain}.json")
    wires = [f"plant.{p} -> controller.{p}" for p in ("x1", "x2", "acc1", "acc2")]
    wires += ["reference.r -> controller.r", "controller.u1 -> plant.u1",
              "controller.u2 -> plant.u2"]
    path = folder / f"closed_loop_{gain}.toml"
    path.write_text(textwrap.dedent(f"""\
        # TwoMass closed loop for the tests
        step_size = {H}
        stop_time = {stop_time}
        connections = {wires!r}
        [blocks.plant]
        file = "TwoMass.fmu"
        [blocks.controller]
        file = "controller_{gain}.json"
        [blocks.reference]
        type = "signal"
        r = {{ kind = "sines", amplitudes = [1.0], frequencies = [1.0], unit = "m" }}
        """).replace("'", '"'))
    return path


@pytest.fixture(scope="module", params=["lz4", "zstd"])
def recorded(tmp_path_factory, request):
    """One traced closed-loop run, in each chunk compression: (system path, trace path,
    Result)."""
    folder = tmp_path_factory.mktemp("traced")
    system = two_mass_system(folder)
    trace = folder / "run.mcap"
    result = simulate(load_system_file(system).build(), H, 1.0, trace=trace, trace_compression=request.param)
    return system, trace, result


def test_write_read_is_bit_exact(recorded):
    _, path, result = recorded
    trace = read(path)
    for column in result.columns:
        t, values = trace.series(column)
        np.testing.assert_array_equal(values, result[column])
        np.testing.assert_array_equal(trace[f"/{column.split('.')[0]}/outputs"].time_ns,
                                      np.arange(result.time.size, dtype=np.int64) * 100_000)
    assert trace.unit("plant.x1") == "m" and trace.unit("reference.r") == "m"
    assert "TwoMass" in trace.metadata["cosim"]["fmu.plant.path"]
    assert trace.metadata["cosim"]["fmu.plant.guid"].startswith("{")


def test_the_mcap_library_reads_our_indexes_and_crcs(recorded):
    _, path, result = recorded
    with open(path, "rb") as f:
        records = list(StreamReader(f, validate_crcs=True).records)  # chunk CRCs checked
    assert sum(type(r).__name__ == "Message" for r in records) == 3 * result.time.size
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == 3 * result.time.size
    sizes = [c.uncompressed_size for c in summary.chunk_indexes]
    assert max(sizes) <= 256 * 1024 and min(sizes[:-1]) >= 64 * 1024


def _decompressed(chunk):
    """A chunk's records, by the official lz4 and zstd decoders."""
    if chunk.compression == "lz4":
        return lz4.frame.decompress(chunk.data)
    assert chunk.compression == "zstd"
    return zstandard.ZstdDecompressor().decompress(chunk.data,
                                                   max_output_size=chunk.uncompressed_size)


def test_every_message_index_entry_points_at_its_message(recorded):
    """Foxglove seeks through the message indexes, which the mcap reader itself never
    checks: each (log_time, offset) must land on a Message record of that channel and
    time in the decompressed chunk."""
    _, path, result = recorded
    with open(path, "rb") as f:
        records = list(StreamReader(f, emit_chunks=True).records)
    checked, chunk = 0, None
    for record in records:
        if isinstance(record, Chunk):
            chunk = _decompressed(record)
        elif isinstance(record, MessageIndex):
            for log_time, offset in record.records:
                opcode, _, channel, _, stamp = struct.unpack_from("<BQHIQ", chunk, offset)
                assert (opcode, channel, stamp) == (0x05, record.channel_id, log_time)
                checked += 1
    assert checked == 3 * result.time.size


@pytest.mark.parametrize("fraction", [0.5, 0.123, 0.377, 0.618, 0.9])
def test_a_cut_file_is_recovered_with_every_complete_chunk(recorded, tmp_path, fraction):
    """At 50 % as the issue asks, and at other places, inside chunks and inside the
    message indexes that follow them."""
    _, path, _ = recorded
    data = path.read_bytes()
    size = int(len(data) * fraction)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:size])
    with pytest.raises(TraceError, match="unfinished.*cosim trace recover"):
        read(cut)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= size]
    assert complete and len(complete) < len(chunks)
    whole = read(path)
    last_ns = max(c.message_end_time for c in complete)  # chunks hold consecutive steps
    expected = sum(int(np.sum(ch.time_ns <= last_ns)) for ch in whole.channels.values())
    report = recover(cut, tmp_path / "fixed.mcap")
    assert report["messages"] == expected
    fixed = read(tmp_path / "fixed.mcap")
    n = fixed["/plant/outputs"].time.size
    np.testing.assert_array_equal(fixed["/plant/outputs"]["x1"], whole["/plant/outputs"]["x1"][:n])
    assert fixed.metadata == whole.metadata


KILLED_RUN = """
import os, signal, sys
import traces.writer
from cosim.files.system import load_system_file
from cosim.master.simulator import simulate

# Once past 2 s of simulated time, the process dies halfway through writing a chunk.
store = traces.writer.TraceWriter._store


class DiesHalfway:
    def __init__(self, file):
        self.file = file

    def write(self, data):
        self.file.write(data[:len(data) // 2])
        self.file.flush()
        os.kill(os.getpid(), signal.SIGKILL)

    def __getattr__(self, name):
        return getattr(self.file, name)


def dying(writer, time_s, columns, first_sequence):  # on the writer thread
    if time_s[0] >= 2.0:
        writer._file = DiesHalfway(writer._file)
    store(writer, time_s, columns, first_sequence)


traces.writer.TraceWriter._store = dying
system = load_system_file(sys.argv[1])
simulate(system.build(), system.step_size, 10.0, trace=sys.argv[2])
"""

KILLED_WHILE_QUEUED = """
import os, signal, sys
import traces.writer
from cosim.files.system import load_system_file
from cosim.master.simulator import simulate

# Once past 2 s of simulated time, the stepping thread dies, whatever is still queued.
write = traces.writer.TraceWriter.write


def dying(writer, time_s, columns, **messages):
    if len(time_s) and time_s[0] >= 2.0:
        os.kill(os.getpid(), signal.SIGKILL)
    write(writer, time_s, columns, **messages)


traces.writer.TraceWriter.write = dying
system = load_system_file(sys.argv[1])
simulate(system.build(), system.step_size, 10.0, trace=sys.argv[2])
"""


def _killed_run(tmp_path, script):
    """Time of the last recovered message of a run ``script`` kills [s]."""
    system = two_mass_system(tmp_path, stop_time=10.0)
    trace = tmp_path / "killed.mcap"
    run = subprocess.run([sys.executable, "-c", script, str(system), str(trace)],
                         cwd=tmp_path)
    assert run.returncode == -signal.SIGKILL
    report = recover(partial_path(trace), tmp_path / "recovered.mcap")
    last = read(tmp_path / "recovered.mcap")["/plant/outputs"].time[-1]
    assert last == pytest.approx(report["end_time_s"], abs=1e-9)
    return last


def test_sigkill_after_2s_loses_at_most_a_tenth_of_a_second(tmp_path):
    """Killed while the writer thread writes the chunk from 2 s on: every chunk before
    it is in the file."""
    assert _killed_run(tmp_path, KILLED_RUN) >= 2.0 - H - 1e-9


def test_sigkill_loses_at_most_the_queue_and_a_tenth_of_a_second(tmp_path):
    """Killed on the stepping thread at 2 s: the queued chunks and the one in flight are
    lost, each at most one write of the simulator, 0.1 s of simulated time."""
    from traces.writer import QUEUE_CHUNKS
    chunk_time = 0.1  # the simulator's CHUNK_TIME [s]
    assert _killed_run(tmp_path, KILLED_WHILE_QUEUED) >= (
        2.0 - chunk_time * (QUEUE_CHUNKS + 1) - H - 1e-9)


def test_ctrl_c_during_cosim_run_leaves_a_finished_trace(tmp_path):
    system = two_mass_system(tmp_path, stop_time=600.0)
    trace = tmp_path / "interrupted.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(system),
                             "--trace", str(trace)], stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)  # not the repo root, whose cosim/ has no FMUs
    _wait_for_growth(partial_path(trace), proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    got = read(trace)["/plant/outputs"]
    assert 0.1 < got.time[-1] < 600.0


def _wait_for_growth(path, proc, size=300_000):
    deadline = time.time() + 60
    while not (path.exists() and path.stat().st_size > size):
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() < deadline, "the run wrote no trace within 60 s"
        time.sleep(0.05)


def test_an_fmu_error_stops_the_run_and_keeps_the_trace(linkage, tmp_path):
    from cosim.fmi.fmi2 import FmuBlock
    from cosim.master.blocks import SignalBlock
    from cosim.master.diagram import Diagram
    plant = FmuBlock("plant", linkage, start_values={"Kp1": -1e6, "theta1_dev0": 1e-3})
    torque = SignalBlock("torque", {"u1": {"kind": "constant", "value": 0.0},
                                    "u2": {"kind": "constant", "value": 0.0}})
    diagram = Diagram([plant, torque], [("torque.u1", "plant.u1"), ("torque.u2", "plant.u2")])
    with pytest.raises(SimulationStopped, match=r"(?s)fmi2DoStep.*at t = 0\.0[1-9].*'theta1'"
                       r".*diverged") as stop:
        simulate(diagram, 1e-3, 10.0, trace=tmp_path / "diverged.mcap")
    partial = stop.value.result
    assert not partial.complete and 10 < partial.time.size < 10001
    got = read(tmp_path / "diverged.mcap")["/plant/outputs"]
    np.testing.assert_array_equal(got["theta1"], partial["plant.theta1"])


def test_replay_with_the_same_controller_gives_zero_difference(recorded, capsys):
    system, trace, _ = recorded
    assert main(["replay", str(trace), "--block",
                 f"controller={system.parent / 'controller_1.0.json'}", "--tol", "0"]) == 0
    out = capsys.readouterr().out
    assert "max 0.000e+00" in out and "DIFFERS" not in out


def test_replay_and_compare_flag_a_one_percent_gain_change(recorded, tmp_path, capsys):
    system, trace, _ = recorded
    other = two_mass_system(tmp_path, gain=1.01)
    assert main(["replay", str(trace), "--block",
                 f"controller={tmp_path / 'controller_1.01.json'}"]) == 1
    assert "DIFFERS" in capsys.readouterr().out
    second = tmp_path / "other.mcap"
    assert main(["run", str(other), "--trace", str(second)]) == 0
    assert main(["trace", "compare", str(trace), str(second), "-o", str(tmp_path / "o.png")]) == 1
    out = capsys.readouterr().out
    assert "controller.u1" in out and "DIFFERS" in out and (tmp_path / "o.png").stat().st_size
    assert main(["trace", "compare", str(trace), str(trace), "--tol", "0"]) == 0


def test_info_plot_and_csv_export(recorded, tmp_path, capsys):
    _, trace, result = recorded
    assert main(["trace", "info", str(trace)]) == 0
    info = capsys.readouterr().out
    assert "/plant/outputs: 10001 messages" in info and "x1 [m]" in info
    assert main(["trace", "plot", str(trace), "plant.x1", "controller.u1",
                 "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 10_000
    assert main(["trace", "export", str(trace), "plant.x1", "plant.acc2",
                 "--csv", str(tmp_path / "t.csv")]) == 0
    rows = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(rows[:, 1], result["plant.x1"])
    np.testing.assert_array_equal(rows[:, 2], result["plant.acc2"])
    assert main(["trace", "plot", str(trace), "plant.nope"]) == 2
    assert "x1" in capsys.readouterr().err


def test_evenly_spaced_offsets_read_the_bytes_the_gather_reads():
    """The strided view taken for evenly spaced messages holds the same bytes as the
    gather any offsets take, and refuses an item past the end as the gather does."""
    from traces._integrity import at_offsets, even_step
    records = np.random.default_rng(3).integers(0, 256, 10_000).astype(np.uint8)
    even = 17 + 478 * np.arange(20)
    assert even_step(even) == 478
    wrapped = np.array([(17 + k * 2**62) % 2**64 for k in range(5)], np.uint64)  # last = first
    for uneven in (even + (np.arange(20) == 7), even[::-1], even[:1], wrapped,
                   wrapped.astype(np.int64)):
        assert even_step(uneven) == 0
    for width in (1, 23, 300):
        got, gathered = at_offsets(records, even, width, 478), at_offsets(records, even, width, 0)
        assert got.shape == gathered.shape == (20,) and got.tobytes() == gathered.tobytes()
        assert got[5].tobytes() == records[17 + 5 * 478:][:width].tobytes()
    for past, step in (([9000, 9990], 990), ([9000, 9990], 0), ([0, 2**62], 2**62),
                       ([0, 2**63 - 1], 2**63 - 1)):
        with pytest.raises((ValueError, IndexError)):
            at_offsets(records, np.array(past), 23, step)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_gathered_payloads_equal_the_official_readers_messages(tmp_path, implementation,
                                                               compression):
    """payload_columns against the mcap library's reader, on a file the mcap writer wrote:
    channels of empty, short and long payloads, sent in a random order (offsets that are
    not evenly spaced) and one channel alone in the last chunks (evenly spaced), whole
    and with a byte selection, whose fixed bytes count the payloads that change them;
    in each of MCAP's compressions (uncompressed records are read in place, in the
    buffers the reader reuses)."""
    from mcap.writer import CompressionType, Writer
    from traces._chunks import Selection, payload_columns
    rng, path = np.random.default_rng(8), tmp_path / "mixed.mcap"
    sizes = {"empty": 0, "short": 5, "long": 300}
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=4096, compression=CompressionType[compression.upper()])
        writer.start()
        schema = writer.register_schema("raw", "none", b"")
        ids = {t: writer.register_channel(t, "raw", schema) for t in sizes}
        order = list(rng.choice(list(sizes), 600)) + ["long"] * 100
        for k, topic in enumerate(order):
            writer.add_message(ids[topic], log_time=k, publish_time=k, sequence=k,
                               data=rng.integers(0, 256, sizes[topic]).astype(np.uint8).tobytes())
        writer.finish()
    with open(path, "rb") as f:
        reader = make_reader(f)
        expected = {ids[t]: [] for t in sizes}
        for _, channel, message in reader.iter_messages():
            expected[channel.id].append((message.log_time, message.data))
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) > 10
        whole = payload_columns(path, f, summary, list(ids.values()))
        seen = []

        def select(channel_id, payload):  # keeps 5 bytes, and counts changes of 2 others
            seen.append(payload)
            return Selection([0, 1, 2, 7, 299], [5, 6])
        kept = payload_columns(path, f, summary, [ids["long"]], select)
    for channel_id, messages in expected.items():
        got = whole[channel_id]
        assert got.time_ns.tolist() == [t for t, _ in messages]
        assert [row.tobytes() for row in got.rows] == [data for _, data in messages]
        assert (got.first, got.last) == (messages[0][1], messages[-1][1])
    got = kept[ids["long"]]
    assert [row.tobytes() for row in got.rows] == \
        [bytes(data[i] for i in (0, 1, 2, 7, 299)) for _, data in expected[ids["long"]]]
    assert len(seen) == 1 and whole[ids["long"]].differing == 0
    assert got.differing == sum(data[5:7] != seen[0][5:7] for _, data in expected[ids["long"]]) > 0


def test_chunk_indexes_giving_more_message_index_bytes_than_the_file_are_refused():
    """The buffers for the message indexes are sized from the summary: a summary that
    gives more bytes than the file holds is named, before anything is allocated."""
    from types import SimpleNamespace
    from traces._chunks import _index_blocks
    indexes = [SimpleNamespace(message_index_length=n) for n in (100, 2**40)]
    with pytest.raises(TraceError, match=r"r.mcap: its chunk indexes give 1099511627876 "
                                         r"bytes of message indexes, more than the file's 5000"):
        _index_blocks("r.mcap", indexes, 5000)
    assert [len(b) for b in _index_blocks("r.mcap", indexes[:1], 5000)] == [100]


def test_message_indexes_outside_the_length_the_chunk_index_gives_are_read_where_they_are(
        recorded):
    """A chunk's message indexes are read in one piece of the length its chunk index
    gives; a writer that gives too short a length still has each index read at its
    offset, to the same pairs."""
    from types import SimpleNamespace
    from traces._chunks import _message_indexes
    _, path, _ = recorded
    with open(path, "rb") as f:
        index = make_reader(f).get_summary().chunk_indexes[0]
        short = SimpleNamespace(message_index_offsets=index.message_index_offsets,
                                message_index_length=20, chunk_start_offset=0)
        whole, cut = (_message_indexes(path, f, i, memoryview(bytearray(i.message_index_length)))
                      for i in (index, short))
    assert len(whole) == len(index.message_index_offsets) > 1
    for channel_id, pairs in whole.items():
        assert pairs.shape[0] > 0 and pairs.shape[1] == 2
        np.testing.assert_array_equal(cut[channel_id], pairs)


@pytest.mark.parametrize("recorded", ["zstd", pytest.param("lz4", marks=pytest.mark.slow)],
                         indirect=True)
@pytest.mark.parametrize("implementation", ["C", pytest.param("numpy", marks=pytest.mark.slow)],
                         indirect=True)
def test_reading_through_the_indexes_equals_reading_message_by_message(recorded, tmp_path, implementation):
    """read() gathers the values with numpy through the message indexes; the mcap
    library's own message iterator is the reference, on our file and on one written
    by the mcap library's writer (recover's output)."""
    from traces.reader import _one_by_one, float64_fields
    _, path, _ = recorded
    recover(path, tmp_path / "rewritten.mcap")
    for file in (path, tmp_path / "rewritten.mcap"):
        trace = read(file)
        with open(file, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            topics = {c.topic: c.metadata.get("topic", c.topic)
                      for c in summary.channels.values()}
            names = {topics[c.topic]: float64_fields(summary.schemas[c.schema_id])
                     for c in summary.channels.values()}
            reference = _one_by_one(file, reader, topics, names)
        for topic, (time_ns, values) in reference.items():
            np.testing.assert_array_equal(trace[topic].time_ns, time_ns)
            for i, got in enumerate(trace[topic].fields.values()):
                np.testing.assert_array_equal(got, values[:, i])


def test_the_background_writer_reads_back_bit_identical(tmp_path):
    """Blocks of 1 to 9000 rows (some split into several chunks) from buffers the caller
    overwrites as soon as ``write`` returns, as the simulator does."""
    rng = np.random.default_rng(1)
    n = 20_000
    values = [rng.normal(size=(n, 2)), rng.normal(size=(n, 1))]
    values[0][:4, 0] = [np.nan, -0.0, np.inf, 5e-324]
    t = np.arange(n) * H
    path = tmp_path / "background.mcap"
    with TraceWriter(path, [("/a/outputs", ["p", "q"]), ("/b/outputs", ["r"])], {}) as writer:
        bounds = [0, 1, 1000, 1999, 11_000, n]
        for start, stop in zip(bounds[:-1], bounds[1:]):
            buffers = [v[start:stop].copy() for v in values]
            writer.write(t[start:stop], buffers)
            for b in buffers:
                b[:] = np.nan
        assert writer.rows_written == n
    trace = read(path)
    for topic, expected in zip(("/a/outputs", "/b/outputs"), values):
        got = np.column_stack(list(trace[topic].fields.values()))
        np.testing.assert_array_equal(got.view(np.uint64), expected.view(np.uint64))
        np.testing.assert_array_equal(trace[topic].time_ns, np.arange(n) * 100_000)


class FailingCompressor:
    def compress(self, data):
        raise zstandard.ZstdError("compressor out of memory")


def test_an_error_on_the_writer_thread_surfaces_on_write_and_close(tmp_path):
    path = tmp_path / "failing.mcap"
    writer = TraceWriter(path, [("/a/outputs", ["p"])], {})
    writer._compressor = FailingCompressor()
    expected = rf"{re.escape(str(path))}.*ZstdError: compressor out of memory"
    deadline = time.time() + 10
    with pytest.raises(TraceWriteError, match=expected):
        while time.time() < deadline:  # the thread fails some time after the first write
            writer.write(np.arange(10) * H, [np.ones((10, 1))])
            time.sleep(0.01)
    with pytest.raises(TraceWriteError, match=expected):
        writer.close()
    writer.close()  # already reported and closed
    assert not path.exists()
    with pytest.raises(TraceError, match="unfinished"):
        read(partial_path(path))


class FullDisk:
    def __init__(self, file):
        self.file = file

    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name):
        return getattr(self.file, name)


def test_a_full_disk_surfaces_on_close_and_the_chunks_before_are_recovered(tmp_path):
    path = tmp_path / "full.mcap"
    writer = TraceWriter(path, [("/a/outputs", ["p"], {"p": "m"})], {"system": "s.toml"})
    writer.write(np.arange(10) * H, [np.ones((10, 1))])
    _wait_for(lambda: len(writer._chunk_indexes) == 1)  # the first chunk is on disk
    writer._file = FullDisk(writer._file)
    writer.write(np.arange(10, 20) * H, [np.ones((10, 1))])
    with pytest.raises(TraceWriteError, match=rf"{re.escape(str(path))}.*No space left"):
        writer.close()
    assert not path.exists()  # never renamed: the partial file keeps the chunks
    report = recover(partial_path(path), tmp_path / "recovered.mcap")
    assert report["messages"] == 10
    assert read(tmp_path / "recovered.mcap").unit("a.p") == "m"


class GatedCompressor:
    """Compresses with ``compressor`` once ``gate`` is set."""

    def __init__(self, compressor):
        self.gate, self.compressor = threading.Event(), compressor

    def compress(self, data):
        self.gate.wait()
        return self.compressor.compress(data)


def test_a_slow_writer_thread_holds_at_most_the_queue_and_one_chunk(tmp_path):
    """``write`` blocks once QUEUE_CHUNKS chunks wait behind the one in flight, which
    bounds what a kill can lose; the chunks are all written once the thread catches up."""
    writer = TraceWriter(tmp_path / "slow.mcap", [("/a/outputs", ["p"])], {})
    gated = writer._compressor = GatedCompressor(writer._compressor)
    rows = writer.chunk_rows()
    n = rows * (QUEUE_CHUNKS + 4)
    values = np.random.default_rng(2).normal(size=(n, 1))
    producer = threading.Thread(target=writer.write, args=(np.arange(n) * H, [values]))
    producer.start()
    _wait_for(lambda: writer.rows_written == rows * (QUEUE_CHUNKS + 1))
    time.sleep(0.2)
    assert producer.is_alive() and writer.rows_written == rows * (QUEUE_CHUNKS + 1)
    gated.gate.set()
    producer.join(timeout=30)
    writer.close()
    np.testing.assert_array_equal(read(tmp_path / "slow.mcap").series("a.p")[1], values[:, 0])


def _wait_for(condition, timeout=10.0):
    deadline = time.time() + timeout
    while not condition():
        assert time.time() < deadline, "the writer thread did not get there in time"
        time.sleep(0.005)


def _two_mass_trace(tmp_path, stop_time=0.5):
    path = tmp_path / "clean.mcap"
    simulate(load_system_file(two_mass_system(tmp_path)).build(), H, stop_time, trace=path)
    return path


def _chunk_spans(path):
    """[(start, end)] byte ranges of the chunk records."""
    with open(path, "rb") as f:
        return [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length)
                for c in make_reader(f).get_summary().chunk_indexes]


def _records_at(path, spans, at):
    """The decompressed records of the chunk record holding byte ``at``, parsed here."""
    start = next(start for start, end in spans if start <= at < end)
    data = path.read_bytes()
    (name_length,) = struct.unpack_from("<I", data, start + 37)
    compression = data[start + 41:start + 41 + name_length].decode()
    (size,) = struct.unpack_from("<Q", data, start + 41 + name_length)
    body = data[start + 49 + name_length:start + 49 + name_length + size]
    return lz4.frame.decompress(body) if compression == "lz4" else compression


def _read_or_error(path):
    """{field: values} of a read, or the TraceError's message (any other error fails)."""
    try:
        trace = read(path)
    except TraceError as e:
        return str(e)
    return {name: trace.series(name) for name in trace.field_names()}


def _assert_exact(got, clean):
    assert got.keys() == clean.keys()
    for name, (t, v) in got.items():
        np.testing.assert_array_equal(t, clean[name][0])
        np.testing.assert_array_equal(v.view(np.uint64), clean[name][1].view(np.uint64))


@pytest.mark.parametrize("implementation", ["C", pytest.param("numpy", marks=pytest.mark.slow)],
                         indirect=True)
def test_a_flipped_byte_anywhere_is_an_error_or_changes_nothing(tmp_path, implementation):
    """Property over 400 seeds: a byte of a real trace set to another value, anywhere.
    The read raises a TraceError (naming the chunk when the byte is in one) or returns
    exactly the clean values; never a wrong value."""
    clean_path = _two_mass_trace(tmp_path)
    data, clean = clean_path.read_bytes(), _read_or_error(clean_path)
    spans = _chunk_spans(clean_path)
    assert len(spans) >= 3
    rng, damaged, errors = np.random.default_rng(15), tmp_path / "damaged.mcap", 0
    for _ in range(400):
        at = int(rng.integers(len(data)))
        flipped = bytearray(data)
        flipped[at] ^= int(rng.integers(1, 256))
        damaged.write_bytes(flipped)
        got = _read_or_error(damaged)
        if isinstance(got, str):
            errors += 1
            assert str(damaged) in got
            # a chunk's fixed head (opcode, length) fails its index check instead; and a
            # compressed byte may change only how lz4 spells the same records (a match's
            # offset into a run of zeros), which leaves the data CRC to catch it
            if any(start + 9 <= at < end for start, end in spans) and "chunk at byte" not in got:
                assert "data section" in got and _records_at(damaged, spans, at) == \
                    _records_at(clean_path, spans, at), (at, got)
        else:
            _assert_exact(got, clean)
    assert errors > 300  # nearly every byte matters; the few that do not are padding-like


def test_a_cut_trace_is_an_error_never_a_wrong_value(tmp_path):
    clean_path = _two_mass_trace(tmp_path)
    data = clean_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for at in np.random.default_rng(16).integers(0, len(data) - 1, 60):
        cut.write_bytes(data[:at])
        got = _read_or_error(cut)
        assert isinstance(got, str) and ("unfinished" in got or "not an MCAP" in got), got


def test_a_big_endian_cdr_message_is_decoded_by_its_header(tmp_path):
    """CDR's encapsulation header says the byte order (0x0000 big endian); the mcap
    library's writer writes the messages, so the reader's record-by-record path reads
    them, as it would a ROS 2 bag from a big-endian machine."""
    from mcap.writer import Writer
    path = tmp_path / "big_endian.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2")
        schema = writer.register_schema("pkg/msg/Point", "ros2msg", b"float64 x\nfloat64 y\n")
        channel = writer.register_channel("/p", "cdr", schema)
        for k, (order, header) in enumerate([(">", b"\x00\x00\x00\x00"),
                                             ("<", b"\x00\x01\x00\x00")]):
            writer.add_message(channel, k, header + struct.pack(f"{order}dd", 0.5, -2.25), k)
        writer.add_message(channel, 2, b"\x00\x07\x00\x00" + struct.pack("<dd", 1, 2), 2)
        writer.finish()
    with pytest.raises(TraceError, match="CDR encapsulation 0x0007"):
        read(path)  # XCDR2 is refused by name, not guessed
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2")
        schema = writer.register_schema("pkg/msg/Point", "ros2msg", b"float64 x\nfloat64 y\n")
        channel = writer.register_channel("/p", "cdr", schema)
        writer.add_message(channel, 0, b"\x00\x00\x00\x00" + struct.pack(">dd", 0.5, -2.25), 0)
        writer.add_message(channel, 1, b"\x00\x01\x00\x00" + struct.pack("<dd", 0.5, -2.25), 1)
        writer.finish()
    trace = read(path)
    np.testing.assert_array_equal(trace["/p"]["x"], [0.5, 0.5])
    np.testing.assert_array_equal(trace["/p"]["y"], [-2.25, -2.25])


def test_a_message_index_that_moves_a_sample_is_an_error_without_the_data_crc(tmp_path, implementation):
    """Writers that leave the data-section CRC at 0 (allowed) still get their indexes
    checked: an index entry whose log time is off names the index."""
    path = _two_mass_trace(tmp_path)
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    data_end = data.rindex(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00", 0,
                           summary.chunk_indexes[-1].chunk_start_offset + 10**9)
    data[data_end + 9:data_end + 13] = b"\x00\x00\x00\x00"  # "no data CRC"
    index = summary.chunk_indexes[1].message_index_offsets[1]
    data[index + 15 + 16 * 3 + 7] ^= 0x40  # the top byte of the 4th entry's log time
    path.write_bytes(data)
    with pytest.raises(TraceError, match=r"message index of channel 1 for the chunk at byte"):
        read(path)


def test_recover_keeps_every_chunk_around_a_corrupt_one(tmp_path, capsys):
    """One flipped byte in the middle chunk's data: recover lists that chunk as lost and
    keeps every message of the others, bit for bit."""
    path = _two_mass_trace(tmp_path, stop_time=0.5)
    clean, spans = read(path), _chunk_spans(path)
    data = bytearray(path.read_bytes())
    middle = spans[len(spans) // 2]
    data[(middle[0] + middle[1]) // 2] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(data)
    with pytest.raises(TraceError, match=rf"chunk at byte {middle[0]} "):
        read(damaged)
    assert main(["trace", "recover", str(damaged), str(tmp_path / "fixed.mcap")]) == 0
    out = capsys.readouterr().out
    assert f"lost: chunk at byte {middle[0]} (t = " in out and "CRC" in out, out
    assert out.count("lost:") == 1, out
    fixed = read(tmp_path / "fixed.mcap")
    with open(path, "rb") as f:
        lost = [c for c in make_reader(f).get_summary().chunk_indexes
                if c.chunk_start_offset == middle[0]][0]
    for topic, channel in clean.channels.items():
        keep = (channel.time_ns < lost.message_start_time) | (
            channel.time_ns > lost.message_end_time)
        np.testing.assert_array_equal(fixed[topic].time_ns, channel.time_ns[keep])
        for name, values in channel.fields.items():
            np.testing.assert_array_equal(fixed[topic][name], values[keep])


def test_recover_finds_the_chunks_after_a_damaged_record_length(tmp_path):
    """A record length pointing past the file: the walk resumes at the next intact chunk."""
    path = _two_mass_trace(tmp_path, stop_time=0.5)
    spans = _chunk_spans(path)
    data = bytearray(path.read_bytes())
    data[spans[1][0] + 8] = 0x7F  # the top byte of the second chunk's length
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(data)
    report = recover(damaged, tmp_path / "fixed.mcap")
    assert len(report["lost"]) == 1 and "damaged record framing" in report["lost"][0]
    fixed, clean = read(tmp_path / "fixed.mcap"), read(path)
    assert fixed["/plant/outputs"].time[-1] == clean["/plant/outputs"].time[-1]
    assert fixed["/plant/outputs"].time.size < clean["/plant/outputs"].time.size


def _synthetic(path, fields, step, n):
    """A trace of one channel /a/outputs with ``fields`` (of "xy") of random values at
    ``step`` [s]; a field's values are the same in every such trace."""
    table = np.random.default_rng(0).normal(size=(n, 2))
    values = table[:, ["xy".index(f) for f in fields]]
    with TraceWriter(path, [("/a/outputs", fields)], {}) as writer:
        writer.write(np.arange(n) * step, [values])
    return path


@pytest.mark.parametrize("make_other, expected", [
    (lambda p: _synthetic(p, ["x", "y"], 1e-3, 50), r"/a/outputs: 100 samples in .*, 50 in"),
    (lambda p: _synthetic(p, ["x"], 1e-3, 100), r"field a\.y is only in .*reference\.mcap"),
    (lambda p: _synthetic(p, ["x", "y"], 2e-3, 50), r"/a/outputs: steps 0\.001 s in .*, 0\.002 s"),
])
def test_compare_fails_on_each_structural_difference(tmp_path, capsys, make_other, expected):
    """The shared samples agree bit for bit, so only the structure can fail the compare."""
    reference = _synthetic(tmp_path / "reference.mcap", ["x", "y"], 1e-3, 100)
    other = make_other(tmp_path / "other.mcap")
    if "steps" in expected:  # the same values at the shared times (every other step)
        trace = read(reference)
        with TraceWriter(other, [("/a/outputs", ["x", "y"])], {}) as writer:
            writer.write(trace["/a/outputs"].time[::2],
                         [np.column_stack([trace["/a/outputs"][f][::2] for f in "xy"])])
    assert main(["trace", "compare", str(reference), str(other)]) == 1
    out = capsys.readouterr().out
    assert re.search("STRUCTURE: " + expected, out), out
    assert "--allow-subset compares what they share" in out
    assert main(["trace", "compare", str(reference), str(other), "--allow-subset"]) == 0
    assert re.search("allowed: " + expected, capsys.readouterr().out)


def test_compare_fails_on_a_truncated_run_and_a_missing_channel(tmp_path, capsys):
    paths = {name: tmp_path / f"{name}.mcap" for name in ("full", "half", "plant_only")}
    for name, extra in (("full", []), ("half", ["--stop-time", "0.1"]),
                        ("plant_only", ["--trace-channels", "plant"])):
        assert main(["run", "two_mass_closed_loop", "--trace", str(paths[name]),
                     *(extra if name == "half" else ["--stop-time", "0.2", *extra])]) == 0
    capsys.readouterr()
    assert main(["trace", "compare", str(paths["full"]), str(paths["half"]), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert not report["passed"] and all(r["passed"] for r in report["fields"])
    assert any("1001 samples in" in line or "2001 samples" in line
               for line in report["structural"]["subset"]), report["structural"]
    assert main(["trace", "compare", str(paths["full"]), str(paths["plant_only"])]) == 1
    out = capsys.readouterr().out
    assert "STRUCTURE: channel /controller/outputs is only in" in out


def test_sigterm_during_cosim_run_exits_143_with_a_finished_trace(tmp_path):
    system = two_mass_system(tmp_path, stop_time=600.0)
    trace = tmp_path / "terminated.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(system),
                             "--trace", str(trace)], stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    _wait_for_growth(partial_path(trace), proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM)" in err and "Traceback" not in err
    assert 0.1 < read(trace)["/plant/outputs"].time[-1] < 600.0
