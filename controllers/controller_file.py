"""The controller file (JSON) that design writes and the master and the FMU export read.

A controller is discrete, with sample time ``ts`` [s]:

    x_c(k+1) = A x_c(k) + B v(k),   u(k) = C x_c(k) + D v(k)

with v = the ``inputs`` (by default y_acc1, y_acc2 [m/s^2], r1, r2 [m]) and u =
the ``outputs`` (u1, u2, torques [N.m] or forces [N]).  The keys are ``ts``,
``A``, ``B``, ``C``, ``D`` (nested lists, row-major), ``inputs``, ``outputs`` and
``provenance``.
"""
from dataclasses import dataclass, field

import numpy as np

from controllers import matrix_file
from controllers.timing import TIMINGS, check

_MATRICES = ("A", "B", "C", "D")


@dataclass
class Controller:
    """A discrete controller; shapes A (n, n), B (n, m), C (p, n), D (p, m)."""

    ts: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: list = field(default_factory=lambda: ["y_acc1", "y_acc2", "r1", "r2"])
    outputs: list = field(default_factory=lambda: ["u1", "u2"])
    #: the sample timing the design assumed, one of controllers.timing.TIMINGS
    timing: str = "paper"
    #: subtracted from the inputs before use, shape (m,); default zeros
    input_offset: np.ndarray = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        try:
            self.ts = float(self.ts)
        except (TypeError, ValueError):
            raise ValueError(f"controller: ts = {self.ts!r}; it must be a number [s].") from None
        if not (np.isfinite(self.ts) and self.ts > 0):
            raise ValueError(f"controller: ts = {self.ts} s; the sample time must be positive.")
        checked = matrix_file.state_space("controller", {k: getattr(self, k) for k in _MATRICES},
                                          matrix_file.abcd_shapes)
        for key, value in checked.items():
            setattr(self, key, value)
        m, p = self.B.shape[1], self.C.shape[0]
        if len(self.inputs) != m or len(self.outputs) != p:
            raise ValueError(f"controller: {len(self.inputs)} input and {len(self.outputs)} "
                             f"output names for {m} inputs and {p} outputs.")
        check(self.timing, TIMINGS, "controller: timing")
        self.input_offset = (np.zeros(m) if self.input_offset is None else matrix_file.vector(
            "controller: input_offset", self.input_offset, self.inputs, "inputs"))

    @property
    def n_states(self):
        return self.A.shape[0]

    def to_control(self):
        """A python-control ``StateSpace`` with sample time ts, from the inputs to u."""
        import control
        return control.ss(self.A, self.B, self.C, self.D, self.ts)

    def to_dict(self):
        return {"ts": self.ts, **{k: getattr(self, k).tolist() for k in _MATRICES},
                "inputs": self.inputs, "outputs": self.outputs, "timing": self.timing,
                "input_offset": self.input_offset.tolist(), "provenance": self.provenance}

    def save(self, path):
        matrix_file.write(path, self.to_dict())


def load_controller(path):
    """Read a controller file; errors name the file and the missing or bad entry."""
    return matrix_file.read(path, ("ts", *_MATRICES),
                            ("inputs", "outputs", "timing", "input_offset", "provenance"),
                            Controller, "controller")
