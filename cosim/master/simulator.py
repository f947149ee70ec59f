"""The fixed-step master: steps a Diagram from t = 0 with t_k = k h.

Per step k: the blocks' inputs are copied from their sources and their outputs
evaluated, in the diagram's schedule (Gauss-Seidel or Jacobi coupling, see
``cosim.master.diagram``); the port values are recorded; then every block advances
from t_k to t_k + h.  That step is one program of ops (``cosim.master.program``), run
in C (``cosim.master.native``) or, where C cannot run an op, in Python.  Time is k h
from an integer counter, so it never drifts.

The steps run in chunks of at most ``blocks.CHUNK_TIME`` = 0.1 s of simulated
time, into a buffer of one chunk.  After each chunk the rows go to the MCAP
trace (if any), to the rows the caller keeps (all, the last seconds, or the
last row) and the progress callback is called.  Memory therefore does not grow
with the run unless the caller keeps every row; a killed process loses at most
the chunks not yet written, and Ctrl-C or SIGTERM leave a finished, readable
trace.
"""
import contextlib
import functools
import shutil
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import native
from .blocks import EndRequested, chunk_rows
from .program import PythonSteps, column_slices, initial_program, step_program


@dataclass
class Result:
    """Recorded outputs of a run.

    ``time`` has shape (N,) [s]; ``values`` has shape (N, total outputs), with
    the columns named ``"block.port"`` in ``columns``.  ``complete`` is False if
    the run stopped early (an FMU error or Ctrl-C); the rows recorded until then
    are kept.  ``texts`` holds the String outputs, ``{"block.name": (N,) str}``.
    """

    time: np.ndarray
    values: np.ndarray
    columns: list
    complete: bool = True
    #: which stepping loop ran: "C" (cosim.master.native) or "Python"
    loop: str = "Python"
    #: what a live stream did (``traces.live.LiveReport``), None without one
    live: object = None
    texts: dict = None

    def __getitem__(self, column):
        if column in (self.texts or {}):
            return self.texts[column]
        try:
            return self.values[:, self.columns.index(column)]
        except ValueError:
            raise KeyError(f"No column '{column}'; columns: "
                           f"{', '.join(self.columns + list(self.texts or {}))}.") from None


class SimulationStopped(RuntimeError):
    """A run stopped early; ``result`` holds what was recorded until then."""

    def __init__(self, message, result):
        super().__init__(message)
        self.result = result


def simulate(diagram, h, stop_time, trace=None, metadata=None, progress=None,
             use_native=True, keep="all", trace_every=1, trace_channels=None,
             trace_compression="lz4", start_time=0.0, live=None, scene=None):
    """Run ``diagram`` at step ``h`` [s] from ``start_time`` to ``stop_time`` [s].

    Parameters
    ----------
    start_time : float
        t_0 [s], >= 0 (a trace's timestamps are unsigned); the FMUs are given
        t_k = start_time + k h, the master's own blocks count k from 0.
    live : callable(channels, strings=..., trace_every=...) -> traces.live.LiveStream, optional
        Opens a live stream on the trace's channels (``trace_channels``, [(topic, fields,
        units)]) and its String outputs' (``strings``, [(topic, names)]), whose frames fall
        on recorded steps (``trace_every``); the run sends it every chunk's rows and closes
        it at its end, and ``Result.live`` holds its report.
    trace : str or Path, optional
        Write an MCAP trace there: one channel ``/<block>/outputs`` per block,
        one message per recorded step.
    metadata : dict of str, optional
        Extra entries of the trace's ``cosim`` metadata record (e.g. the system file).
    progress : callable(done, total), optional
        ``progress(k, n_steps)`` after each chunk of steps (``controllers.progress``'s
        convention; ``quarters`` turns a ``say(text)`` into one).  With a trace, k is the
        last step whose trace rows are on disk (the trace is compressed and written
        on a second thread), so a killed run keeps at least what was reported.
    use_native : bool
        Step in C when every block allows it (``cosim.master.native``); False forces
        the Python loop.
    keep : "all", float or None
        The rows the Result holds: every step ("all"; memory grows with the
        run), the last ``keep`` seconds (a ring buffer, e.g. for a live plot), or
        only the last row (None; memory independent of the run's length).
    trace_every : int
        Record every ``trace_every``-th step (k = 0, N, 2N, ...) in the trace.
    trace_channels : list of str, optional
        The blocks whose outputs the trace records (default all).
    trace_compression : str
        The trace's chunk compression, ``"lz4"`` or ``"zstd"`` (``traces.writer``).
    scene : traces.scene.SceneSpec, optional
        With a trace, record the mechanism in 3D on ``/tf`` and ``/scene`` at the spec's
        ``rate_hz`` (``traces.scene.SceneFrames``), from the recorded ports it names.

    Returns
    -------
    Result
        The kept rows at t_k = start_time + k h, N = (stop_time - start_time) / h.

    Raises
    ------
    SimulationStopped
        On a block error, KeyboardInterrupt or SIGTERM, with the partial result
        attached; the trace then holds the same rows and is finished.
    """
    blocks = diagram.order
    columns = [f"{b.name}.{p}" for b in blocks for p in b.outputs]
    stream = None
    try:  # the run owns the blocks: a refused start closes them too
        n_steps = check_times(start_time, stop_time, h)
        kept = _Kept(keep, n_steps, len(columns), h, start_time,
                     [f"{b.name}.{p}" for b in blocks for p in b.string_outputs])
        traced = _traced_blocks(blocks, trace_channels, trace_every)
        stream = (live(output_channels(traced), strings=string_channels(traced),
                       trace_every=trace_every) if live else None)
        frames = _scene_frames(scene, trace, traced, h, trace_every)
        writer = _open_trace(trace, diagram, h, n_steps, traced, trace_every,
                             {"start_time_s": repr(float(start_time)), **(metadata or {})},
                             trace_compression, frames)
    except Exception:
        for b in blocks:
            b.close()
        _closed(stream, early=True)
        raise
    chunk = chunk_rows(h)
    values = np.empty((min(chunk, n_steps + 1), len(columns)))
    traced_columns = [cols for b, cols in column_slices(blocks) if b in traced and b.outputs]
    texts = [b for b in blocks if b.string_outputs]
    stepper, k, done = None, 0, 0

    def hand_on(k0, k1):
        """Steps k0..k1-1, in rows 0.. of values, to the trace and the kept rows."""
        rows, time = values[:k1 - k0], start_time + np.arange(k0, k1) * h
        strings = {b: b.texts(k0, k1) for b in texts}  # taken every chunk: none pile up
        if writer:
            every = slice((-k0) % trace_every, None, trace_every)
            recorded = [rows[every, cols] for cols in traced_columns]
            writer.write(time[every], recorded,
                         strings=[strings[b][every] for b in texts if b in traced],
                         messages=frames.messages(time[every], recorded,
                                                  k0 + every.start) if frames else None)
        if stream:
            stream.write(time, [rows[:, cols] for cols in traced_columns], k0,
                         [strings[b] for b in texts if b in traced])
        kept.add(k0, rows, [sum((list(strings[b][i]) for b in texts), [])
                            for i in range(k1 - k0)] if texts else ())
        return k1
    try:
        with sigterm_as_interrupt():
            for b in blocks:
                b.initialize(h, n_steps, start_time)
            program = step_program(diagram, values)  # after initialize: it points into buffers
            stepper = ((use_native and native.build(program, n_steps, h))
                       or PythonSteps(program, n_steps, h))
            while k <= n_steps:
                k1 = min(k + chunk, n_steps + 1)
                for b in blocks:
                    b.prepare(k, k1)
                if k == 0:
                    PythonSteps(initial_program(diagram), 0, h)(0, 1)
                stepper(k, k1)
                done = k = hand_on(k, k1)
                if progress:
                    progress(_durable_step(writer, k - 1, h, start_time), n_steps)
    except (KeyboardInterrupt, Exception) as e:
        k = at = stepper.k if stepper else 0
        if isinstance(e, EndRequested) and k < n_steps:
            k += 1  # the ending step's outputs were read before its advance: keep its row
        if k > done:  # the complete steps of the chunk in progress
            done = hand_on(done, k)
        if (isinstance(e, EndRequested) and getattr(e, "reached_end", True) and k <= n_steps
                and stepper is not None):
            k = _finish_ended_step(diagram, program, stepper, k - 1, h, n_steps, hand_on)
        if writer and k == 0:  # refused before its first step: an existing trace stays
            writer.discard()
        reason = ("terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
                  if isinstance(e, KeyboardInterrupt) else str(e))
        raise SimulationStopped(f"Run stopped at t = {start_time + at * h:.6g} s: {reason}",
                                kept.result(columns, False, _loop_name(stepper),
                                            _closed(stream, early=True))) from e
    finally:
        for b in blocks:
            b.close()
        if writer:
            writer.close()  # after discard, nothing to do
    return kept.result(columns, True, _loop_name(stepper), _closed(stream))


def output_channels(blocks):
    """The trace's and the live stream's channels of ``blocks``: [(topic, ports, units)]; a
    block with String outputs only has none (an empty ROS 2 message no decoder reads)."""
    return [(f"/{b.name}/outputs", b.outputs, b.units) for b in blocks if b.outputs]


def string_channels(blocks):
    """The trace's channels of the String outputs of ``blocks``: [(topic, names)]."""
    return [(f"/{b.name}/strings", b.string_outputs) for b in blocks if b.string_outputs]


def _closed(stream, early=False):
    """A live stream closed (once: its report is kept), or None; ``early``: the run
    stopped before its end, so what the stream holds goes out unpaced."""
    return stream.close(early) if stream else None


def _finish_ended_step(diagram, program, stepper, k, h, n_steps, hand_on):
    """After a block ended the run in step k: the rest of step k, and the row at its end
    (k + 1), as the last row; returns the number of rows kept.  A failure there keeps the
    rows up to k and says why in the log of the error it raises, so the end stays clean."""
    steps = stepper if isinstance(stepper, PythonSteps) else PythonSteps(program, n_steps, h)
    for b in diagram.order:
        b.prepare(k + 1, k + 2)
    try:
        steps.finish(k, k, stepper.op)
    except (Exception, KeyboardInterrupt):  # noqa: BLE001 - the run ends either way
        return k + 1
    return hand_on(k + 1, k + 2)


def check_times(start_time, stop_time, h, names=("start_time", "stop_time")):
    """The number of steps of ``h`` [s] from ``start_time`` to ``stop_time`` [s]; ValueError
    naming the time that is wrong, as ``names`` call them (``step_count``'s checks, and a
    start time >= 0 s, since a trace's timestamps are unsigned, and before the stop time)."""
    if isinstance(start_time, bool) or not (np.isfinite(start_time) and 0 <= start_time
                                            < stop_time):
        raise ValueError(f"{names[0]} = {start_time!r} s: give a time >= 0 s (a trace's "
                         f"timestamps are unsigned) and before {names[1]} = {stop_time} s.")
    return step_count(stop_time - start_time, h,
                      names[1] if start_time == 0 else f"{names[1]} - {names[0]}")


def _durable_step(writer, k, h, start_time):
    """Step k, or with a trace the last step whose rows are on disk (not past k)."""
    if writer is None:
        return k
    stored = writer.stored_time_s
    return -1 if stored is None else min(k, int(round((stored - start_time) / h)))


class _Kept:
    """The rows a run keeps for its Result: all, a ring of the last seconds, or the last."""

    def __init__(self, keep, n_steps, n_columns, h, start_time, text_columns=()):
        if keep == "all":
            rows = n_steps + 1
        elif keep is None:
            rows = 1
        elif isinstance(keep, (int, float)) and np.isfinite(keep) and keep > 0:
            rows = min(n_steps + 1, max(1, int(round(keep / h))))
        else:
            raise ValueError(f"keep = {keep!r}; give \"all\", a positive number of seconds "
                             f"(the last ones) or None (the last row only).")
        # values, the time, and a pointer per String output (the texts themselves aside)
        need, free = 8 * rows * (n_columns + 1 + len(text_columns)), _available_memory()
        if free is not None and need > free:
            raise ValueError(f"keep = {keep!r}: the result would hold {rows} rows x "
                             f"{n_columns} columns = {need / 1e9:.3g} GB, more than the "
                             f"{free / 1e9:.3g} GB of memory available; keep the last seconds "
                             f"(keep = 10.0) or only the last row (keep = None).")
        self.h, self.t0, self.values, self.count = h, start_time, np.empty((rows, n_columns)), 0
        self.text_columns = list(text_columns)
        self.texts = np.full((rows, len(self.text_columns)), "", dtype=object)

    def add(self, k0, rows, texts):
        """Steps k0 .. k0 + len(rows) - 1 (k0 is the next step after the last added), and
        their String outputs (one list of str per row)."""
        size, end = len(self.values), k0 + len(rows)
        first = max(k0, end - size)  # earlier rows of this chunk would be overwritten anyway
        at = np.arange(first, end) % size
        self.values[at] = rows[first - k0:]
        if self.text_columns:
            self.texts[at] = texts[first - k0:]
        self.count = end

    def result(self, columns, complete, loop, live=None):
        size = len(self.values)
        start = max(0, self.count - size)
        order = np.arange(start, self.count) % size
        texts = {c: self.texts[order, i].astype(str) for i, c in enumerate(self.text_columns)}
        return Result(self.t0 + np.arange(start, self.count) * self.h, self.values[order], columns,
                      complete=complete, loop=loop, live=live, texts=texts)


def _available_memory():
    """MemAvailable [bytes] from /proc/meminfo, or None where there is none."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


#: The smallest size of a compressed trace relative to its records (lz4 gives 0.50 and
#: zstd 0.44 on the linkage): a run whose trace surely does not fit is refused.
SMALLEST_COMPRESSION = 0.25


def _check_disk(path, rows, writer_step_bytes):
    """Refuse a trace that could not fit on the disk even at the best compression."""
    need = SMALLEST_COMPRESSION * rows * writer_step_bytes
    free = shutil.disk_usage(Path(path).parent if str(Path(path).parent) else ".").free
    if need > free:
        raise ValueError(f"trace {path}: {rows} recorded steps of {writer_step_bytes} bytes "
                         f"would take at least {need / 1e9:.3g} GB (compressed), more than "
                         f"the {free / 1e9:.3g} GB free there; record fewer steps ([trace] "
                         f"every = N, channels = [...]) or a shorter run.")


def _loop_name(stepper):
    return "C" if isinstance(stepper, native.NativeSteps) else "Python"


#: The most steps a run may take: 1e10 steps of 1e-4 s are 11.6 days simulated, longer
#: than any run this master is for; beyond it a typo (stop_time = 1e308) would end in an
#: OverflowError or a run that never ends.
MAX_STEPS = 10**10


def step_count(duration, h, what="stop_time"):
    """The number of steps of ``h`` [s] that make ``duration`` [s] (``what`` names it in
    errors): both finite and positive, ``duration`` a whole multiple of ``h``, at most
    MAX_STEPS steps."""
    if not (np.isfinite(h) and h > 0 and np.isfinite(duration) and duration > 0):
        raise ValueError(f"{what} = {duration} s with step {h} s: both must be finite and "
                         f"positive.")
    if duration / h > MAX_STEPS:
        raise ValueError(f"{what} = {duration:g} s is too many steps of {h:g} s "
                         f"({duration / h:.3g}); at most {MAX_STEPS:.0e} steps "
                         f"({MAX_STEPS * h:.4g} s) are run.")
    n_steps = int(round(duration / h))
    if n_steps < 1 or abs(n_steps * h - duration) > 1e-9 * max(1.0, duration):
        raise ValueError(f"{what} = {duration} s must be a positive whole multiple of the "
                         f"step {h} s.")
    return n_steps


def _traced_blocks(blocks, channels, every):
    """The blocks a trace records, checked: known names, ``every`` a whole number >= 1."""
    if not (isinstance(every, (int, np.integer)) and not isinstance(every, bool) and every >= 1):
        raise ValueError(f"trace every = {every!r}; give a whole number of steps >= 1.")
    names = [b.name for b in blocks if b.outputs or b.string_outputs]
    if channels is None:
        return [b for b in blocks if b.name in names]
    unknown = [c for c in channels if c not in names]
    if unknown or not channels:
        raise ValueError(f"trace channels {list(channels)!r}: "
                         + (f"no block {', '.join(map(repr, unknown))}" if unknown else "none given")
                         + f"; blocks with outputs: {', '.join(names)}.")
    return [b for b in blocks if b.name in channels]


def _scene_frames(scene, trace, traced, h, every):
    """The trace's ``traces.scene.SceneFrames``, or None without a trace or a scene."""
    if scene is None or trace is None:
        return None
    from traces.scene import SceneFrames
    return SceneFrames(scene, output_channels(traced), h, every)


def _open_trace(path, diagram, h, n_steps, traced, every, metadata, compression, frames):
    if path is None:
        return None
    from traces.scene import message_channels
    from traces.writer import TraceWriter, step_bytes
    _check_disk(path, n_steps // every + 1, step_bytes([len(b.outputs) for b in traced
                                                        if b.outputs]))
    channels = output_channels(traced)
    options = {"trace_every": str(every), "trace_channels": ", ".join(b.name for b in traced)}
    if frames:
        options["scene_every"] = str(frames.every)
    return TraceWriter(path, channels, {**run_metadata(diagram, h), **options, **(metadata or {})},
                       compression=compression, string_channels=string_channels(traced),
                       message_channels=message_channels() if frames else ())


def run_metadata(diagram, h):
    """What a trace needs to be understood and replayed: step, wiring, FMUs, versions."""
    meta = {"step_size_s": repr(h), "coupling": diagram.coupling,
            "blocks": ", ".join(f"{b.name}:{type(b).__name__}" for b in diagram.order),
            "connections": "; ".join(f"{src.name}.{src.outputs[j]} -> {dst.name}.{dst.inputs[i]}"
                                     for (dst, i), (src, j) in diagram.sources.items())}
    for b in diagram.order:
        if hasattr(b, "instance"):
            meta[f"fmu.{b.name}.guid"] = b.instance.md.guid
            meta[f"fmu.{b.name}.path"] = str(b.path)
            meta[f"fmu.{b.name}.start_values"] = repr(b.start_values)
            solver = getattr(b, "solver", None)  # a Model Exchange block: how it integrates
            meta[f"fmu.{b.name}.interface"] = "ModelExchange" if solver else "CoSimulation"
            if solver:
                meta[f"fmu.{b.name}.solver"] = solver.describe()
    meta["version.linkage-cosim"] = _own_version()
    for package in ("fmpy", "numpy", "scipy", "control", "lz4", "zstandard"):
        meta[f"version.{package}"] = _version(package)
    return meta


def _version(module):
    """The version of a module this run loaded; one it did not load played no part in it
    (and looking it up through importlib.metadata costs a tenth of a second)."""
    loaded = sys.modules.get(module)
    return "not loaded" if loaded is None else str(getattr(loaded, "__version__", "unknown"))


@functools.cache
def _own_version():
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("linkage-cosim")
    except PackageNotFoundError:
        return "not installed (a source tree)"


class Terminated(KeyboardInterrupt):
    """SIGTERM during a run: a KeyboardInterrupt, so it gets Ctrl-C's clean-up (a finished
    trace); the command line exits with 143 (128 + SIGTERM) for it, 130 for Ctrl-C."""


#: Exit statuses of an interrupted command, by convention 128 + the signal.
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


def interrupted_status(error):
    """The exit status for a KeyboardInterrupt (Ctrl-C, or SIGTERM as Terminated)."""
    return EXIT_TERMINATED if isinstance(error, Terminated) else EXIT_INTERRUPTED


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Turn SIGTERM into Terminated, so a terminated run finishes its trace."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise Terminated(f"signal {signum}")
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
