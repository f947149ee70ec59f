"""Identification from periodic data: starting models, the structured ML fit, the order.

For each candidate order n (``ORDERS``: from 2 p, the positions and velocities, up):

1. starting models of A: the frequency-domain subspace (``controllers.frequency_subspace``)
   with several numbers of block rows, and, where the caller gives one, a subspace
   estimate from the time series (N4SID on block averages);
2. each start put in the mechanical basis, its B (and the transient) solved by linear
   least squares given A (``structured_start``);
3. the ML fit from each start (``controllers.frequency_ml.fit``); the lowest cost wins.

The order is the lowest whose cost passes the chi-square test of the model at
``CHI2_LEVEL``: 2 V / kappa is chi-square with the fit's degrees of freedom, kappa =
nu / (nu - p) the inflation of a cost weighted by a covariance estimated with nu
degrees of freedom.  If no order passes (distortion or noise the weights do not
describe), the lowest order whose cost the next order does not lower significantly
(likelihood ratio at the same level) is taken, and the report says so.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import logm

from controllers import frequency_ml as fml
from controllers import periodic
from controllers.zoh import resolvent
from controllers import frequency_subspace as fsub
from controllers._distributions import chi2_sf

#: Significance of the order tests.
CHI2_LEVEL = 0.01
#: Extra orders tried above 2 p.
EXTRA_ORDERS = 4
#: Iterations (Jacobians) of the fit of the order above the one that passes.
CHECK_ITERATIONS = 20
#: Block rows of the frequency-domain subspace starts, as n + these.
SUBSPACE_ROWS = (1, 3, 6)
#: The time-domain start: N4SID block rows, and the decimated rate as a multiple of the
#: band's top frequency.
N4SID_HORIZON = 20
DECIMATION_RATE = 8
#: A model is refused as a start or a result if a continuous pole has a real part above
#: -this [1/s] (not stable by a margin).
STABILITY_MARGIN = 1e-6


@dataclass
class OrderFit:
    """The best fit of one order, with the costs of every start."""

    fit: fml.Fit
    starts: dict              # label -> cost (inf where the start failed, with why)
    p_value: float            # of the chi-square test of the fit's cost
    failures: dict = field(default_factory=dict)


@dataclass
class PeriodicResult:
    """Every candidate structure's fit (by ``label``), the one chosen and why."""

    fits: dict                # label -> OrderFit, in the order fitted
    choice: str
    reason: str
    integral: bool
    #: the periodic data the fits were weighted by (``fit_without_transients``)
    data: object = None

    @property
    def best(self):
        return self.fits[self.choice].fit

    @property
    def order(self):
        return self.best.structure.n

    @property
    def passed(self):
        """Whether the chosen structure's cost passes the chi-square test."""
        return self.fits[self.choice].p_value >= CHI2_LEVEL


def continuous_poles(A_c):
    return np.linalg.eigvals(A_c)


def structured_start(structure, A_c, C_acc):
    """A's free rows, in the mechanical basis, of a start (A_c (n, n), C_acc (p, n),
    continuous, any basis) through C_pos = C_acc A_c^-2."""
    C_pos = np.linalg.solve(A_c.T, np.linalg.solve(A_c.T, C_acc.T)).T
    A_m, _ = fml.mechanical_form(A_c, np.zeros((A_c.shape[0], structure.m)), C_pos)
    return structure.pack(A_m, np.zeros((structure.n, structure.m)))[:structure.nonlinear_size]


def subspace_starts(problem, n, band_hz):
    """(label, A_c, C_acc) starts of order n from the frequency-domain subspace."""
    a = fsub.mobius_parameter(np.sqrt(band_hz[0] * band_hz[1]), problem.ts)
    scale = 1 / np.sqrt(np.mean(np.abs(problem.Y) ** 2, axis=1))
    starts = []
    for extra in SUBSPACE_ROWS:
        q = n + extra
        if q * problem.Y.shape[1] > 2 * len(problem.z):
            continue
        A_d, C, _ = fsub.observability(problem.z, problem.U, problem.Y, n, q, a, scale)
        A_c = np.real_if_close(logm(A_d), tol=1e6) / problem.ts
        if np.iscomplexobj(A_c):
            continue
        starts.append((f"frequency subspace, {q} block rows", A_c, C))
    return starts


def fit_order(structure, problem, starts, max_evaluations=None):
    """The best ML fit of ``structure`` over ``starts`` [(label, A_c, C_acc)], each within
    ``max_evaluations`` (default: the fit's)."""
    costs, failures, best = {}, {}, None
    for label, A_c, C_acc in starts:
        try:
            result = fml.fit(structure, problem, structured_start(structure, A_c, C_acc), label,
                             max_evaluations)
        except (ValueError, np.linalg.LinAlgError) as e:
            costs[label], failures[label] = float("inf"), str(e)
            continue
        unstable = _instability(structure, result)
        if unstable:
            costs[label], failures[label] = float("inf"), unstable
            continue
        costs[label] = result.cost
        if best is None or result.cost < best.cost:
            best = result
    return best, costs, failures


def _instability(structure, result):
    A = structure.matrices(result.model_theta)[0]
    worst = continuous_poles(A).real.max()
    return (f"a pole with real part {worst:.3g} 1/s: not stable by {STABILITY_MARGIN:g}"
            if worst > -STABILITY_MARGIN else "")


def inflation(problem):
    """kappa = nu / (nu - p) for a cost weighted by a covariance with nu degrees of freedom."""
    nu, p = problem.covariance_dof, problem.Y.shape[1]
    return 1.0 if nu is None else nu / (nu - p)


def chi2_p_value(fit_, problem):
    """P(chi2_dof > 2 V / kappa)."""
    return float(chi2_sf(2 * fit_.cost / inflation(problem), fit_.dof))


def candidates(p, m, integral, pickup, orders=None):
    """The model structures to try, by increasing number of identifiable parameters (then
    order): orders 2 p (+ m with integral action) .. 2 p + EXTRA_ORDERS, or ``orders``;
    without and/or with the pickup (``pickup`` False, True or "auto": both)."""
    low = 2 * p + (m if integral else 0)
    orders = sorted(orders) if orders is not None else range(low, 2 * p + EXTRA_ORDERS + 1)
    pickups = (False, True) if pickup == "auto" else (bool(pickup),)
    structures = [fml.Structure(n, p, m, integral, f) for n in orders for f in pickups]
    return sorted(structures, key=lambda s: (identifiable(s), s.n, s.pickup))


def identifiable(structure):
    """Its parameters less the r n of the basis of z."""
    return structure.size - structure.r * structure.n


def label(structure):
    """"6", or "6 + pickup"."""
    return f"{structure.n}" + (" + pickup" if structure.pickup else "")


def fit_candidates(problem, band_hz, integral=False, pickup="auto", orders=None,
                   extra_starts=None, say=None):
    """Fit the candidate structures (``candidates``) in turn and choose one (module docstring).

    Candidates are fitted until one passes the chi-square test, and then one more, whose
    fit is stopped after CHECK_ITERATIONS iterations (an over-order fit converges slowly, its
    extra mode drifting towards a cancellation): its cost bounds the next candidate's from
    above, for the likelihood-ratio line of the report.

    Parameters
    ----------
    problem : controllers.frequency_ml.Problem
    band_hz : (float, float)
        The excited band, for the subspace's frequency map.
    integral : bool
        The compliance is zero at DC (joint loops with integral action).
    pickup : {False, True, "auto"}
        Fit an acceleration reading proportional to position (``frequency_ml.Structure``);
        "auto": candidates with and without it.
    orders : iterable of int, optional
        The orders tried, default 2 p .. 2 p + EXTRA_ORDERS (with integral action, from
        2 p + m).
    extra_starts : callable(n) -> [(label, A_c, C_acc)], optional
        More starts per order (a time-domain subspace estimate).
    say : callable(str), optional

    Returns
    -------
    PeriodicResult
    """
    say = say or (lambda text: None)
    p, m = problem.Y.shape[1], problem.U.shape[1]
    fits, passed = {}, None
    for structure in candidates(p, m, integral, pickup, orders):
        name = label(structure)
        starts = subspace_starts(problem, structure.n, band_hz) + list(
            extra_starts(structure.n) if extra_starts else [])
        budget = None if passed is None else CHECK_ITERATIONS
        best, costs, failures = fit_order(structure, problem, starts, budget)
        if best is None:
            say(f"  order {name}: no start converged to a stable model")
            continue
        fits[name] = OrderFit(best, costs, chi2_p_value(best, problem), failures)
        say(f"  order {name}: cost {best.cost:.6g} (expected "
            f"{inflation(problem) * best.dof / 2:.6g} +- "
            f"{inflation(problem) * np.sqrt(2 * best.dof) / 2:.3g}), chi-square p = "
            f"{fits[name].p_value:.3g}, best start: {best.start}")
        if passed is not None:
            break
        if fits[name].p_value >= CHI2_LEVEL:
            passed = name
    if not fits:
        raise ValueError("periodic identification: no order gave a stable model; check that "
                         "the plant is stable and the excitation reaches it.")
    choice, reason = choose(fits, problem)
    return PeriodicResult(fits, choice, reason, integral)


def fit_without_transients(data, band_hz, integral=False, pickup=False, orders=None,
                           extra_starts=None, say=None):
    """``fit_candidates`` on periodic data, after the spread between periods is cleared of each
    period's own transient (``periodic.remove_transients``) with the poles of a first fit
    of the lowest order, weighted white (``periodic.PeriodicData.white_covariance``): a
    slow mode that has not died out in the settling periods makes the periods differ by
    more than the noise near its frequency.

    Returns
    -------
    (PeriodicResult, controllers.periodic.PeriodicData)
        The result, and the data with the cleared spread it was weighted by.
    """
    problem = fml.Problem.of(data, white=True)
    p, m = problem.Y.shape[1], problem.U.shape[1]
    low = min(orders) if orders else 2 * p + (m if integral else 0)
    structure = fml.Structure(low, p, m, integral)
    first, _, _ = fit_order(structure, problem, subspace_starts(problem, low, band_hz)
                            + list(extra_starts(low) if extra_starts else []))
    if first is not None:
        A, B, C_pos, F = first.structure.matrices(first.model_theta)
        data = periodic.remove_transients(data, A, fml.accelerations(A, B, C_pos, F)[0])
    result = fit_candidates(fml.Problem.of(data), band_hz, integral, pickup, orders,
                            extra_starts, say)
    return result, data


def choose(fits, problem):
    """(label, reason): the first candidate (in the order fitted) whose cost passes the
    chi-square test, else by the likelihood ratio (module docstring)."""
    kappa = inflation(problem)
    for name, f in fits.items():
        if f.p_value >= CHI2_LEVEL:
            return name, (f"the simplest structure whose cost passes the chi-square test at "
                          f"{CHI2_LEVEL:g}: 2V/kappa = {2 * f.fit.cost / kappa:.1f} for "
                          f"{f.fit.dof} degrees of freedom (p = {f.p_value:.3g})")
    names = list(fits)
    for name, nxt in zip(names, names[1:]):
        a, b = fits[name].fit, fits[nxt].fit
        gained = max(a.cost - b.cost, 0.0) * 2 / kappa
        if chi2_sf(gained, max(b.rank - a.rank, 1)) >= CHI2_LEVEL:
            return name, (f"no structure passes the chi-square test (the residual is larger "
                          f"than the noise: nonlinear distortion or a noise the weights do not "
                          f"describe); {nxt} does not lower the cost significantly (likelihood "
                          f"ratio {gained:.1f} for {max(b.rank - a.rank, 1)} parameters)")
    return names[-1], (f"no structure passes the chi-square test, and each richer one lowers "
                       f"the cost significantly up to the richest tried, {names[-1]}")


def time_domain_starts(u, y, ts, band_hz, horizon=N4SID_HORIZON):
    """``extra_starts`` for ``fit_candidates``: N4SID (``controllers.n4sid``) on block means of
    the time series u (N, m), y (N, p) at ts [s], decimated to about DECIMATION_RATE
    times the band's top; A mapped to continuous time through the matrix logarithm.  The
    block mean of an input that is not held is no exact ZOH sample, so this is a start,
    not an estimate."""
    from controllers.n4sid import n4sid
    block = max(1, int(1 / (DECIMATION_RATE * band_hz[1] * ts)))
    count = u.shape[0] // block
    means = lambda x: x[:count * block].reshape(count, block, -1).mean(axis=1)
    u_d, y_d = means(u), means(y)

    def starts(n):
        try:
            result = n4sid(u_d, y_d, order=n, horizon=horizon, enforce_stability=True)
        except (ValueError, np.linalg.LinAlgError):
            return []
        A_c = np.real_if_close(logm(result.A), tol=1e6) / (ts * block)
        return [] if np.iscomplexobj(A_c) else [(f"N4SID on means of {block} samples", A_c,
                                                 result.C)]
    return starts


def residual_series(fit, data):
    """(e, u): the residual of the period mean, Y - G U - T at every kept bin, and the
    input, as time series band-limited to the kept bins and sampled at twice their top
    (2 K + 2 samples a period), for ``controllers.residuals.tests``.  Under the model, e
    is the noise of the mean: white."""
    structure = fit.structure
    A, B, C_pos, F = structure.matrices(fit.model_theta)
    C_acc, D_acc = fml.accelerations(A, B, C_pos, F)
    R, Gamma = resolvent(A, data.ts, data.z_minus_1)
    CR = C_acc @ R @ np.concatenate([Gamma @ B, fit.theta[-structure.n:, None]], axis=1)
    m = B.shape[1]
    E = (data.Y - np.einsum("kij,kj->ki", CR[:, :, :m] + D_acc, data.U)
         - data.z[:, None] * CR[:, :, m])
    size = 2 * data.bins.size + 2
    spectrum = lambda X: np.vstack([np.zeros((1, X.shape[1])), X, np.zeros((1, X.shape[1]))])
    return (np.fft.irfft(spectrum(E), size, axis=0), np.fft.irfft(spectrum(data.U), size, axis=0))


PICKUPS = (False, True, "auto")


def estimate_periodic(record, integral=False, pickup="auto", order=None, frequencies=(),
                      ts=None, say=None):
    """The inertance and compliance of a periodic experiment's record, by the structured
    frequency-domain ML (the estimator ``controllers.estimator.estimate`` calls for such a
    record).

    Parameters
    ----------
    record : controllers.experiment.Experiment
        Its settings name the excitation (``excitation``, ``period_steps``).
    integral : bool
        The compliance is zero at DC (joint loops with integral action).
    pickup : {False, True, "auto"}
        Fit an acceleration reading proportional to position; "auto": only if no order
        passes the chi-square test without it and one passes with it.
    order : int, optional
        The model order; default: the chi-square choice.
    frequencies : sequence of float
        [Hz] where the compliance's uncertainty is reported (the commands).
    ts : float, optional
        The model's sample time [s], default the record's; the fit is continuous, so any
        ts is exact (ZOH).
    say : callable(str), optional

    Returns
    -------
    (controllers.model.Model, PeriodicResult)
        The result holds the periodic data it was weighted by (``data``).
    """
    from controllers import experiment as exp
    from controllers import residuals, uncertainty
    from controllers.model import Model
    if pickup not in PICKUPS:
        raise ValueError(f"identify: pickup = {pickup!r}; choose true, false or \"auto\".")
    say = say or (lambda text: None)
    start = time.perf_counter()
    spec, steps = record.settings["excitation"], record.settings["period_steps"]
    u, y, _ = exp.preprocess(record, decimation="none")
    band = _band(spec, steps, record.ts)
    data = periodic.from_record(u, y, steps, skip=spec["settle"], band=band,
                                input_names=record.settings["inputs"],
                                output_names=record.acceleration_names(), ts=record.ts)
    say(f"  {data.periods} periods of {steps * record.ts:g} s averaged ({spec['settle']} to "
        f"settle), {int(data.lines.sum())} lines in {band[0]:g}-{band[1]:g} Hz")
    orders = None if order is None else [order]
    extra = time_domain_starts(u[spec["settle"] * steps:], y[spec["settle"] * steps:],
                               record.ts, band)
    result, data = fit_without_transients(data, band, integral, pickup, orders, extra, say)
    result.data = data
    fit = result.best
    model_ts = ts or record.ts
    problem = fml.Problem.of(data)
    e, u_band = residual_series(fit, data)
    A_d, B_d, C_acc, D_acc, C_pos = fit.discrete(model_ts)
    noise = data.band_noise_std() * np.sqrt(record.ts / model_ts)  # white: the same density
    provenance = {
        "source": "acceleration-based identification from a periodic excitation "
                  "(controllers.identify_periodic)",
        "experiment": record.settings,
        "path": "frequency-domain maximum likelihood of the structured model",
        "estimator": _estimator_summary(result, data, problem),
        "noise": {"rest_std_m_s2": exp.rest_noise(record).tolist(),
                  "periods_std_m_s2": data.time_noise_std.tolist(),
                  "band_std_m_s2": data.band_noise_std().tolist(),
                  "model_m_s2_per_sample": noise.tolist(), "at_ts_s": model_ts,
                  "source": "the spread between periods over the kept lines, each period's "
                            "transient removed, as white noise (model_m_s2_per_sample: at "
                            "the model's ts)"},
        "distortion": data.distortion_report(band),
        "uncertainty": uncertainty.of(fit, data.ts, frequencies),
        "residual_tests": residuals.tests(e, u_band, record.acceleration_names(),
                                          record.settings["inputs"]),
        "order": result.order, "structure": result.choice, "order_reason": result.reason,
        "runtime_s": {"identification": time.perf_counter() - start},
        "trace": record.settings.get("trace"),
    }
    model = Model(model_ts, A_d, B_d, C_acc, D_acc, C_pos, inputs=record.settings["inputs"],
                  outputs=record.acceleration_names(), positions=record.position_names(),
                  acc_offset=exp.rest_reading(record).tolist(), noise=noise.tolist(),
                  provenance=provenance)
    say(f"  order {result.choice} ({result.reason}); in {time.perf_counter() - start:.1f} s")
    return model, result


def _band(spec, steps, ts):
    """[Hz] the lines the fit uses: a multisine's band; a PRBS's lines below a quarter of
    its clock, where the held spectrum has fallen by less than 1 dB."""
    if spec["kind"] == "multisine":
        return tuple(float(f) for f in spec["band"])
    return 1.0 / (steps * ts), 0.25 / (spec["hold"] * ts)


def _estimator_summary(result, data, problem):
    """JSON-ready: the structure, every order's fit and starts, the data's size."""
    fit = result.best
    return {
        "method": "frequency-domain ML (controllers.frequency_ml): Levenberg-Marquardt with "
                  "variable projection from several starts, weights from the spread between "
                  "periods",
        "structure": {"form": "mechanical: C_pos = [I 0 0], C_pos B = 0, C_acc = C_pos A^2 "
                              "(+ F C_pos), D_acc = C_pos A B",
                      "integral_action": fit.structure.integral,
                      "pickup": fit.structure.pickup},
        "lines": int(data.lines.sum()), "periods_averaged": data.periods,
        "settling_periods": data.skipped,
        "covariance_degrees_of_freedom": problem.covariance_dof,
        "candidates": {name: {"order": f.fit.structure.n, "pickup": f.fit.structure.pickup,
                              "cost": f.fit.cost,
                              "expected_cost": inflation(problem) * f.fit.dof / 2,
                              "dof": f.fit.dof, "p_value": f.p_value, "best_start": f.fit.start,
                              "starts": f.starts, **({"failures": f.failures} if f.failures
                                                     else {})}
                       for name, f in result.fits.items()},
        "choice": result.choice,
        "passed_chi_square": result.passed,
    }


def holdout(model, record):
    """The model's fit on a periodic validation record it was not identified from: the
    mean of its whole periods at every line up to the band's top, against the model's
    periodic response plus a transient fitted by least squares
    (``periodic.fitted_transient``), per channel 100 (1 - |Y - Y_model| / |Y|) [%] (by
    Parseval, the fit of the band-limited time series); the compliance likewise against
    recorded positions, if any.

    Returns
    -------
    controllers.holdout.HoldoutFit
    """
    from controllers import experiment as exp
    from controllers.holdout import HoldoutFit
    if not np.isclose(model.ts, record.ts, rtol=1e-12, atol=0):
        raise ValueError(f"holdout: the model's ts {model.ts:g} s is not the record's "
                         f"{record.ts:g} s.")
    spec, steps = record.settings["excitation"], record.settings["period_steps"]
    u, y, _ = exp.preprocess(record, decimation="none")
    periods = u.shape[0] // steps
    bins = np.arange(1, int(_band(spec, steps, record.ts)[1] * steps * record.ts) + 1)
    mean = lambda x: np.fft.rfft(x[:periods * steps].reshape(periods, steps, -1),
                                 axis=1).mean(axis=0)[bins]
    z = np.exp(2j * np.pi * bins / steps)
    U = mean(u)
    fit = HoldoutFit(_band_fit(model, model.C_acc, model.D_acc, z, U, mean(y)),
                     int(periods * steps), record.acceleration_names(), record.settings.get("seed"))
    names = record.position_names()
    if names and all(n in record.outputs for n in names):
        p = np.column_stack([record.outputs[n] for n in names])
        p = p[record.rest_steps:] - p[:record.rest_steps].mean(axis=0)
        fit.position_fit_percent = _band_fit(model, model.C_pos, np.zeros_like(model.D_acc), z,
                                             U, mean(p))
        fit.positions = names
    return fit


def _band_fit(model, C, D, z, U, Y):
    """Fit % per output of (model.A, model.B, C, D) on the mean spectrum Y at the points z,
    a transient fitted by least squares."""
    n = model.n_states
    R = np.linalg.solve(z[:, None, None] * np.eye(n) - model.A, np.eye(n)[None])
    residual = Y - np.einsum("kij,kj->ki", C @ R @ model.B + D, U)
    residual = residual - periodic.fitted_transient(z[:, None, None] * (C @ R), residual)
    return (100 * (1 - np.linalg.norm(residual, axis=0) / np.linalg.norm(Y, axis=0))).tolist()
