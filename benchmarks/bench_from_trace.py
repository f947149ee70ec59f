"""Identification from a 100 s recording at 10 kHz (`cosim identify --from-trace`), with
the time split into reading, decoding and N4SID, in one run.

The recording is the linkage's excitation experiment written as a ROS 2 bag by the
official writers (sensor_msgs/msg/JointState and sensor_msgs/msg/Imu, both at 10 kHz:
2e6 messages).  Reading is the MCAP record walk without decoding
(``iter_messages``); decoding is the rest of ``traces.recording.read_fields``; the
N4SID is ``identify_experiment`` on the aligned record.  Target: reading and
decoding together take less time than the N4SID.

    python benchmarks/bench_from_trace.py [--duration 100]
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mcap.reader import make_reader  # noqa: E402

import test_identify_recording as rig  # noqa: E402
from controllers import identify as ident  # noqa: E402
from controllers.recording import experiment_from_samples  # noqa: E402
from cosim.experiment import run_excitation  # noqa: E402
from traces.recording import read_fields  # noqa: E402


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
            messages = sum(1 for _ in make_reader(f).iter_messages())
        reading = time.perf_counter() - start
        fields = [f for f in rig.FIELDS if not f.startswith("--")]
        start = time.perf_counter()
        series = read_fields(path, fields)
        read_and_decode = time.perf_counter() - start
    groups = [fields[0:2], fields[2:4], [], fields[4:6]]
    start = time.perf_counter()
    experiment = experiment_from_samples(*({f: series[f] for f in g} for g in groups))
    aligning = time.perf_counter() - start
    start = time.perf_counter()
    ident.identify_experiment(experiment, decimation="sample")
    n4sid = time.perf_counter() - start
    decoding = read_and_decode - reading
    print(f"recording: {args.duration:g} s at 10 kHz, {messages} messages, {size / 1e6:.0f} MB, "
          f"written in {written:.1f} s")
    print(f"  reading (record walk)   {reading:8.2f} s")
    print(f"  decoding (ROS 2 CDR)    {decoding:8.2f} s")
    print(f"  aligning                {aligning:8.2f} s")
    print(f"  N4SID and model         {n4sid:8.2f} s")
    ratio = (reading + decoding) / n4sid
    print(f"(reading + decoding) / N4SID = {ratio:.2f}  (target < 1: "
          f"{'met' if ratio < 1 else 'NOT met'})")


if __name__ == "__main__":
    main()
