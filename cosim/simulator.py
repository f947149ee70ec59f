"""The fixed-step master: steps a Diagram from t = 0 with t_k = k h.

Per step k: every block's inputs are copied from their sources and its outputs
evaluated, in the diagram's order; the port values are recorded; then every
block advances from t_k to t_k + h.  Time is k h from an integer counter, so it
never drifts.
"""
from dataclasses import dataclass

import numpy as np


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

    def __getitem__(self, column):
        return self.values[:, self.columns.index(column)]


class SimulationStopped(RuntimeError):
    """A run stopped early; ``result`` holds what was recorded until then."""

    def __init__(self, message, result):
        super().__init__(message)
        self.result = result


def simulate(diagram, h, stop_time):
    """Run ``diagram`` at step ``h`` [s] from 0 to ``stop_time`` [s].

    Returns
    -------
    Result
        Rows at t_k = k h for k = 0 .. N, N = stop_time / h.

    Raises
    ------
    SimulationStopped
        On a block error or KeyboardInterrupt, with the partial result attached.
    """
    n_steps = int(round(stop_time / h))
    if n_steps < 1 or abs(n_steps * h - stop_time) > 1e-9 * max(1.0, stop_time):
        raise ValueError(f"stop_time {stop_time} s must be a positive whole multiple of the "
                         f"step {h} s.")
    blocks = diagram.order
    copies = {b: [(b.u, i, src.y, j) for (dst, i), (src, j) in diagram.sources.items()
                  if dst is b] for b in blocks}
    plan = [(b, copies[b] if b.feedthrough else []) for b in blocks]
    late = [(b, copies[b]) for b in blocks if not b.feedthrough and copies[b]]
    columns = [f"{b.name}.{p}" for b in blocks for p in b.outputs]
    slices, start = [], 0
    for b in blocks:
        slices.append((b.y, slice(start, start + len(b.outputs))))
        start += len(b.outputs)
    values = np.empty((n_steps + 1, start))
    k = 0
    try:
        for b in blocks:
            b.initialize(h, n_steps)
        for k in range(n_steps + 1):
            for b, copies in plan:
                for u, i, y, j in copies:
                    u[i] = y[j]
                b.output(k)
            for b, copies in late:  # strictly proper blocks read their inputs after all outputs
                for u, i, y, j in copies:
                    u[i] = y[j]
            row = values[k]
            for y, cols in slices:
                row[cols] = y
            if k < n_steps:
                for b in blocks:
                    b.advance(k)
    except (KeyboardInterrupt, Exception) as e:
        partial = Result(np.arange(k) * h, values[:k].copy(), columns, complete=False)
        reason = "interrupted" if isinstance(e, KeyboardInterrupt) else str(e)
        raise SimulationStopped(f"Run stopped at t = {k * h:.6g} s: {reason}", partial) from e
    finally:
        for b in blocks:
            b.close()
    return Result(np.arange(n_steps + 1) * h, values, columns)
