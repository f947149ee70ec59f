"""Identification from a recording (issue 12): `cosim identify --from-trace` on a ROS 2-style
MCAP written with the official `mcap` and `mcap-ros2-support` writers (not ours), with
sensor_msgs/msg/JointState at 10 kHz and sensor_msgs/msg/Imu at 1 kHz.

The truth: the same experiment identified from the master's own record.  The recording
holds the same samples (the IMU every 10th step, which is where the hold-rate samples
fall), so the two models must agree to rounding.
"""
import json
import subprocess
import sys

import numpy as np
import pytest
from mcap_ros2.writer import Writer

from controllers.identify import estimate_n4sid
from controllers.analysis import frequency_response
from controllers.model import load_model
from cosim.workflows.experiment import run_excitation
from cosim.cli.recording import HOLDOUT_FRACTION, _head
from support.rig import FIELDS, IMU_EVERY, JOINT_STATE, header, write_recording

@pytest.fixture(scope="module")
def experiment():
    return run_excitation("TwoBarLinkage", 20.0, 0.1, seed=1, hold=100)


@pytest.fixture(scope="module")
def recording(experiment, tmp_path_factory):
    path = tmp_path_factory.mktemp("rig") / "rig.mcap"
    write_recording(path, experiment)
    return path


@pytest.fixture(scope="module")
def short_recording(experiment, tmp_path_factory):
    """The first second of the rig's recording: enough for what is refused before reading."""
    path = tmp_path_factory.mktemp("rig") / "short.mcap"
    write_recording(path, _head(experiment, 0.05))
    return path


def cosim(*args, cwd):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def _responses(model, freqs):
    zero = np.zeros((model.C_pos.shape[0], model.B.shape[1]))
    return (frequency_response((model.A, model.B, model.C_acc, model.D_acc), freqs, model.ts),
            frequency_response((model.A, model.B, model.C_pos, zero), freqs, model.ts))


@pytest.mark.slow
def test_the_model_from_a_ros2_recording_is_the_model_from_the_run(experiment, recording, tmp_path):
    out = cosim("identify", "--from-trace", recording, *FIELDS, "--decimation", "sample",
                "--ts", "1e-4", "-o", "rig_model.json", "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert (summary["hold"], summary["sample_time_s"]) == (10, pytest.approx(1e-3))
    assert summary["rest_samples"] == experiment.rest_steps // IMU_EVERY
    assert min(summary["holdout"]["fit_percent"]) > 99.0
    ours = load_model(tmp_path / "rig_model.json")
    truth, _ = estimate_n4sid(_head(experiment, 1 - HOLDOUT_FRACTION),
                                         decimation="sample")
    assert ours.ts == truth.ts == 1e-4
    np.testing.assert_allclose(ours.acc_offset, truth.acc_offset, rtol=1e-12, atol=1e-12)
    freqs = np.geomspace(0.1, 100.0, 25)
    for a, b in zip(_responses(ours, freqs), _responses(truth, freqs)):
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(b))


@pytest.mark.parametrize("fields, message", [
    (["--excite", "/joint_states:torque[0]", "/joint_states:effort[1]"],
     r"field /joint_states:torque\[0\]: torque\[0\] is not in the messages of /joint_states; "
     r"their fields: .*effort\[0\]"),
    pytest.param(["--excite", "/joints:effort[0]", "/joint_states:effort[1]"],
                 r"no topic /joints; its topics: /imu, /joint_states", marks=pytest.mark.slow),
    pytest.param(["--excite", "/joint_states:effort[7]", "/joint_states:effort[1]"],
                 r"effort\[7\] is not in the messages", marks=pytest.mark.slow),
    pytest.param(["--excite", "/joint_states:header", "/joint_states:effort[1]"],
                 r"field /joint_states:header is a message, not a number; reach into it, e\.g\. "
                 r"/joint_states:header\.stamp\.sec", marks=pytest.mark.slow),
    (["--excite", "joint_states.effort[0]"], r"give TOPIC:PATH"),
])
def test_a_bad_field_is_named_with_what_is_valid(short_recording, tmp_path, fields, message):
    rest = ["--accelerations", "/imu:linear_acceleration.x", "/imu:linear_acceleration.y"]
    out = cosim("identify", "--from-trace", short_recording, *fields, *rest, "-o", "m.json",
                cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert str(short_recording) in out.stderr or "TOPIC:PATH" in out.stderr
    assert __import__("re").search(message, out.stderr), out.stderr
    assert not (tmp_path / "m.json").exists()


def test_jittered_stamps_are_refused_naming_the_topic_and_the_offset(experiment, tmp_path):
    short = _head(experiment, 0.1)
    path = tmp_path / "jitter.mcap"
    write_recording(path, short, jitter_at=1234)
    out = cosim("identify", "--from-trace", path, *FIELDS, "-o", "m.json", cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert f"{path}: /joint_states:effort[0]: not uniformly sampled: jitter" in out.stderr, out.stderr
    assert "between t = 0.123" in out.stderr


def test_too_few_samples_and_no_rest_are_refused(experiment, short_recording, tmp_path):
    out = cosim("identify", "--from-trace", short_recording, *FIELDS, "-o", "m.json", cwd=tmp_path)
    assert out.returncode == 2 and "identification needs at least 200" in out.stderr
    short = _head(experiment, 0.05)
    moving = __import__("dataclasses").replace(short, u=short.u + 0.01)
    path = tmp_path / "moving.mcap"
    write_recording(path, moving)
    out = cosim("identify", "--from-trace", path, *FIELDS, "-o", "m.json", cwd=tmp_path)
    assert out.returncode == 2 and "does not start at rest" in out.stderr


def _identify_refused(argv, capsys):
    """The last stderr line of `cosim identify ...` run here, which must exit 2 cleanly."""
    from cosim.cli import main
    try:
        status = main(["identify", *map(str, argv)])
    except SystemExit as e:  # argparse's own errors
        status = e.code
    err = capsys.readouterr().err
    assert status == 2 and "Traceback" not in err, err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("content", [b"", b"not a recording\n", "half"])
def test_an_empty_text_or_cut_recording_gets_the_message_trace_info_gives(
        short_recording, tmp_path, capsys, content):
    path = tmp_path / "bad.mcap"
    data = short_recording.read_bytes()
    path.write_bytes(data[:len(data) // 2] if content == "half" else content)
    last = _identify_refused(["--from-trace", path, *FIELDS, "-o", tmp_path / "m.json"], capsys)
    from cosim.cli import main
    assert main(["trace", "info", str(path)]) == 2
    assert last == capsys.readouterr().err.strip().splitlines()[-1]
    assert str(path) in last and not (tmp_path / "m.json").exists()


@pytest.mark.parametrize("fields, words", [
    (FIELDS[:5] + [FIELDS[4]], "the field /imu:linear_acceleration.x is given twice in "
                               "--accelerations"),
    (FIELDS[:6] + ["--positions", FIELDS[2]], "the field /joint_states:effort[1] is given twice "
                                              "(--excite and --positions)"),
])
def test_a_field_given_twice_is_refused(short_recording, tmp_path, capsys, fields, words):
    """Once the model silently had one output fewer."""
    last = _identify_refused(["--from-trace", short_recording, *fields, "-o", tmp_path / "m.json"],
                             capsys)
    assert words in last, last


@pytest.mark.parametrize("argv, words", [
    (["--trace", "t.mcap"], "--trace is not used with --from-trace (--trace: no experiment runs"),
    (["--bode", "b.png", "--seed", "3"], "--seed, --bode are not used with --from-trace"),
    (["--set", "m2=2"], "--set is not used with --from-trace"),
])
def test_options_a_recording_does_not_take_are_refused(short_recording, tmp_path, capsys, argv,
                                                        words):
    last = _identify_refused(["--from-trace", short_recording, *FIELDS, "-o", tmp_path / "m.json",
                              *argv], capsys)
    assert words in last, last


def test_recording_options_without_a_recording_are_refused(tmp_path, capsys):
    last = _identify_refused(["TwoMass", "--excite", "/a:b", "-o", tmp_path / "m.json"], capsys)
    assert "--excite is not used without --from-trace REC.mcap" in last


def test_an_imu_rate_that_does_not_divide_the_hold_is_refused(experiment, tmp_path, capsys):
    """The inputs are held 100 steps, the IMU samples every 3rd: the held value changes
    between IMU samples.  Once this identified at a wrong sample time and wrote the model."""
    path = tmp_path / "imu3.mcap"
    write_recording(path, _head(experiment, 0.1), imu_every=3)
    last = _identify_refused(["--from-trace", path, *FIELDS, "-o", tmp_path / "m.json"], capsys)
    assert "/joint_states:effort[0]: its value changes at t = " in last
    assert "between two instants of the common grid of 0.0003 s" in last
    assert not (tmp_path / "m.json").exists()


def test_traces_read_decodes_another_tools_recording(experiment, tmp_path):
    """`traces.read` (so `cosim trace info|plot|export|compare`) takes the ROS 2 bag too:
    one field per numeric leaf of the nested messages, by its path."""
    from traces.reader import read
    short = _head(experiment, 0.1)
    path = tmp_path / "short.mcap"
    write_recording(path, short)
    trace = read(path)
    np.testing.assert_array_equal(trace.series("/joint_states:effort[1]")[1], short.u[:, 1])
    np.testing.assert_array_equal(trace.series("/imu:linear_acceleration.y")[1],
                                  short.outputs["acc_t"][::IMU_EVERY])
    assert "/imu:orientation_covariance[8]" in trace.field_names()
    out = cosim("trace", "info", path, cwd=tmp_path)
    assert out.returncode == 0 and "linear_acceleration.x" in out.stdout, out.stderr


def test_whole_columns_equal_the_official_decoder_message_by_message(short_recording):
    """traces.cdr_columns reads a channel's leaves for all messages at once; the official
    decoder, message by message, is the truth for every value."""
    from traces.recording import columns, decoded_channels
    path = short_recording
    from unittest import mock
    with mock.patch("traces.recording.decoded_channels", side_effect=AssertionError("slow")):
        fast = columns(path, ["/imu", "/joint_states"])  # both through their layouts
    slow = decoded_channels(path, ["/imu", "/joint_states"])
    for topic in ("/imu", "/joint_states"):
        np.testing.assert_array_equal(fast[topic][0], slow[topic][0])
        assert fast[topic][1].keys() == slow[topic][1].keys()
        for leaf, values in slow[topic][1].items():  # text leaves too (the frame id)
            np.testing.assert_array_equal(fast[topic][1][leaf].astype(values.dtype), values, leaf)
    assert slow["/imu"][1]["header.frame_id"].dtype.kind == "U"


def test_reading_reports_the_bytes_of_the_file_on_either_path(experiment, tmp_path):
    """read_fields' progress counts the file's bytes up to its size, through the message
    indexes and, for a channel without them, through the official decoder."""
    from traces.recording import decoded_channels, read_fields
    path = tmp_path / "short.mcap"
    write_recording(path, _head(experiment, 0.2))
    size = path.stat().st_size
    for read in (lambda progress: read_fields(path, FIELDS[1:3], progress=progress),
                 lambda progress: decoded_channels(path, ["/imu"], progress=progress)):
        calls = []
        read(lambda done, total, calls=calls: calls.append((done, total)))
        done = [d for d, _ in calls]
        assert len(calls) > 3 and {t for _, t in calls} == {size}
        assert done == sorted(done) and 0 < done[0] < size and done[-1] == size


def test_kept_leaves_equal_the_official_decoder(short_recording):
    """read_fields gathers only the bytes of the fields it is asked for (and the stamps
    and the bytes that fix the layout); the official decoder is the truth."""
    from traces.recording import columns, decoded_channels
    path = short_recording
    keep = {"/imu": {"linear_acceleration.y"}, "/joint_states": {"effort[1]", "position[0]"}}
    from unittest import mock
    with mock.patch("traces.recording.decoded_channels", side_effect=AssertionError("slow")):
        fast = columns(path, list(keep), keep=keep)
    slow = decoded_channels(path, list(keep))
    for topic, leaves in keep.items():
        assert set(fast[topic][1]) == leaves | {"header.stamp.sec", "header.stamp.nanosec"}
        for leaf in fast[topic][1]:
            np.testing.assert_array_equal(np.asarray(fast[topic][1][leaf], float),
                                          slow[topic][1][leaf], leaf)


def test_a_layout_change_at_the_same_size_is_read_by_the_official_decoder(tmp_path):
    """Joint names "ab", "c" and then "a", "bc": every message has the same size, but
    position[0] moves by a byte; the fixed bytes (string lengths) catch it."""
    path = tmp_path / "renamed.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        joints = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        for k in range(40):
            writer.write_message("/joint_states", joints, {
                "header": header(k, 1e-3), "name": ["ab", "c"] if k < 20 else ["a", "bc"],
                "position": [float(k), -float(k)], "velocity": [], "effort": []},
                log_time=k * 1_000_000, publish_time=k * 1_000_000)
        writer.finish()
    from traces.recording import read_fields
    _, position = read_fields(path, ["/joint_states:position[0]"])["/joint_states:position[0]"]
    np.testing.assert_array_equal(position, np.arange(40.0))


def _protobuf_classes():
    """Message classes a rig's protobuf logger might define (built at run time, no protoc)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    proto = descriptor_pb2.FileDescriptorProto(name="rig.proto", package="rig", syntax="proto3")
    double, repeated = descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE, \
        descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED
    vector = proto.message_type.add(name="Vector3")
    for number, axis in enumerate("xyz", 1):
        vector.field.add(name=axis, number=number, type=double)
    imu = proto.message_type.add(name="ImuSample")
    imu.field.add(name="linear_acceleration", number=1, type_name=".rig.Vector3",
                  type=descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE)
    joints = proto.message_type.add(name="JointSample")
    joints.field.add(name="position", number=1, type=double, label=repeated)
    joints.field.add(name="effort", number=2, type=double, label=repeated)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    return (message_factory.GetMessageClass(pool.FindMessageTypeByName("rig.ImuSample")),
            message_factory.GetMessageClass(pool.FindMessageTypeByName("rig.JointSample")))


@pytest.mark.slow  # two identifications from 10 kHz recordings (~20 s)
def test_a_protobuf_recording_identifies_as_its_ros2_twin(experiment, tmp_path):
    """The same samples logged as protobuf (mcap-protobuf-support's writer, times from
    the log time) and as ROS 2: the same model."""
    from mcap_protobuf.writer import Writer as ProtobufWriter
    short = _head(experiment, 0.3)
    ros2 = tmp_path / "ros2.mcap"
    write_recording(ros2, short)
    Imu, Joints = _protobuf_classes()
    protobuf = tmp_path / "protobuf.mcap"
    with open(protobuf, "wb") as f:
        writer = ProtobufWriter(f)
        for k in range(len(short.time)):
            t_ns = 1_700_000_000_000_000_000 + int(round(k * short.ts * 1e9))
            writer.write_message("/joint_states", Joints(
                position=[short.outputs["theta1"][k], short.outputs["theta2"][k]],
                effort=list(short.u[k])), log_time=t_ns, publish_time=t_ns)
            if k % IMU_EVERY == 0:
                writer.write_message("/imu", Imu(linear_acceleration={
                    "x": short.outputs["acc_n"][k], "y": short.outputs["acc_t"][k]}),
                    log_time=t_ns, publish_time=t_ns)
        writer.finish()
    models = {}
    for name, path in (("ros2", ros2), ("protobuf", protobuf)):
        out = cosim("identify", "--from-trace", path, *FIELDS, "--decimation", "sample",
                    "-o", f"{name}.json", cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        models[name] = load_model(tmp_path / f"{name}.json")
    freqs = np.geomspace(0.1, 100.0, 25)
    for a, b in zip(_responses(models["protobuf"], freqs), _responses(models["ros2"], freqs)):
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))
