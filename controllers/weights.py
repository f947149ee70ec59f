"""The paper's weights and the design defaults: the one place these numbers live.

All weights are discrete transfer functions in z at the paper's sample time
``TS_PAPER`` = 1e-4 s (Sec. VIII), applied diagonally (W(z) I_2):

- W_r(z) = (z - 1) / ((z - 0.999)(z - 0.9999)), the reference model (Sec. III, VIII);
- W_s(z) = W_r(z), the sensitivity weight (Sec. VII); the working W_s has
  its zero at ``W_S_ZERO_WORKING`` instead of 1;
- W_cs(z) = 0.2 (z - 0.999) / (z - 0.99), the model-error weight on y_acc (Sec. VII).

Units.  W_s weights position errors and W_cs weights accelerations [m/s^2].
With positions in m, the printed W_cs (gain 0.2) makes the sensitivity worse,
not better; ``W_CS_GAIN_WORKING`` is the gain that reproduces the improvement
of the paper's Fig. 8 with positions in m (see docs/lqg.md for the numbers).
``POSITION_UNITS`` gives the scale of the alternative reading, positions in mm.

The weights are ``Discrete`` transfer functions, realized here with numpy
alone, so a design with the default weights never imports python-control (whose
import, with scipy.signal and matplotlib, takes longer than the design itself).
Users may pass python-control TransferFunction or StateSpace weights instead.

Working defaults of the standard problem (3.2)-(3.5): D_1 = B (process noise
enters through the inputs, true in any identified state basis), D_2 = 1e-2 I
(accelerometer noise), eps = 1e-2 (noise on the measured reference), and
R = 1e-6 I (z contains R u, so the control weight is R^T R).
"""
from dataclasses import dataclass

import numpy as np

from controllers.timing import TS_PAPER

#: (numerator, denominator) coefficients in descending powers of z
W_R = ([1.0, -1.0], list(np.polymul([1.0, -0.999], [1.0, -0.9999])))
W_CS_SHAPE = ([1.0, -0.999], [1.0, -0.99])
W_CS_GAIN_PAPER = 0.2
#: 1000x below the paper's gain: on the linkage the same sensitivities as the
#: paper's gain with positions in mm (docs/lqg.md)
W_CS_GAIN_WORKING = 2e-4
#: W_s's zero in the working setting.  The paper's W_s = W_r has it at z = 1,
#: which leaves a regulator pole of the mixed problem within ~1e-8 of the unit
#: circle, inside or outside by rounding; 1 - 1e-6 moves it to 1 - ~1e-6 and
#: changes |G_sens| at the command frequencies by < 0.1 % (docs/lqg.md)
W_S_ZERO_WORKING = 1.0 - 1e-6

#: position unit -> scale from m; "mm" multiplies positions (and commands) by 1000
POSITION_UNITS = {"m": 1.0, "mm": 1e3}

#: A mixed design for the delayed timing that keeps mixed sensitivity's tracking
#: advantage and tolerates wide gain errors under both couplings (docs/lqg.md, "Mixed
#: sensitivity that survives deployment"): W_s = (z - 0.9999)/((z - 0.995)(z - 0.999)),
#: flat over both commands and with less gain below 0.2 Hz, where the linkage's
#: nonlinearity makes DC accelerations of the sines; W_cs = 1e-4 (z - 0.999)/(z - 0.6)
#: weights high-frequency accelerations more; a cheaper control, a faster estimator.
ROBUST_MIXED = {"W_s": ([1.0, -0.9999], list(np.polymul([1.0, -0.995], [1.0, -0.999]))),
                "W_cs": ([1e-4, -1e-4 * 0.999], [1.0, -0.6]),
                "R": 6e-5, "D2": 5e-3, "eps": 1e-2, "D1": 7.0}

R_GAIN = 1e-6     # R = R_GAIN I
D2_GAIN = 1e-2    # D_2 = D2_GAIN I  [m/s^2 per unit noise]
EPS = 1e-2        # eps: noise on the reference measurement [m per unit noise]


@dataclass(frozen=True)
class Discrete:
    """A SISO discrete transfer function num(z) / den(z), coefficients in descending
    powers of z, at sample time ``dt`` [s]."""
    num: tuple
    den: tuple
    dt: float

    def __call__(self, z):
        """The value at the complex point(s) ``z``."""
        return np.polyval(self.num, z) / np.polyval(self.den, z)

    def realization(self):
        """(A, B, C, D) in controllable canonical form, the form scipy.signal.tf2ss and
        python-control (without slycot) give."""
        den = np.asarray(self.den, dtype=float)
        num = np.asarray(self.num, dtype=float) / den[0]
        den = den / den[0]
        n = len(den) - 1
        if len(num) > n + 1:
            raise ValueError(f"weights: {self} is improper (more zeros than poles).")
        num = np.concatenate([np.zeros(n + 1 - len(num)), num])
        D = num[:1]
        rest = num[1:] - D * den[1:]
        A = np.eye(n, k=-1)
        A[:1] = -den[1:]
        return A, np.eye(n, 1), rest.reshape(1, n), D.reshape(1, 1)


def _siso(coefficients, ts, gain=1.0):
    num, den = coefficients
    return Discrete(tuple(gain * np.asarray(num, dtype=float)), tuple(map(float, den)), float(ts))


def w_r(ts=TS_PAPER):
    """The reference model W_r as a SISO ``Discrete`` weight (applied as W_r I_2)."""
    return at_sample_time(_siso(W_R, TS_PAPER), ts)


def w_s(ts=TS_PAPER, zero=1.0):
    """The sensitivity weight: W_s = W_r (Sec. VIII) for ``zero`` = 1, else W_r's zero moved there."""
    num = [1.0, -zero]
    return at_sample_time(_siso((num, W_R[1]), TS_PAPER), ts)


def w_cs(gain=W_CS_GAIN_PAPER, ts=TS_PAPER):
    """The model-error weight gain (z - 0.999)/(z - 0.99); the paper's gain is 0.2."""
    return at_sample_time(_siso(W_CS_SHAPE, TS_PAPER, gain), ts)


def at_sample_time(weight, ts):
    """The SISO ``Discrete`` weight (written at its own dt) moved to sample time ``ts`` [s].

    Each pole and zero p maps to p**(ts/dt), which keeps its continuous-time
    corner frequency, and the gain scales by (ts/dt)**(poles - zeros), which
    keeps the magnitude below the corners.  At ts == dt it is returned as is.
    """
    dt = weight.dt
    if np.isclose(ts, dt, rtol=1e-12, atol=0):
        return weight
    if not (np.isfinite(ts) and ts > 0):
        raise ValueError(f"weights: ts = {ts} s; the sample time must be positive.")
    zeros, poles = np.roots(weight.num), np.roots(weight.den)
    both = np.concatenate([zeros, poles])
    if np.any(np.abs(both) <= 0) or np.any(both.real < 0):
        raise ValueError("weights: a pole or zero at or left of z = 0 has no continuous-time "
                         "equivalent; give the weight at the model's sample time instead.")
    ratio = ts / dt
    num, den = np.poly(zeros ** ratio).real, np.poly(poles ** ratio).real
    lead = weight.num[0] / weight.den[0]
    gain = lead * ratio ** (len(poles) - len(zeros))
    return Discrete(tuple(gain * num), tuple(den), float(ts))


def _is_control(weight):
    """A python-control system, recognised without importing python-control."""
    return type(weight).__module__.split(".")[0] == "control"


def describe(weight):
    """A plain, JSON-ready description of a discrete weight (SISO TF: num, den; else A, B, C, D)."""
    if isinstance(weight, Discrete):
        return {"num": list(weight.num), "den": list(weight.den), "dt": weight.dt}
    import control
    if isinstance(weight, control.TransferFunction) and weight.ninputs == weight.noutputs == 1:
        return {"num": np.asarray(weight.num[0][0], dtype=float).tolist(),
                "den": np.asarray(weight.den[0][0], dtype=float).tolist(), "dt": float(weight.dt)}
    sys = control.ss(weight)
    return {**{k: np.asarray(getattr(sys, k), dtype=float).tolist() for k in "ABCD"},
            "dt": float(weight.dt)}


def realization(weight, size, ts, name="weight"):
    """(A, B, C, D) of ``weight`` acting on ``size`` channels at sample time ``ts`` [s].

    ``weight`` is a ``Discrete`` or a discrete python-control TransferFunction or
    StateSpace.  A SISO weight is applied diagonally (W I_size, block-diagonal
    realization); a MIMO python-control system must already be size x size.
    """
    if not (isinstance(weight, Discrete) or _is_control(weight)):
        raise ValueError(f"{name}: expected a weights.Discrete or a discrete python-control "
                         f"TransferFunction or StateSpace, not {type(weight).__name__}.")
    if not (weight.dt and weight.dt is not True and np.isclose(weight.dt, ts, rtol=1e-9, atol=0)):
        raise ValueError(f"{name}: its sample time is {weight.dt}, the model's is {ts} s; "
                         f"move it with weights.at_sample_time(W, {ts}).")
    if isinstance(weight, Discrete):
        A, B, C, D = weight.realization()
        ninputs = noutputs = 1
    else:
        import control
        sys = control.ss(weight)
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float))
                      for m in (sys.A, sys.B, sys.C, sys.D))
        ninputs, noutputs = weight.ninputs, weight.noutputs
    if ninputs == noutputs == 1 and size != 1:
        eye = np.eye(size)
        return np.kron(eye, A), np.kron(eye, B), np.kron(eye, C), np.kron(eye, D)
    if ninputs != size or noutputs != size:
        raise ValueError(f"{name}: {noutputs}x{ninputs}, expected SISO or {size}x{size}.")
    return A, B, C, D


def mixed(ts=TS_PAPER, wcs_gain=W_CS_GAIN_WORKING, ws_zero=W_S_ZERO_WORKING):
    """{"W_s", "W_cs"} for ``lqg.design(..., mixed=True, **)``: W_cs of gain ``wcs_gain``
    and W_s with its zero at ``ws_zero``, at sample time ``ts`` [s]; by default the
    working weights."""
    return {"W_s": w_s(ts, ws_zero), "W_cs": w_cs(wcs_gain, ts)}


def paper_mixed(ts=TS_PAPER):
    """The printed Sec. VIII weights: W_cs gain 0.2, W_s = W_r."""
    return mixed(ts, W_CS_GAIN_PAPER, 1.0)


def robust_mixed(ts=TS_PAPER):
    """``ROBUST_MIXED`` as keyword arguments of ``lqg.design(..., mixed=True, **)``: the
    weights moved to ``ts``, R, D2, eps, and D1 as a multiple of the design model's B."""
    W_s = at_sample_time(_siso(ROBUST_MIXED["W_s"], TS_PAPER), ts)
    W_cs = at_sample_time(_siso(ROBUST_MIXED["W_cs"], TS_PAPER), ts)
    return {"W_s": W_s, "W_cs": W_cs, **{k: ROBUST_MIXED[k] for k in ("R", "D2", "eps", "D1")}}


#: The mixed-sensitivity presets by name, each a function of the sample time [s]
#: (``cosim paper``'s designs and ``cosim design --mixed`` / ``--mixed-robust``).
MIXED_PRESETS = {"paper": paper_mixed, "working": mixed, "robust": robust_mixed}
