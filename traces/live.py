"""A run streamed live to Foxglove (or Lichtblick) over the Foxglove SDK's WebSocket server.

``LiveStream`` takes the rows ``traces.writer.TraceWriter`` takes (``write(time_s,
columns)``), on the same channels: one per block, its ROS 2 topic, ``ros2msg`` schema of
float64 fields and CDR messages, and the metadata that keeps the original names and
units.  So a layout made for a trace works on a live run, and the official decoders read
both.

- **Display rate.** Rows are decimated to ``rate_hz`` (every N-th step, N =
  round(1 / (rate_hz h)), at least 1), on the run's step grid, so the instants are the
  trace's.
- **Real time.** With ``realtime`` (a factor: 1 is wall-clock speed, 2 twice as fast)
  each frame waits for its wall-clock instant, which paces the run; a frame that comes
  later than one display period is an overrun, counted with the worst lateness.
- **Clients never hold the run.** The frames are logged on a thread of their own (the
  C loop runs without the GIL meanwhile), handed over ``BATCH_S`` of simulated time at a
  time behind a queue of ``QUEUE_BATCHES`` batches; an unpaced run that finds it full
  drops that batch's frames and counts them.  The SDK
  sends to each client from its own threads through a queue of ``BACKLOG`` messages and
  drops the oldest beyond it, so a slow, late or vanished client costs frames, not time.
  Frames logged while no client is subscribed (to any channel, the 3D scene's
  included) are counted as unseen.
- **Simulated time.** The server offers the protocol's Time capability and sends each
  frame's time after it, so a viewer's clock and plots run on the run's time, not on
  when the messages arrive.
"""
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np

from traces.writer import CDR_HEADER, channel_metadata, ros_channels, schema_text

#: Messages the SDK queues per client before it drops the oldest: 4 s of a 60 Hz stream
#: of four channels.
BACKLOG = 1024
DEFAULT_RATE_HZ = 60.0
#: [s] simulated time handed to the sending thread at once, and the batches that may wait.
BATCH_S, QUEUE_BATCHES = 0.5, 4


@dataclass
class LiveReport:
    """What a live stream did: frames sent and unseen, the decimation, the overruns."""

    url: str
    every_steps: int
    frames: int = 0
    unseen: int = 0
    dropped: int = 0
    overruns: int = 0
    worst_late_s: float = 0.0
    #: why the stream stopped before the run did (the run goes on without it), or None
    failed: str = None

    def text(self):
        pace = (f"; {self.overruns} frames late, the worst by {1e3 * self.worst_late_s:.1f} ms"
                if self.overruns else "")
        drops = (f", {self.dropped} dropped (the sending thread fell behind the run)"
                 if self.dropped else "")
        failed = f"; the stream STOPPED early: {self.failed}" if self.failed else ""
        return (f"live: {self.frames} frames on {self.url} (every {self.every_steps} steps), "
                f"{self.unseen} with no client subscribed{drops}{pace}{failed}")


class LiveStream:
    """The live channels of a run (module docstring).

    Parameters
    ----------
    channels : list of (topic, fields, units)
        As ``TraceWriter`` takes them.
    h : float
        The run's step [s].
    rate_hz : float
        Display rate [Hz].
    port : int
        The WebSocket server's port (0: a free one, see ``url``); host 127.0.0.1.
    realtime : float or None
        Pace the frames at this multiple of wall-clock speed; None: as fast as the run.
    scene : traces.scene.SceneSpec, optional
        Add the mechanism in 3D: ``/tf`` (foxglove.FrameTransforms) and ``/scene``
        (foxglove.SceneUpdate), one message each per frame.
    """

    def __init__(self, channels, h, rate_hz=DEFAULT_RATE_HZ, port=8765, realtime=None,
                 host="127.0.0.1", scene=None):
        import foxglove  # only a live run needs the SDK
        if not (rate_hz > 0 and np.isfinite(rate_hz)):
            raise ValueError(f"--live-rate = {rate_hz!r} Hz; give a positive rate.")
        if realtime is not None and not (realtime > 0 and np.isfinite(realtime)):
            raise ValueError(f"--realtime = {realtime!r}; give a positive factor (1: wall-clock "
                             f"speed).")
        self.every = max(1, int(round(1.0 / (rate_hz * h))))
        self.realtime, self._h = realtime, h
        self._context = foxglove.Context()
        try:
            # the Time capability: a viewer's clock is the run's simulated time (else
            # Lichtblick stamps each message with its arrival and the plots stall with it)
            self._server = foxglove.start_server(name="linkage-cosim", host=host, port=port,
                                                 context=self._context,
                                                 capabilities=[foxglove.Capability.Time],
                                                 message_backlog_size=BACKLOG)
        except Exception as e:  # the SDK raises its own error for a port in use
            raise OSError(f"--live: cannot serve on {host}:{port} ({e}); choose another "
                          f"--port.") from None
        self.report = LiveReport(f"ws://{host}:{self._server.port}", self.every)
        try:  # a refused scene or channel must not leave the port bound
            self._channels = [self._channel(foxglove, c, names)
                              for c, names in zip(channels, ros_channels(channels))]
            self._scene = None
            if scene is not None:
                from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

                from traces.scene import TOPICS, Scene
                self._scene = (Scene(scene, channels, 1.0 / (self.every * h)),
                               FrameTransformsChannel(TOPICS[0][0], context=self._context),
                               SceneUpdateChannel(TOPICS[1][0], context=self._context))
        except BaseException:
            self._server.stop()
            raise
        self._clock = None  # (wall time, run time) of the first frame
        self._queue, self._error, self._pending = queue.Queue(QUEUE_BATCHES), None, []
        self._thread = threading.Thread(target=self._send, name="live stream", daemon=True)
        self._thread.start()

    def _channel(self, foxglove, channel, names):
        ros_topic, name, ros_fields = names
        schema = foxglove.Schema(name=name, encoding="ros2msg",
                                 data=schema_text(ros_fields.values()).encode())
        return foxglove.Channel(ros_topic, schema=schema, message_encoding="cdr",
                                metadata=dict(channel_metadata(channel, ros_fields)),
                                context=self._context)

    @property
    def port(self):
        return self._server.port

    def write(self, time_s, columns, first_step):
        """Hand the rows of steps first_step, first_step + 1, ... that fall on the display
        grid (k a multiple of ``every``) to the sending thread: ``time_s`` (n,) [s], one
        (n, fields) array per channel.  The rows are copied before this returns, and handed
        on ``BATCH_S`` of simulated time at a time (fewer wake-ups of the sending thread,
        which is most of the stream's cost).  Paced, it waits while ``QUEUE_BATCHES``
        batches wait; unpaced, a batch that finds the queue full is dropped and counted,
        so the run never waits for the stream."""
        if self._error is not None:  # the stream stopped: the run goes on without it
            return
        pick = slice((-first_step) % self.every, None, self.every)
        times = np.array(np.asarray(time_s)[pick])
        if times.size:
            self._pending.append((times, [np.array(values[pick], dtype="<f8")
                                          for values in columns]))
            if times[-1] - self._pending[0][0][0] >= BATCH_S:
                self._hand_on()

    def _hand_on(self):
        """The pending rows to the sending thread, as one batch."""
        if not self._pending:
            return
        batch = (np.concatenate([times for times, _ in self._pending]),
                 [np.concatenate(parts) for parts in zip(*(c for _, c in self._pending))])
        self._pending = []
        if self.realtime is not None:
            self._queue.put(batch)
            return
        try:
            self._queue.put_nowait(batch)
        except queue.Full:
            self.report.dropped += batch[0].size

    def _send(self):
        """The sending thread: each chunk's CDR payloads laid out at once, then logged."""
        try:
            while (chunk := self._queue.get()) is not None:
                times, columns = chunk
                payloads = [_cdr_messages(values) for values in columns]
                scene = self._scene[1:] if self._scene else ()
                seen = any(channel.has_sinks() for channel in [*self._channels, *scene])
                for i, log_time in enumerate(np.round(times * 1e9).astype(np.int64).tolist()):
                    self._pace(times[i])
                    for channel, messages in zip(self._channels, payloads):
                        channel.log(messages[i], log_time=log_time)
                    if self._scene:
                        for channel, message in zip(scene, self._scene[0].messages(
                                columns, i, log_time)):
                            channel.log(message, log_time=log_time)
                    self._server.broadcast_time(log_time)
                self.report.frames += times.size
                self.report.unseen += 0 if seen else times.size
        except Exception as e:  # noqa: BLE001 - reported; the run goes on without the stream
            self._error = e
            self.report.failed = f"{type(e).__name__}: {e}"
            while self._queue.get() is not None:
                pass  # let write and close go on

    def _pace(self, t):
        if self.realtime is None:
            return
        now = time.monotonic()
        if self._clock is None:
            self._clock = (now, t)
        due = self._clock[0] + (t - self._clock[1]) / self.realtime
        if now < due:
            time.sleep(due - now)
        elif now - due > self.every * self._h / self.realtime:
            self.report.overruns += 1
            self.report.worst_late_s = max(self.report.worst_late_s, now - due)

    def close(self):
        """Send what is pending and queued, stop the server; returns the ``LiveReport``
        (its ``failed`` says why the stream stopped early, if it did)."""
        if self._error is None:
            self._hand_on()
        self._queue.put(None)
        self._thread.join()
        for channel in self._channels + list(self._scene[1:] if self._scene else ()):
            channel.close()
        self._server.stop()
        return self.report


def _cdr_messages(rows):
    """One CDR message (header and float64 fields) per row of ``rows`` (n, fields)."""
    rows = np.asarray(rows, dtype="<f8")
    layout = np.empty(len(rows), dtype=[("header", "V4"), ("values", "<f8", (rows.shape[1],))])
    layout["header"], layout["values"] = np.void(CDR_HEADER), rows
    data, size = layout.tobytes(), layout.dtype.itemsize
    return [data[i * size:(i + 1) * size] for i in range(len(rows))]
