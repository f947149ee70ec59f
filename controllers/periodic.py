"""Periodic data in the frequency domain: period averaging, noise and distortion per line.

A periodic excitation u of N samples per period drives the plant for P whole periods
after ``skip`` settling periods.  The DFT of each period (unnormalised:
Y_p(k) = sum_t y_p(t) exp(-2 pi j k t / N)) gives, at every DFT bin k,

- the mean over periods, Y(k), the estimate of the periodic response;
- the spread between periods, whose sample covariance is the noise covariance per
  line (``sample_covariance``); the covariance of the mean is that over P;
- the excited lines (``lines``: the bins where U(k) != 0, U the DFT of one period of
  u, which is exactly periodic) and the lines left empty, where the mean shows the
  plant's nonlinear distortion above the noise.

In periodic steady state Y(k) = G(z_k) U(k) + noise exactly, z_k = exp(2 pi j k / N),
for the discrete model of the sampled plant.  A transient left over from before the
first kept period adds T(z_k) = C_acc (z_k I - A)^-1 z_k (x_first - x_last) to
every period's DFT: a smooth term with the plant's poles that the estimator fits
(``controllers.frequency_ml``) and that ``remove_transients`` subtracts from each
period before the spread is taken again.

Noise used for weighting (``line_covariance``): the per-line sample covariance, pooled
over the 2 POOL + 1 nearest bins (the sensor noise is smooth in frequency; P - 1
degrees of freedom per bin alone would make the weights themselves noisy), over P,
plus the level of the nonlinear distortion at the nearest empty odd lines, which the
excited lines carry too.
"""
from dataclasses import dataclass, field

import numpy as np

from controllers.zoh import resolvent
from controllers._distributions import chi2_isf

#: Bins on each side pooled into a line's noise covariance.
POOL = 5
#: Empty odd lines averaged for the distortion level at an excited line, and the
#: significance at which their power counts as distortion rather than noise.
DISTORTION_NEIGHBOURS = 8
DISTORTION_LEVEL = 0.01
#: Bins kept beyond the highest excited line, as a multiple of it (for the distortion
#: and noise reports).
KEEP_BEYOND = 2.0
#: A floor under every variance, relative to the largest line's power: the rounding
#: of noise-free data (a linear plant without noise has a spread of ~1e-16 relative).
RELATIVE_FLOOR = 1e-24
CONDITION_FLOOR = 1e-12


@dataclass
class PeriodicData:
    """Period-averaged spectra of one periodic experiment.

    Attributes
    ----------
    ts : float
        Sample time [s].
    period_steps : int
        N, samples per period.
    periods : int
        P, the periods averaged.
    skipped : int
        Settling periods dropped before them.
    bins : ndarray (K,) int
        The DFT bins kept, 1 .. about KEEP_BEYOND times the highest excited line.
    U : ndarray (K, m) complex
        DFT of one period of the input.
    Y : ndarray (K, p) complex
        Mean over the periods of the outputs' DFT.
    Y_periods : ndarray (P, K, p) complex
        Each period's DFT, for the spread.
    lines : ndarray (K,) bool
        The excited bins the fit uses (U != 0, within the band asked for).
    spread : ndarray (K, p, p) complex
        Sample covariance between periods of one period's DFT at each bin (P - 1
        degrees of freedom), after ``remove_transients`` if it was applied.
    time_noise_std : ndarray (p,)
        The noise standard deviation per sample of each output, from the spread of the
        time samples between periods [output unit] (with any transient still in them;
        ``band_noise_std`` has it removed).
    input_names, output_names : list of str
    transient : ndarray (K, p) complex
        The mean's own transient at every kept bin, fitted on the bins not excited
        (``remove_transients``; zero before), so that the empty lines show distortion, not
        a transient's leakage.
    """

    ts: float
    period_steps: int
    periods: int
    skipped: int
    bins: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    Y_periods: np.ndarray
    lines: np.ndarray
    spread: np.ndarray
    time_noise_std: np.ndarray
    input_names: list = field(default_factory=list)
    output_names: list = field(default_factory=list)
    transient: np.ndarray = None

    def __post_init__(self):
        if self.transient is None:
            self.transient = np.zeros_like(self.Y)

    @property
    def frequencies(self):
        """The kept bins' frequencies [Hz]."""
        return self.bins / (self.period_steps * self.ts)

    @property
    def z_minus_1(self):
        """exp(2 pi j k / N) - 1 at the kept bins (to full precision near z = 1)."""
        return np.expm1(2j * np.pi * self.bins / self.period_steps)

    @property
    def z(self):
        """exp(2 pi j k / N) at the kept bins."""
        return 1 + self.z_minus_1

    def excited(self):
        """(z - 1, U, Y) at the excited lines only."""
        return self.z_minus_1[self.lines], self.U[self.lines], self.Y[self.lines]

    def band_noise_std(self):
        """(p,): each output's noise standard deviation per sample, as white noise of the
        density the spread shows over the kept bins (a bin's spread is N sigma^2), after
        ``remove_transients`` if it was applied [output unit]."""
        level = np.real(np.diagonal(self.spread, axis1=1, axis2=2)).mean(axis=0)
        return np.sqrt(level / self.period_steps)

    @property
    def unexcited(self):
        """Mask of the kept bins where the input has no power."""
        return ~np.any(np.abs(self.U) > 1e-9 * np.abs(self.U).max(), axis=1)

    def empty_odd(self):
        """Mask of the kept bins that are odd, unexcited, and not above the highest line."""
        top = self.bins[self.lines].max()
        return (self.bins % 2 == 1) & self.unexcited & (self.bins <= top)

    def noise_of_mean(self):
        """(K, p, p): the pooled spread over P, the covariance of Y at each kept bin."""
        return pooled(self.spread) / self.periods

    def distortion(self):
        """(K, p): power of the nonlinear distortion per output at each kept bin, from the
        nearest DISTORTION_NEIGHBOURS empty odd lines: their mean |Y|^2 minus their mean
        noise, where that mean exceeds the noise significantly (chi-square at
        DISTORTION_LEVEL), else 0; zero where the data have no empty odd line."""
        empty = np.flatnonzero(self.empty_odd())
        K, p = self.Y.shape
        if empty.size == 0:
            return np.zeros((K, p))
        noise = np.real(np.diagonal(self.noise_of_mean(), axis1=1, axis2=2))[empty]
        power = np.abs((self.Y - self.transient)[empty]) ** 2
        count = min(DISTORTION_NEIGHBOURS, empty.size)
        nearest = np.argsort(np.abs(self.bins[:, None] - self.bins[empty][None, :]),
                             axis=1)[:, :count]
        level, floor = power[nearest].mean(axis=1), noise[nearest].mean(axis=1)
        # |Y|^2 / noise of a complex Gaussian is chi-square(2) / 2
        significant = level > floor * chi2_isf(DISTORTION_LEVEL, 2 * count) / (2 * count)
        return np.where(significant, level - floor, 0.0)

    def line_covariance(self):
        """(L, p, p) at the excited lines: the noise of the mean plus the distortion level,
        positive definite: its eigenvalues are kept above RELATIVE_FLOOR of the largest
        line's power and CONDITION_FLOOR of the line's largest eigenvalue (the rounding of
        a spread that one transient direction dominates)."""
        cov = self.noise_of_mean()[self.lines]
        p = cov.shape[1]
        cov = cov + self.distortion()[self.lines][:, :, None] * np.eye(p)
        w, V = np.linalg.eigh((cov + np.conj(np.swapaxes(cov, 1, 2))) / 2)
        floor = np.maximum(RELATIVE_FLOOR * np.max(np.abs(self.Y[self.lines]) ** 2),
                           CONDITION_FLOOR * w[:, -1:])
        w = np.maximum(w, np.maximum(floor, np.finfo(float).tiny))
        return np.einsum("lij,lj,lkj->lik", V, w, np.conj(V))

    def white_covariance(self):
        """(L, p, p) at the excited lines: one diagonal covariance for all, each output's
        median spread over the kept bins, over P (a frequency-flat weighting that a
        transient near a few bins cannot spoil), floored as in ``line_covariance``."""
        level = np.median(np.real(np.diagonal(self.spread, axis1=1, axis2=2)), axis=0)
        floor = RELATIVE_FLOOR * np.max(np.abs(self.Y[self.lines]) ** 2)
        diagonal = np.maximum(level / self.periods, max(floor, np.finfo(float).tiny))
        return np.broadcast_to(np.diag(diagonal), (int(self.lines.sum()),) + diagonal.shape * 2)

    def distortion_report(self, band=None):
        """Per output, the power of the mean spectrum at the lines left empty against the
        noise of the mean there: at the odd ones (odd-order distortion, which the excited
        lines carry too) and the even ones (even-order, which they do not), each with its
        excess over the noise in dB, whether that excess is significant (chi-square at
        DISTORTION_LEVEL) and the distortion's power relative to the excited lines, in dB.
        ``band`` [Hz] limits the lines compared (default: up to the highest line)."""
        f = self.frequencies
        top = self.bins[self.lines].max()
        inside = (self.bins <= top) if band is None else (f >= band[0]) & (f <= band[1])
        empty = self.unexcited & inside
        noise = np.real(np.diagonal(self.noise_of_mean(), axis1=1, axis2=2))
        power = np.abs(self.Y - self.transient) ** 2
        report = []
        for j, name in enumerate(self.output_names or range(self.Y.shape[1])):
            signal = float(np.mean(power[self.lines & inside, j]))
            entry = {"output": name}
            for parity, mask in (("odd", empty & (self.bins % 2 == 1)),
                                 ("even", empty & (self.bins % 2 == 0))):
                count = int(mask.sum())
                if count == 0:
                    entry[parity] = {"lines": 0}
                    continue
                level, floor = float(np.mean(power[mask, j])), float(np.mean(noise[mask, j]))
                threshold = chi2_isf(DISTORTION_LEVEL, 2 * count) / (2 * count)
                entry[parity] = {"lines": count,
                                 "over_noise_db": _db(level / floor) if floor > 0 else None,
                                 "significant": bool(level > threshold * floor),
                                 "distortion_db": _db(max(level - floor, 0.0) / signal),
                                 "noise_db": _db(floor / signal)}
            report.append(entry)
        return report


def _db(ratio):
    return float(10 * np.log10(ratio)) if ratio > 0 else float("-inf")


def from_record(u, y, period_steps, skip=1, band=None, input_names=(), output_names=(),
                ts=1e-4):
    """Average a periodic record: u (N_total, m), y (N_total, p) from the first sample of
    the excitation; the first ``skip`` periods settle, the following whole periods are kept.
    Only the lines within ``band`` [Hz] (default all) count as excited.

    Raises
    ------
    ValueError
        Fewer than 2 kept periods, or an input that does not repeat period after period.
    """
    u, y = np.atleast_2d(u.T).T, np.atleast_2d(y.T).T
    N = int(period_steps)
    periods = u.shape[0] // N - skip
    if periods < 2:
        raise ValueError(f"periodic data: {u.shape[0]} samples hold {u.shape[0] // N} periods of "
                         f"{N}; with {skip} to settle, at least 2 must remain to measure the "
                         f"noise.")
    kept = slice(skip * N, (skip + periods) * N)
    u_p = u[kept].reshape(periods, N, -1)
    if np.max(np.abs(u_p - u_p[0])) > 1e-12 * max(np.max(np.abs(u_p)), 1e-300):
        raise ValueError("periodic data: the input is not periodic with a period of "
                         f"{N} samples; a periodic excitation is needed (multisine, periodic "
                         "prbs).")
    y_p = y[kept].reshape(periods, N, -1)
    U_all = np.fft.rfft(u_p[0], axis=0)
    excited_bins = np.flatnonzero(np.any(np.abs(U_all) > 1e-9 * np.abs(U_all).max(), axis=1))
    f = excited_bins / (N * ts)
    inside = (f > 0) if band is None else (f >= band[0] * (1 - 1e-9)) & (f <= band[1] * (1 + 1e-9))
    excited_bins = excited_bins[inside & (excited_bins > 0)]
    if excited_bins.size == 0:
        raise ValueError("periodic data: the input excites no line above DC"
                         + ("" if band is None else f" within {band[0]:g}-{band[1]:g} Hz") + ".")
    top = min(int(KEEP_BEYOND * excited_bins.max()) + 1, N // 2)
    bins = np.arange(1, top + 1)
    Y_periods = np.fft.rfft(y_p, axis=1)[:, bins]
    U = U_all[bins]
    lines = np.isin(bins, excited_bins)
    deviation = y_p - y_p.mean(axis=0)
    time_std = np.sqrt((deviation ** 2).sum(axis=(0, 1)) / ((periods - 1) * N))
    data = PeriodicData(float(ts), N, periods, int(skip), bins, U, Y_periods.mean(axis=0),
                        Y_periods, lines, None, time_std, list(input_names),
                        list(output_names))
    data.spread = sample_covariance(Y_periods)
    return data


def sample_covariance(Y_periods):
    """(K, p, p): the sample covariance of the periods' DFT at each bin, P - 1 degrees of
    freedom."""
    D = Y_periods - Y_periods.mean(axis=0)
    return np.einsum("pki,pkj->kij", D, np.conj(D)) / (Y_periods.shape[0] - 1)


def pooled(spread, width=POOL):
    """Each bin's covariance averaged with its ``width`` neighbours on either side."""
    K = spread.shape[0]
    cumulative = np.concatenate([np.zeros((1,) + spread.shape[1:], complex),
                                 np.cumsum(spread, axis=0)])
    low = np.clip(np.arange(K) - width, 0, K)
    high = np.clip(np.arange(K) + width + 1, 0, K)
    return (cumulative[high] - cumulative[low]) / (high - low)[:, None, None]


def transient_basis(A, C, ts, z_minus_1):
    """(K, p, n): C (z_k I - A_d)^-1 z_k of the ZOH model of the continuous A (n, n) at ts
    [s], at z_k = 1 + z_minus_1: the DFT of a transient per unit of x_first - x_last."""
    R, _ = resolvent(A, ts, z_minus_1)
    return (1 + z_minus_1)[:, None, None] * (C @ R)


def remove_transients(data, A, C):
    """The data with the spread taken again after each period's own transient is fitted
    and subtracted, and with the mean's transient fitted at the bins not excited.

    ``A`` (n, n), ``C`` (p, n) are a continuous model of the plant.  Each period's
    deviation from the mean, over every kept bin, is fitted in least squares by the
    transient term of ``transient_basis`` with a real vector per period (the state
    difference across the period), which is removed; n real parameters per period
    against 2 p K real values, so the spread keeps its P - 1 degrees of freedom
    to within n / (2 p K).  Returns a new PeriodicData.
    """
    basis = transient_basis(A, C, data.ts, data.z_minus_1)  # (K, p, n)
    deviations = data.Y_periods - data.Y
    cleaned = np.stack([d - fitted_transient(basis, d) for d in deviations])
    spread = np.einsum("pki,pkj->kij", cleaned, np.conj(cleaned)) / (data.periods - 1)
    empty = data.unexcited
    transient = fitted_transient(basis[empty], data.Y[empty], basis)
    return PeriodicData(**{**data.__dict__, "spread": spread, "transient": transient})


def fitted_transient(basis, values, evaluate=None):
    """The least-squares transient through ``values`` (K, p): ``basis`` (K, p, n) times a
    real state difference, evaluated on ``evaluate`` (default the same ``basis``)."""
    K, p, n = basis.shape
    M = basis.reshape(K * p, n)
    coef = np.linalg.lstsq(np.vstack([M.real, M.imag]),
                           np.concatenate([values.real.ravel(), values.imag.ravel()]),
                           rcond=None)[0]
    target = basis if evaluate is None else evaluate
    return target @ coef
