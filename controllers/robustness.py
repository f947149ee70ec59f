"""How fragile a controller is: the robustness report the paper does not give.

For a plant model and a controller (see ``analysis.closed_loop``), the
spectral radius of A_c (the controller on its own), and under each coupling of
``controllers.timing.COUPLINGS`` (Gauss-Seidel: the sample holds u(k); Jacobi:
it holds u(k-1), as in libcosim, ecos and fmpy.ssp):

- the closed loop's spectral radius, its margin 1 - rho from the unit circle,
  and its slowest time constant;
- the accelerometer gain errors it survives: C_acc and D_acc scaled by
  (1 + d), and D_acc alone scaled by (1 + d).  The range is the interval of d
  around 0 where the closed loop stays stable, found by doubling |d| from 1e-6
  until unstable and bisecting; islands of stability beyond the first
  instability are not looked for.  Two criteria: "strict", 1 - rho(A_cl) >
  h2.STABILITY_MARGIN; and "fast", no mode grows faster than exp(t / 1000 s).
  They differ when the nominal loop has real poles within ~1e-9 of z = 1 (the
  mixed designs do: DC position is invisible to accelerometers), which a tiny
  gain error pushes just outside, into a drift with a time constant of hours;
- the balanced (skew 0) disk margin of each loop at the plant input, the
  others closed: alpha_i = 1 / max_f |S_i - 1/2| with S_i = [(I - K G)^-1]_ii,
  giving the gain range [(1 - alpha/2)/(1 + alpha/2), (1 + alpha/2)/(1 - alpha/2)]
  and the phase margin 2 atan(alpha/2);
- the peak of each diagonal entry of G_sens and of its largest singular value.

Frequency peaks are taken on ``analysis.frequency_grid`` (0.01 Hz to Nyquist)
and refined by a finer grid around the peak.

``report`` gives a ``RobustnessReport``; its ``summary()`` is what ``lqg.design`` stores
in a controller file's provenance, and ``of(controller)`` reads it back.
"""
from dataclasses import asdict, dataclass

import numpy as np

from . import analysis
from .h2 import STABILITY_MARGIN, spectral_radius
from .timing import COUPLINGS, NOMINAL_COUPLING, TIMINGS

#: how each coupling is named in reports
COUPLING_LABELS = {"gauss-seidel": "Gauss-Seidel coupling (our master's default; the sample "
                                   "holds u(k))",
                   "jacobi": "Jacobi coupling (libcosim, ecos, fmpy.ssp; the sample holds "
                             "u(k-1))"}

GAIN_ERROR_LIMITS = (-0.99, 10.0)  # d is searched within these
BISECTION_STEPS = 30
SLOW_GROWTH_S = 1000.0  # [s] the "fast" criterion tolerates growth slower than exp(t / this)
#: where ``lqg.design`` stores the report's ``summary()`` in a controller's provenance
PROVENANCE_KEY = "robustness"
#: the note of a loop too near the unit circle for margins to mean anything
NO_MARGINS = "closed loop not stable by the margin; no margins computed"


@dataclass
class GainErrorRange:
    """The stable intervals [d_low, d_high] of a gain error d (``gain_error_range``)."""

    strict: list  # 1 - rho(A_cl) > h2.STABILITY_MARGIN
    fast: list    # no mode grows faster than exp(t / SLOW_GROWTH_S)

    @classmethod
    def from_summary(cls, data, where):
        return _read(cls, data, where, strict=_PAIR, fast=_PAIR)


@dataclass
class DiskMargin:
    """The balanced disk margin of one loop at the plant input (``disk_margins``)."""

    loop: str                # the plant input
    alpha: float
    gain_range: list         # [low, high]; high None when unbounded (alpha >= 2)
    phase_margin_deg: float  # [deg]
    at_hz: float             # [Hz] where |S_i - 1/2| peaks

    @classmethod
    def from_summary(cls, data, where):
        return _read(cls, data, where, loop=_TEXT, alpha=_NUMBER, gain_range=_GAINS,
                     phase_margin_deg=_NUMBER, at_hz=_NUMBER)


@dataclass
class Peak:
    """The largest value of a frequency response's magnitude and where it is."""

    peak: float
    at_hz: float  # [Hz]

    @classmethod
    def from_summary(cls, data, where):
        return _read(cls, data, where, peak=_NUMBER, at_hz=_NUMBER)


@dataclass
class CouplingReport:
    """The closed loop under one coupling (``coupling_report``): its stability and, when it
    is stable by h2.STABILITY_MARGIN, its margins; otherwise ``note`` says why there are none."""

    closed_loop_spectral_radius: float
    slowest_time_constant_s: float  # [s]; inf when unstable
    note: str = None
    acc_gain_error_range: GainErrorRange = None    # C_acc and D_acc scaled by 1 + d
    d_acc_gain_error_range: GainErrorRange = None  # D_acc alone scaled by 1 + d
    disk_margins_at_input: list = None             # a DiskMargin per plant input
    sensitivity_peaks: dict = None                 # {"S11": Peak, ..., "sigma_max": Peak}

    @property
    def closed_loop_1_minus_radius(self):
        return 1 - self.closed_loop_spectral_radius

    @property
    def stable(self):
        return bool(self.closed_loop_spectral_radius < 1)

    def summary(self):
        """JSON-ready, keyed by the field names; the margins only when computed, the note
        only when there is one."""
        out = {"closed_loop_spectral_radius": self.closed_loop_spectral_radius,
               "closed_loop_1_minus_radius": self.closed_loop_1_minus_radius,
               "slowest_time_constant_s": self.slowest_time_constant_s, "stable": self.stable}
        if self.note is not None:
            out["note"] = self.note
        if self.acc_gain_error_range is not None:
            out.update(acc_gain_error_range=asdict(self.acc_gain_error_range),
                       d_acc_gain_error_range=asdict(self.d_acc_gain_error_range),
                       disk_margins_at_input=[asdict(m) for m in self.disk_margins_at_input],
                       sensitivity_peaks={k: asdict(p) for k, p in self.sensitivity_peaks.items()})
        return out

    @classmethod
    def from_summary(cls, data, where):
        """The report ``summary`` wrote; ``closed_loop_1_minus_radius`` and ``stable``
        follow from the spectral radius and are not read."""
        report = _read(cls, data, where, closed_loop_spectral_radius=_NUMBER,
                       slowest_time_constant_s=_NUMBER)
        if "note" in data:
            report.note = _entry(data, "note", where, *_TEXT)
        if "acc_gain_error_range" in data:  # the margins were computed
            report.acc_gain_error_range, report.d_acc_gain_error_range = (
                GainErrorRange.from_summary(_entry(data, key, where, *_OBJECT), f"{where}.{key}")
                for key in ("acc_gain_error_range", "d_acc_gain_error_range"))
            report.disk_margins_at_input = [
                DiskMargin.from_summary(m, f"{where}.disk_margins_at_input[{i}]")
                for i, m in enumerate(_entry(data, "disk_margins_at_input", where, *_LIST))]
            report.sensitivity_peaks = {
                k: Peak.from_summary(p, f"{where}.sensitivity_peaks.{k}")
                for k, p in _entry(data, "sensitivity_peaks", where, *_OBJECT).items()}
        return report

    def lines(self):
        """Plain-text lines: stability, then the gain-error ranges, disk margins and peaks."""
        head = f"closed loop: rho(A_cl) = 1 {-self.closed_loop_1_minus_radius:+.3g}, "
        if not self.stable:
            return [head + "UNSTABLE: a run coupled this way diverges"]
        if self.note is not None:
            return [head + self.note]
        lines = [head + f"slowest time constant {self.slowest_time_constant_s:.3g} s, stable"]
        for gains, text in (
                (self.acc_gain_error_range, "accelerometer gain error (C_acc, D_acc x (1+d))"),
                (self.d_acc_gain_error_range, "feedthrough error (D_acc alone x (1+d))        ")):
            (lo, hi), (flo, fhi) = gains.strict, gains.fast
            lines.append(f"{text}: stable for d in [{100 * lo:+.3g} %, {100 * hi:+.3g} %]; no "
                         f"growth faster than e^(t/{SLOW_GROWTH_S:g} s) for [{100 * flo:+.3g} %, "
                         f"{100 * fhi:+.3g} %]")
        for dm in self.disk_margins_at_input:
            high = "inf" if dm.gain_range[1] is None else f"{dm.gain_range[1]:.3g}"
            lines.append(f"disk margin at input {dm.loop}: alpha = {dm.alpha:.3g} (gain "
                         f"{dm.gain_range[0]:.3g} to {high}, phase "
                         f"+-{dm.phase_margin_deg:.3g} deg), worst at {dm.at_hz:.4g} Hz")
        for key, pk in self.sensitivity_peaks.items():
            lines.append(f"sensitivity peak {key}: {pk.peak:.4g} "
                         f"({20 * np.log10(pk.peak):.3g} dB) at {pk.at_hz:.4g} Hz")
        return lines


@dataclass
class RobustnessReport:
    """``report``'s result: the controller alone and the closed loop under each coupling."""

    controller_spectral_radius: float  # rho(A_c)
    timing: str                        # the controller's, one of controllers.timing.TIMINGS
    couplings: dict                    # {coupling: CouplingReport}

    @property
    def nominal_coupling(self):
        """The coupling under which the timing's design model is exact."""
        return NOMINAL_COUPLING[self.timing]

    def summary(self):
        """JSON-ready, keyed by the field names (and ``nominal_coupling``)."""
        return {"controller_spectral_radius": self.controller_spectral_radius,
                "timing": self.timing, "nominal_coupling": self.nominal_coupling,
                "couplings": {c: rep.summary() for c, rep in self.couplings.items()}}

    @classmethod
    def from_summary(cls, data, where):
        """The report ``summary`` wrote, read back (e.g. from a controller file's provenance).

        Parameters
        ----------
        data : dict
            The summary, as JSON gives it back.
        where : str
            Where it comes from (a file and its field), for the messages.

        Raises
        ------
        ValueError
            Naming ``where``, the field at fault and what is valid there.
        """
        timing = _entry(data, "timing", where, lambda v: isinstance(v, str) and v in TIMINGS,
                        f"one of {', '.join(TIMINGS)}")
        couplings = _entry(data, "couplings", where,
                           lambda v: isinstance(v, dict) and set(v) <= set(COUPLINGS),
                           f"an object with an entry per coupling of {', '.join(COUPLINGS)}")
        return cls(_entry(data, "controller_spectral_radius", where, *_NUMBER), timing,
                   {c: CouplingReport.from_summary(rep, f"{where}.couplings.{c}")
                    for c, rep in couplings.items()})

    def lines(self):
        """Plain-text lines, fragility first, one block per coupling."""
        rho = self.controller_spectral_radius
        lines = [f"timing '{self.timing}' (its design model is exact under "
                 f"{self.nominal_coupling} coupling); controller spectral radius rho(A_c) = "
                 f"{rho:.4g}{'  (the controller alone is unstable)' if rho > 1 + 1e-9 else ''}"]
        for coupling, rep in self.couplings.items():
            lines.append(f"under {COUPLING_LABELS[coupling]}:")
            lines += ["  " + line for line in rep.lines()]
        return lines


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


#: (check, what is valid) of the entries of a summary
_NUMBER = (_is_number, "a number")
_TEXT = (lambda v: isinstance(v, str), "a string")
_OBJECT = (lambda v: isinstance(v, dict), "a JSON object")
_LIST = (lambda v: isinstance(v, list), "a list")
_PAIR = (lambda v: isinstance(v, list) and len(v) == 2 and all(map(_is_number, v)),
         "[low, high], two numbers")
_GAINS = (lambda v: isinstance(v, list) and len(v) == 2 and _is_number(v[0])
          and (v[1] is None or _is_number(v[1])), "[low, high], numbers (high null if unbounded)")


def _entry(data, key, where, check, valid):
    """data[key] if ``check`` passes it; else a ValueError naming ``where``.key and ``valid``."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} = {data!r:.60}; it must be a JSON object.")
    if key not in data:
        raise ValueError(f"{where} lacks {key}, {valid}.")
    if not check(data[key]):
        raise ValueError(f"{where}.{key} = {data[key]!r:.60}; give {valid}.")
    return data[key]


def _read(cls, data, where, **kinds):
    """``cls`` of the entries ``kinds`` names, each checked by its (check, what is valid)."""
    return cls(**{key: _entry(data, key, where, *kind) for key, kind in kinds.items()})


def of(controller, where="controller"):
    """The robustness report ``lqg.design`` stored in ``controller``'s provenance, or None
    when it holds none (a controller file made elsewhere).

    Raises
    ------
    ValueError
        When the stored report is malformed, naming ``where`` (e.g. the file) and the field.
    """
    data = controller.provenance.get(PROVENANCE_KEY)
    return None if data is None else RobustnessReport.from_summary(
        data, f"{where}: provenance {PROVENANCE_KEY}")


def report(plant, controller):
    """The robustness report of ``controller`` on ``plant``, under both couplings.

    Returns
    -------
    RobustnessReport
    """
    return RobustnessReport(spectral_radius(controller.A), controller.timing,
                            {c: coupling_report(plant, controller, c) for c in COUPLINGS})


def stability(plant, controller, coupling="gauss-seidel"):
    """The closed loop's spectral radius and slowest time constant [s] under ``coupling``,
    without margins.

    Returns
    -------
    CouplingReport
    """
    rho = spectral_radius(analysis.closed_loop(plant, controller, coupling)[0])
    return CouplingReport(rho, float(np.inf if rho >= 1 else -plant.ts / np.log(rho)))


def coupling_report(plant, controller, coupling):
    """Stability, gain-error ranges, disk margins and sensitivity peaks under ``coupling``.

    Returns
    -------
    CouplingReport
    """
    out = stability(plant, controller, coupling)
    if not out.stable or out.closed_loop_1_minus_radius <= STABILITY_MARGIN:
        out.note = NO_MARGINS
        return out
    out.acc_gain_error_range, out.d_acc_gain_error_range = (
        GainErrorRange(gain_error_range(plant, controller, which, coupling=coupling),
                       gain_error_range(plant, controller, which, SLOW_GROWTH_S, coupling))
        for which in ("acc_gain", "feedthrough_gain"))
    out.disk_margins_at_input = disk_margins(plant, controller, coupling)
    out.sensitivity_peaks = sensitivity_peaks(plant, controller, coupling)
    return out


def gain_error_range(plant, controller, which="acc_gain", growth_s=None, coupling="gauss-seidel"):
    """[d_low, d_high]: the stable interval of the gain error d around 0.

    ``which`` is "acc_gain" (C_acc and D_acc scaled by 1 + d) or
    "feedthrough_gain" (D_acc alone).  With ``growth_s`` [s], modes growing
    slower than exp(t / growth_s) count as stable.  An end at the search limit
    means no instability was found up to it.
    """
    bound = 1 - STABILITY_MARGIN if growth_s is None else np.exp(plant.ts / growth_s)

    def stable(d):
        A_cl = analysis.closed_loop(plant, controller, coupling, **{which: 1.0 + d})[0]
        return spectral_radius(A_cl) < bound

    ends = []
    for sign, limit in ((-1, GAIN_ERROR_LIMITS[0]), (1, GAIN_ERROR_LIMITS[1])):
        good, d = 0.0, sign * 1e-6
        while abs(d) < abs(limit) and stable(d):
            good, d = d, 2 * d
        if abs(d) >= abs(limit):
            d = limit
            if stable(d):
                ends.append(float(limit))
                continue
        bad = d
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (good + bad)
            good, bad = (mid, bad) if stable(mid) else (good, mid)
        ends.append(float(good))
    return ends


def input_sensitivity(plant, controller, coupling="gauss-seidel"):
    """(A, B, C, D) of S_in = (I - K G)^-1, from a disturbance at the plant input to u + d."""
    A_cl = analysis.closed_loop(plant, controller, coupling)[0]
    sampled = analysis.loop_plant(plant, coupling)
    B12 = controller.B[:, :plant.C_acc.shape[0]]
    B_d = np.vstack([sampled.B, B12 @ sampled.D_acc])
    C_u = np.hstack([np.zeros((controller.C.shape[0], sampled.n_states)), controller.C])
    return A_cl, B_d, C_u, np.eye(plant.B.shape[1])


def _peak(matrices, ts, value):
    """max over frequency of value(G(f)), refined around the coarse peak: (max, f [Hz])."""
    f = analysis.frequency_grid(ts)
    v = np.array([value(G) for G in analysis.frequency_response(matrices, f, ts)])
    k = int(np.argmax(v))
    fine = np.logspace(np.log10(f[max(k - 1, 0)]), np.log10(f[min(k + 1, len(f) - 1)]), 101)
    v_fine = np.array([value(G) for G in analysis.frequency_response(matrices, fine, ts)])
    j = int(np.argmax(v_fine))
    return (float(v_fine[j]), float(fine[j])) if v_fine[j] >= v[k] else (float(v[k]), float(f[k]))


def disk_margins(plant, controller, coupling="gauss-seidel"):
    """Per input loop, its balanced disk margin: alpha, gain range, phase margin [deg], peak
    f [Hz] (a list of DiskMargin)."""
    S_in = input_sensitivity(plant, controller, coupling)
    out = []
    for i in range(plant.B.shape[1]):
        worst, f = _peak(S_in, plant.ts, lambda G: abs(G[i, i] - 0.5))
        alpha = 1.0 / worst
        low, high = ((1 - alpha / 2) / (1 + alpha / 2), (1 + alpha / 2) / (1 - alpha / 2)) \
            if alpha < 2 else (0.0, np.inf)
        out.append(DiskMargin(plant.inputs[i], alpha,
                              [low, float(high) if np.isfinite(high) else None],
                              float(np.degrees(2 * np.arctan(alpha / 2))), f))
    return out


def sensitivity_peaks(plant, controller, coupling="gauss-seidel"):
    """Peaks of |G_sens_ii| and of sigma_max(G_sens), with their frequencies [Hz]: {"S11":
    Peak, ..., "sigma_max": Peak}."""
    G = analysis.closed_loop(plant, controller, coupling)
    out = {}
    for i in range(plant.C_pos.shape[0]):
        out[f"S{i + 1}{i + 1}"] = Peak(*_peak(G, plant.ts, lambda M: abs(M[i, i])))
    out["sigma_max"] = Peak(*_peak(G, plant.ts, lambda M: np.linalg.norm(M, 2)))
    return out
