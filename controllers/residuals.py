"""Residual tests of an identified model (Ljung, System Identification, 16.6).

- whiteness: the normalised autocorrelation r_ee(tau) / r_ee(0) of each output's
  residual at lags 1..LAGS.  A model that explains the data leaves white residuals:
  Q = N sum_tau r(tau)^2 is then chi-square with LAGS degrees of freedom (the
  Box-Pierce statistic);
- independence from the input: the normalised cross-correlations
  r_eu(tau) / sqrt(r_ee(0) r_uu(0)) of each residual with each input at lags -LAGS..LAGS
  (negative: the residual before the input).  For a white residual independent of the
  input, S = N r^T R_u^+ r is chi-square with rank R_u degrees of freedom, R_u the
  input's normalised autocorrelation matrix (Toeplitz, lags 0..2 LAGS; its
  pseudo-inverse, as a band-limited input makes it singular).

A test passes when its p-value is at least 1 - LEVEL.  The values and the band
+-z / sqrt(N) (z the two-sided normal quantile of LEVEL), where a single white value
lies with probability LEVEL, are kept for plots.
"""
import numpy as np
from controllers._distributions import chi2_sf, norm_isf
import scipy.linalg

LAGS = 25
LEVEL = 0.99
#: Relative singular values of R_u below this are its null space.
RCOND = 1e-8


def correlation(a, b, lags):
    """sum_t a(t + tau) b(t) / N for tau in ``lags`` (1-D arrays of equal length N)."""
    n = a.size
    spectrum = np.fft.rfft(a, 2 * n) * np.conj(np.fft.rfft(b, 2 * n))
    full = np.fft.irfft(spectrum, 2 * n) / n
    return full[np.asarray(lags) % (2 * n)]


def tests(e, u, names=(), input_names=(), lags=LAGS, level=LEVEL):
    """Whiteness of each column of the residual e (N, p) and its cross-correlation with
    each column of u (N, m), as JSON-ready dicts with the values, the statistic, its
    p-value and a verdict."""
    e = np.atleast_2d(e.T).T - np.mean(e, axis=0)
    u = np.atleast_2d(u.T).T - np.mean(u, axis=0)
    N = e.shape[0]
    band = float(norm_isf((1 - level) / 2) / np.sqrt(N))
    auto_lags, cross_lags = np.arange(1, lags + 1), np.arange(-lags, lags + 1)
    names = list(names) or [f"y{i + 1}" for i in range(e.shape[1])]
    input_names = list(input_names) or [f"u{j + 1}" for j in range(u.shape[1])]
    inverses = [_inverse_autocorrelation(u[:, j], 2 * lags + 1) for j in range(u.shape[1])]
    whiteness, cross = {}, {}
    for i, name in enumerate(names):
        r0 = correlation(e[:, i], e[:, i], [0])[0]
        r = correlation(e[:, i], e[:, i], auto_lags) / r0
        whiteness[name] = _verdict(r, N * r @ r, lags, level)
        for j, other in enumerate(input_names):
            c = correlation(e[:, i], u[:, j], cross_lags) / np.sqrt(
                r0 * correlation(u[:, j], u[:, j], [0])[0])
            inverse, rank = inverses[j]
            cross[f"{name} x {other}"] = _verdict(c, N * c @ inverse @ c, rank, level)
    return {"samples": int(N), "lags": int(lags), "level": level, "band": band,
            "whiteness": whiteness, "cross_correlation": cross,
            "passed": all(v["passed"] for v in (*whiteness.values(), *cross.values()))}


def _inverse_autocorrelation(x, size):
    """(R^+, rank) of the normalised autocorrelation matrix of x at lags 0..size-1."""
    r = correlation(x, x, np.arange(size))
    R = scipy.linalg.toeplitz(r / r[0])
    inverse, rank = scipy.linalg.pinvh(R, atol=0, rtol=RCOND, return_rank=True)
    return inverse, int(rank)


def _verdict(values, statistic, dof, level):
    p = float(chi2_sf(statistic, dof))
    return {"values": values.tolist(), "statistic": float(statistic), "dof": int(dof),
            "p_value": p, "passed": p >= 1 - level}
