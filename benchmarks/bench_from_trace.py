"""Identification from a 100 s recording at 10 kHz (`cosim identify --from-trace`), with
the time split into reading, decoding and N4SID, in one run.

The recording is the linkage's excitation experiment written as a ROS 2 bag by the
official writers (sensor_msgs/msg/JointState and sensor_msgs/msg/Imu, both at 10 kHz:
2e6 messages, zstd chunks).  Reading and decoding are ``traces.recording.read_fields``
of the command's fields, as the command calls it; within it, reading is
``traces._chunks.payload_columns`` with the same byte selection (each chunk's
decompression, CRC, message-index checks and the gather of the fields' bytes, on a
thread pool), and decoding is the rest (the columns through each channel's CDR
layout, checked against the official decoder).  The floor of reading is printed too:
the chunks' decompression and CRC alone, on the same threads.  For comparison: the
official decoder message by message (``iter_decoded_messages``) on a tenth of the
messages.  The N4SID is ``estimate_n4sid`` on the aligned record, with the
command's defaults.  The parts are timed in ``--repeat`` rounds, interleaved, each
after the same short rest (``SETTLE``), and the best of each counts (every round is
printed); the first round also pays the imports.  Target: reading and decoding together
take less time than the N4SID.

    python benchmarks/bench_from_trace.py [--duration 100] [--repeat 3]
"""
import argparse
import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from support import rig  # noqa: E402
from controllers.identify import estimate_n4sid
from controllers.recording import experiment_from_samples
from cosim.workflows.experiment import run_excitation
from traces import _scan as scan
from traces._chunks import WORKERS, payload_columns
from traces._integrity import chunk_records, read_chunk
from traces.recording import _narrowed, read_fields


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0, help="[s] of recording")
    parser.add_argument("--repeat", type=int, default=3,
                        help="rounds of the timed parts, interleaved; the best of each counts")
    args = parser.parse_args()
    record = run_excitation("TwoBarLinkage", args.duration, 0.1, seed=1, hold=100)
    fields = [f for f in rig.FIELDS if not f.startswith("--")]
    groups = [fields[0:2], fields[2:4], [], fields[4:6]]
    times = {part: [] for part in ("read_fields", "reading", "floor", "aligning", "n4sid")}
    cpu = {part: [] for part in ("read_fields", "n4sid")}  # [s] of the process, all threads
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rig.mcap"
        start = time.perf_counter()
        rig.write_recording(path, record, imu_every=1)  # the IMU at 10 kHz too
        written = time.perf_counter() - start
        size = path.stat().st_size
        for _ in range(args.repeat):  # round by round, so a burst of load hits every part
            series = _timed(times["read_fields"], cpu["read_fields"], read_fields, path, fields)
            messages = _timed(times["reading"], [], _reading, path, fields)
            times["floor"].append(_decompressing(path))
            experiment = _timed(times["aligning"], [], experiment_from_samples,
                                *({f: series[f] for f in g} for g in groups))
            _timed(times["n4sid"], cpu["n4sid"], estimate_n4sid, experiment)
        start = time.perf_counter()
        with open(path, "rb") as f:
            for i, _ in enumerate(make_reader(f, decoder_factories=[DecoderFactory()])
                                  .iter_decoded_messages()):
                if i >= messages // 10:
                    break
        one_by_one = 10 * (time.perf_counter() - start)
    best = {part: min(seconds) for part, seconds in times.items()}
    print(f"recording: {args.duration:g} s at 10 kHz, {messages} messages, {size / 1e6:.0f} MB, "
          f"written in {written:.1f} s")
    print(f"best of {args.repeat} rounds (every round: "
          + "; ".join(f"{part} {' '.join(f'{s:.2f}' for s in seconds)}"
                      for part, seconds in times.items()) + ")")
    print(f"  reading (chunks, indexes)  {best['reading']:8.2f} s   ({WORKERS} worker threads, "
          f"the {'C' if scan.NATIVE is not None else 'numpy'} scanner; the decompression and "
          f"CRC alone: {best['floor']:.2f} s)")
    print(f"  decoding (CDR columns)     {best['read_fields'] - best['reading']:8.2f} s   (the "
          f"official decoder one by one: {one_by_one:.0f} s, extrapolated from a tenth)")
    print(f"  read_fields, all of it     {best['read_fields']:8.2f} s")
    print(f"  aligning                   {best['aligning']:8.2f} s")
    print(f"  N4SID and model            {best['n4sid']:8.2f} s")
    print("CPU time of the process, all threads (every round): "
          + "; ".join(f"{part} {' '.join(f'{s:.2f}' for s in seconds)} s"
                      for part, seconds in cpu.items()))
    ratio = best["read_fields"] / best["n4sid"]
    print(f"(reading + decoding) / N4SID = {ratio:.2f}  (target < 1: "
          f"{'met' if ratio < 1 else 'NOT met'})")


#: [s] of rest before each timed part: OpenBLAS's threads spin for a while after a
#: BLAS call (the previous round's N4SID), taking a core from whatever runs next
#: (0.07 s more for read_fields right after BLAS work, measured); the command reads
#: before any N4SID.
SETTLE = 0.5


def _timed(seconds, cpu_seconds, function, *args):
    """``function(*args)``, its wall time appended to ``seconds`` and the process's CPU
    time over it (user and system, every thread) to ``cpu_seconds``."""
    time.sleep(SETTLE)
    start, used = time.perf_counter(), _cpu()
    result = function(*args)
    seconds.append(time.perf_counter() - start)
    cpu_seconds.append(_cpu() - used)
    return result


def _cpu():
    times = os.times()
    return times.user + times.system


def _reading(path, fields):
    """The number of messages on the topics of ``fields``, after payload_columns gathered
    their bytes as read_fields does."""
    topics = {f.partition(":")[0] for f in fields}
    keep = {t: {f.partition(":")[2] for f in fields if f.startswith(t + ":")} for t in topics}
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        channels = {c.id: c for c in summary.channels.values() if c.topic in topics}

        def select(channel_id, payload):
            channel = channels[channel_id]
            return _narrowed(summary.schemas[channel.schema_id], payload, keep[channel.topic])[0]
        payloads = payload_columns(path, f, summary, list(channels), select)
    return sum(len(p.time_ns) for p in payloads.values())


def _decompressing(path):
    """[s] of only decompressing and CRC-checking every chunk (read beforehand), on
    ``WORKERS`` threads."""
    with open(path, "rb") as f:
        indexes = make_reader(f).get_summary().chunk_indexes
        records = [read_chunk(path, f, index) for index in indexes]
    time.sleep(SETTLE)
    start = time.perf_counter()
    with ThreadPoolExecutor(WORKERS) as pool:  # each chunk let go at once, as the reader does
        for _ in pool.map(chunk_records, [path] * len(indexes), indexes, records):
            pass
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
