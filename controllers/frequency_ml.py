"""Frequency-domain maximum likelihood of a structured acceleration model.

The model (``Structure``) is continuous-time in a "mechanical" state basis: the
first p states are the positions, the next p their velocities, the last r = n - 2p
anything else (the joint loops' integrators):

    d/dt [x1; x2; z] = [0 I 0; A21 A22 A23; A31 A32 A33] [x1; x2; z] + [0; B2; B3] u
    y_pos = x1,   y_acc = [A21 A22 A23] x + B2 u.

Position is the double integral of the measured acceleration by construction:
C_pos = [I 0 0], C_pos B = 0, C_acc = C_pos A^2 and D_acc = C_pos A B.  The
compliance is fitted directly, not derived after the fact.  With ``integral``
the compliance is zero at DC (joint loops with integral action): [B2; B3] =
[A23; A33] K, so that a constant u is balanced by z = -K u with x1 = x2 = 0.

Any minimal model with C_pos B = 0 and independent positions and velocities has
this form (``mechanical_form``); the basis of z is free (r^2 + 2 p r directions
the cost does not see), which the Levenberg-Marquardt steps leave alone and the
covariances handle by pseudo-inverse.

Cost.  At the excited lines, in periodic steady state, the ZOH model at the data's
sample time ts gives Y(k) = G(z_k) U(k) + T(z_k) with the transient term of
``controllers.periodic``.  The estimate minimises

    V(theta) = sum_k e_k^H C_k^-1 e_k,   e_k = Y(k) - G(z_k) U(k) - T(z_k),

with C_k the covariance of Y(k) (``PeriodicData.line_covariance``): the negative
log-likelihood of Gaussian noise on the outputs (the input is generated, so exact).
It is minimised by ``scipy.optimize.least_squares`` (MINPACK's Levenberg-Marquardt,
``method="lm"``, Jacobian by forward differences, ``x_scale="jac"``), tolerances
``TOLERANCES``, from several starting models; the best is kept.

Under the model, 2 V is chi-square with 2 p L - d degrees of freedom (L lines, d
the identifiable parameters: all but the r^2 + 2 p r of the basis of z); the Fisher
information is 2 J^T J of the whitened residual, and its inverse on the identifiable
directions the Cramer-Rao bound of the parameters, mapped to the compliance by the
gradient of G_pos(z) (``finished``, ``relative_error_quantiles``).
"""
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from controllers.zoh import c2d, resolvent

#: ``least_squares`` tolerances of the fit (relative, on cost, parameters and gradient).
TOLERANCES = {"ftol": 1e-10, "xtol": 1e-10, "gtol": 1e-10}
#: Most iterations (Jacobians) of a fit.
ITERATIONS = 300
#: Singular values below this times the largest count as zero (a basis' complement).
RANK_TOLERANCE = 1e-8
#: Relative step of the central differences of the covariances.
DIFFERENCE_STEP = 1e-5


@dataclass(frozen=True)
class Structure:
    """The mechanical-form model class: n states, p positions (= accelerations), m inputs.

    ``integral``: the compliance is zero at DC.  ``pickup``: the accelerometers also read
    F y_pos, F (p, p) fitted, a reading proportional to position (a bias that turns with
    the sensor, or gravity seen through a tilt): C_acc = C_pos A^2 + F C_pos.

    The parameters are theta = [A's rows p.. (p + r) n; F (p^2, with pickup); the linear
    ones: K (r m, with integral) or B's rows p.. ((p + r) m)], row-major.
    """

    n: int
    p: int
    m: int
    integral: bool = False
    pickup: bool = False

    def __post_init__(self):
        if self.n < 2 * self.p:
            raise ValueError(f"mechanical form: {self.n} states cannot hold {self.p} positions "
                             f"and their velocities; the order must be at least {2 * self.p}.")
        if self.integral and self.r < self.m:
            raise ValueError(f"mechanical form with integral action: a zero DC compliance for "
                             f"{self.m} inputs needs at least {self.m} states beyond the "
                             f"positions and velocities; order {self.n} has {self.r}.")

    @property
    def r(self):
        return self.n - 2 * self.p

    @property
    def nonlinear_size(self):
        """Parameters the response depends on nonlinearly: A's free rows and F."""
        return (self.p + self.r) * self.n + (self.p ** 2 if self.pickup else 0)

    @property
    def size(self):
        """Number of model parameters (a fit's transient adds n more)."""
        return self.nonlinear_size + (self.r if self.integral else self.p + self.r) * self.m

    def matrices(self, theta):
        """(A_c (n, n), B_c (n, m), C_pos (p, n), F (p, p)) of the model parameters."""
        n, p, m = self.n, self.p, self.m
        A = self._a(theta)
        F = (theta[(n - p) * n:self.nonlinear_size].reshape(p, p) if self.pickup
             else np.zeros((p, p)))
        B = self.input_map(A) @ theta[self.nonlinear_size:self.size].reshape(-1, m)
        C_pos = np.eye(p, n)
        return A, B, C_pos, F

    def _a(self, theta):
        n, p = self.n, self.p
        A = np.zeros((n, n))
        A[:p, p:2 * p] = np.eye(p)
        A[p:] = theta[:(n - p) * n].reshape(n - p, n)
        return A

    def input_map(self, A):
        """S (n, columns) with B = S X, X the linear input parameters: B's free rows, or
        with integral action K (B = [0; A's z columns below the positions] K)."""
        p = self.p
        S = (A[:, 2 * p:] if self.integral else np.eye(self.n)[:, p:]).copy()
        S[:p] = 0.0
        return S

    def pack(self, A, B, F=None):
        """The parameters of (A, B, F) already in mechanical form (``mechanical_form``)."""
        X = np.linalg.lstsq(self.input_map(A), B, rcond=None)[0]
        parts = [A[self.p:].ravel()]
        if self.pickup:
            parts.append(np.zeros(self.p ** 2) if F is None else np.asarray(F).ravel())
        return np.concatenate(parts + [X.ravel()])


def mechanical_form(A, B, C_pos):
    """(A, B) of a continuous model in the basis [y_pos; d/dt y_pos; z], z orthogonal to
    the rows of [C_pos; C_pos A]; C_pos B is set to zero (exactly zero for a model whose
    positions have relative degree two, the residue of the fit for others)."""
    p, n = C_pos.shape
    top = np.vstack([C_pos, C_pos @ A])
    if np.linalg.matrix_rank(top) < 2 * p:
        raise ValueError("mechanical form: the positions and velocities of the model are not "
                         "independent; it cannot be put in the mechanical basis.")
    T = np.vstack([top, _complement(top)])
    A_m = T @ A @ np.linalg.inv(T)
    A_m[:p] = np.eye(p, n, p)
    B_m = T @ B
    B_m[:p] = 0.0
    return A_m, B_m


def _complement(rows):
    """An orthonormal basis (as rows) of the orthogonal complement of ``rows``' span."""
    if rows.shape[0] == 0:
        return np.eye(rows.shape[1])
    _, s, vt = np.linalg.svd(rows)
    return vt[int(np.sum(s > RANK_TOLERANCE * s[0])):]


def accelerations(A, B, C_pos, F):
    """(C_acc, D_acc) = (C_pos A^2 + F C_pos, C_pos A B)."""
    return C_pos @ A @ A + F @ C_pos, C_pos @ A @ B


def discrete(structure, theta, ts):
    """(A_d, B_d, C_acc, D_acc, C_pos) at ts [s] (ZOH) of the model parameters."""
    A, B, C_pos, F = structure.matrices(theta)
    A_d, B_d = c2d(A, B, ts)
    return (A_d, B_d, *accelerations(A, B, C_pos, F), C_pos)


def responses(structure, theta, z_minus_1, ts):
    """(G_acc (K, p, m), G_pos (K, p, m)) of the ZOH model at the points z = 1 + z_minus_1."""
    A, B, C_pos, F = structure.matrices(theta)
    C_acc, D_acc = accelerations(A, B, C_pos, F)
    R, Gamma = resolvent(A, ts, z_minus_1)
    RB = R @ (Gamma @ B)
    return C_acc @ RB + D_acc, C_pos @ RB


@dataclass
class Problem:
    """The data a fit sees: the excited lines as z - 1 (L,), U (L, m), Y (L, p), whitening
    (L, p, p) (inverse Cholesky factors of the lines' covariances), the sample time [s],
    and the covariance estimate's degrees of freedom (None: known)."""

    z_minus_1: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    whitening: np.ndarray
    ts: float
    covariance_dof: object = None

    @classmethod
    def of(cls, data, white=False):
        """The problem of ``controllers.periodic.PeriodicData``, weighted by its lines'
        covariances (``line_covariance``) or, with ``white``, by one per output
        (``white_covariance``)."""
        from controllers.periodic import POOL
        zm1, U, Y = data.excited()
        cov = data.white_covariance() if white else data.line_covariance()
        W = np.linalg.inv(np.linalg.cholesky(cov))
        return cls(zm1, U, Y, W, data.ts, None if white else (data.periods - 1) * (2 * POOL + 1))

    @property
    def z(self):
        return 1 + self.z_minus_1

    @property
    def residuals(self):
        """Real residuals: 2 p L."""
        return 2 * self.Y.size


def residual(structure, problem, theta):
    """The whitened residual [Re; Im] of the parameters [model; transient (n)]."""
    n, m = structure.n, structure.m
    A, B, C_pos, F = structure.matrices(theta)
    C_acc, D_acc = accelerations(A, B, C_pos, F)
    R, Gamma = resolvent(A, problem.ts, problem.z_minus_1)
    rhs = np.concatenate([Gamma @ B, theta[-n:, None]], axis=1)
    CR = C_acc @ R @ rhs                                                    # (L, p, m + 1)
    e = (problem.Y - np.einsum("lij,lj->li", CR[:, :, :m] + D_acc, problem.U)
         - problem.z[:, None] * CR[:, :, m])
    return _whitened(problem, e)


def _whitened(problem, e):
    w = np.einsum("lij,lj->li", problem.whitening, e)
    return np.concatenate([w.real.ravel(), w.imag.ravel()])


def linear_solution(structure, problem, nonlinear):
    """(theta with the transient, whitened residual): given the ``nonlinear`` parameters
    (A's free rows, F), the rest, on which the response is linear (B = S X,
    B_d = Gamma B with Gamma = int_0^ts exp(A s) ds, D_acc = B2) and the transient, by
    least squares."""
    n, p, m = structure.n, structure.p, structure.m
    theta = np.concatenate([nonlinear, np.zeros(structure.size - nonlinear.size)])
    A, _, C_pos, F = structure.matrices(theta)
    C_acc, _ = accelerations(A, np.zeros((n, m)), C_pos, F)
    z = problem.z
    R, Gamma = resolvent(A, problem.ts, problem.z_minus_1)                  # (L, n, n)
    CR = C_acc @ R
    M = CR @ Gamma
    M[:, :, p:2 * p] += np.eye(p)                                              # D_acc = B2
    S = structure.input_map(A)
    columns = S.shape[1]
    # vec(M S X U) = (U^T kron M S) vec(X), column-major vec
    design = np.concatenate([np.einsum("lj,lab->lajb", problem.U, M @ S).reshape(
        len(z), p, m * columns), z[:, None, None] * CR], axis=2)
    Wd = np.einsum("lij,ljk->lik", problem.whitening, design).reshape(-1, design.shape[2])
    Wy = np.einsum("lij,lj->li", problem.whitening, problem.Y).ravel()
    lhs = np.vstack([Wd.real, Wd.imag])
    rhs = np.concatenate([Wy.real, Wy.imag])
    solution = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    X = solution[:m * columns].reshape(m, columns).T
    return np.concatenate([nonlinear, X.ravel(), solution[m * columns:]]), rhs - lhs @ solution


@dataclass
class Fit:
    """One converged fit.

    Attributes
    ----------
    structure : Structure
    theta : ndarray
        Model parameters (``structure.size``), then the transient (n).
    cost : float
        V = sum_k e_k^H C_k^-1 e_k at the optimum.
    dof : int
        2 p L minus the identifiable parameters.
    rank : int
        The identifiable parameters: all but the change of basis of z.
    covariance : ndarray
        The parameters' covariance, pinv(2 J^T J) (the Cramer-Rao bound at the estimate).
    start : str
        Which starting model it came from.
    evaluations : int
    """

    structure: Structure
    theta: np.ndarray
    cost: float
    dof: int
    rank: int
    covariance: np.ndarray
    start: str
    evaluations: int
    jacobian: np.ndarray = field(repr=False, default=None)

    @property
    def model_theta(self):
        return self.theta[:-self.structure.n]

    def discrete(self, ts):
        """(A_d, B_d, C_acc, D_acc, C_pos) at ts [s]."""
        return discrete(self.structure, self.model_theta, ts)


def fit(structure, problem, nonlinear0, start="", max_evaluations=None):
    """Minimise V over the nonlinear parameters from ``nonlinear0``, with B (or K) and the
    transient solved by least squares at each evaluation (variable projection, Golub
    and Pereyra 1973)."""
    budget = max_evaluations or ITERATIONS
    result = least_squares(lambda a: linear_solution(structure, problem, a)[1], nonlinear0,
                           method="lm", x_scale="jac", max_nfev=budget, **TOLERANCES)
    theta, _ = linear_solution(structure, problem, result.x)
    return finished(structure, problem, theta, start, int(result.nfev))


def finished(structure, problem, theta, start, evaluations):
    """The Fit at ``theta``: cost, degrees of freedom, and the covariance from the Jacobian
    J of the whitened residual, Cov = N (2 N^T J^T J N)^-1 N^T with N an orthonormal
    basis of the directions a change of the z basis does not reach (``gauge_directions``):
    the Cramer-Rao bound at theta, with the directions the data cannot see taken out
    exactly rather than by a rank threshold on J."""
    J = numerical_jacobian(lambda th: residual(structure, problem, th), theta)
    Q = gauge_directions(structure, theta)
    N = _complement((Q / np.maximum(np.linalg.norm(Q, axis=0), np.finfo(float).tiny)).T).T
    JN = J @ N
    covariance = N @ np.linalg.solve(2 * JN.T @ JN, N.T)
    r = residual(structure, problem, theta)
    return Fit(structure, theta, float(r @ r), problem.residuals - N.shape[1], N.shape[1],
               covariance, start, evaluations, J)


def gauge_directions(structure, theta):
    """(len(theta), r n): how the parameters [model; transient] move under the change of
    basis z -> (I + e E) z, for each E = e_i e_j^T with i a z state and j any: the r^2 + 2 p r
    directions that keep the mechanical form and every response.  A -> E A - A E,
    B -> E B (so K -> E_zz K), F and C_pos unchanged, the transient -> E delta."""
    n, p = structure.n, structure.p
    A, B, _, _ = structure.matrices(theta[:structure.size])
    delta = theta[structure.size:]
    S = structure.input_map(A)
    X = np.linalg.lstsq(S, B, rcond=None)[0]
    columns = []
    for i in range(2 * p, n):
        for j in range(n):
            E = np.zeros((n, n))
            E[i, j] = 1.0
            dX = E[2 * p:, 2 * p:] @ X if structure.integral else (E @ B)[p:]
            parts = [(E @ A - A @ E)[p:].ravel()]
            if structure.pickup:
                parts.append(np.zeros(p * p))
            columns.append(np.concatenate(parts + [dX.ravel(), E @ delta]))
    return np.array(columns).T if columns else np.zeros((theta.size, 0))


def numerical_jacobian(f, x, relative=DIFFERENCE_STEP):
    """Central differences of f at x, step relative * max(|x_i|, 1e-3 typical |x|)."""
    typical = max(np.median(np.abs(x[x != 0])) if np.any(x != 0) else 1.0, 1e-12)
    columns = []
    for i in range(x.size):
        h = relative * max(abs(x[i]), 1e-3 * typical)
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        columns.append((f(up) - f(down)) / (2 * h))
    return np.column_stack(columns)


def response_covariance(fit_, z_minus_1, ts, what="compliance"):
    """At the points z = 1 + z_minus_1: the gradient of vec G (what: "compliance" or
    "inertance") with respect to the model parameters, (K, p m, d) complex, by central
    differences, and the responses (K, p, m)."""
    structure, theta = fit_.structure, fit_.model_theta
    pick = 1 if what == "compliance" else 0
    G = lambda th: responses(structure, th, z_minus_1, ts)[pick]
    G0 = G(theta)
    flat = lambda th: np.concatenate([G(th).real.ravel(), G(th).imag.ravel()])
    J = numerical_jacobian(flat, theta)
    half = J.shape[0] // 2
    grad = (J[:half] + 1j * J[half:]).reshape(G0.shape[0], G0[0].size, theta.size)
    return grad, G0


def relative_error_quantiles(fit_, frequencies, ts, quantiles=(0.5, 0.95), samples=4000,
                             seed=0, what="compliance"):
    """The distribution, under the fit's covariance, of the relative error
    sigma_max(dG(f)) / sigma_max(G(f)) at each frequency [Hz]: its RMS and the
    ``quantiles`` (Monte Carlo over ``samples`` draws, linearised in the parameters).

    Returns
    -------
    dict with "rms" (F,) and one (F,) array per quantile, keyed "q50", "q95" ...
    """
    zm1 = np.expm1(2j * np.pi * np.asarray(frequencies, float) * ts)
    grad, G = response_covariance(fit_, zm1, ts, what)
    cov = fit_.covariance[:grad.shape[2], :grad.shape[2]]
    w, V = np.linalg.eigh((cov + cov.T) / 2)
    factor = V * np.sqrt(np.clip(w, 0, None))
    draws = np.random.default_rng(seed).standard_normal((factor.shape[1], samples))
    dtheta = factor @ draws                                               # (d, S)
    dG = np.einsum("fkd,ds->fsk", grad, dtheta).reshape(G.shape[0], samples, *G.shape[1:])
    err = np.linalg.norm(dG, 2, axis=(2, 3)) / np.linalg.norm(G, 2, axis=(1, 2))[:, None]
    out = {"rms": np.sqrt(np.mean(err ** 2, axis=1))}
    for q in quantiles:
        out[f"q{round(100 * q)}"] = np.quantile(err, q, axis=1)
    return out
