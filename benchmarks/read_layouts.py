"""Reading a recording without indexes against reading the same messages with them.

The recording is the rig's ROS 2 bag of ``tests/support/rig.py`` (JointState at 10 kHz,
Imu at 1 kHz; written by the official writers, zstd chunks with every index).  The
same records are then written again by the official ``mcap`` writer unchunked, with
no index: the layout a logger that streams straight to disk makes.  Each file is read
by ``traces.recording.read_fields`` for the fields ``cosim identify --from-trace``
takes, in ``--repeat`` interleaved rounds, the best of each counting.  Target: the
unindexed read takes at most 2x the indexed one.

    python benchmarks/read_layouts.py [--duration 100] [--repeat 3]
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import IndexType, Writer

from support import rig  # noqa: E402
from cosim.workflows.experiment import run_excitation
from traces.recording import read_fields


def unindexed_copy(source, target):
    """``source``'s schemas, channels and messages, rewritten unchunked and unindexed."""
    with open(source, "rb") as f, open(target, "wb") as out:
        writer = Writer(out, use_chunking=False, index_types=IndexType.NONE,
                        repeat_channels=False, repeat_schemas=False, use_statistics=False,
                        use_summary_offsets=False)
        writer.start(profile="ros2", library="benchmark")
        for record in StreamReader(f).records:
            if isinstance(record, Schema):
                writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                writer.register_channel(record.topic, record.message_encoding, record.schema_id)
            elif isinstance(record, Message):
                writer.add_message(record.channel_id, record.log_time, record.data,
                                   record.publish_time, record.sequence)
        writer.finish()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0, help="[s] of recording")
    parser.add_argument("--repeat", type=int, default=3, help="interleaved rounds")
    args = parser.parse_args()
    record = run_excitation("TwoBarLinkage", args.duration, 0.1, seed=1, hold=100)
    fields = [f for f in rig.FIELDS if not f.startswith("--")]
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"indexed": Path(tmp) / "indexed.mcap", "unindexed": Path(tmp) / "flat.mcap"}
        rig.write_recording(paths["indexed"], record)
        unindexed_copy(paths["indexed"], paths["unindexed"])
        walls, values = {k: [] for k in paths}, {}
        for _ in range(args.repeat):
            for kind, path in paths.items():
                start = time.perf_counter()
                values[kind] = read_fields(path, fields)
                walls[kind].append(time.perf_counter() - start)
        same = all((values["indexed"][f][1] == values["unindexed"][f][1]).all() for f in fields)
        sizes = {k: p.stat().st_size / 1e6 for k, p in paths.items()}
    best = {k: min(v) for k, v in walls.items()}
    print(f"{args.duration:g} s recording, {len(record.time)} JointState messages; "
          f"the same values from both files: {same}")
    for kind in paths:
        print(f"  {kind:9s} {sizes[kind]:6.1f} MB  best {best[kind]:.3f} s  rounds "
              + ", ".join(f"{w:.3f}" for w in walls[kind]))
    ratio = best["unindexed"] / best["indexed"]
    print(f"ratio unindexed / indexed: {ratio:.2f} (target <= 2: "
          f"{'met' if ratio <= 2 else 'NOT met'})")


if __name__ == "__main__":
    main()
