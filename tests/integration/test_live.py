"""A live run (``cosim run --live``, ``traces.live``) watched by a WebSocket client of our
own that speaks the Foxglove protocol (subprotocol ``foxglove.sdk.v1``: serverInfo,
advertise, subscribe, binary MessageData), not the SDK's.  What arrives is decoded by
the official ROS 2 CDR decoder (``mcap_ros2``) and compared with the run's MCAP trace at
the same instants: the live stream and the trace are one set of values.
"""
import asyncio
import json
import math
import re
import struct
import threading
import time

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from cosim.cli import main
from cosim.files.examples import load_system, resolve_system
from cosim.master.diagram import Diagram
from cosim.master.simulator import simulate
from traces.live import LiveStream
from traces.reader import read

from support.scene import tip_of
from support.texts import CountingText

websockets = pytest.importorskip("websockets")
H = 1e-4
MESSAGE_DATA = 0x01  # the server's binary opcode of a message


def live_run(tmp_path, stop, rate_hz=60.0, realtime=2.0, client=None, scene=False,
             diagram=None, h=H, trace_every=1):
    """The bundled linkage loop (or ``diagram``, at step ``h``) traced and streamed, a
    client run against it while it runs; returns (trace path, stream report, what the
    client returned).  With a client, the run starts once it has subscribed, so what it
    sees depends on no machine's speed."""
    system = load_system(resolve_system("linkage_closed_loop"))
    opened, box = threading.Event(), {}

    def factory(channels, strings=(), trace_every=1):
        box["stream"] = stream = LiveStream(channels, h, rate_hz, port=0, realtime=realtime,
                                            scene=system.scene_spec() if scene else None,
                                            strings=strings, trace_every=trace_every)
        opened.set()
        waited = time.monotonic()
        while client and not stream.subscribed() and time.monotonic() - waited < 30:
            time.sleep(0.01)
        return stream
    trace = tmp_path / "run.mcap"
    run = threading.Thread(target=lambda: box.update(result=simulate(
        diagram or system.build(), h, stop, trace=trace, live=factory, keep=None,
        trace_every=trace_every)))
    run.start()
    assert opened.wait(30)
    got = asyncio.run(client(box["stream"].port, run)) if client else None
    run.join(120)
    assert not run.is_alive()
    return trace, box["result"].live, got


async def subscribe_all(ws):
    """serverInfo, then advertise: subscribe to every channel; {subscription: channel}."""
    channels = {}
    while not channels:
        message = json.loads(await asyncio.wait_for(ws.recv(), 10))
        if message["op"] == "advertise":
            channels = {i + 1: c for i, c in enumerate(message["channels"])}
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": c["id"]} for i, c in channels.items()]}))
    return channels


def reader(port, run):
    """A client that reads every message until the server closes the connection at the
    run's end: [(channel, log_time, bytes)].  A message on a channel the server has
    unadvertised fails it (Lichtblick reports one as "on unknown subscription")."""
    async def read_all(_, __):
        async with websockets.connect(f"ws://127.0.0.1:{port}",
                                      subprotocols=["foxglove.sdk.v1"]) as ws:
            channels, got, gone = await subscribe_all(ws), [], set()
            while True:  # to the server's close: the messages sent before it are read
                try:
                    message = await asyncio.wait_for(ws.recv(), 1.0)
                except websockets.ConnectionClosed:
                    break
                except asyncio.TimeoutError:
                    if not run.is_alive():
                        break
                    continue
                if isinstance(message, str) and json.loads(message)["op"] == "unadvertise":
                    gone |= set(json.loads(message)["channelIds"])
                elif isinstance(message, bytes) and message[0] == MESSAGE_DATA:
                    subscription, log_time = struct.unpack_from("<IQ", message, 1)
                    assert channels[subscription]["id"] not in gone, "after its unadvertise"
                    got.append((channels[subscription], log_time, message[13:]))
            return got
    return read_all(port, run)


TIME = 0x02  # the server's binary opcode of its clock (the Time capability)


def clock_reader(port, run):
    """A client subscribed to every channel that reads the server's capabilities, every
    time it sends, and the time a viewer would stamp each message with: the last one
    received before it (Lichtblick's ``receiveTime``), beside the message's log time."""
    async def read_times(_, __):
        async with websockets.connect(f"ws://127.0.0.1:{port}",
                                      subprotocols=["foxglove.sdk.v1"]) as ws:
            info = json.loads(await asyncio.wait_for(ws.recv(), 10))
            await subscribe_all(ws)
            times, stamped = [], []
            while run.is_alive():
                try:
                    message = await asyncio.wait_for(ws.recv(), 1.0)
                except (asyncio.TimeoutError, websockets.ConnectionClosed):
                    continue
                if isinstance(message, bytes) and message[0] == TIME:
                    times.append(struct.unpack_from("<Q", message, 1)[0])
                elif isinstance(message, bytes) and message[0] == MESSAGE_DATA:
                    stamped.append((times[-1] if times else None,
                                    struct.unpack_from("<Q", message, 5)[0]))
            return info, times, stamped
    return read_times(port, run)


def test_a_viewer_s_clock_is_the_run_s_simulated_time(tmp_path):
    """The Time capability: a viewer (Lichtblick) otherwise stamps messages with their
    arrival, and its plots stall whenever it does.  Each frame's time is sent before its
    messages, so a viewer stamps a message with its own time or the frame's before."""
    _, report, (info, times, stamped) = live_run(tmp_path, 2.0, client=clock_reader)
    assert info["op"] == "serverInfo" and "time" in info["capabilities"]
    steps = np.array(times) / (H * 1e9)
    assert len(times) >= report.frames // 2 and np.all(np.diff(times) > 0)
    assert np.all(np.abs(steps - np.round(steps)) < 1e-6)
    assert np.all(np.round(steps) % report.every_steps == 0)  # a frame's time
    # the SDK sends its time and data messages through separate queues, which need not
    # keep their order: a message may come before its frame's time, never after the next
    frame_ns = report.every_steps * H * 1e9
    assert len(stamped) >= 4 * (len(times) - 1)  # the reading stops with the run
    assert all(0 <= log - t <= frame_ns * (1 + 1e-9) if t is not None else log == times[0]
               for t, log in stamped)


def test_a_live_client_sees_the_trace_s_values_at_the_display_instants(tmp_path):
    trace, report, got = live_run(tmp_path, 3.0, client=reader)
    recorded = read(trace)
    every = report.every_steps  # paced twice as fast as real time: 60 frames per second
    assert every == math.ceil(2.0 / (60 * H)) and report.frames == int(3.0 / H) // every + 1
    assert len(got) >= 4 * report.frames // 3  # a quarter of the frames or more, 4 channels
    on_trace_rows(got, recorded, every)


def on_trace_rows(got, recorded, every):
    """Each float64 message a client got decodes, with the official ROS 2 CDR decoder, to
    the trace's values at its instant, which is on the display grid (every ``every``
    steps)."""
    decoders = {}
    for channel, log_time, payload in got:
        topic = channel.get("metadata", {}).get("topic")
        if channel["encoding"] != "cdr" or topic not in recorded:
            continue
        assert channel["schemaEncoding"] == "ros2msg"
        decode = decoders.setdefault(topic, DecoderFactory().decoder_for("cdr", Schema(
            id=1, name=channel["schemaName"], encoding="ros2msg",
            data=channel["schema"].encode())))
        message = decode(payload)
        k = log_time / (H * 1e9)
        assert abs(k - round(k)) < 1e-6 and round(k) % every == 0  # on the display grid
        row = int(np.argmin(np.abs(recorded[topic].time - log_time * 1e-9)))
        assert recorded[topic].time_ns[row] == log_time
        for key, port in channel["metadata"].items():
            if key.startswith("field."):
                assert getattr(message, key[len("field."):]) == recorded[topic][port][row], port
    assert decoders, "no float64 message reached the client"


def test_an_unpaced_run_sends_no_more_than_the_display_rate_on_recorded_rows(tmp_path,
                                                                             monkeypatch):
    """Unpaced, the linkage runs far faster than real time: its frames stay within 60 per
    second of wall-clock time (the first, one per display instant passed, the last),
    each on a recorded row with the trace's values; the 3D scene's trail still holds
    every grid row of its last 2 s of simulated time, on the FMU's X, Y.  (The queue is
    made long enough that a loaded machine drops no hand-over, whose rows the trail
    would miss: drops are the next test's.)"""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    import traces.live as live
    from traces.scene import TRAIL_S
    monkeypatch.setattr(live, "QUEUE_BATCHES", 10**6)
    logged, real_log = [], LiveStream._log_frame

    def log(self, columns, strings, i, log_time, lay_out):
        logged.append(log_time)
        return real_log(self, columns, strings, i, log_time, lay_out)
    monkeypatch.setattr(LiveStream, "_log_frame", log)
    started = time.monotonic()
    trace, report, got = live_run(tmp_path, 60.0, realtime=None, client=reader, scene=True,
                                  trace_every=10)
    wall_s = time.monotonic() - started
    every = report.every_steps
    assert every % 10 == 0 and report.dropped == 0, report
    assert report.frames + report.thinned == int(60.0 / H) // every + 1
    assert report.frames <= 2 + 60.0 * wall_s + 1, (report.frames, wall_s)
    recorded = read(trace)
    on_trace_rows(got, recorded, every)
    assert logged[-1] == round(int(60.0 / H) // every * every * H * 1e9)  # last grid row
    # the last the client got: the SDK's stop may leave a slow client's last ones unsent
    log_time, payload = [(t, p) for c, t, p in got if c["topic"] == "/scene"][-1]
    trail = {e.id: e for e in SceneUpdate.FromString(payload).entities}["trail"].lines[0]
    k = round(log_time / (H * 1e9))
    rows = (k - every * np.arange(len(trail.points))[::-1]) // 10
    assert len(trail.points) == min(int(TRAIL_S / (every * H)), k // every + 1)
    plant = recorded["/plant/outputs"]
    assert np.abs([p.x for p in trail.points] - plant["X"][rows]).max() <= 1e-12
    assert np.abs([p.y for p in trail.points] - plant["Y"][rows]).max() <= 1e-12


def test_string_outputs_stream_as_the_trace_records_them(tmp_path):
    """A String output that changes at every step (the Reference-FMU Feedthrough, told
    the step): its /strings channel streams, each message decoded by the official ROS 2
    decoder holds the text the trace recorded at that instant."""
    h = 0.01
    trace, report, got = live_run(tmp_path, 3.0, rate_hz=50.0, realtime=1.0, client=reader,
                                  diagram=Diagram([CountingText("ft")], []), h=h)
    texts = [(c, t, p) for c, t, p in got if c["topic"] == "/ft/strings"]
    assert len(texts) >= report.frames // 2 and report.every_steps == 2
    channel = texts[0][0]
    assert channel["schema"] == "string string_output\n" and channel["encoding"] == "cdr"
    assert channel["metadata"]["field.string_output"] == "String_output"
    decode = DecoderFactory().decoder_for("cdr", Schema(
        id=1, name=channel["schemaName"], encoding="ros2msg", data=channel["schema"].encode()))
    recorded = read(trace)["/ft/strings"]
    for _, log_time, payload in texts:
        row = int(np.flatnonzero(recorded.time_ns == log_time)[0])
        assert decode(payload).string_output == recorded["String_output"][row] == \
            f"step {row} é"


def test_a_client_that_never_reads_does_not_hold_the_run(tmp_path):
    """Subscribed, then silent: the SDK's bounded queue drops its frames; the run ends."""
    async def stuck(port, run):
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                      max_queue=1, close_timeout=0.5) as ws:
            await subscribe_all(ws)
            while run.is_alive():
                await asyncio.sleep(0.05)
    _, report, _ = live_run(tmp_path, 2.0, rate_hz=1000.0, realtime=None, client=stuck)
    grid = int(2.0 / H) // report.every_steps + 1
    assert report.frames + report.dropped + report.thinned == grid


def test_live_options_without_live_are_refused(capsys):
    assert main(["run", "linkage_closed_loop", "--realtime", "2"]) == 2
    assert "--realtime: only for a live run; add --live." in capsys.readouterr().err


def test_cosim_run_live_reports_what_it_streamed(capsys):
    assert main(["run", "two_mass_closed_loop", "--live", "--port", "0", "--stop-time",
                 "0.5", "--live-rate", "20"]) == 0
    err = capsys.readouterr().err
    assert "open it in Foxglove or Lichtblick" in err and "(grid: every 500 steps)" in err
    assert "unpaced" in err and "add --realtime to watch the loop" in err
    sent = int(re.search(r"live: (\d+) frames on ws://127\.0\.0\.1:", err)[1])
    left = [re.search(pattern, err) for pattern in (
        r"(\d+) dropped \(the sending thread fell behind",
        r"(\d+) more grid steps left out to stay within 20 frames per wall-clock second")]
    assert sent + sum(int(m[1]) for m in left if m) == 11  # 0.5 s at 20 Hz, both ends


def test_the_3d_scene_decodes_with_foxglove_s_schemas_and_puts_the_tip_at_x_y(tmp_path):
    """/tf and /scene of a live run, decoded with the official protobuf schemas
    (foxglove-schemas-protobuf): the link frames' chain (rotation theta1; translation a1,
    rotation theta2; then a2 along link 2) and the tip sphere land on the FMU's own X, Y
    at that instant, to 1e-12 m."""
    trace, report, got = live_run(tmp_path, 2.0, client=reader, scene=True)
    plant = read(trace)["/plant/outputs"]
    a1, a2 = load_system(resolve_system("linkage_closed_loop")).scene_spec().lengths
    checked = 0
    for channel, log_time, payload in got:
        if channel["topic"] not in ("/tf", "/scene"):
            continue
        assert channel["encoding"] == "protobuf"
        row = int(np.argmin(np.abs(plant.time - log_time * 1e-9)))
        X, Y = plant["X"][row], plant["Y"][row]
        x, y = tip_of(channel["topic"], payload, a1, a2)
        assert abs(x - X) <= 1e-12 and abs(y - Y) <= 1e-12, (x - X, y - Y)
        checked += 1
    assert checked >= report.frames  # both channels, half the frames or more


def test_a_stream_that_fails_stops_alone_and_the_run_goes_on(tmp_path, monkeypatch):
    """The sending thread fails mid-run: the run completes, its trace has each row once,
    the report says why the stream stopped, and the port is free again."""
    calls = {"n": 0}
    real = LiveStream._log_frame

    def failing(self, *frame):
        calls["n"] += 1
        if calls["n"] > 1:
            raise RuntimeError("injected")
        return real(self, *frame)
    monkeypatch.setattr(LiveStream, "_log_frame", failing)
    trace, report, _ = live_run(tmp_path, 3.0, rate_hz=1e4, realtime=None)
    assert report.failed == "RuntimeError: injected" and "STOPPED early" in report.text()
    time = read(trace)["/plant/outputs"].time
    assert len(time) == int(3.0 / H) + 1 and len(np.unique(time)) == len(time)


def test_frames_no_client_sees_are_counted_not_laid_out(tmp_path, monkeypatch):
    from traces.scene import Scene
    laid_out = []
    real = Scene._frame
    monkeypatch.setattr(Scene, "_frame", lambda self, *a: laid_out.append(1) or real(self, *a))
    _, report, _ = live_run(tmp_path, 1.0, realtime=None, scene=True)
    assert report.frames == report.unseen > 0 and laid_out == []


def test_a_full_queue_drops_frames_but_never_the_last(tmp_path, monkeypatch):
    """A sending thread held on its first frame until the run ends: the unpaced run
    (a frame at every chunk, at 10 kHz) drops the hand-overs the queue cannot hold
    rather than wait, and the last grid row still goes out as the last frame."""
    sent, ended = [], threading.Event()
    real_log, real_close = LiveStream._log_frame, LiveStream.close

    def held(self, columns, strings, i, log_time, lay_out):
        ended.wait(30)
        sent.append(log_time)
        return real_log(self, columns, strings, i, log_time, lay_out)

    def close(self, early=False):
        ended.set()
        return real_close(self, early)
    monkeypatch.setattr(LiveStream, "_log_frame", held)
    monkeypatch.setattr(LiveStream, "close", close)
    _, report, _ = live_run(tmp_path, 3.0, rate_hz=1e4, realtime=None)
    grid = int(3.0 / H) // report.every_steps
    assert report.dropped > 0 and sent[-1] == round(grid * report.every_steps * H * 1e9)
    assert report.frames + report.dropped + report.thinned == grid + 1


def test_a_stream_that_fails_on_the_run_s_thread_stops_alone(tmp_path, monkeypatch):
    """The frame clock, called by write on the stepping thread, fails: the stream stops,
    the run does not."""
    from traces.live import _FrameClock

    def broken(self, n):
        raise RuntimeError("injected")
    monkeypatch.setattr(_FrameClock, "frames", broken)
    trace, report, _ = live_run(tmp_path, 1.0, realtime=None)
    assert report.failed == "RuntimeError: injected" and report.frames == 0
    assert len(read(trace)["/plant/outputs"].time) == int(1.0 / H) + 1


def test_a_run_that_stops_early_sends_what_is_queued_unpaced(monkeypatch):
    """In slow motion (0.05x) two seconds of rows would take 40 s to pace out; a run
    that stops early (Ctrl-C) closes its stream without waiting for any of them."""
    import traces.live as live
    waits = []
    monkeypatch.setattr(live, "_sleep", waits.append)
    stream = LiveStream([("/b/outputs", ["y"], {})], H, realtime=0.05, port=0)
    k = np.arange(int(2.0 / H))
    stream.write(k * H, [np.sin(k[:, None] * H)], 0)
    report = stream.close(early=True)
    assert waits == [] and report.frames == len(k[::stream.every])
