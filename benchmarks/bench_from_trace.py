"""Identification from a 100 s recording at 10 kHz (`cosim identify --from-trace`), with
the time split into reading, decoding and N4SID, in one run.

The recording is the linkage's excitation experiment written as a ROS 2 bag by the
official writers (sensor_msgs/msg/JointState and sensor_msgs/msg/Imu, both at 10 kHz:
2e6 messages).  Reading is the chunks' decompression and the message-index gather
(``traces.chunks.payload_columns``); decoding is the columns through each channel's
CDR layout, checked against the official decoder (``traces.cdr_columns``); for
comparison, the official decoder message by message (``iter_decoded_messages``) on
a tenth of the messages.  The N4SID is ``identify_experiment`` on the aligned record.
Target: reading and decoding together take less time than the N4SID.

    python benchmarks/bench_from_trace.py [--duration 100]
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

import test_identify_recording as rig  # noqa: E402
from controllers import identify as ident  # noqa: E402
from controllers.recording import experiment_from_samples  # noqa: E402
from cosim.experiment import run_excitation  # noqa: E402
from traces.chunks import payload_columns  # noqa: E402
from traces.recording import _layout_columns, read_fields  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0, help="[s] of recording")
    args = parser.parse_args()
    record = run_excitation("TwoBarLinkage", args.duration, 0.1, seed=1, hold=100)
    rig.IMU_EVERY = 1  # the IMU at 10 kHz too
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rig.mcap"
        start = time.perf_counter()
        rig.write_recording(path, record)
        written = time.perf_counter() - start
        size = path.stat().st_size
        start = time.perf_counter()
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
            ids = {c.topic: c.id for c in summary.channels.values()}
            payloads = payload_columns(path, f, summary, list(ids.values()))
        reading = time.perf_counter() - start
        messages = sum(len(t) for t, _ in payloads.values())
        start = time.perf_counter()
        factory = DecoderFactory()
        for topic, channel_id in ids.items():
            schema = summary.schemas[summary.channels[channel_id].schema_id]
            _layout_columns(schema, payloads[channel_id], factory.decoder_for("cdr", schema))
        decoding = time.perf_counter() - start
        start = time.perf_counter()
        with open(path, "rb") as f:
            for i, _ in enumerate(make_reader(f, decoder_factories=[factory])
                                  .iter_decoded_messages()):
                if i >= messages // 10:
                    break
        one_by_one = 10 * (time.perf_counter() - start)
        fields = [f for f in rig.FIELDS if not f.startswith("--")]
        start = time.perf_counter()
        series = read_fields(path, fields)
        read_fields_s = time.perf_counter() - start
    groups = [fields[0:2], fields[2:4], [], fields[4:6]]
    start = time.perf_counter()
    experiment = experiment_from_samples(*({f: series[f] for f in g} for g in groups))
    aligning = time.perf_counter() - start
    start = time.perf_counter()
    ident.identify_experiment(experiment, decimation="sample")
    n4sid = time.perf_counter() - start
    print(f"recording: {args.duration:g} s at 10 kHz, {messages} messages, {size / 1e6:.0f} MB, "
          f"written in {written:.1f} s")
    print(f"  reading (chunks, indexes)  {reading:8.2f} s")
    print(f"  decoding (CDR columns)     {decoding:8.2f} s   (the official decoder one by one: "
          f"{one_by_one:.0f} s, extrapolated from a tenth)")
    print(f"  read_fields, all of it     {read_fields_s:8.2f} s")
    print(f"  aligning                   {aligning:8.2f} s")
    print(f"  N4SID and model            {n4sid:8.2f} s")
    ratio = (reading + decoding) / n4sid
    print(f"(reading + decoding) / N4SID = {ratio:.2f}  (target < 1: "
          f"{'met' if ratio < 1 else 'NOT met'})")


if __name__ == "__main__":
    main()
