"""Frequency-domain subspace identification: starting models for the maximum likelihood.

McKelvey, Akcay and Ljung (1996), "Subspace-based multivariable system identification
from frequency response data", input/output form: from the lines z_k, U(k), Y(k), the
extended observability matrix of order n is the dominant left singular subspace of
the rows [z^i Y(k)], i < q, after the rows [z^i U(k)] are projected out.

At ts = 1e-4 s the excited lines (up to ~15 Hz) crowd within 0.6 degree of z = 1,
where the powers z^i are nearly equal and the subspace is ill-conditioned.  The lines
are first spread around the unit circle by the Mobius map
w = (z - a) / (1 - a z), real a in (-1, 1), which maps rational functions of z to
rational functions of w of the same degree and the unit circle onto itself; ``a`` is
chosen so that the band's geometric centre goes to w = j.  A realisation (A_w, C_w)
in w maps back exactly: A = (A_w + a I)(I + a A_w)^-1, C = (1 - a^2) C_w (I + a A_w)^-2.

Only (A, C) come from the subspace; B (and D, and the transient) follow by linear
least squares given A (``controllers.identify_periodic``).
"""
import numpy as np


def mobius_parameter(f_center_hz, ts):
    """a such that exp(2 pi j f_center ts) maps to w = j."""
    t = np.tan(np.pi * f_center_hz * ts)
    return float((1 - t) / (1 + t))


def observability(z, U, Y, n, q, a, weights=None):
    """(A (n, n), C (p, n)) in the z domain from the lines z (L,), U (L, m), Y (L, p).

    ``q`` > n block rows; ``weights`` (L,), optional, scale each line (1 / noise std).
    """
    L, p = Y.shape
    w = (z - a) / (1 - a * z)
    powers = w[:, None] ** np.arange(q)[None, :]                      # (L, q)
    s = np.ones(L) if weights is None else np.asarray(weights, float)
    Yq = (powers[:, :, None] * Y[:, None, :]).reshape(L, -1) * s[:, None]   # (L, q p)
    Uq = (powers[:, :, None] * U[:, None, :]).reshape(L, -1) * s[:, None]   # (L, q m)
    stacked = np.vstack([np.hstack([Uq.real, Yq.real]), np.hstack([Uq.imag, Yq.imag])])
    r = np.linalg.qr(stacked, mode="r")
    mu = Uq.shape[1]
    R22 = r[mu:, mu:].T                        # the outputs' part orthogonal to the inputs'
    left, sv, _ = np.linalg.svd(R22, full_matrices=False)
    O = left[:, :n] * np.sqrt(sv[:n])
    A_w = np.linalg.lstsq(O[:-p], O[p:], rcond=None)[0]
    C_w = O[:p]
    eye = np.eye(n)
    inv = np.linalg.inv(eye + a * A_w)
    A = (A_w + a * eye) @ inv
    C = (1 - a * a) * C_w @ inv @ inv
    return _stable(A), C, sv


def _stable(A):
    """A with every eigenvalue outside the unit circle reflected inside (1 / conj)."""
    lam, V = np.linalg.eig(A)
    outside = np.abs(lam) >= 1
    if not outside.any():
        return A
    lam = np.where(outside, 1 / np.conj(lam) * (1 - 1e-6), lam)
    return np.real(V @ np.diag(lam) @ np.linalg.inv(V))
