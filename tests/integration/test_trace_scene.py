"""The 3D mechanism in MCAP traces: /tf (foxglove.FrameTransforms) and /scene
(foxglove.SceneUpdate), recorded beside the ports at the [scene] table's rate.

The truths: Foxglove's official protobuf schemas (``foxglove-schemas-protobuf``) and the
official MCAP protobuf decoder read every message; the link chain and the tip sphere
land on the FMU's own X, Y at the frame's instant to 1e-12 m; the official ROS 2 decoder
still reads every port channel, and ``traces.read`` still gives every port."""
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as Protobuf
from mcap_ros2.decoder import DecoderFactory as Ros2

from cosim.cli import main
from cosim.files.examples import load_system, resolve_system
from cosim.files.system import SystemFileError, load_system_file
from traces.reader import read
from traces.recover import recover

from support.scene import tip_of

H = 1e-4


def _run(tmp_path, *options, system="linkage_closed_loop", stop="1"):
    trace = tmp_path / "run.mcap"
    assert main(["run", system, "--trace", str(trace), "--stop-time", stop, *options]) == 0
    return trace


def _decoded(path):
    """{topic: [(log time [ns], decoded)]} of every channel, by both official decoders."""
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2(), Protobuf()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


@pytest.fixture(scope="module")
def traced(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("scene"), stop="2")


def test_the_scene_lands_on_the_fmu_s_own_tip(traced):
    a1, a2 = load_system(resolve_system("linkage_closed_loop")).scene_spec().lengths
    plant = read(traced)["/plant/outputs"]
    step_of = {int(t): k for k, t in enumerate(plant.time_ns)}
    with open(traced, "rb") as f:
        messages = [(c.topic, m.log_time, m.data) for _, c, m in
                    make_reader(f).iter_messages(topics=["/tf", "/scene"])]
    every = int(round(1 / (60.0 * H)))  # the default 60 Hz on the 1e-4 s step
    assert len(messages) == 2 * (int(2.0 / H) // every + 1)
    for topic, log_time, payload in messages:
        k = step_of[log_time]  # on a recorded step ...
        assert k % every == 0  # ... of the frame grid
        X, Y = plant["X"][k], plant["Y"][k]
        x, y = tip_of(topic, payload, a1, a2)
        assert abs(x - X) <= 1e-12 and abs(y - Y) <= 1e-12, (topic, x - X, y - Y)


def test_both_official_decoders_read_the_whole_trace(traced):
    decoded = _decoded(traced)
    ours = read(traced)
    assert set(decoded) == set(ours.channels) == {
        "/plant/outputs", "/controller/outputs", "/rotation/outputs", "/reference/outputs",
        "/tf", "/scene"}
    xs = np.array([m.x for _, m in decoded["/plant/outputs"]])
    assert np.array_equal(xs, ours.series("plant.X")[1])
    assert ours["/scene"].drawn and not ours["/plant/outputs"].drawn
    assert all(not n.startswith("/scene") for n in ours.field_names(drawn=False))


def test_frames_fall_on_recorded_steps_when_the_trace_is_decimated(tmp_path):
    trace = _run(tmp_path, "--trace-every", "7")
    plant = read(trace)["/plant/outputs"]
    frames = read(trace)["/tf"].time_ns
    every = 7 * int(round(167 / 7))  # 1 / (60 Hz x 1e-4 s) = 167 steps, to a multiple of 7
    assert set(frames) <= set(plant.time_ns.tolist())
    assert np.all(np.rint(frames * 1e-9 / H).astype(int) % every == 0)
    assert read(trace).metadata["cosim"]["scene_every"] == str(every)


def test_the_scene_can_be_left_out(tmp_path, traced, capsys):
    trace = _run(tmp_path, "--no-trace-scene", stop="2")
    assert "/scene" not in read(trace).channels
    # the same run with and without its scene: the ports agree, and the scene, drawn
    # from them, is no difference of its own
    capsys.readouterr()
    assert main(["trace", "compare", str(traced), str(trace), "--tol", "0"]) == 0
    assert "only in" not in capsys.readouterr().out
    source = load_system_file(resolve_system("linkage_closed_loop")).text
    off = tmp_path / "off.toml"
    off.write_text(source.replace("[scene]", "[trace]\nscene = false\n\n[scene]")
                   .replace('file = "', f'file = "{resolve_system("linkage_closed_loop").parent}/'))
    trace = _run(tmp_path, system=str(off))
    assert set(read(trace).channels) == {"/plant/outputs", "/controller/outputs",
                                         "/rotation/outputs", "/reference/outputs"}


@pytest.mark.parametrize("line, words", [
    ("rate = 0", "[scene] rate = 0; give the frames a trace records per second [Hz]"),
    ("rate = true", "[scene] rate = True"),
])
def test_a_bad_scene_rate_is_refused(tmp_path, line, words):
    source = resolve_system("linkage_closed_loop")
    bad = tmp_path / "bad.toml"
    bad.write_text(source.read_text().replace("[scene]", f"[scene]\n{line}")
                   .replace('file = "', f'file = "{source.parent}/'))
    with pytest.raises(SystemFileError, match=words.replace("[", r"\[").replace("]", r"\]")):
        load_system_file(bad)


def test_recovery_keeps_the_scene(traced, tmp_path):
    """A trace cut in the middle (a killed run) keeps its scene through `recover`."""
    cut = tmp_path / "cut.mcap"
    data = traced.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    report = recover(cut, tmp_path / "back.mcap")
    back = _decoded(tmp_path / "back.mcap")
    assert len(back["/scene"]) > 10 and len(back["/tf"]) == len(back["/scene"])
    # the last message is a row's: the scene's chunks follow the rows' with earlier times
    assert report["end_time_s"] == max(t for m in back.values() for t, _ in m) * 1e-9
