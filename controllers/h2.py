"""The standard H2 (LQG) problem of Sec. III and its checked Riccati solve.

The standard problem (3.2)-(3.5), with state x~ = [x; x_r]:

    x~(k+1) = A x~ + D1 w + B u
    z(k)    = E1 x~ + E2 u              z = [y_pos - r; R u]
    y(k)    = C x~ + D2 w + D u         y = [y_acc; r]

with w = [w_r; w_1; w_2] unit-intensity white noise.  The printed
D2 = [0 0 D_2; D_r 0 eps I] shares one noise w_2 between y_acc and r, which
makes D2 D2^T singular.  We read it, as the text means, as independent noises
on the two measurements: w_2 = [w_acc; w_ref] and D2 = [0 0 D_2 0; D_r 0 0 eps I].

Solving it takes two discrete algebraic Riccati equations (DAREs) with cross
terms, both through ``scipy.linalg.solve_discrete_are(..., s=...)``:

    regulator  X = A'XA - (A'XB + S)(R~ + B'XB)^-1 (B'XA + S') + Q,
               Q = E1'E1, R~ = E2'E2, S = E1'E2,  K = (R~ + B'XB)^-1 (B'XA + S')
    predictor  Y = AYA' - (AYC' + V12)(V2 + CYC')^-1 (CYA' + V12') + V1,
               V1 = D1 D1', V2 = D2 D2', V12 = D1 D2',  L = (AYC' + V12)(V2 + CYC')^-1

and the controller is the strictly proper one-step predictor, the H2-optimal
controller among strictly proper ones:

    x_c(k+1) = (A - B K - L C + L D K) x_c + L y,   u = -K x_c.

The L D K term accounts for the D_acc u feedthrough in y_acc, so that with the
plant the closed loop is exactly (5.2).

Numerics: every solution is checked by its residual (relative to the size of
the equation's terms, tolerance ``RESIDUAL_TOL``) and refused unless the
regulator and predictor poles lie inside the unit circle by ``STABILITY_MARGIN``.
"""
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from controllers import weights

#: relative residual a DARE solution must meet
RESIDUAL_TOL = 1e-8
#: 1 - |pole| every regulator, predictor and closed-loop pole must exceed.  The
#: default design has a predictor pole at 1 - 1e-9 (W_r's zero at z = 1, see
#: docs/lqg.md); below 1e-12 float64 rounding of these matrices (~1e-16 times
#: their norms and eigenvector conditioning) can no longer tell stable from not.
STABILITY_MARGIN = 1e-12


@dataclass
class StandardProblem:
    """The matrices of (3.2) and what they were built from.

    ``A`` (N, N), ``D1`` (N, nw), ``B`` (N, m); ``E1`` (nz, N), ``Dzw`` (nz, nw),
    ``E2`` (nz, m); ``C`` (ny, N), ``D2`` (ny, nw), ``D`` (ny, m).  ``Dzw`` is
    zero unless a weight with direct feedthrough sees the reference noise.
    """

    ts: float
    A: np.ndarray
    D1: np.ndarray
    B: np.ndarray
    E1: np.ndarray
    Dzw: np.ndarray
    E2: np.ndarray
    C: np.ndarray
    D2: np.ndarray
    D: np.ndarray
    states: dict = field(default_factory=dict)   # block name -> slice of x~
    settings: dict = field(default_factory=dict)  # weights and options, JSON-ready


@dataclass
class Solution:
    """Riccati solutions, gains, the controller (A_c, B_c, C_c) and the checks made."""

    X: np.ndarray
    Y: np.ndarray
    K: np.ndarray
    L: np.ndarray
    A_c: np.ndarray
    B_c: np.ndarray
    C_c: np.ndarray
    checks: dict


def check_settings(model, R, D1, D2, eps):
    """The weights as arrays, with errors naming the bad one."""
    m, p = model.B.shape[1], model.C_acc.shape[0]
    R = checked_matrix("R", R, (m, m))
    if not np.allclose(R, R.T, rtol=1e-12, atol=0) or np.min(np.linalg.eigvalsh((R + R.T) / 2)) <= 0:
        raise ValueError(f"R must be symmetric positive definite (it weights u in z = [e; R u]); "
                         f"its eigenvalues are {np.linalg.eigvals(R)}.")
    D1 = checked_matrix("D1", model.B if D1 is None else D1, (model.n_states, None))
    D2 = checked_matrix("D2", D2, (p, p))
    if np.linalg.matrix_rank(D2) < p:
        raise ValueError("D2 (accelerometer noise) must be nonsingular: D2 D2^T is the "
                         "measurement noise covariance the predictor inverts.")
    if not (np.isscalar(eps) and np.isfinite(eps) and eps > 0):
        raise ValueError(f"eps = {eps!r}; the reference-measurement noise must be a positive "
                         f"number (default {weights.EPS}).")
    return R, D1, D2, float(eps)


def checked_matrix(name, value, shape):
    mat = np.asarray(value, dtype=float)
    if mat.ndim == 0 and shape[0] == shape[1]:
        mat = mat * np.eye(shape[0])
    mat = np.atleast_2d(mat)
    if mat.shape[0] != shape[0] or (shape[1] is not None and mat.shape[1] != shape[1]):
        want = f"({shape[0]}, {'any' if shape[1] is None else shape[1]})"
        raise ValueError(f"{name} has shape {mat.shape}, expected {want} for this model.")
    if not np.all(np.isfinite(mat)):
        raise ValueError(f"{name} holds NaN or Inf entries.")
    return mat


def noise_inputs(D1, D2, eps, B_r, D_r, n_mid):
    """The w-columns of (3.3), (3.5) and (7.5), with w = [w_r; w_1; w_acc; w_ref].

    ``n_mid`` is the number of weight states between x and x_r (0 for the plain
    problem); their noise rows are returned zero and filled in by the caller.
    Returns (D1 rows for [x; mid; x_r], D2 rows for [y_acc; r]).
    """
    n, n1 = D1.shape
    p, q = D2.shape[0], D_r.shape[0]
    nr, nwr = B_r.shape
    zero = np.zeros
    state = np.block([[zero((n, nwr)), D1, zero((n, p)), zero((n, q))],
                      [zero((n_mid, nwr + n1 + p + q))],
                      [B_r, zero((nr, n1 + p + q))]])
    measurement = np.block([[zero((p, nwr + n1)), D2, zero((p, q))],
                            [D_r, zero((q, n1 + p)), eps * np.eye(q)]])
    return state, measurement


def standard_problem(model, R=weights.R_GAIN, D1=None, D2=weights.D2_GAIN, eps=weights.EPS, W_r=None):
    """The standard problem (3.2)-(3.5) for ``model`` (a controllers.model.Model).

    Parameters
    ----------
    R, D2 : float or array
        Control weight (m, m) and accelerometer noise (p, p); a number means that times I.
    D1 : array (n, n1), optional
        Process noise input; default B (noise enters with the inputs).
    eps : float
        Noise on the measured reference [position unit].
    W_r : python-control SISO or (q x q) discrete system, optional
        Reference model; default the paper's, moved to the model's ts.
    """
    D1_setting = "B" if D1 is None else np.asarray(D1, dtype=float).tolist()
    R, D1, D2, eps = check_settings(model, R, D1, D2, eps)
    W_r = weights.w_r(model.ts) if W_r is None else W_r
    q = model.C_pos.shape[0]
    A_r, B_r, C_r, D_r = weights.realization(W_r, q, model.ts, "W_r")
    n, nr, m = model.n_states, A_r.shape[0], model.B.shape[1]
    D1_all, D2_all = noise_inputs(D1, D2, eps, B_r, D_r, 0)
    nw = D1_all.shape[1]
    zero = np.zeros
    return StandardProblem(
        ts=model.ts,
        A=scipy.linalg.block_diag(model.A, A_r),
        D1=D1_all,
        B=np.vstack([model.B, zero((nr, m))]),
        E1=np.block([[model.C_pos, -C_r], [zero((m, n + nr))]]),
        Dzw=np.vstack([-D_r @ np.eye(D_r.shape[1], nw), zero((m, nw))]),
        E2=np.vstack([zero((q, m)), R]),
        C=scipy.linalg.block_diag(model.C_acc, C_r),
        D2=D2_all,
        D=np.vstack([model.D_acc, zero((q, m))]),
        states={"x": slice(0, n), "x_r": slice(n, n + nr)},
        settings={"problem": "LQG (3.2)-(3.5)", "R": R.tolist(), "D1": D1_setting,
                  "D2": D2.tolist(), "eps": eps, "W_r": weights.describe(W_r)})


def solve(problem, margin=STABILITY_MARGIN, residual_tol=RESIDUAL_TOL):
    """Both DAREs of ``problem``, checked; the predictor-form controller.

    Raises
    ------
    ValueError
        If a DARE has no stabilizing solution, its residual exceeds
        ``residual_tol``, or a regulator or predictor pole is not inside the
        unit circle by ``margin`` (in 1 - |pole|).
    """
    P = problem
    problems = (_pbh_failures(P.A.T, P.C.T, "detectable", "(A, C): the measurements y = "
                              "[y_acc; r] cannot see")
                + _pbh_failures(P.A, P.B, "stabilizable", "(A, B): the inputs u cannot move"))
    if problems:
        raise ValueError(" ".join(problems) + " A design model needs a position output C_pos on "
                         "its own states (4.8), not a double integrator unseen by y_acc (4.4).")
    Q, Rz, S = P.E1.T @ P.E1, P.E2.T @ P.E2, P.E1.T @ P.E2
    V1, V2, V12 = P.D1 @ P.D1.T, P.D2 @ P.D2.T, P.D1 @ P.D2.T
    X = _dare(P.A, P.B, Q, Rz, S, "regulator")
    Y = _dare(P.A.T, P.C.T, V1, V2, V12, "predictor")
    K = np.linalg.solve(Rz + P.B.T @ X @ P.B, P.B.T @ X @ P.A + S.T)
    L = np.linalg.solve(V2 + P.C @ Y @ P.C.T, P.C @ Y @ P.A.T + V12.T).T
    checks = {
        "riccati_solver": "scipy.linalg.solve_discrete_are with s= (generalized Schur)",
        "residual_tol": residual_tol,
        "regulator_residual": _residual(P.A, P.B, Q, Rz, S, X),
        "predictor_residual": _residual(P.A.T, P.C.T, V1, V2, V12, Y),
        "stability_margin": margin,
        "regulator_1_minus_radius": 1 - spectral_radius(P.A - P.B @ K),
        "predictor_1_minus_radius": 1 - spectral_radius(P.A - L @ P.C),
    }
    for which in ("regulator", "predictor"):
        if checks[f"{which}_residual"] > residual_tol:
            raise ValueError(f"The {which} DARE residual is {checks[f'{which}_residual']:.2g}, "
                             f"above {residual_tol:g}: the solution is not accurate. The problem "
                             f"is badly scaled; scale positions, R or the noises.")
    check_margin(checks["regulator_1_minus_radius"], margin, "regulator A - B K",
                  "a mode is nearly unweighted in z, through a zero on the unit circle: of the "
                  "position error (the linkage's PID integrators at z = 1), or, in the mixed "
                  "problem, of the paper's W_s at z = 1 (weights.mixed moves it to "
                  "1 - 1e-6); or increase R")
    check_margin(checks["predictor_1_minus_radius"], margin, "predictor A - L C",
                  "as eps -> 0 the predictor puts a pole on W_r's zero at z = 1 (1 - |pole| "
                  "is about eps |den_r(1)| / |num_r'(1)|); increase eps (default "
                  f"{weights.EPS:g})")
    A_c = P.A - P.B @ K - L @ P.C + L @ P.D @ K
    return Solution(X, Y, K, L, A_c, L, -K, checks)


def optimal_cost(problem, solution):
    """The H2 norm squared of w -> z from the Riccati solutions alone.

    With u = -K x^ and x^ the one-step prediction (error covariance Y),
    E[z'z] = tr(X V1) + tr(K'(R~ + B'XB) K Y) + tr(Dzw Dzw').
    """
    P, X, Y, K = problem, solution.X, solution.Y, solution.K
    gain = P.E2.T @ P.E2 + P.B.T @ X @ P.B
    return float(np.trace(X @ P.D1 @ P.D1.T) + np.trace(K.T @ gain @ K @ Y)
                 + np.trace(P.Dzw @ P.Dzw.T))


def spectral_radius(A):
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _dare(a, b, q, r, s, which):
    try:
        X = scipy.linalg.solve_discrete_are(a, b, q, r, s=s)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise ValueError(f"The {which} DARE has no stabilizing solution ({e}). A mode on the "
                         f"unit circle is not weighted (regulator: by z; predictor: by the "
                         f"noises w), or the weights are singular.") from None
    if not np.all(np.isfinite(X)):
        raise ValueError(f"The {which} DARE returned non-finite values.")
    return (X + X.T) / 2


def _residual(a, b, q, r, s, X):
    """||a'Xa - X - (a'Xb + s)(r + b'Xb)^-1 (b'Xa + s') + q|| / (size of those terms)."""
    gain = a.T @ X @ b + s
    correction = gain @ np.linalg.solve(r + b.T @ X @ b, gain.T)
    res = a.T @ X @ a - X - correction + q
    scale = sum(np.linalg.norm(t) for t in (a.T @ X @ a, X, correction, q))
    return float(np.linalg.norm(res) / scale)


def _pbh_failures(A, B, property_, what):
    """PBH test on the modes with |lambda| >= 1 - 1e-9: rank [lambda I - A, B] must be full."""
    n = A.shape[0]
    eig = np.linalg.eigvals(A)
    scale = max(np.linalg.norm(A), np.linalg.norm(B), 1.0)
    bad = [lam for lam in eig[np.abs(eig) >= 1 - 1e-9]
           if np.linalg.svd(np.hstack([lam * np.eye(n) - A, B]), compute_uv=False)[-1]
           < 1e-10 * scale]
    if not bad:
        return []
    modes = ", ".join(f"z = {np.real_if_close(lam):.6g}" for lam in bad)
    return [f"The problem is not {property_}: {what} the mode(s) at {modes}."]


def check_margin(one_minus_radius, margin, what, hint):
    if one_minus_radius < margin:
        where = (f"1 - {one_minus_radius:.3g}" if one_minus_radius >= 0
                 else f"1 + {-one_minus_radius:.3g}")
        raise ValueError(f"The {what} has a pole at |z| = {where}, not inside the unit circle by "
                         f"the required {margin:g}: essentially on it, so the controller is not "
                         f"reliably stable. Likely cause: {hint}.")
