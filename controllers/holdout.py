"""A model's fit on data it was not identified from (the hold-out), and whether one fit is worse.

- ``holdout_fit``: a model simulated on a white-noise validation record, per channel
  100 (1 - |y - y_model| / |y - mean y|) [%], with the error against the record's
  empirical transfer function (``empirical_transfer_function``, ``etf_error``), as a
  ``HoldoutFit``;
- ``significantly_worse``: whether one hold-out residual exceeds another's on the same
  data beyond the noise.

A periodic record's hold-out fit is ``controllers.identify_periodic.holdout``'s, a
``HoldoutFit`` too.
"""
from dataclasses import asdict, dataclass, field

import numpy as np

from controllers import experiment as exp
from controllers.analysis import frequency_response
from controllers._distributions import norm_isf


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
