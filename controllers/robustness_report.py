"""The robustness report as data (``controllers.robustness`` computes it).

``RobustnessReport`` holds the controller's spectral radius and a ``CouplingReport``
per coupling; ``summary()`` is the JSON that ``lqg.design`` stores in a controller
file's provenance, and ``of(controller)`` reads it back.  This module needs no
design tools (``controllers.robustness`` imports python-control, which loads
matplotlib), so ``cosim run`` can read a controller's report to warn about its
coupling and still start quickly.
"""
from dataclasses import asdict, dataclass

import numpy as np

from controllers.timing import NOMINAL_COUPLING, SAMPLINGS, TIMINGS

#: how each coupling is named in reports
COUPLING_LABELS = {"gauss-seidel": "Gauss-Seidel coupling (our master's default, OMSimulator; "
                                   "the sample is 0 steps old, it holds u(k))",
                   "jacobi": "Jacobi coupling (libcosim, ecos, fmpy.ssp; the sample is 1 step "
                             "old, it holds u(k-1))",
                   "jacobi-rotation-block": "Jacobi coupling with the rotation as a block of "
                                            "its own (system files, SSP packages; the sample "
                                            "is 2 steps old)"}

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
                           lambda v: isinstance(v, dict) and set(v) <= set(SAMPLINGS),
                           f"an object with an entry per sampling of {', '.join(SAMPLINGS)}")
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
