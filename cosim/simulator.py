"""The fixed-step master: steps a Diagram from t = 0 with t_k = k h.

Per step k: the blocks' inputs are copied from their sources and their outputs
evaluated, in the diagram's schedule (Gauss-Seidel or Jacobi coupling, see
``cosim.diagram``); the port values are recorded; then every block advances
from t_k to t_k + h.  Time is k h from an integer counter, so it
never drifts.

The steps run in chunks of at most 0.1 s of simulated time.  After each chunk
the recorded rows go to the MCAP trace (if any) and the progress callback is
called, so a killed process loses at most one chunk and Ctrl-C or SIGTERM
leave a finished, readable trace.
"""
import contextlib
import signal
import threading
from dataclasses import dataclass

import numpy as np

from . import native

#: Longest chunk of simulated time between trace writes [s].
CHUNK_TIME = 0.1


@dataclass
class Result:
    """Recorded outputs of a run.

    ``time`` has shape (N,) [s]; ``values`` has shape (N, total outputs), with
    the columns named ``"block.port"`` in ``columns``.  ``complete`` is False if
    the run stopped early (an FMU error or Ctrl-C); the rows recorded until then
    are kept.
    """

    time: np.ndarray
    values: np.ndarray
    columns: list
    complete: bool = True
    #: which stepping loop ran: "C" (cosim.native) or "Python"
    loop: str = "Python"

    def __getitem__(self, column):
        try:
            return self.values[:, self.columns.index(column)]
        except ValueError:
            raise KeyError(f"No column '{column}'; columns: {', '.join(self.columns)}.") from None


class SimulationStopped(RuntimeError):
    """A run stopped early; ``result`` holds what was recorded until then."""

    def __init__(self, message, result):
        super().__init__(message)
        self.result = result


class PythonSteps:
    """Steps k0 <= k < k1 of a diagram in Python; ``k`` is the step in progress.

    It runs ``diagram.schedule`` (see ``cosim.diagram``).  ``native.build``
    runs the same schedule in C for diagrams whose blocks it knows; this is the
    reference it is tested against.
    """

    def __init__(self, diagram, values, n_steps):
        blocks = diagram.order

        def buffers(copies):
            return [(dst.u, i, src.y, j) for dst, i, src, j in copies]
        self.plan = [(b, buffers(copies)) for b, copies in diagram.schedule.early]
        self.late = [(b, buffers(copies)) for b, copies in diagram.schedule.late]
        self.record = [(b.y, cols) for b, cols in column_slices(blocks)]
        self.blocks, self.values, self.n_steps, self.k = blocks, values, n_steps, 0

    def __call__(self, k0, k1):
        values, n_steps = self.values, self.n_steps
        for k in range(k0, k1):
            self.k = k
            for b, copies in self.plan:
                for u, i, y, j in copies:
                    u[i] = y[j]
                b.output(k)
            for b, copies in self.late:  # inputs that arrive after every output
                for u, i, y, j in copies:
                    u[i] = y[j]
            row = values[k]
            for y, cols in self.record:
                row[cols] = y
            if k < n_steps:
                for b in self.blocks:
                    b.advance(k)
        self.k = k1


def column_slices(blocks):
    """[(block, slice of its output columns)] in the recorded ``values``."""
    out, start = [], 0
    for b in blocks:
        out.append((b, slice(start, start + len(b.outputs))))
        start += len(b.outputs)
    return out


def simulate(diagram, h, stop_time, trace=None, metadata=None, progress=None,
             use_native=True):
    """Run ``diagram`` at step ``h`` [s] from 0 to ``stop_time`` [s].

    Parameters
    ----------
    trace : str or Path, optional
        Write an MCAP trace there: one channel ``/<block>/outputs`` per block,
        one message per step.
    metadata : dict of str, optional
        Extra entries of the trace's ``cosim`` metadata record (e.g. the system file).
    progress : callable, optional
        ``progress(k, n_steps)`` after each chunk of steps.
    use_native : bool
        Step in C when every block allows it (``cosim.native``); False forces
        the Python loop.

    Returns
    -------
    Result
        Rows at t_k = k h for k = 0 .. N, N = stop_time / h.

    Raises
    ------
    SimulationStopped
        On a block error, KeyboardInterrupt or SIGTERM, with the partial result
        attached; the trace then holds the same rows and is finished.
    """
    blocks = diagram.order
    try:  # the run owns the blocks: a refused start closes them too
        n_steps = _step_count(h, stop_time)
        writer = _open_trace(trace, diagram, h, metadata)
    except Exception:
        for b in blocks:
            b.close()
        raise
    columns = [f"{b.name}.{p}" for b in blocks for p in b.outputs]
    values = np.empty((n_steps + 1, len(columns)))
    time = np.arange(n_steps + 1) * h
    traced = [cols for b, cols in column_slices(blocks) if b.outputs]
    chunk = max(1, int(round(CHUNK_TIME / h)))
    stepper, k = PythonSteps(diagram, values, n_steps), 0
    try:
        with _sigterm_as_interrupt():
            for b in blocks:
                b.initialize(h, n_steps)
            stepper = (use_native and native.build(diagram, values, n_steps, h)) or stepper
            while k <= n_steps:
                k1 = min(k + chunk, n_steps + 1)
                stepper(k, k1)
                if writer:
                    writer.write(time[k:k1], [values[k:k1, cols] for cols in traced])
                k = k1
                if progress:
                    progress(k - 1, n_steps)
    except (KeyboardInterrupt, Exception) as e:
        k = stepper.k
        if writer and k > 0:
            done = writer.rows_written
            writer.write(time[done:k], [values[done:k, cols] for cols in traced])
        partial = Result(time[:k].copy(), values[:k].copy(), columns, complete=False,
                         loop=_loop_name(stepper))
        reason = "interrupted" if isinstance(e, KeyboardInterrupt) else str(e)
        raise SimulationStopped(f"Run stopped at t = {k * h:.6g} s: {reason}", partial) from e
    finally:
        for b in blocks:
            b.close()
        if writer:
            writer.close()
    return Result(time, values, columns, loop=_loop_name(stepper))


def _loop_name(stepper):
    return "Python" if isinstance(stepper, PythonSteps) else "C"


def _step_count(h, stop_time):
    n_steps = int(round(stop_time / h)) if h > 0 else 0
    if n_steps < 1 or abs(n_steps * h - stop_time) > 1e-9 * max(1.0, stop_time):
        raise ValueError(f"stop_time {stop_time} s must be a positive whole multiple of the "
                         f"step {h} s.")
    return n_steps


def _open_trace(path, diagram, h, metadata):
    if path is None:
        return None
    from traces.writer import TraceWriter
    blocks = diagram.order
    channels = [(f"/{b.name}/outputs", b.outputs, b.units) for b in blocks if b.outputs]
    return TraceWriter(path, channels, {**run_metadata(diagram, h), **(metadata or {})})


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
    for package in ("linkage-cosim", "fmpy", "numpy", "scipy", "control", "mcap"):
        meta[f"version.{package}"] = _version(package)
    return meta


def _version(package):
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(package)
    except PackageNotFoundError:
        return "not installed"


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """Turn SIGTERM into KeyboardInterrupt, so a terminated run finishes its trace."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
