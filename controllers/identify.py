"""Acceleration-based identification (Sec. IV): experiment -> N4SID -> inertance and compliance model.

Two paths, chosen by the hold N_h of the excitation:

- ``hold = 1``, the paper's: plain white torque, N4SID on the raw data at ts.
  At ts = 1e-4 s, A is close to I, the order-revealing singular values are
  1e-3 (two-mass) to 1e-6 (linkage) of the first, and 1e-3 relative sensor
  noise or the linkage's nonlinear distortion buries them.
- ``hold > 1``, multi-rate: each input value is held N_h steps, N4SID runs on
  the samples k = 0, N_h, 2 N_h, ... at ts_h = N_h ts (where the ZOH model is
  exact), and A, B are mapped exactly to ts by A_c, B_c = d2c(A_h, B_h, ts_h),
  A, B = c2d(A_c, B_c, ts); C_acc and D_acc are the same at both rates.  With
  ``decimation="average"`` (the default) the outputs are instead averaged over
  each hold interval, an exact linear map as well (``interval_average``), with
  sqrt(N_h) times less white noise; C_acc and D_acc are mapped back exactly.
  Conditions: the hold is exact (the input really is constant over each
  interval), and no mode lies near the hold rate's Nyquist frequency
  1/(2 ts_h) (the matrix logarithm is then the unique real one).

The compliance output matrix C_pos then follows from (4.3)-(4.11)
(``compliance_printed``) or exactly from C_acc A_c^-2 (``compliance_exact``).
"""
import time
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from traces.files import save_figure

from controllers import experiment as exp
from controllers.analysis import frequency_grid, frequency_response
from controllers.model import Model
from controllers.n4sid import n4sid
from controllers.progress import quarters
from controllers.zoh import c2d, d2c
from controllers._distributions import norm_isf

#: Number of Markov parameters in (4.11).
MARKOV_PARAMETERS = 6
#: The paper's command bandwidth [Hz] (Sec. VIII), for the in-band errors.
BAND = (0.01, 50.0)
COMPLIANCE_METHODS = ("printed", "exact")


def double_integrator(ts, channels):
    """A minimal realization (A (2c, 2c), B (2c, c), C (c, 2c)) of G_dint = ts^2/(z-1)^2 I_c, (4.3)."""
    A1 = np.array([[1.0, 1.0], [0.0, 1.0]])
    B1 = np.array([[0.0], [ts ** 2]])
    C1 = np.array([[1.0, 0.0]])
    eye = np.eye(channels)
    return np.kron(eye, A1), np.kron(eye, B1), np.kron(eye, C1)


def compliance_printed(A, B, C_acc, D_acc, ts, n_markov=MARKOV_PARAMETERS):
    """C_pos,id by the paper's Markov-parameter least squares, (4.3)-(4.11).

    Forms G_comp = G_dint G_inrt, (4.4)-(4.6), with G_dint = ts^2/(z-1)^2 I,
    the Markov parameters F = [C_comp B_comp ... C_comp A_comp^5 B_comp] and
    G = [B ... A^5 B], and solves F = C_pos,id G in least squares.  The paper
    prints C_pos,id = (G^+ F)^T, which does not conform (G^+ is 6m x n, F is
    q x 6m); the least-squares solution it describes is C_pos,id = F G^+ =
    ((G^T)^+ F^T)^T, computed here by ``numpy.linalg.lstsq`` (SVD).

    This G_dint is not the ZOH double integrator, so the result carries a
    half-sample error: C_pos,id is about C_pos (I - (ts/2) A_c), and the
    relative compliance error grows like pi f ts.

    Returns
    -------
    (C_pos (q, n), relative_residual)
    """
    n, q = A.shape[0], C_acc.shape[0]
    A_di, B_di, C_di = double_integrator(ts, q)
    A_comp = np.block([[A, np.zeros((n, A_di.shape[0]))], [B_di @ C_acc, A_di]])
    B_comp = np.vstack([B, B_di @ D_acc])
    C_comp = np.hstack([np.zeros((q, n)), C_di])
    F, G = [], []
    x_comp, x = B_comp, B
    for _ in range(n_markov):
        F.append(C_comp @ x_comp)
        G.append(x)
        x_comp, x = A_comp @ x_comp, A @ x
    F, G = np.hstack(F), np.hstack(G)
    C_pos = np.linalg.lstsq(G.T, F.T, rcond=None)[0].T
    residual = np.linalg.norm(C_pos @ G - F) / np.linalg.norm(F)
    return C_pos, float(residual)


def compliance_exact(A, B, C_acc, ts):
    """C_pos,id = C_acc A_c^-2, exact for a ZOH model whose accelerations are d^2/dt^2 of the positions.

    With y_pos = C_pos x, y_acc = C_pos A_c^2 x + C_pos A_c B_c u, so C_acc =
    C_pos A_c^2 in any state basis; A_c = d2c(A, B, ts) through the matrix logarithm.
    Needs A_c nonsingular (no integrator or rigid-body mode in the model).
    """
    A_c, _ = d2c(A, B, ts)
    cond = np.linalg.cond(A_c)
    if cond > 1e12:
        raise ValueError(f"compliance_exact: A_c is singular to working precision (condition "
                         f"{cond:.3g}); a rigid-body or integrator mode has no finite compliance "
                         f"from accelerations. Use the printed method.")
    return np.linalg.solve(A_c.T, np.linalg.solve(A_c.T, C_acc.T)).T


def zero_dc_inertance(A, B, C_acc):
    """D_acc = -C_acc (I - A)^-1 B: the feedthrough that makes the inertance zero at DC.

    A stable mechanism held at a constant torque does not accelerate: G_inrt(z = 1) =
    C_acc (I - A)^-1 B + D_acc = 0 (for the ZOH model as for the continuous one, where
    it reads D_acc = C_acc A_c^-1 B_c, as relative degree two of the positions says).
    N4SID fits D_acc on its own, a little off (1e-4 relative on the linkage), and a
    controller that double-integrates accelerations turns that DC error into a slow
    drift (docs/identification.md).
    """
    return -C_acc @ np.linalg.solve(np.eye(A.shape[0]) - A, B)


def to_fast_rate(A_h, B_h, ts_h, ts):
    """Map a ZOH model (A_h, B_h) at ts_h [s] exactly to ts [s], through A_c, B_c = d2c(A_h, B_h, ts_h)."""
    A_c, B_c = d2c(A_h, B_h, ts_h)
    return c2d(A_c, B_c, ts)


def interval_average(A, B, hold):
    """(M, P) with mean_k y(jN + k) = C M x_j + (D + C P) u_j over a hold interval of N = ``hold`` steps.

    For x(k+1) = A x + B u, y = C x + D u at the fast rate, u held over the
    interval: x(jN + k) = A^k x_j + S_k B u_j, S_k = I + A + ... + A^(k-1), so
    M = (1/N) sum_k A^k and P = (1/N) sum_k S_k B, k = 0 .. N-1.
    """
    n = A.shape[0]
    power, S = np.eye(n), np.zeros((n, n))
    M, P = np.zeros((n, n)), np.zeros_like(B)
    for _ in range(hold):
        M += power
        P += S @ B
        S = S + power
        power = power @ A
    return M / hold, P / hold


def output_map_from_average(A, B, C_avg, D_avg, hold):
    """C, D of the fast-rate model from those identified on interval-averaged outputs.

    Inverts ``interval_average``: C = C_avg M^-1, D = D_avg - C P.
    """
    M, P = interval_average(A, B, hold)
    C = np.linalg.solve(M.T, C_avg.T).T
    return C, D_avg - C @ P


def estimate_n4sid(record, noise=0.0, order=None, horizon=40, weighting="N4SID",
                        compliance="exact", enforce_stability=True, decimation="average",
                        say=None, ts=None):
    """The inertance and compliance of a white-noise experiment's record, by N4SID (the
    estimator ``controllers.estimator.estimate`` calls for such a record).

    Parameters
    ----------
    record : controllers.experiment.Experiment
    noise : float
        White sensor noise added to y_acc, relative to each channel's std.
    order : int, optional
        Model order; default: the suggestion from the singular values.
    horizon : int
        N4SID block rows.
    weighting : {"N4SID", "MOESP", "CVA"}
    compliance : {"exact", "printed"}
    enforce_stability : bool
    decimation : {"average", "sample"}
        With hold > 1: identify on the means of y_acc over the hold intervals
        (sqrt(hold) times less white noise; C and D are then mapped back
        exactly by ``output_map_from_average``), or on every hold-th sample.
    say : callable(str), optional
        Receives a line at each quarter of the QR and one with N4SID's result.
    ts : float, optional
        The model's sample time [s]; default the record's.  Another one (a recording
        at 1 kHz, a controller at 10 kHz) maps (A, B) exactly through the ZOH
        inverse (``to_fast_rate``).

    Returns
    -------
    (Model, N4sidResult)
        The model at ``ts``, with its provenance.
    """
    if compliance not in COMPLIANCE_METHODS:
        raise ValueError(f"identify: unknown compliance method {compliance!r}; choose one of "
                         f"{', '.join(COMPLIANCE_METHODS)}.")
    if decimation not in ("sample", "average"):
        raise ValueError(f"identify: decimation must be 'sample' or 'average', not {decimation!r}.")
    say = say or (lambda text: None)
    start, hold, model_ts = time.perf_counter(), record.hold, ts or record.ts
    ts = record.ts
    u, y, ts_id = exp.preprocess(record, noise=noise, decimation=decimation)
    qr_progress = quarters(say, lambda done, total: f"  QR of the block Hankel matrix: "
                                                    f"{done}/{total} columns")
    result = n4sid(u, y, order=order, horizon=horizon, weighting=weighting,
                   enforce_stability=enforce_stability, progress=qr_progress)
    A, B = (result.A, result.B) if hold == 1 else to_fast_rate(result.A, result.B, ts_id, ts)
    C_acc, D_acc = result.C, result.D
    if decimation == "average" and hold > 1:
        C_acc, D_acc = output_map_from_average(A, B, C_acc, D_acc, hold)
    if model_ts != ts:
        A, B, ts = *to_fast_rate(A, B, ts, model_ts), model_ts
    D_acc_fit, D_acc = D_acc, zero_dc_inertance(A, B, C_acc)
    if compliance == "printed":
        C_pos, _ = compliance_printed(A, B, C_acc, D_acc, ts)
    else:
        C_pos = compliance_exact(A, B, C_acc, ts)
    elapsed = time.perf_counter() - start
    say(f"  N4SID on {u.shape[0]} samples at {ts_id:g} s in {elapsed:.1f} s: order "
        f"{result.order} ({result.order_reason})")
    provenance = {
        "source": "acceleration-based identification (controllers.identify)",
        "experiment": record.settings,
        "path": "paper (raw white noise)" if hold == 1 else "multi-rate (held white noise)",
        "identification_ts_s": ts_id,
        "options": {"order": order, "horizon": horizon, "weighting": weighting,
                    "enforce_stability": enforce_stability, "noise_relative": noise,
                    "decimation": decimation if hold > 1 else "none",
                    "compliance": compliance},
        "n_samples": int(u.shape[0]),
        "singular_values": result.singular_values,
        "order": result.order, "suggested_order": result.suggested_order,
        "order_reason": result.order_reason,
        "stability_enforced": result.stability_enforced,
        "zero_dc_inertance": {"D_acc": "-C_acc (I - A)^-1 B (identify.zero_dc_inertance)",
                              "relative_change_of_fitted_D_acc": float(
                                  np.linalg.norm(D_acc - D_acc_fit) / np.linalg.norm(D_acc_fit))},
        "fit": {"relative_residual": result.relative_residual,
                "noise_covariance_R": result.R},
        "runtime_s": {"identification": elapsed},
        "trace": record.settings["trace"],
    }
    model = Model(ts, A, B, C_acc, D_acc, C_pos, inputs=record.settings["inputs"],
                  outputs=record.acceleration_names(), positions=record.position_names(),
                  acc_offset=exp.rest_reading(record).tolist(), provenance=provenance)
    return model, result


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


@dataclass
class HoldoutFit:
    """``holdout_fit``'s report: a model simulated on data it was not identified from."""

    fit_percent: list       # per acceleration channel, 100 (1 - |y - y_model| / |y - mean y|)
    samples: int            # scored, at the hold rate
    channels: list          # the acceleration channels' names
    seed: object            # the experiment's seed (None for a recording)
    etf_hinf_relative: object = None  # ``etf_error``; None where the ETF is nowhere defined
    etf_band_hz: object = None        # [low, high] where it is
    position_fit_percent: list = None  # the compliance against recorded positions, if any
    positions: list = None
    #: (measured, simulated) accelerations (N, p) scored, for ``significantly_worse``
    series: tuple = field(default=None, repr=False)

    def summary(self):
        """JSON-ready; the positions' entries only when the record has positions."""
        return {k: v for k, v in asdict(self).items() if k != "series"
                and (v is not None or k not in ("position_fit_percent", "positions"))}


#: The one-sided significance at which a hold-out fit counts as worse than another.
WORSE_LEVEL = 0.01


def significantly_worse(fit, other):
    """Whether ``fit``'s squared hold-out residual exceeds ``other``'s (the same data) by more
    than the noise on the difference can explain: with e = y - y_model = n + d, the
    difference of the two sums of squares is sum (d_a^2 - d_b^2) + 2 n (d_a - d_b), whose
    noise part has the standard deviation 2 sigma |y_a - y_b| per channel, sigma the
    noise's (bounded by the smaller residual's RMS).  Returns (worse, z)."""
    (y, a), (_, b) = fit.series, other.series
    ea, eb = y - a, y - b
    sigma = np.sqrt(np.minimum(np.mean(ea ** 2, axis=0), np.mean(eb ** 2, axis=0)))
    difference = np.sum(ea ** 2 - eb ** 2, axis=0)
    spread = 2 * sigma * np.linalg.norm(a - b, axis=0)
    z = float(difference.sum() / max(np.sqrt(np.sum(spread ** 2)), np.finfo(float).tiny))
    return z > norm_isf(WORSE_LEVEL), z


def holdout_fit(model, record, scored_from=0):
    """The model's simulation fit on a validation experiment it was not identified from,
    per acceleration channel: 100 (1 - |y - y_model| / |y - mean y|) [%].

    ``scored_from`` (samples at the hold rate) scores only the later samples: the model
    runs from rest through the whole record, so a recording's held-back tail starts from
    the state the earlier inputs left.

    Needs no linearization of the plant: the model is driven by the record's held inputs
    at the hold rate (``A^hold``, ``sum A^i B``: exact for inputs held over each
    interval), from rest, against the record's accelerations sampled at the same
    instants with their rest reading removed (``experiment.preprocess``).  When the
    record holds positions, the compliance (C_pos) is scored against them too
    (``position_fit_percent``).
    """
    u, y, _ = exp.preprocess(record, decimation="sample")
    hold, n = record.hold, model.n_states
    A_h, B_h, power = np.eye(n), np.zeros_like(model.B), np.eye(n)
    for _ in range(hold):
        B_h, power = B_h + power @ model.B, power @ model.A
    A_h = power
    x, y_model, p_model = np.zeros(n), np.empty_like(y), np.empty((len(u), model.C_pos.shape[0]))
    for k in range(len(u)):
        y_model[k] = model.C_acc @ x + model.D_acc @ u[k]
        p_model[k] = model.C_pos @ x
        x = A_h @ x + B_h @ u[k]
    fit = HoldoutFit(_fit(y[scored_from:], y_model[scored_from:]), int(len(y) - scored_from),
                     record.acceleration_names(), record.settings.get("seed"),
                     **etf_error((A_h, B_h, model.C_acc, model.D_acc), u[scored_from:],
                                 y[scored_from:], model.ts * hold),
                     series=(y[scored_from:], y_model[scored_from:]))
    measured = _measured_positions(record, len(u))
    if measured is not None:
        # the compliance is derived from the accelerations alone; the recorded positions,
        # never used to identify, check it
        fit.position_fit_percent = _fit(measured[scored_from:], p_model[scored_from:])
        fit.positions = record.position_names()
    return fit


#: The empirical transfer function: Welch segments [samples at the hold rate], and the
#: multiple coherence a frequency needs to count (below it, noise or leakage dominate).
ETF_SEGMENT = 128
ETF_COHERENCE = 0.9
#: Fewest segments' worth of data for an ETF (with half overlap, about twice as many
#: averages); a shorter hold-out reports none.
ETF_SEGMENTS = 3


def empirical_transfer_function(u, y, ts, segment=ETF_SEGMENT):
    """Welch estimate G(f) = S_yu S_uu^-1 from inputs u (N, m) and outputs y (N, p) at ts [s].

    Returns
    -------
    (f (F,) [Hz], G (F, p, m), coherence (F, p))
        Hann windows, half overlap, no detrending; the multiple coherence of each output.
    """
    from scipy.signal import csd
    signals = np.hstack([u, y])
    m = u.shape[1]
    pairs = {(i, j): csd(signals[:, i], signals[:, j], fs=1 / ts, nperseg=segment,
                         detrend=False)  # the data are about rest already
             for i in range(signals.shape[1]) for j in range(signals.shape[1])
             if i < m or i == j}
    f = pairs[(0, 0)][0]
    S = lambda rows, cols: np.stack([np.stack([pairs[(i, j)][1] for j in cols], -1)
                                     for i in rows], -2)
    S_uu, S_uy = S(range(m), range(m)), S(range(m), range(m, signals.shape[1]))
    G = np.swapaxes(np.linalg.solve(S_uu, S_uy), -1, -2)        # (F, p, m)
    explained = np.real(np.einsum("fki,fij,fkj->fk", np.conj(G), S_uu, G))
    power = np.real(np.stack([pairs[(k, k)][1] for k in range(m, signals.shape[1])], -1))
    return f, G, explained / np.maximum(power, np.finfo(float).tiny)


def etf_error(matrices, u, y, ts):
    """The H-inf error of a model (A, B, C, D at ts [s]) against the empirical transfer
    function of (u, y), relative: max_f sigma(G - G_etf) / max_f sigma(G_etf) over the
    frequencies where every output's coherence is at least ETF_COHERENCE (the ETF is
    well defined there); None when no frequency qualifies or the data are shorter than
    ETF_SEGMENTS segments."""
    none = {"etf_hinf_relative": None, "etf_band_hz": None}
    if len(u) < ETF_SEGMENTS * ETF_SEGMENT:  # too few averages: S_uu is (near) singular
        return none
    f, G_etf, coherence = empirical_transfer_function(u, y, ts)
    # below two bins the Hann window's main lobe reaches DC: not an estimate of G there
    keep = (f >= 2.0 / (ETF_SEGMENT * ts)) & np.all(coherence >= ETF_COHERENCE, axis=1)
    if not keep.any():
        return none
    G = frequency_response(matrices, f[keep], ts)
    error = np.linalg.norm(G - G_etf[keep], 2, axis=(1, 2)).max()
    return {"etf_hinf_relative": float(error / np.linalg.norm(G_etf[keep], 2, axis=(1, 2)).max()),
            "etf_band_hz": [float(f[keep].min()), float(f[keep].max())]}


def _fit(y, y_model):
    """100 (1 - |y - y_model| / |y - mean y|) per column [%]."""
    residual = np.linalg.norm(y - y_model, axis=0)
    return (100 * (1 - residual / np.linalg.norm(y - y.mean(axis=0), axis=0))).tolist()


def _measured_positions(record, samples):
    """The recorded positions at the hold-rate instants, minus their rest value, or None
    when the record has none."""
    names = record.position_names()
    if not names or not all(n in record.outputs for n in names):
        return None
    p = np.column_stack([record.outputs[n] for n in names])
    rest = record.rest_steps
    return (p[rest::record.hold] - p[:rest].mean(axis=0))[:samples]


def plot_singular_values(result, path):
    """Semilog plot of the N4SID singular values with the chosen and suggested orders, to ``path``."""
    from matplotlib.figure import Figure
    s = result.singular_values
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    k = np.arange(1, s.size + 1)
    ax.semilogy(k, np.maximum(s, s[0] * 1e-17), "o-", ms=4)
    ax.axvline(result.order + 0.5, color="C1", ls="--", label=f"order {result.order}")
    if result.suggested_order != result.order:
        ax.axvline(result.suggested_order + 0.5, color="C2", ls=":",
                   label=f"suggested {result.suggested_order}")
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (scaled data)")
    ax.set_title(f"N4SID ({result.weighting}), horizon {result.horizon}, {result.n_samples} samples",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_bode(report, path):
    """Bode magnitude of every inertance and compliance channel, identified against true, to ``path``."""
    from matplotlib.figure import Figure
    c = report.curves
    f = c["freqs"]
    p, m = c["inertance_true"].shape[1:]
    fig = Figure(figsize=(4 * m, 2.6 * 2 * p))
    axes = fig.subplots(2 * p, m, sharex=True, squeeze=False)
    for row, kind in enumerate(("inertance", "compliance")):
        for i in range(p):
            for j in range(m):
                ax = axes[row * p + i, j]
                ax.loglog(f, np.abs(c[f"{kind}_true"][:, i, j]), "k-", lw=1.2, label="true")
                ax.loglog(f, np.abs(c[f"{kind}_id"][:, i, j]), "C1--", lw=1.0, label="identified")
                ax.set_title(f"{kind} y{i + 1}/u{j + 1}", fontsize=9)
                if j == 0:
                    unit = "(m/s²)" if kind == "inertance" else "m"
                    ax.set_ylabel(f"|{kind}| [{unit}/{report.input_units[j]}]", fontsize=8)
                ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    fig.suptitle(f"{report.plant}: identified vs true linearization (ts = {report.ts_s:g} s)",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
