"""Traces follow the ROS 2 naming rules, so official decoders accept them.

Every trace is decoded with ``mcap_ros2`` (the ROS 2 ``rosidl`` parser,
independent of our writer) and its values checked bit for bit against
``traces.read``; names are checked against the rules Foxglove applies.  Old
traces (raw port names, no mapping metadata) still read.
"""
import re
import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from cosim.cli import main
from traces.naming import field_names, message_names, topic_names
from traces.reader import read
from traces.writer import TraceWriter

import mcap_ros2.decoder as mcap_ros2_decoder  # the official ROS 2 decoder (test extra)

MESSAGE_TYPE = re.compile(r"^(?!.*__)(?!.*_/)[a-z][a-z0-9_]*/msg/[A-Z][A-Za-z0-9]*$")
FIELD = re.compile(r"^(?!.*__)(?!.*_$)[a-z][a-z0-9_]*$")
TOPIC = re.compile(r"^(/(?!\d)(?!\w*__)\w+)+$", re.ASCII)

HOSTILE = ["X", "x", "q[1]", "tipAccel.n", "Y__z_", "_a", "9lives", "ÄÖ"]


def decoded(path):
    """{ROS topic: (schema name, channel metadata, [(log_time, message)])} through
    mcap_ros2's decoder, of every ROS 2 channel (the protobuf 3D scene aside: its own test
    is tests/integration/test_trace_scene.py)."""
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
        ros2 = [c.topic for c in reader.get_summary().channels.values()
                if c.message_encoding == "cdr"]
        for schema, channel, message, ros in reader.iter_decoded_messages(topics=ros2):
            out.setdefault(channel.topic, (schema.name, channel.metadata, []))[2].append(
                (message.log_time, ros))
    return out


def check_decodes_as_read(path):
    """Every decoded value equals, bit for bit, what ``traces.read`` gives under the
    original names; every name follows the ROS 2 rules."""
    trace, messages = read(path), decoded(path)
    assert len(messages) == len([c for c in trace.channels.values() if not c.drawn])
    for ros_topic, (schema, metadata, rows) in messages.items():
        assert MESSAGE_TYPE.match(schema), schema
        assert TOPIC.match(ros_topic), ros_topic
        channel = trace[metadata["topic"]]
        ros_fields = list(rows[0][1].__slots__)
        assert all(FIELD.match(f) for f in ros_fields), ros_fields
        assert [metadata[f"field.{f}"] for f in ros_fields] == list(channel.fields)
        np.testing.assert_array_equal([t for t, _ in rows], channel.time_ns)
        for ros_field in ros_fields:
            values = np.array([getattr(m, ros_field) for _, m in rows])
            original = channel[metadata[f"field.{ros_field}"]]
            np.testing.assert_array_equal(values.view(np.uint64), original.view(np.uint64))
    return trace


@pytest.mark.parametrize("example", ["linkage_closed_loop", "two_mass_closed_loop"])
def test_a_closed_loop_trace_decodes_with_mcap_ros2(example, tmp_path):
    path = tmp_path / f"{example}.mcap"
    assert main(["run", example, "--stop-time", "0.2", "--trace", str(path)]) == 0
    trace = check_decodes_as_read(path)
    assert trace["/plant/outputs"].time.size == 2001
    assert {s for s, _, _ in decoded(path).values()} >= {"cosim_msgs/msg/PlantOutputs",
                                                         "cosim_msgs/msg/ReferenceOutputs"}


def hostile_trace(path, seed=0):
    """A trace of hostile port and block names at ``path``, with NaN, infinities, -0 and
    a subnormal; returns ({topic: (n, fields) values}, time [s])."""
    rng = np.random.default_rng(seed)
    channels = [("/plant/outputs", HOSTILE, {"X": "m", "ÄÖ": "°C"}),
                ("/lqg-2/outputs", ["u"]), ("/lqg_2/outputs", ["u", "U"]),
                ("/lqg2/outputs", ["Ü"])]
    n = 3000
    time = np.arange(n) * 1e-4  # [s]
    values = [rng.normal(size=(n, len(c[1]))) for c in channels]
    values[0][:4, 0] = [np.nan, np.inf, -0.0, 5e-324]
    with TraceWriter(path, channels, {"system": "hostile"}) as writer:
        for start, stop in ((0, 7), (7, 2500), (2500, n)):
            writer.write(time[start:stop], [v[start:stop] for v in values])
    return {c[0]: v for c, v in zip(channels, values)}, time


def test_hostile_names_decode_with_mcap_ros2_and_read_back_as_given(tmp_path):
    values, time = hostile_trace(tmp_path / "hostile.mcap")
    trace = check_decodes_as_read(tmp_path / "hostile.mcap")
    assert list(trace.channels) == list(values)
    for topic, expected in values.items():
        for i, name in enumerate(trace[topic].fields):
            np.testing.assert_array_equal(trace[topic][name].view(np.uint64),
                                          expected[:, i].view(np.uint64))
    np.testing.assert_array_equal(trace["/plant/outputs"].time_ns,
                                  np.arange(time.size) * 100_000)
    assert trace.series("plant.tipAccel.n")[1].size == time.size
    assert trace.unit("plant.X") == "m" and trace.unit("plant.ÄÖ") == "°C"
    assert trace.unit("plant.x") == "" and trace.metadata["cosim"]["system"] == "hostile"
    schemas = {t: schema for t, (schema, _, _) in decoded(tmp_path / "hostile.mcap").items()}
    assert schemas == {"/plant/outputs": "cosim_msgs/msg/PlantOutputs",
                       "/lqg_2_2/outputs": "cosim_msgs/msg/Lqg22Outputs",
                       "/lqg_2/outputs": "cosim_msgs/msg/Lqg2Outputs",
                       "/lqg2/outputs": "cosim_msgs/msg/Lqg2Outputs2"}


def test_the_trace_cli_takes_the_original_names(tmp_path, capsys):
    values, _ = hostile_trace(tmp_path / "hostile.mcap")
    assert main(["trace", "info", str(tmp_path / "hostile.mcap")]) == 0
    info = capsys.readouterr().out
    assert "/lqg-2/outputs" in info and "q[1]" in info and "X [m]" in info
    assert main(["trace", "export", str(tmp_path / "hostile.mcap"), "plant.q[1]", "lqg-2.u",
                 "--csv", str(tmp_path / "t.csv")]) == 0
    header = (tmp_path / "t.csv").read_text().splitlines()[0]
    assert header == "time [s],plant.q[1],lqg-2.u"
    rows = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(rows[:, 1], values["/plant/outputs"][:, 2])
    np.testing.assert_array_equal(rows[:, 2], values["/lqg-2/outputs"][:, 0])


def test_the_field_mapping_is_documented_stable_and_collision_free():
    mapping = field_names(HOSTILE)
    assert mapping == {"X": "x_2", "x": "x", "q[1]": "q_1", "tipAccel.n": "tip_accel_n",
                       "Y__z_": "y_z", "_a": "a", "9lives": "f_9lives", "ÄÖ": "ao"}
    assert field_names(list(HOSTILE)) == mapping
    clashing = ["a.b", "a_b", "a-b", "A_B", "aB", "a_b_2", "", "_", "."]
    names = field_names(clashing)
    assert len(set(names.values())) == len(clashing)
    assert all(FIELD.match(n) for n in names.values()) and names["a_b"] == "a_b"
    assert field_names(clashing) == names


def test_topics_and_message_types_are_valid_and_distinct():
    blocks = ["plant", "reference", "lqg_2", "lqg-2", "lqg2", "2nd", "a b", "Ünï", "x__y", "_"]
    topics = topic_names([f"/{b}/outputs" for b in blocks])
    assert topics["/plant/outputs"] == "/plant/outputs"
    assert topics["/lqg-2/outputs"] == "/lqg_2_2/outputs"
    assert len(set(topics.values())) == len(blocks)
    assert all(TOPIC.match(t) for t in topics.values()), topics
    types = message_names(list(topics.values()))
    assert types["/plant/outputs"] == "cosim_msgs/msg/PlantOutputs"
    assert types["/reference/outputs"] == "cosim_msgs/msg/ReferenceOutputs"
    assert types["/lqg_2/outputs"] == "cosim_msgs/msg/Lqg2Outputs"
    assert len(set(types.values())) == len(blocks)
    assert all(MESSAGE_TYPE.match(t) for t in types.values()), types


def test_a_trace_in_the_old_layout_still_reads(tmp_path):
    """Before the ROS 2 names: schema ``cosim_msgs/plant_outputs``, raw port names as
    fields, ``unit.<port>`` metadata and no mapping; written with the mcap library."""
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="linkage-cosim traces")
        schema = writer.register_schema("cosim_msgs/plant_outputs", "ros2msg",
                                        b"float64 theta1\nfloat64 X\n")
        channel = writer.register_channel("/plant/outputs", "cdr", schema,
                                          {"unit.X": "m", "unit.theta1": "rad"})
        writer.add_metadata("cosim", {"step_size_s": "0.001"})
        for k in range(50):
            writer.add_message(channel, k * 1_000_000, b"\x00\x01\x00\x00" +
                               struct.pack("<2d", 0.5 * k, -float(k)), k * 1_000_000, k)
        writer.finish()
    trace = read(path)
    np.testing.assert_array_equal(trace["/plant/outputs"].time_ns, np.arange(50) * 1_000_000)
    np.testing.assert_array_equal(trace.series("plant.X")[1], -np.arange(50.0))
    np.testing.assert_array_equal(trace.series("plant.theta1")[1], 0.5 * np.arange(50))
    assert trace.unit("plant.X") == "m" and trace.metadata["cosim"]["step_size_s"] == "0.001"
    assert trace.field_names() == ["plant.theta1", "plant.X"]


def test_one_block_port_parser_for_the_diagram_and_the_traces():
    """A vendor's dotted port splits after the block name everywhere (it used to split at
    the last dot in the trace reader, so "plant.tip.x" was looked up as port x of block
    "plant.tip")."""
    from cosim.master.blocks import SignalBlock
    from cosim.master.diagram import Diagram
    from traces.naming import split_port
    from traces.reader import split_field_name
    assert split_port("plant.tipAccel.n") == ("plant", "tipAccel.n")
    assert split_field_name("plant.tipAccel.n") == ("/plant/outputs", "tipAccel.n")
    with pytest.raises(ValueError, match="has no dot"):
        Diagram([SignalBlock("ref.a", {"r": {"kind": "constant", "value": 1.0}})], [])
