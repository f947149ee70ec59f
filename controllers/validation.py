"""An identified model against the true model of its plant: frequency responses and modes.

- ``validation_report``: the inertance's and the compliance's errors
  (``response_errors``), the feedthrough's, and the continuous modes paired
  (``continuous_modes``, ``match_modes``), as a ``ValidationReport``;
- ``BAND``: the paper's command bandwidth [Hz], where the in-band errors are taken.

The true model is given (``cosim.workflows.linearize.true_model`` computes it from an
FMU); nothing here runs a plant.
"""
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from controllers.analysis import frequency_grid, frequency_response

#: The paper's command bandwidth [Hz] (Sec. VIII), for the in-band errors.
BAND = (0.01, 50.0)


def _sigma_max(G):
    return np.linalg.norm(G, ord=2, axis=(1, 2))


@dataclass
class ResponseErrors:
    """How far an identified frequency response is from the true one (``response_errors``)."""

    hinf_relative: float  # max_f sigma_max(G_id - G_true) / max_f sigma_max(G_true)
    band_relative: float  # the same with f in BAND
    at: dict              # {"3.18 Hz": sigma_max(dG) / sigma_max(G_true) there}
    #: max over f in uncertainty.BAND (0.5-10 Hz) of the pointwise ratio, as ``at``
    pointwise_max: float = float("nan")


@dataclass
class ValidationReport:
    """``validation_report``'s result: an identified model against the true model of ``plant``."""

    plant: str
    ts_s: float
    inertance: ResponseErrors
    compliance: ResponseErrors
    D_error: float          # max |D_acc - D_acc,true| [m/s^2 per input unit]
    modes: list             # ``match_modes``: the paired continuous modes and their errors
    max_mode_error: float   # the largest of their relative errors (inf without a pair)
    order_true: int
    input_units: list       # the FMU's units of the inputs where the truth says, else "u"
    order_identified: int
    #: "freqs" [Hz] and the responses (F, p, m) "inertance_true", "inertance_id",
    #: "compliance_true", "compliance_id", for ``plot_bode``; not in ``summary``
    curves: dict = field(repr=False)

    def summary(self):
        """JSON-ready: everything but the curves, eigenvalues as [real, imag] [rad/s]."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "curves"}
        out.update(inertance=asdict(self.inertance), compliance=asdict(self.compliance))
        out["modes"] = [{k: [v.real, v.imag] if isinstance(v, complex) else v
                         for k, v in m.items()} for m in self.modes]
        return out


def response_errors(G_id, G_true, freqs, at=()):
    """H-infinity-relative, in-band and pointwise relative errors of G_id against G_true.

    ``hinf_relative`` = max_f sigma_max(G_id - G_true) / max_f sigma_max(G_true), over the grid;
    ``band_relative``, the same with f restricted to BAND (pointwise ratios are
    not used there: the inertance, and the linkage's compliance with its
    integral action, vanish at DC);
    ``at`` = the pointwise sigma_max(dG)/sigma_max(G_true) at the frequencies ``at`` [Hz]
    (the nearest grid point), keyed "3.18 Hz"; ``pointwise_max``, its largest value over
    ``controllers.uncertainty.BAND``.
    """
    from controllers.uncertainty import BAND as POINTWISE
    err, ref = _sigma_max(G_id - G_true), _sigma_max(G_true)
    freqs = np.asarray(freqs)
    band = (freqs >= BAND[0]) & (freqs <= BAND[1])
    inner = (freqs >= POINTWISE[0]) & (freqs <= POINTWISE[1])
    pointwise = err / ref
    return ResponseErrors(float(err.max() / ref.max()), float(err[band].max() / ref[band].max()),
                          {f"{f:g} Hz": float(pointwise[np.argmin(np.abs(freqs - f))])
                           for f in sorted(at)},
                          float(pointwise[inner].max()) if inner.any() else float("nan"))


def continuous_modes(A, ts):
    """Continuous eigenvalues log(lambda)/ts [rad/s] of A (principal branch, as in d2c)."""
    return np.log(np.linalg.eigvals(A).astype(complex)) / ts


def match_modes(identified, true):
    """Pair identified with true continuous eigenvalues (minimal total distance).

    Returns a list of dicts with both eigenvalues, their natural frequencies
    |s|/(2 pi) [Hz] and the relative error |s_id - s_true| / |s_true|.
    """
    from scipy.optimize import linear_sum_assignment
    if len(identified) != len(true):
        return []
    cost = np.abs(np.subtract.outer(identified, true))
    rows, cols = linear_sum_assignment(cost)
    pairs = sorted(zip(rows, cols), key=lambda rc: abs(true[rc[1]]))
    return [{"true": complex(true[c]), "identified": complex(identified[r]),
             "f_true_hz": float(abs(true[c]) / (2 * np.pi)),
             "f_identified_hz": float(abs(identified[r]) / (2 * np.pi)),
             "relative_error": float(abs(identified[r] - true[c]) / abs(true[c]))}
            for r, c in pairs]


def validation_report(model, truth, plant, frequencies=()):
    """The validation report of ``model`` against ``truth``, the true model of ``plant`` at
    model.ts (``cosim.workflows.linearize.true_model``), with pointwise errors at ``frequencies``
    [Hz] (a study's command frequencies).

    Returns
    -------
    ValidationReport
    """
    modes_true = continuous_modes(truth.A, model.ts)
    modes_id = continuous_modes(model.A, model.ts)
    freqs = frequency_grid(model.ts, 1e-3, 3001,
                           [*np.abs(modes_true) / (2 * np.pi), *frequencies])
    zero = np.zeros((truth.C_pos.shape[0], truth.B.shape[1]))
    curves = {
        "freqs": freqs,
        "inertance_true": frequency_response((truth.A, truth.B, truth.C_acc, truth.D_acc),
                                             freqs, model.ts),
        "inertance_id": frequency_response((model.A, model.B, model.C_acc, model.D_acc),
                                           freqs, model.ts),
        "compliance_true": frequency_response((truth.A, truth.B, truth.C_pos, zero), freqs,
                                              model.ts),
        "compliance_id": frequency_response((model.A, model.B, model.C_pos, zero), freqs,
                                            model.ts),
    }
    modes = match_modes(modes_id, modes_true)
    return ValidationReport(
        plant=plant, ts_s=model.ts,
        inertance=response_errors(curves["inertance_id"], curves["inertance_true"], freqs,
                                  frequencies),
        compliance=response_errors(curves["compliance_id"], curves["compliance_true"], freqs,
                                   frequencies),
        D_error=float(np.max(np.abs(model.D_acc - truth.D_acc))), modes=modes,
        max_mode_error=max((m["relative_error"] for m in modes), default=float("inf")),
        order_true=truth.n_states,
        input_units=truth.provenance.get("input_units", ["u"] * truth.B.shape[1]),
        order_identified=model.n_states, curves=curves)
