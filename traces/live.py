"""A run streamed live to Foxglove (or Lichtblick) over the Foxglove SDK's WebSocket server.

``LiveStream`` takes the rows ``traces.writer.TraceWriter`` takes (``write(time_s,
columns, first_step, strings)``), on the same channels: one per block, its ROS 2 topic,
``ros2msg`` schema of float64 (or ``string``) fields and CDR messages, and the metadata
that keeps the original names and units.  So a layout made for a trace works on a live
run, and the official decoders read both.

- **Display rate.** At most ``rate_hz`` frames per second of wall-clock time, which is
  what a screen shows and what Lichtblick calls its limit for a topic.  The frames are
  rows of the run's step grid, every N-th step: N = 1 / (rate_hz h), or F / (rate_hz h)
  for a run paced at F times real time (finer in slow motion), rounded up (so never
  more often than the rate) to a multiple of the trace's ``every``, so the instants
  are the trace's.
- **Unpaced runs** go faster than any screen: a frame is taken when the wall clock has
  passed the next display instant, spread over the grid rows of the chunk that crossed
  it (``_FrameClock``).  The other grid rows are left out, counted as ``thinned``; they
  still extend the 3D scene's trail, which spans its last 2 s of simulated time (but
  for the rows of a hand-over dropped, below).  The last grid row is sent as the last
  frame, whatever the queue holds.
- **Real time.** With ``realtime`` (a factor: 1 is wall-clock speed, 2 twice as fast)
  each frame waits for its wall-clock instant, which paces the run; a frame that comes
  later than one display period is an overrun, counted with the worst lateness.
- **Clients never hold the run.** The frames are logged on a thread of their own (the
  C loop runs without the GIL meanwhile), behind a queue of ``QUEUE_BATCHES`` hand-overs
  (paced: ``BATCH_S`` of simulated time each; unpaced: each chunk that holds a frame); an
  unpaced run that finds it full drops that hand-over's frames and counts them, but for
  its newest row, which waits for the next hand-over (it may be the run's last).  The SDK
  sends to each client from its own threads through a queue of ``BACKLOG`` messages and
  drops the oldest beyond it, so a slow, late or vanished client costs frames, not time.
  Frames no client is subscribed to (on any channel, the 3D scene's included) are
  counted as unseen and not laid out.  A failure of the stream, on either thread,
  stops the stream and is reported; the run goes on.  A run that stops early (an
  error, Ctrl-C) sends what is queued unpaced.
- **Simulated time.** The server offers the protocol's Time capability and sends each
  frame's time before its messages: a viewer stamps a message with the last time it was
  sent (Lichtblick's ``receiveTime``), so its clock and plots run on the run's time, not
  on when the messages arrive.
"""
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np

from traces.scene import every_steps
from traces.writer import CDR_HEADER, cdr_strings, channel_metadata, ros_channels, schema_text

_sleep = time.sleep  # the pacing's wait (a test counts them)

#: Messages the SDK queues per client before it drops the oldest: about 3 s of the
#: linkage's stream (60 frames a second, each on four channels and the scene's two).
BACKLOG = 1024
DEFAULT_RATE_HZ = 60.0
#: [s] simulated time a paced run hands to the sending thread at once, and the hand-overs
#: that may wait.
BATCH_S, QUEUE_BATCHES = 0.5, 4


@dataclass
class LiveReport:
    """What a live stream did: the frames sent, unseen, thinned and dropped, the grid
    and display rate, the overruns."""

    url: str
    every_steps: int
    rate_hz: float = DEFAULT_RATE_HZ
    frames: int = 0
    unseen: int = 0
    #: grid rows left out to stay within ``rate_hz`` frames per wall-clock second
    thinned: int = 0
    dropped: int = 0
    overruns: int = 0
    worst_late_s: float = 0.0
    #: why the stream stopped before the run did (the run goes on without it), or None
    failed: str = None

    def text(self):
        pace = (f"; {self.overruns} frames late, the worst by {1e3 * self.worst_late_s:.1f} ms"
                if self.overruns else "")
        thinned = (f", {self.thinned} more grid steps left out to stay within "
                   f"{self.rate_hz:g} frames per wall-clock second" if self.thinned else "")
        drops = (f", {self.dropped} dropped (the sending thread fell behind the run)"
                 if self.dropped else "")
        failed = f"; the stream STOPPED early: {self.failed}" if self.failed else ""
        return (f"live: {self.frames} frames on {self.url} ({self.grid()}), {self.unseen} "
                f"with no client subscribed{thinned}{drops}{pace}{failed}")

    def grid(self):
        """Which steps may be frames, in words."""
        return ("grid: every step" if self.every_steps == 1
                else f"grid: every {self.every_steps} steps")


class _FrameClock:
    """Which grid rows of an unpaced run become frames: at most ``rate_hz`` per
    wall-clock second from the clock's start (the stream's opening), the run's first row
    among them.  When a chunk's rows arrive after the next display instant, the display
    instants passed since are spread evenly over them, ending at the newest row."""

    def __init__(self, rate_hz, clock=time.monotonic):
        self._period_s, self._clock = 1.0 / rate_hz, clock
        self._next, self._first = clock(), True

    def frames(self, n):
        """The frames among a chunk's n grid rows, as a bool mask."""
        mask, now = np.zeros(n, dtype=bool), self._clock()
        mask[0], self._first = self._first, False
        if now < self._next:
            return mask
        count = 1 + int(min(n, (now - self._next) / self._period_s))  # min: no overflow
        count = min(n, count)
        mask[n - 1 - (np.arange(count) * n) // count] = True
        # a run slower than the display sends every row and owes no frames later
        self._next = max(self._next + count * self._period_s, now)
        return mask


class LiveStream:
    """The live channels of a run (module docstring).

    Parameters
    ----------
    channels : list of (topic, fields, units)
        As ``TraceWriter`` takes them.
    h : float
        The run's step [s].
    rate_hz : float
        Display rate: frames per second of wall-clock time, at most [Hz].
    port : int
        The WebSocket server's port (0: a free one, see ``url``); host 127.0.0.1.
    realtime : float or None
        Pace the frames at this multiple of wall-clock speed; None: as fast as the run.
    scene : traces.scene.SceneSpec, optional
        Add the mechanism in 3D: ``/tf`` (foxglove.FrameTransforms) and ``/scene``
        (foxglove.SceneUpdate), one message each per frame.
    strings : list of (topic, names)
        The String outputs' channels, as ``TraceWriter``'s ``string_channels``.
    trace_every : int
        The trace records every trace_every-th step: the grid is a multiple of it, so
        every frame is a recorded row.
    """

    def __init__(self, channels, h, rate_hz=DEFAULT_RATE_HZ, port=8765, realtime=None,
                 host="127.0.0.1", scene=None, strings=(), trace_every=1):
        import foxglove  # only a live run needs the SDK
        if not (rate_hz > 0 and np.isfinite(rate_hz)):
            raise ValueError(f"--live-rate = {rate_hz!r} Hz; give a positive rate.")
        if realtime is not None and not (realtime > 0 and np.isfinite(realtime)):
            raise ValueError(f"--realtime = {realtime!r}; give a positive factor (1: wall-clock "
                             f"speed).")
        # paced, the grid keeps the frames at the display rate of the wall clock: coarser
        # for a run faster than real time, finer in slow motion
        self.every = every_steps(rate_hz / (realtime or 1.0), h, trace_every, at_most=True)
        self.realtime, self._h = realtime, h
        self._frame_clock = None if realtime else _FrameClock(rate_hz)
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name="linkage-cosim", host=host, port=port,
                                                 context=self._context,
                                                 capabilities=[foxglove.Capability.Time],
                                                 message_backlog_size=BACKLOG)
        except Exception as e:  # the SDK raises its own error for a port in use
            raise OSError(f"--live: cannot serve on {host}:{port} ({e}); choose another "
                          f"--port.") from None
        self.report = LiveReport(f"ws://{host}:{self._server.port}", self.every, rate_hz)
        try:  # a refused scene or channel must not leave the port bound
            self._open_channels(foxglove, channels, strings, scene)
        except BaseException:
            self._server.stop()
            raise
        self._clock = None  # (wall time, run time) of the first paced frame
        self._hurry, self._lost_frames, self._lost_rows = False, 0, 0
        self._queue, self._error, self._pending = queue.Queue(QUEUE_BATCHES), None, []
        self._thread = threading.Thread(target=self._send, name="live stream", daemon=True)
        self._thread.start()

    def _open_channels(self, foxglove, channels, strings, scene):
        """The float64 and string channels (named as a trace's), and the 3D scene's."""
        texts = [(topic, list(names), {}) for topic, names in strings]
        names = ros_channels(list(channels) + texts)
        self._channels = [self._channel(foxglove, c, n, "float64")
                          for c, n in zip(channels, names)]
        self._texts = [self._channel(foxglove, c, n, "string")
                       for c, n in zip(texts, names[len(channels):])]
        self._scene = None
        if scene is not None:
            from traces.scene import Scene, message_channels
            self._scene = (Scene(scene, channels, 1.0 / (self.every * self._h)),
                           *(foxglove.Channel(c.topic, schema=foxglove.Schema(
                               name=c.schema_name, encoding=c.schema_encoding,
                               data=c.schema_data), message_encoding=c.message_encoding,
                               metadata=c.metadata, context=self._context)
                             for c in message_channels()))

    def _channel(self, foxglove, channel, names, kind):
        ros_topic, name, ros_fields = names
        schema = foxglove.Schema(name=name, encoding="ros2msg",
                                 data=schema_text(ros_fields.values(), kind).encode())
        return foxglove.Channel(ros_topic, schema=schema, message_encoding="cdr",
                                metadata=dict(channel_metadata(channel, ros_fields)),
                                context=self._context)

    @property
    def port(self):
        return self._server.port

    def _all_channels(self):
        return self._channels + self._texts + list(self._scene[1:] if self._scene else ())

    def subscribed(self):
        """Whether a client is subscribed to any channel (the 3D scene's included)."""
        return any(channel.has_sinks() for channel in self._all_channels())

    def write(self, time_s, columns, first_step, strings=()):
        """``_write``, on the stepping thread: a failure there stops the stream, not the
        run."""
        if self._error is not None:  # the stream stopped: the run goes on without it
            return
        try:
            self._write(time_s, columns, first_step, strings)
        except Exception as e:  # noqa: BLE001 - reported; the run goes on without the stream
            self._fail(e)

    def _fail(self, e):
        self._error = e
        self.report.failed = f"{type(e).__name__}: {e}"

    def _write(self, time_s, columns, first_step, strings):
        """Hand the rows of steps first_step, first_step + 1, ... that fall on the grid (k a
        multiple of ``every``) to the sending thread: ``time_s`` (n,) [s], one (n, fields)
        array per channel, and one list of n tuples of str per string channel.  The rows
        are copied before this returns.  Paced, they are handed on ``BATCH_S`` of simulated
        time at a time (fewer wake-ups of the sending thread), and this waits while
        ``QUEUE_BATCHES`` batches wait; unpaced, each chunk that holds a frame is handed
        on at once, and dropped and counted if it finds the queue full, so the run never
        waits for the stream."""
        pick = slice((-first_step) % self.every, None, self.every)
        times = np.array(np.asarray(time_s)[pick])
        if not times.size:
            return
        frames = (self._frame_clock.frames(times.size) if self._frame_clock
                  else np.ones(times.size, dtype=bool))
        self._pending.append((times, [np.array(values[pick], dtype="<f8") for values in columns],
                              [list(rows)[pick] for rows in strings], frames))
        if (frames.any() if self._frame_clock
                else times[-1] - self._pending[0][0][0] >= BATCH_S):
            self._hand_on()

    def _hand_on(self, wait=False):
        """The pending rows to the sending thread, as one hand-over (``wait``: even if
        the queue is full, as a paced run always does)."""
        if not self._pending:
            return
        times, *parts, frames = zip(*self._pending)
        batch = (np.concatenate(times), [np.concatenate(c) for c in zip(*parts[0])],
                 [sum(rows, []) for rows in zip(*parts[1])], np.concatenate(frames))
        self._pending = []
        if wait or self.realtime is not None:
            self._queue.put(batch)
            return
        try:
            self._queue.put_nowait(batch)
        except queue.Full:  # counted here, on the stepping thread, added up in close
            times, columns, strings, frames = batch
            self._lost_frames += int(frames[:-1].sum())
            self._lost_rows += int((~frames[:-1]).sum())
            # the newest row waits for the next hand-over: it may be the run's last
            self._pending = [(times[-1:], [c[-1:] for c in columns],
                              [rows[-1:] for rows in strings], np.zeros(1, dtype=bool))]

    def _send(self):
        """The sending thread: each frame of a hand-over paced and logged; every grid row
        extends the scene's trail."""
        try:
            while (batch := self._queue.get()) is not None:
                times, columns, strings, frames = batch
                log_times = np.round(times * 1e9).astype(np.int64).tolist()
                picked = np.flatnonzero(frames).tolist()
                scene = (self._scene[0].frames(columns, picked, [log_times[i] for i in picked])
                         if self._scene else [None] * len(picked))
                for i, lay_out in zip(picked, scene):
                    self._pace(times[i])
                    self._log_frame(columns, strings, i, log_times[i], lay_out)
                self.report.frames += int(frames.sum())
                self.report.thinned += int((~frames).sum())
        except Exception as e:  # noqa: BLE001 - reported; the run goes on without the stream
            self._fail(e)
            while self._queue.get() is not None:
                pass  # let write and close go on

    def _log_frame(self, columns, strings, i, log_time, lay_out):
        """Row i of a hand-over, on every channel, after its time; ``lay_out``: the
        function that makes its (FrameTransforms, SceneUpdate), called only if a client
        sees it, or None without a scene."""
        if not self.subscribed():
            self.report.unseen += 1
            return
        self._server.broadcast_time(log_time)
        for channel, values in zip(self._channels, columns):
            channel.log(_cdr_message(values[i]), log_time=log_time)
        for channel, rows in zip(self._texts, strings):
            channel.log(cdr_strings(rows[i]), log_time=log_time)
        if lay_out:
            for channel, message in zip(self._scene[1:], lay_out()):
                channel.log(message, log_time=log_time)

    def _pace(self, t):
        if self.realtime is None or self._hurry:
            return
        now = time.monotonic()
        if self._clock is None:
            self._clock = (now, t)
        due = self._clock[0] + (t - self._clock[1]) / self.realtime
        if now < due:
            _sleep(due - now)
        elif now - due > self.every * self._h / self.realtime:
            self.report.overruns += 1
            self.report.worst_late_s = max(self.report.worst_late_s, now - due)

    def close(self, early=False):
        """Send what is pending and queued (unpaced, the last grid row as a frame), stop
        the server; returns the ``LiveReport`` (its ``failed`` says why the stream stopped
        early, if it did).  ``early``: the run stopped before its end (an error, Ctrl-C),
        so what is queued goes out unpaced, at once."""
        self._hurry = early
        if self._error is None:
            if self._pending:
                self._pending[-1][3][-1] = True
            self._hand_on(wait=True)
        self._queue.put(None)
        self._thread.join()
        # the server first: closing a channel unadvertises it, which may overtake the
        # channel's last messages (Lichtblick then reports them on an unknown subscription)
        self._server.stop()
        for channel in self._all_channels():
            channel.close()
        self.report.dropped += self._lost_frames
        self.report.thinned += self._lost_rows
        return self.report


def _cdr_message(row):
    """The CDR message (header and float64 fields) of one row of float64 values."""
    return CDR_HEADER + np.ascontiguousarray(row, dtype="<f8").tobytes()
