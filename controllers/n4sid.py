"""N4SID subspace identification (Van Overschee & De Moor, 1994), our own implementation.

Combined deterministic-stochastic identification of

    x(k+1) = A x(k) + B u(k) + w(k)
    y(k)   = C x(k) + D u(k) + v(k)

from input samples u (N, m) and output samples y (N, p), D estimated.

Numerics, in order:

1. Every channel is scaled to unit standard deviation (the weighted SVD is not
   scale invariant for the N4SID and MOESP weightings); the result is scaled back.
2. The block Hankel matrix H = [U_{0|2i-1}; Y_{0|2i-1}] / sqrt(j), of
   r = 2 i (m + p) rows and j = N - 2i + 1 columns, is never formed.  Its LQ
   factor H = L Q^T is accumulated by Householder QR of H^T in chunks of
   columns, R <- qr([R; H_chunk^T]), so memory is O(r^2 + chunk r) and 10^6
   samples fit easily.  Q is not kept: every projection of rows of H equals the
   same projection of the rows of L, since Q has orthonormal columns.
3. Projections are least-squares solves (``numpy.linalg.lstsq``, SVD based)
   with the relative rank tolerance ``RCOND``; the oblique projection is
   O_i = Y_f /_{U_f} W_p = (Y_f / U_f^perp) (W_p / U_f^perp)^+ W_p.
4. The weighted SVD W1 O_i W2 gives the singular values for the order
   (N4SID: W1 = W2 = I; MOESP: W2 = projection onto U_f^perp; CVA: also
   W1 = ((Y_f/U_f^perp)(Y_f/U_f^perp)^T)^(-1/2), a pseudo-inverse from an SVD).
5. Gamma_i = W1^-1 U_1 S_1^(1/2); the states X_i = Gamma_i^+ O_i and
   X_{i+1} = Gamma_{i-1}^+ O_{i-1}; then [A B; C D] by least squares on
   [X_{i+1}; Y_{i|i}] = [A B; C D] [X_i; U_{i|i}] (the state-sequence least
   squares of VODM 1994; with noise, its finite-horizon bias vanishes only for
   white inputs or i -> infinity, so keep the input white and i generous).
   The residuals give the noise covariances Q, S, R.
6. Optionally, stability: if the spectral radius of A is >= 1, A is replaced
   by Maciejowski's estimate Gamma_i^+ [Gamma_i shifted up; 0] (stable by
   construction), C by the first block row of Gamma_i, and B, D are refitted.
"""
import warnings
from dataclasses import dataclass

import numpy as np

#: Relative singular-value tolerance of the least-squares projections.
RCOND = 1e-11
#: The input's block Hankel matrix must have a condition number below this.
MAX_INPUT_CONDITION = 1e8
#: Singular values below this times s_1 are treated as numerically zero.
NUMERICAL_FLOOR = 1e-13

WEIGHTINGS = ("N4SID", "MOESP", "CVA")


class OrderWarning(UserWarning):
    """The chosen order is far from the singular-value gap."""


@dataclass
class N4sidResult:
    """An identified model and how it was found.

    Attributes
    ----------
    A (n, n), B (n, m), C (p, n), D (p, m) : ndarray
        In the units of the data (e.g. B, D in [output unit / input unit]).
    singular_values : ndarray (i p,)
        Of the weighted oblique projection, scaled data, descending.
    order, suggested_order : int
    order_reason : str
        Why ``suggested_order`` was suggested.
    horizon : int
        Block rows i.
    weighting : str
    Q (n, n), S (n, p), R (p, p) : ndarray
        Covariances of the residuals w, v of the state and output equations,
        in the units of the data.
    stability_enforced : bool
        Whether A was replaced by the stable estimate.
    relative_residual : float
        ||v|| / ||Y_{i|i}|| of the output equation (scaled data).
    n_samples : int
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    singular_values: np.ndarray
    order: int
    suggested_order: int
    order_reason: str
    horizon: int
    weighting: str
    Q: np.ndarray
    S: np.ndarray
    R: np.ndarray
    stability_enforced: bool = False
    relative_residual: float = float("nan")
    n_samples: int = 0

    @property
    def spectral_radius(self):
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))


def check_data(u, y, horizon):
    """Validate and return (u (N, m), y (N, p)) as float arrays.

    Raises ValueError naming the input for: mismatched lengths, NaN or Inf
    entries, a horizon below 2, too few samples for the horizon, and a channel
    that is constant (zero standard deviation).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    u = u[:, None] if u.ndim == 1 else u
    y = y[:, None] if y.ndim == 1 else y
    if u.ndim != 2 or y.ndim != 2:
        raise ValueError(f"n4sid: u and y must be (N, channels) arrays; got shapes {u.shape}, "
                         f"{y.shape}.")
    if u.shape[0] != y.shape[0]:
        raise ValueError(f"n4sid: u has {u.shape[0]} samples but y has {y.shape[0]}; give "
                         f"both on the same time grid.")
    for name, data in (("u", u), ("y", y)):
        bad = ~np.isfinite(data)
        if bad.any():
            k, c = np.argwhere(bad)[0]
            raise ValueError(f"n4sid: {name} holds {int(bad.sum())} NaN or Inf entries (first at "
                             f"sample {k}, channel {c}); remove or interpolate them before "
                             f"identification.")
    horizon = int(horizon)
    if horizon < 2:
        raise ValueError(f"n4sid: horizon (block rows) must be at least 2, not {horizon}.")
    m, p = u.shape[1], y.shape[1]
    rows = 2 * horizon * (m + p)
    needed = rows + 2 * horizon - 1
    if u.shape[0] < needed:
        raise ValueError(f"n4sid: {u.shape[0]} samples are too few for horizon {horizon}: the "
                         f"block Hankel matrix has {rows} rows and needs at least as many "
                         f"columns, i.e. N >= {needed}. Record longer or lower the horizon.")
    for name, data in (("u", u), ("y", y)):
        std = data.std(axis=0)
        if np.any(std == 0):
            raise ValueError(f"n4sid: channel {int(np.argmin(std))} of {name} is constant; it "
                             f"carries no information. Drop it or excite it.")
    return u, y


def lq_factor(u, y, horizon, chunk=20000, progress=None):
    """The lower-triangular factor L (r, r) of H = [U_{0|2i-1}; Y_{0|2i-1}] / sqrt(j) = L Q^T.

    Rows of L are ordered as the rows of H: block rows u(0..2i-1) (m each),
    then y(0..2i-1) (p each).  Computed by chunked Householder QR of H^T, never
    holding H.

    Parameters
    ----------
    u (N, m), y (N, p) : ndarray
    horizon : int
        Block rows i.
    chunk : int
        Columns of H per QR update (memory ~ chunk * r * 8 bytes).
    progress : callable(done, total), optional
        Called after each update with the columns of H factored so far and their number
        (``controllers.progress``).
    """
    i2 = 2 * horizon
    m, p = u.shape[1], y.shape[1]
    rows = i2 * (m + p)
    j = u.shape[0] - i2 + 1
    chunk = max(int(chunk), rows)
    windows_u = np.lib.stride_tricks.sliding_window_view(u, (i2, m))[:, 0]
    windows_y = np.lib.stride_tricks.sliding_window_view(y, (i2, p))[:, 0]
    R = np.zeros((0, rows))
    for start in range(0, j, chunk):
        stop = min(start + chunk, j)
        block = np.hstack([windows_u[start:stop].reshape(stop - start, -1),
                           windows_y[start:stop].reshape(stop - start, -1)])
        R = np.linalg.qr(np.vstack([R, block]), mode="r")
        if progress is not None:
            progress(stop, j)
    if R.shape[0] < rows:
        R = np.vstack([R, np.zeros((rows - R.shape[0], rows))])
    return R.T / np.sqrt(j)


def _perp(M, B):
    """Rows of M projected onto the orthogonal complement of the row space of B: M / B^perp."""
    coef = np.linalg.lstsq(B.T, M.T, rcond=RCOND)[0]
    return M - (B.T @ coef).T


def _oblique(A, B, C):
    """A /_B C: the rows of A projected along the row space of B onto the row space of C."""
    A_perp, C_perp = _perp(A, B), _perp(C, B)
    X = np.linalg.lstsq(C_perp.T, A_perp.T, rcond=RCOND)[0].T
    return X @ C


class _Blocks:
    """Row slices of L for block rows of U and Y: ``u(a, b)`` is U_{a|b-1}."""

    def __init__(self, L, horizon, m, p):
        self.L, self.m, self.p, self.offset = L, m, p, 2 * horizon * m

    def u(self, a, b):
        return self.L[a * self.m:b * self.m]

    def y(self, a, b):
        return self.L[self.offset + a * self.p:self.offset + b * self.p]


def check_persistent_excitation(L, horizon, m):
    """Raise ValueError if the input is not persistently exciting of order 2i.

    The input rows of L (first 2 i m rows, lower triangular block) must be well
    conditioned: condition number below ``MAX_INPUT_CONDITION``.
    """
    L_uu = L[:2 * horizon * m, :2 * horizon * m]
    s = np.linalg.svd(L_uu, compute_uv=False)
    condition = s[0] / s[-1] if s[-1] > 0 else np.inf
    if condition > MAX_INPUT_CONDITION:
        raise ValueError(f"n4sid: the input is not persistently exciting of order {2 * horizon} "
                         f"(condition number of its block Hankel matrix {condition:.3g} > "
                         f"{MAX_INPUT_CONDITION:.0e}). Excite every input with a broadband "
                         f"signal (white noise, PRBS), or lower the horizon.")
    return condition


def suggest_order(singular_values, max_order):
    """The order at the largest drop of the singular values, and the reason.

    Candidates are n = 1 .. max_order with s_n above the numerical floor
    (``NUMERICAL_FLOOR`` s_1); the suggestion maximizes log10(s_n / s_{n+1}).

    Returns
    -------
    (int, str, ndarray)
        The order, a sentence saying why, and the gaps log10(s_n/s_{n+1}) [decades]
        for n = 1 .. max_order (``-inf`` where not a candidate).
    """
    s = np.asarray(singular_values, dtype=float)
    max_order = min(max_order, s.size - 1)
    floor = NUMERICAL_FLOOR * s[0]
    with np.errstate(divide="ignore"):
        gaps = np.log10(s[:max_order]) - np.log10(np.maximum(s[1:max_order + 1], floor * 1e-3))
    gaps[s[:max_order] <= floor] = -np.inf
    n = int(np.argmax(gaps)) + 1
    ranked = np.argsort(gaps)[::-1]
    runner = int(ranked[1]) + 1 if max_order > 1 else n
    reason = (f"largest drop of the singular values is after s_{n}: s_{n}/s_{n + 1} = "
              f"{10 ** gaps[n - 1]:.3g} ({gaps[n - 1]:.2f} decades)")
    if max_order > 1 and np.isfinite(gaps[runner - 1]):
        reason += f"; the next largest is after s_{runner} ({gaps[runner - 1]:.2f} decades)"
    if gaps[n - 1] < 1.0:
        reason += "; no drop reaches one decade, so the order is poorly determined"
    return n, reason, gaps


def _weighted_svd(blocks, horizon, weighting):
    i = horizon
    U_f = blocks.u(i, 2 * i)
    W_p = np.vstack([blocks.u(0, i), blocks.y(0, i)])
    Y_f = blocks.y(i, 2 * i)
    O_i = _oblique(Y_f, U_f, W_p)
    if weighting == "N4SID":
        W1_inv = None
        target = O_i
    else:
        target = _perp(O_i, U_f)
        W1_inv = None
        if weighting == "CVA":
            # W1 = (Y_f/U_f^perp (Y_f/U_f^perp)^T)^(-1/2) from the SVD Y_f/U_f^perp = U_y S_y V_y^T,
            # as a pseudo-inverse: noise-free, Y_f/U_f^perp has only rank n.
            U_y, s_y, _ = np.linalg.svd(_perp(Y_f, U_f), full_matrices=False)
            keep = s_y > RCOND * s_y[0]
            U_y, s_y = U_y[:, keep], s_y[keep]
            target = (U_y / s_y).T @ target
            W1_inv = U_y * s_y
    U, s, _ = np.linalg.svd(target, full_matrices=False)
    # CVA noise-free keeps only the nonzero directions; pad to i p values.
    s = np.concatenate([s, np.zeros(Y_f.shape[0] - s.size)])
    return O_i, U, s, W1_inv


def n4sid(u, y, order=None, horizon=20, weighting="N4SID", enforce_stability=False,
          chunk=20000, progress=None):
    """Identify (A, B, C, D) from input-output data by N4SID.

    Parameters
    ----------
    u : ndarray (N, m)
        Inputs, one row per sample, in their units (e.g. [N.m]).
    y : ndarray (N, p)
        Outputs (e.g. [m/s^2]), sampled at the same instants; y(k) may depend on u(k).
        Remove means and biases before (a linear model has no offset).
    order : int, optional
        The state dimension n; default: the suggestion from the singular values.
        At most (i - 1) p, so that Gamma_{i-1} has full column rank.
    horizon : int
        Block rows i of the Hankel matrices; choose i > n / p, larger helps noisy data.
    weighting : {"N4SID", "MOESP", "CVA"}
    enforce_stability : bool
        Replace an A with spectral radius >= 1 by the stable Maciejowski estimate.
    chunk : int
        Hankel columns per QR update.
    progress : callable(done, total), optional
        The QR's progress in Hankel columns (``lq_factor``).

    Returns
    -------
    N4sidResult

    Raises
    ------
    ValueError
        Bad data (see ``check_data``), an unknown weighting, an input that is
        not persistently exciting, or an order the horizon does not allow.

    Warns
    -----
    OrderWarning
        If ``order`` is given and its singular-value drop is less than half the
        largest one (in decades).
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"n4sid: unknown weighting {weighting!r}; choose one of "
                         f"{', '.join(WEIGHTINGS)}.")
    u, y = check_data(u, y, horizon)
    i, m, p = int(horizon), u.shape[1], y.shape[1]
    max_order = (i - 1) * p
    if order is not None and not 1 <= int(order) <= max_order:
        raise ValueError(f"n4sid: order {order} is not allowed with horizon {i} and {p} outputs: "
                         f"it must be between 1 and (i - 1) p = {max_order}. Raise the horizon "
                         f"to at least {int(order) // p + 2} for this order.")
    u_scale, y_scale = u.std(axis=0), y.std(axis=0)
    L = lq_factor(u / u_scale, y / y_scale, i, chunk=chunk, progress=progress)
    check_persistent_excitation(L, i, m)
    blocks = _Blocks(L, i, m, p)
    O_i, U, s, W1_inv = _weighted_svd(blocks, i, weighting)
    suggested, reason, gaps = suggest_order(s, max_order)
    if order is None:
        n = suggested
    else:
        n = int(order)
        if n != suggested and gaps[n - 1] < 0.5 * gaps[suggested - 1]:
            warnings.warn(f"n4sid: order {n} is far from the singular-value gap: s_{n}/s_{n + 1} "
                          f"spans {gaps[n - 1]:.2f} decades, but the {reason}.", OrderWarning,
                          stacklevel=2)
    Gamma = U[:, :n] * np.sqrt(s[:n])
    if W1_inv is not None:
        Gamma = W1_inv @ Gamma
    A, B, C, D, resid, enforced, rel = _system_matrices(blocks, i, Gamma, O_i, enforce_stability)
    # Back to data units: u_s = u / su, y_s = y / sy.
    B = B / u_scale
    D = (y_scale[:, None] * D) / u_scale
    C = y_scale[:, None] * C
    cov = resid @ resid.T
    T = np.concatenate([np.ones(n), y_scale])
    cov = T[:, None] * cov * T[None, :]
    return N4sidResult(A, B, C, D, s, n, suggested, reason, i, weighting,
                       cov[:n, :n], cov[:n, n:], cov[n:, n:], enforced, rel, u.shape[0])


def _system_matrices(blocks, i, Gamma, O_i, enforce_stability):
    """[A B; C D] from the states, and the residuals (scaled data)."""
    p = blocks.p
    W_p_plus = np.vstack([blocks.u(0, i + 1), blocks.y(0, i + 1)])
    O_prev = _oblique(blocks.y(i + 1, 2 * i), blocks.u(i + 1, 2 * i), W_p_plus)
    X_i = np.linalg.lstsq(Gamma, O_i, rcond=RCOND)[0]
    X_next = np.linalg.lstsq(Gamma[:-p], O_prev, rcond=RCOND)[0]
    U_ii, Y_ii = blocks.u(i, i + 1), blocks.y(i, i + 1)
    lhs = np.vstack([X_next, Y_ii])
    rhs = np.vstack([X_i, U_ii])
    theta = np.linalg.lstsq(rhs.T, lhs.T, rcond=RCOND)[0].T
    n = Gamma.shape[1]
    A, C = theta[:n, :n], theta[n:, :n]
    enforced = False
    if enforce_stability and np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        # Maciejowski (1995): appending a zero block row makes the shift
        # least-squares solution stable.
        shifted = np.vstack([Gamma[p:], np.zeros((p, n))])
        A = np.linalg.lstsq(Gamma, shifted, rcond=RCOND)[0]
        C = Gamma[:p]
        BD = np.linalg.lstsq(U_ii.T, np.vstack([X_next - A @ X_i, Y_ii - C @ X_i]).T,
                             rcond=RCOND)[0].T
        theta = np.block([[A, BD[:n]], [C, BD[n:]]])
        enforced = True
    resid = lhs - theta @ rhs
    rel = float(np.linalg.norm(resid[n:]) / np.linalg.norm(Y_ii))
    return A, theta[:n, n:], C, theta[n:, n:], resid, enforced, rel
