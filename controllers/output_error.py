"""Output-error refinement of an N4SID model from a white-noise (non-periodic) record.

The record's inputs are held over ``hold`` steps, and the outputs averaged over each
hold interval (``controllers.experiment.preprocess``, decimation "average"): the data
obey the exact ZOH model at ts_h = hold ts with the averaged output map
(``controllers.rates.interval_average``).  The model is the structured one of
``controllers.frequency_ml`` (positions the double integral of the accelerations,
optionally a zero DC compliance), continuous-time, mapped exactly to the fast rate ts
and from it to the held, averaged samples.  From rest (the record starts with a lead-in
at rest), its simulated output y_m is fitted to the data by minimising

    V = sum_k sum_i (y_i(k) - y_m,i(k))^2 / s_i^2,

s_i the noise of channel i at the hold rate (its rest-segment standard deviation over
sqrt(hold)): the maximum likelihood for white output noise, which is what a sensor's
noise is.  The response is linear in B (or K) given A, so those are solved by least
squares at each evaluation (variable projection), and Levenberg-Marquardt
(``scipy.optimize.least_squares``, ``method="lm"``) moves A's free rows.  The simulation
runs mode by mode (``scipy.signal.lfilter`` on the eigenvalues of the held A), which
needs a diagonalisable A: a start whose eigenvectors are conditioned worse than
MAX_CONDITION is refused.

The order: ``refine`` starts from N4SID at each order from the N4SID model's own (at
least 2 p, + m with integral action) up, and keeps the lowest whose next order does not
lower the cost significantly (a likelihood ratio at LEVEL, the noise
scaled by the residual's own variance, so that an error in the rest segment's noise
estimate does not decide it).  It returns the refined model; the caller compares it with
the N4SID model on held-out data and keeps the better (``controllers.estimator.refined``).
"""
import numpy as np
from scipy.optimize import least_squares

from controllers import experiment as exp
from controllers import frequency_ml as fml
from controllers.rates import interval_average
from controllers.identify_periodic import identifiable, structured_start
from controllers.zoh import c2d, d2c
from controllers._distributions import chi2_sf

#: Eigenvector condition above which the modal simulation is not trusted.
MAX_CONDITION = 1e8
#: Most iterations of the fit, of the fits of higher orders that check it (their extra
#: mode drifts towards a cancellation and converges slowly; unconverged, they bound the
#: improvement from below), and the tolerances.
ITERATIONS = 100
CHECK_ITERATIONS = 20
#: The residual of a step to an unstable model (per sample: far above any fit's).
UNSTABLE = 1e6
#: Orders tried above 2 p, and the likelihood ratio's level.
EXTRA_ORDERS = 4
LEVEL = 0.01
TOLERANCES = {"ftol": 1e-10, "xtol": 1e-10, "gtol": 1e-10}


def refine(model, record, integral=False, horizon=40):
    """The output-error refinement of ``model`` (an N4SID model at the record's ts) on
    ``record`` (a held white-noise experiment), the order chosen again (module docstring).

    Returns
    -------
    (controllers.model.Model, dict)
        The refined model at ``model.ts`` and a JSON-ready report (the orders tried with
        their costs, the one kept and why, the noise weights).

    Raises
    ------
    ValueError
        A hold of 1 (no averaged ZOH map).
    """
    if record.hold < 2:
        raise ValueError("output error: the record's inputs are not held; refinement needs a "
                         "held excitation.")
    u, y, ts_h = exp.preprocess(record, decimation="average")
    weights = 1 / np.maximum(exp.rest_noise(record) / np.sqrt(record.hold),
                             1e-12 * np.abs(y).max())
    data = (u, y * weights, weights, record.ts, record.hold)
    p, m = model.C_pos.shape[0], model.B.shape[1]
    fits, failures = {}, {}
    for structured in ((True, False) if integral else (False,)):
        low = max(model.n_states, 2 * p + (m if structured else 0))
        for n in range(low, 2 * p + EXTRA_ORDERS + 1):
            budget = ITERATIONS if not fits else CHECK_ITERATIONS
            try:
                fits[n] = _fit(n, p, m, structured, data, u, y, ts_h, record.ts, horizon, budget)
            except (ValueError, np.linalg.LinAlgError) as e:
                failures[f"{n}{' with integral action' if structured else ''}"] = str(e)
                continue
            if len(fits) > 1 and _order(fits, y.size)[0] < n:
                break                                    # n does not improve on n - 1
        if fits:
            integral = structured
            break
    if not fits:
        raise ValueError(f"output error: no order gave a model: {failures}")
    order, reason = _order(fits, y.size)
    structure, theta, cost, iterations = fits[order]
    A, B, C_pos, F = structure.matrices(theta)
    A_d, B_d = c2d(A, B, model.ts)
    C_acc, D_acc = fml.accelerations(A, B, C_pos, F)
    refined = type(model)(model.ts, A_d, B_d, C_acc, D_acc, C_pos, inputs=model.inputs,
                          outputs=model.outputs, positions=model.positions,
                          acc_offset=model.acc_offset, noise=model.noise,
                          provenance=dict(model.provenance))
    report = {"method": "output error on interval means at the hold rate "
                        "(controllers.output_error), from N4SID at each order",
              "integral_action": integral, "order": order, "order_reason": reason,
              "orders": {str(n): {"cost": f[2], "iterations": f[3]} for n, f in fits.items()},
              "failures": failures, "samples": int(u.shape[0]),
              "noise_weights_m_s2": (1 / weights).tolist()}
    return refined, report


def _fit(n, p, m, integral, data, u, y, ts_h, ts, horizon, iterations):
    """(structure, theta, cost, iterations) of the OE fit of order n from N4SID's."""
    import warnings
    from controllers.n4sid import OrderWarning, n4sid
    with warnings.catch_warnings():  # an order away from N4SID's gap is the point here
        warnings.simplefilter("ignore", OrderWarning)
        start = n4sid(u, y, order=n, horizon=horizon, enforce_stability=True)
    A_c, _ = d2c(start.A, start.B, ts_h)
    structure = fml.Structure(n, p, m, integral)
    residual = lambda a: _solution(structure, data, a)[1]
    result = least_squares(residual, structured_start(structure, A_c, start.C), method="lm",
                           x_scale="jac", max_nfev=iterations, **TOLERANCES)
    theta, r = _solution(structure, data, result.x)
    return structure, theta, float(r @ r), int(result.nfev)


def _order(fits, samples):
    """(order, reason): the lowest order the next does not improve significantly."""
    orders = sorted(fits)
    for n, nxt in zip(orders, orders[1:]):
        cost, better = fits[n][2], fits[nxt][2]
        extra = identifiable(fits[nxt][0]) - identifiable(fits[n][0])
        ratio = (cost - better) / (better / samples)         # chi-square(extra) under n
        if chi2_sf(max(ratio, 0.0), max(extra, 1)) >= LEVEL:
            return n, (f"order {nxt} does not lower the cost significantly (likelihood ratio "
                       f"{ratio:.1f} for {extra} parameters)")
    return orders[-1], f"each order lowers the cost significantly up to {orders[-1]}"


def _solution(structure, data, nonlinear):
    """(theta, weighted residual) with B (or K) solved given A's rows ``nonlinear``."""
    u, y_weighted, weights, ts, hold = data
    n, p, m = structure.n, structure.p, structure.m
    theta = np.concatenate([nonlinear, np.zeros(structure.size - nonlinear.size)])
    A, _, C_pos, F = structure.matrices(theta)
    C_acc, _ = fml.accelerations(A, np.zeros((n, m)), C_pos, F)
    A_d, Gamma = c2d(A, np.eye(n), ts)
    M, P = interval_average(A_d, Gamma, hold)            # per unit B: S_k Gamma
    A_h, sums = np.eye(n), np.zeros((n, n))              # A_d^hold, sum_i<hold A_d^i
    for _ in range(hold):
        sums, A_h = sums + A_h, A_d @ A_h
    if np.max(np.abs(np.linalg.eigvals(A_h))) >= 1:      # a step to an unstable model: refused
        return theta, np.full(y_weighted.size, UNSTABLE)
    B_h = sums @ Gamma
    S = structure.input_map(A)
    E = np.eye(p, n, p)                                  # D_acc = B2 = E B
    C_avg, D_avg = C_acc @ M, E + C_acc @ P              # y = C_avg x + D_avg B u per unit B
    columns = S.shape[1]
    regressors = (_held_responses(A_h, B_h @ S, C_avg, u)
                  + np.einsum("pj,km->kpjm", D_avg @ S, u))          # (N, p, columns, m)
    design = (regressors * weights[None, :, None, None]).reshape(-1, columns * m)
    solution = np.linalg.lstsq(design, y_weighted.ravel(), rcond=None)[0]
    X = solution.reshape(columns, m)
    return np.concatenate([nonlinear, X.ravel()]), y_weighted.ravel() - design @ solution


def _held_responses(A_h, B_h, C, u):
    """(N, p, c, m): C x at each held sample, from rest, driven by each input alone through
    each column of B_h (n, c): mode by mode, x = V xi, xi_i(k + 1) = lambda_i xi_i
    + (V^-1 B_h)_i u(k), so C x = sum_i (C V)_i g_i (V^-1 B_h)_i with g_i = u filtered by
    1 / (z - lambda_i)."""
    from scipy.signal import lfilter  # here: importing scipy.signal takes about a second
    lam, V = np.linalg.eig(A_h)
    if np.linalg.cond(V) > MAX_CONDITION:
        raise ValueError("output error: A is nearly defective (eigenvector condition "
                         f"{np.linalg.cond(V):.3g}); the modal simulation is not trusted.")
    modal = np.linalg.solve(V, B_h)                                    # (n, c)
    Q = np.einsum("pi,ic->ipc", C @ V, modal).reshape(lam.size, -1)    # (n, p c)
    p, c = C.shape[0], B_h.shape[1]
    out = np.empty((u.shape[0], p, c, u.shape[1]))
    for j in range(u.shape[1]):
        g = np.column_stack([lfilter([0.0, 1.0], [1.0, -l], u[:, j]) for l in lam])  # (N, n)
        out[:, :, :, j] = np.real(g @ Q).reshape(-1, p, c)
    return out
