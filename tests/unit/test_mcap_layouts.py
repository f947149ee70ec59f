"""Every layout the official Python writer makes is read as the official stream reader reads
it: chunked or not, with or without each index, summary offsets, statistics, repeated
schemas and channels, each compression.  Two channels per file: flat float64 messages
(the fast reader's kind) and a nested ROS 2 message (the official decoder's), plus a
metadata record and an attachment.  The truth is ``mcap.stream_reader.StreamReader``
with the official ROS 2 decoder, independent of our indexes."""
import numpy as np
import pytest
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from traces.reader import read
from traces.recording import read_fields

N = 300  # messages per channel: several chunks at the small chunk size below
FLAT = ("linkage_cosim/msg/Outputs", "float64 x\nfloat64 y\n")
NESTED = ("demo/msg/Joint", "string name\nfloat64[] effort\nint32 count\n")
DEFAULTS = dict(chunk_size=2048, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
                repeat_channels=True, repeat_schemas=True, use_chunking=True,
                use_statistics=True, use_summary_offsets=True, enable_crcs=True,
                enable_data_crcs=False)
LAYOUTS = {
    "default": {},
    "unchunked": dict(use_chunking=False),
    "unchunked, no summary offsets": dict(use_chunking=False, use_summary_offsets=False),
    "no indexes": dict(index_types=IndexType.NONE),
    "chunk index only": dict(index_types=IndexType.CHUNK),
    "message index only": dict(index_types=IndexType.MESSAGE),
    "no metadata or attachment index": dict(index_types=IndexType.CHUNK | IndexType.MESSAGE),
    "channels not repeated": dict(repeat_channels=False),
    "schemas not repeated": dict(repeat_schemas=False),
    "nothing repeated, no statistics": dict(repeat_channels=False, repeat_schemas=False,
                                            use_statistics=False),
    "no summary offsets": dict(use_summary_offsets=False),
    "lz4": dict(compression=CompressionType.LZ4),
    "uncompressed": dict(compression=CompressionType.NONE),
    "no CRCs": dict(enable_crcs=False),
    "data CRC": dict(enable_data_crcs=True),
}


def _write(path, options):
    with open(path, "wb") as f:
        writer = Writer(f, **{**DEFAULTS, **options})
        writer.start(profile="ros2", library="test")
        ids = {}
        for topic, (name, text) in {"/flat": FLAT, "/joint": NESTED}.items():
            schema = writer.register_schema(name, "ros2msg", text.encode())
            ids[topic] = (writer.register_channel(topic, "cdr", schema),
                          serialize_dynamic(name, text)[name])
        writer.add_metadata("setup", {"rig": "bench 3"})
        for k in range(N):
            messages = {"/flat": {"x": 0.5 * k, "y": -1.0 / (k + 1)},
                        "/joint": {"name": f"j{k % 3}", "effort": [k * 0.25, -k * 1.5],
                                   "count": k}}
            for topic, message in messages.items():
                channel, encode = ids[topic]
                writer.add_message(channel, log_time=1_000_000 * k, publish_time=0,
                                   data=encode(message), sequence=k)
        writer.add_attachment(create_time=1, log_time=2, name="calibration.yaml",
                              media_type="text/yaml", data=b"scale: 1.02\n")
        writer.finish()


def _truth(path):
    """{topic: (log times, decoded messages)} by the official stream reader."""
    decoders, schemas, channels, out = DecoderFactory(), {}, {}, {}
    with open(path, "rb") as f:
        for record in StreamReader(f, validate_crcs=True).records:
            kind = type(record).__name__
            if kind == "Schema":
                schemas[record.id] = record
            elif kind == "Channel":
                channels[record.id] = record
            elif kind == "Message":
                channel = channels[record.channel_id]
                decode = decoders.decoder_for("cdr", schemas[channel.schema_id])
                times, messages = out.setdefault(channel.topic, ([], []))
                times.append(record.log_time)
                messages.append(decode(record.data))
    return out


@pytest.mark.parametrize("options", LAYOUTS.values(), ids=LAYOUTS.keys())
def test_every_layout_of_the_official_writer_reads_as_the_stream_reader_reads_it(
        tmp_path, options):
    path = tmp_path / "layout.mcap"
    _write(path, options)
    truth, trace = _truth(path), read(path)
    assert sorted(trace.channels) == ["/flat", "/joint"]
    for topic, (times, _) in truth.items():
        assert len(times) == N  # a file with messages never reads as empty
        np.testing.assert_array_equal(trace[topic].time_ns, times)
    flat = trace["/flat"]
    np.testing.assert_array_equal(flat["x"], [m.x for m in truth["/flat"][1]])
    np.testing.assert_array_equal(flat["y"], [m.y for m in truth["/flat"][1]])
    joint = trace["/joint"]
    for i in range(2):
        np.testing.assert_array_equal(joint[f"effort[{i}]"],
                                      [m.effort[i] for m in truth["/joint"][1]])
    np.testing.assert_array_equal(joint["count"], [m.count for m in truth["/joint"][1]])
    assert trace.metadata == {"setup": {"rig": "bench 3"}}
    assert [(a.name, a.media_type, a.size) for a in trace.attachments] == [
        ("calibration.yaml", "text/yaml", 12)]
    assert trace.attachment_data("calibration.yaml") == b"scale: 1.02\n"
    fields = read_fields(path, ["/joint:effort[1]", "/flat:y"])  # the recording API
    np.testing.assert_array_equal(fields["/joint:effort[1]"][1],
                                  [m.effort[1] for m in truth["/joint"][1]])
    np.testing.assert_array_equal(fields["/flat:y"][1], [m.y for m in truth["/flat"][1]])


def test_recover_keeps_attachments_and_metadata(tmp_path):
    from traces.recover import recover
    source = tmp_path / "layout.mcap"
    _write(source, {"use_chunking": False})
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(source.read_bytes()[:-200])  # the summary and footer lost
    report = recover(cut, tmp_path / "recovered.mcap")
    assert report["attachments"] == 1 and report["messages"] == 2 * N, report
    trace = read(tmp_path / "recovered.mcap")
    assert trace.attachment_data("calibration.yaml") == b"scale: 1.02\n"
    assert trace.metadata == {"setup": {"rig": "bench 3"}}


@pytest.mark.parametrize("options", [LAYOUTS["unchunked"], LAYOUTS["no indexes"]],
                         ids=["unchunked", "no indexes"])
def test_the_walk_without_indexes_equals_in_numpy_and_in_c(tmp_path, monkeypatch, options):
    """The C record walker and payload gather (traces/native/scan.c) against their numpy
    fallbacks, on files only the walk can read."""
    from traces import _scan
    if _scan.NATIVE is None:
        pytest.skip("the C library is not built here")
    path = tmp_path / "layout.mcap"
    _write(path, options)
    native = read(path)
    monkeypatch.setattr(_scan, "NATIVE", None)
    fallback = read(path)
    for topic in ("/flat", "/joint"):
        np.testing.assert_array_equal(native[topic].time_ns, fallback[topic].time_ns)
        assert native[topic].fields.keys() == fallback[topic].fields.keys()
        for name, values in native[topic].fields.items():
            np.testing.assert_array_equal(values, fallback[topic][name])

