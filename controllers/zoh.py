"""Exact zero-order-hold conversions between continuous and discrete time.

``c2d`` uses the block-matrix exponential expm([[A, B], [0, 0]] ts), which is
exact for inputs held constant over each sample.  ``d2c`` inverts it through
the principal matrix logarithm of the same block matrix; that inverse is valid
while every discrete eigenvalue lies off the negative real axis, i.e. no mode
is at or near the Nyquist frequency 1/(2 ts), and the hold is exact.
"""
import numpy as np
from scipy.linalg import expm, logm


def c2d(A, B, ts):
    """ZOH discretization: (A_c (n, n), B_c (n, m), ts [s]) -> (A_d, B_d)."""
    A, B = np.atleast_2d(A), np.atleast_2d(B)
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    E = expm(block * ts)
    return E[:n, :n], E[:n, n:]


def d2c(A, B, ts, nyquist_margin=0.05):
    """Inverse ZOH: (A_d (n, n), B_d (n, m), ts [s]) -> (A_c, B_c).

    Raises
    ------
    ValueError
        If an eigenvalue of A_d lies within ``nyquist_margin`` rad of the
        negative real axis (a mode near Nyquist, where the logarithm is not
        unique) or on the origin.
    """
    A, B = np.atleast_2d(A), np.atleast_2d(B)
    n, m = B.shape
    eig = np.linalg.eigvals(A)
    near = np.abs(np.angle(eig)) > np.pi - nyquist_margin
    if np.any(np.abs(eig) < 1e-12) or np.any(near):
        raise ValueError(f"d2c: A has eigenvalues {eig[near | (np.abs(eig) < 1e-12)]} at the "
                         f"origin or near the negative real axis (a mode near the Nyquist "
                         f"frequency {0.5 / ts:.4g} Hz); the ZOH inverse is not unique. Sample "
                         f"faster, or hold the excitation for fewer samples.")
    block = np.eye(n + m)
    block[:n, :n], block[:n, n:] = A, B
    L = logm(block) / ts
    L = np.real_if_close(L, tol=1e6)
    if np.iscomplexobj(L):
        raise ValueError("d2c: the matrix logarithm is complex; A has a real negative eigenvalue.")
    return L[:n, :n], L[:n, n:]


def resolvent(A, ts, z_minus_1):
    """((z - 1) I - A Gamma)^-1 (K, n, n) at the points z = 1 + ``z_minus_1`` (K,), and Gamma
    = int_0^ts exp(A s) ds (n, n), for a continuous A (n, n) and ts [s].

    This is (z I - A_d)^-1 of the ZOH model, A_d = exp(A ts) = I + A Gamma, without
    forming z I - A_d: at ts = 1e-4 s the lines below 15 Hz and the eigenvalues of A_d all
    lie within 1e-2 of 1, and the difference would lose three of its sixteen digits.
    Give z - 1 as ``numpy.expm1(1j * omega * ts)``.
    """
    n = A.shape[0]
    _, Gamma = c2d(A, np.eye(n), ts)
    shifted = z_minus_1[:, None, None] * np.eye(n) - A @ Gamma
    return np.linalg.solve(shifted, np.broadcast_to(np.eye(n), shifted.shape)), Gamma
