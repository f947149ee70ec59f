"""The linear plant model shared by identification, design and analysis.

A model is discrete, with sample time ``ts`` [s] and ZOH inputs u [N.m or N]:

    x(k+1)   = A x(k) + B u(k)
    y_acc(k) = C_acc x(k) + D_acc u(k)      Cartesian accelerations [m/s^2]
    y_pos(k) = C_pos x(k)                   positions [m]

It is stored as JSON with the keys ``ts``, ``A``, ``B``, ``C_acc``, ``D_acc`` and
``C_pos`` (nested lists, row-major), plus ``inputs``, ``outputs`` (the
acceleration names), ``positions``, ``acc_offset`` and ``provenance``, so any
tool can read it.

``acc_offset`` [m/s^2], one value per acceleration, is what the accelerometers
read with the plant at rest (u = 0): the 1 g a real accelerometer senses and
its biases.  The model's y_acc is the reading minus it.  The identification
experiment measures it; a design copies it into the controller's
``input_offset``, which the controller subtracts from its inputs.  A file
without it (an older one, or a true model) means "unknown", not zero:
``None`` here.

``noise`` [m/s^2 per sample at ts], one value per acceleration, is the standard
deviation of the accelerometers' white noise the experiment measured; a design
takes it as the sensor noise of its Kalman filter.  ``None``: unknown.
"""
from dataclasses import dataclass, field

import numpy as np

from controllers import matrix_file

_MATRICES = ("A", "B", "C_acc", "D_acc", "C_pos")

def _shapes(arrays):
    """The shapes of a model's matrices from A's states, B's inputs and the C's rows."""
    n, m = arrays["A"].shape[0], arrays["B"].shape[1]
    p, q = arrays["C_acc"].shape[0], arrays["C_pos"].shape[0]
    return ({"A": (n, n), "B": (n, m), "C_acc": (p, n), "D_acc": (p, m), "C_pos": (q, n)},
            f"{n} states, {m} inputs, {p} accelerations, {q} positions")


@dataclass
class Model:
    """A discrete plant model; shapes A (n, n), B (n, m), C_acc (p, n), D_acc (p, m), C_pos (q, n)."""

    ts: float
    A: np.ndarray
    B: np.ndarray
    C_acc: np.ndarray
    D_acc: np.ndarray
    C_pos: np.ndarray
    inputs: list = field(default_factory=lambda: ["u1", "u2"])
    outputs: list = field(default_factory=lambda: ["y_acc1", "y_acc2"])
    positions: list = field(default_factory=lambda: ["p1", "p2"])
    #: [m/s^2] the accelerometers' rest reading, one per acceleration, or None (unknown)
    acc_offset: list = None
    provenance: dict = field(default_factory=dict)
    #: [m/s^2 per sample] the accelerometers' noise std, one per acceleration, or None
    noise: list = None

    def __post_init__(self):
        checked = matrix_file.state_space("model", {k: getattr(self, k) for k in _MATRICES},
                                          _shapes)
        for key, value in checked.items():
            setattr(self, key, value)
        self.ts = float(self.ts)
        self._check()
        if self.acc_offset is not None:
            self.acc_offset = matrix_file.vector("model: acc_offset", self.acc_offset,
                                                 self.outputs, "accelerations").tolist()
        if self.noise is not None:
            noise = matrix_file.vector("model: noise", self.noise, self.outputs, "accelerations")
            if np.any(noise < 0):
                raise ValueError(f"model: noise = {noise.tolist()}; the accelerometers' noise "
                                 f"standard deviations [m/s^2] cannot be negative.")
            self.noise = noise.tolist()

    def _check(self):
        m, p, q = self.B.shape[1], self.C_acc.shape[0], self.C_pos.shape[0]
        if not (self.ts > 0 and np.isfinite(self.ts)):
            raise ValueError(f"model: ts = {self.ts} s; the sample time must be positive.")
        for key, names, size in (("inputs", self.inputs, m), ("outputs", self.outputs, p),
                                 ("positions", self.positions, q)):
            if len(names) != size:
                raise ValueError(f"model: {len(names)} {key} names for {size} {key}.")

    @property
    def n_states(self):
        return self.A.shape[0]

    def to_control(self, output="acceleration"):
        """A python-control ``StateSpace`` with sample time ts, from u to the accelerations
        (``output="acceleration"``) or the positions (``output="position"``)."""
        import control
        if output == "acceleration":
            return control.ss(self.A, self.B, self.C_acc, self.D_acc, self.ts)
        if output == "position":
            return control.ss(self.A, self.B, self.C_pos,
                              np.zeros((self.C_pos.shape[0], self.B.shape[1])), self.ts)
        raise ValueError(f"output must be 'acceleration' or 'position', not {output!r}.")

    def to_dict(self):
        d = {"ts": self.ts, **{k: getattr(self, k).tolist() for k in _MATRICES}}
        d.update(inputs=self.inputs, outputs=self.outputs, positions=self.positions)
        if self.acc_offset is not None:
            d["acc_offset"] = self.acc_offset
        if self.noise is not None:
            d["noise"] = self.noise
        d["provenance"] = self.provenance
        return d

    def save(self, path):
        matrix_file.write(path, self.to_dict())


def load_model(path):
    """Read a model file; errors name the file and the missing or bad entry."""
    return matrix_file.read(path, ("ts", *_MATRICES),
                            ("inputs", "outputs", "positions", "acc_offset", "provenance",
                             "noise"), Model, "model")
