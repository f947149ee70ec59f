"""The periodic identification's parts on synthetic data, where the truth is known exactly:
the excitation's design, period averaging and its noise estimates, the structured ML fit,
its Cramer-Rao bound against the spread of repeated estimates, and the residual tests.
No FMU: the data are the ZOH model's exact periodic response plus Gaussian noise."""
import numpy as np
import pytest

from controllers import excitation, frequency_ml as fml, identify_periodic as ip
from controllers import periodic, residuals, uncertainty
from controllers.model import Model
from controllers.zoh import c2d

TS = 1e-4


def two_mass():
    """The paper's two-mass system (2.5), (2.7): continuous A, B, C_pos."""
    m1, m2, k1, k2, c1, c2 = 1.0, 2.0, 400.0, 400.0, 2.0, 2.0
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1],
                  [-(k1 + k2) / m1, k2 / m1, -(c1 + c2) / m1, c2 / m1],
                  [k2 / m2, -k2 / m2, c2 / m2, -c2 / m2]])
    B = np.array([[0, 0], [0, 0], [-1 / m1, 0], [1 / m2, 1 / m2]])
    return A, B, np.eye(2, 4)


def model_of(A, B, C_pos):
    A_d, B_d = c2d(A, B, TS)
    return Model(TS, A_d, B_d, C_pos @ A @ A, C_pos @ A @ B, C_pos)


def synthetic(truth, sigma, periods=6, seed=0, rms=1.0, lines=15, period=10.0):
    """PeriodicData of ``truth`` (a Model) driven by a two-input multisine: each period's
    DFT is the exact steady-state response plus complex white noise of std sigma per
    sample (variance N sigma^2 per bin)."""
    design = excitation.multisine((0.1, 15.0), lines, period, TS, rms, channels=2, seed=seed)
    N = design.period_steps
    U_all = np.fft.rfft(design.samples, axis=0)
    bins = np.arange(1, 2 * int(max(k.max() for k in design.lines)) + 2)
    z = np.exp(2j * np.pi * bins / N)
    R = np.linalg.solve(z[:, None, None] * np.eye(truth.n_states) - truth.A, truth.B[None])
    Y = np.einsum("kij,kj->ki", truth.C_acc @ R + truth.D_acc, U_all[bins])
    rng = np.random.default_rng(seed + 1000)
    noise = (rng.standard_normal((periods, bins.size, 2))
             + 1j * rng.standard_normal((periods, bins.size, 2))) * np.sqrt(N / 2) * sigma
    Yp = Y[None] + noise
    lines_mask = np.isin(bins, np.concatenate(design.lines))
    return periodic.PeriodicData(TS, N, periods, 1, bins, U_all[bins], Yp.mean(axis=0), Yp,
                                 lines_mask, periodic.sample_covariance(Yp), np.full(2, sigma))


def compliance_error(fit, truth, frequencies):
    """sigma_max(dG) / sigma_max(G) of the compliance at ``frequencies`` [Hz]."""
    zm1 = np.expm1(2j * np.pi * np.asarray(frequencies) * TS)
    G = fml.responses(fit.structure, fit.model_theta, zm1, TS)[1]
    R = np.linalg.solve((1 + zm1)[:, None, None] * np.eye(truth.n_states) - truth.A,
                        truth.B[None])
    G_true = truth.C_pos @ R
    return (np.linalg.norm(G - G_true, 2, axis=(1, 2))
            / np.linalg.norm(G_true, 2, axis=(1, 2)))


# ----------------------------------------------------------------------- excitation

def test_multisine_lines_are_odd_interleaved_and_in_band():
    design = excitation.multisine((0.1, 15.0), 31, 10.0, TS, 0.1, channels=2, seed=3)
    u1, u2 = design.lines
    assert len(u1) == len(u2) == 31
    every = np.concatenate(design.lines)
    assert np.all(every % 2 == 1) and len(set(every)) == every.size      # odd, each once
    f = every / design.period_s
    assert f.min() >= 0.1 - 1e-12 and f.max() <= 15.0 + 1e-12
    # each input's DFT has power on its own lines only
    spectrum = np.abs(np.fft.rfft(design.samples, axis=0))
    for c, own in enumerate(design.lines):
        excited = np.flatnonzero(spectrum[:, c] > 1e-9 * spectrum[:, c].max())
        np.testing.assert_array_equal(excited, own)
    np.testing.assert_allclose(np.sqrt((design.samples ** 2).mean(axis=0)), 0.1, rtol=1e-12)
    assert design.crest_factors().max() < 2.0      # random phases alone give ~3.5


def test_log_spacing_puts_more_lines_low_than_linear_spacing():
    log = excitation.multisine((0.1, 15.0), 10, 20.0, TS, 1.0, spacing="log")
    linear = excitation.multisine((0.1, 15.0), 10, 20.0, TS, 1.0, spacing="linear")
    assert (log.frequencies(0) < 1.0).sum() > (linear.frequencies(0) < 1.0).sum()


@pytest.mark.parametrize("kwargs, message", [
    ({"band": (0.1, 15.0), "lines": 80}, "need 160 odd lines"),
    ({"band": (15.0, 0.1), "lines": 3}, "0 < low < high"),
    ({"band": (0.1, 15.0), "lines": 3, "period": 1.00005}, "not a whole number"),
])
def test_multisine_refuses_impossible_designs(kwargs, message):
    settings = {"period": 10.0, **kwargs}
    with pytest.raises(ValueError, match=message):
        excitation.multisine(settings["band"], settings["lines"], settings["period"], TS, 1.0,
                             channels=2)


@pytest.mark.parametrize("bits", [5, 9, 12])
def test_maximum_length_sequence_has_the_ideal_autocorrelation(bits):
    s = excitation.maximum_length_sequence(bits)
    N = 2 ** bits - 1
    r = np.fft.ifft(np.abs(np.fft.fft(s)) ** 2).real
    assert s.size == N and r[0] == pytest.approx(N)
    np.testing.assert_allclose(r[1:], -1.0, atol=1e-9)


# ------------------------------------------------------------------ period averaging

def test_period_averaging_measures_the_noise_and_refuses_an_aperiodic_input():
    rng = np.random.default_rng(1)
    N, P, sigma = 2000, 8, 0.03
    u = np.tile(np.sin(2 * np.pi * 5 * np.arange(N) / N), P + 1)[:, None]
    y = np.column_stack([2 * u[:, 0], -u[:, 0]]) + sigma * rng.standard_normal(((P + 1) * N, 2))
    data = periodic.from_record(u, y, N, skip=1, ts=1e-3)
    assert data.periods == P and np.flatnonzero(data.lines).tolist() == [4]   # bin 5
    np.testing.assert_allclose(data.time_noise_std, sigma, rtol=0.03)
    np.testing.assert_allclose(data.band_noise_std(), sigma, rtol=0.1)
    np.testing.assert_allclose(data.Y[4] / data.U[4, 0], [2, -1], rtol=1e-2)
    with pytest.raises(ValueError, match="not periodic"):
        periodic.from_record(u + 1e-3 * rng.standard_normal(u.shape), y, N, ts=1e-3)
    with pytest.raises(ValueError, match="at least 2 must remain"):
        periodic.from_record(u[:2 * N], y[:2 * N], N, skip=1, ts=1e-3)


def test_each_periods_transient_is_removed_from_the_spread():
    """A decaying transient that differs from period to period inflates the spread near
    its mode far above the noise; with the plant's model it is fitted and removed, and the
    spread is the noise's again."""
    A, B, C_pos = two_mass()
    truth = model_of(A, B, C_pos)
    data = synthetic(truth, 0.01, periods=5)
    basis = periodic.transient_basis(A, C_pos @ A @ A, TS, data.z_minus_1)
    rng = np.random.default_rng(5)
    Yp = data.Y_periods + np.einsum("kpn,in->ikp", basis, 0.05 * rng.standard_normal((5, 4)))
    dirty = periodic.PeriodicData(**{**data.__dict__, "Y_periods": Yp, "Y": Yp.mean(axis=0),
                                     "spread": periodic.sample_covariance(Yp)})
    assert dirty.band_noise_std().min() > 3 * 0.01
    clean = periodic.remove_transients(dirty, A, C_pos @ A @ A)
    np.testing.assert_allclose(clean.band_noise_std(), 0.01, rtol=0.1)


# -------------------------------------------------------------------- the ML fit

def test_noise_free_data_are_fitted_exactly_in_the_structure():
    A, B, C_pos = two_mass()
    truth = model_of(A, B, C_pos)
    data = synthetic(truth, 1e-9)
    result = ip.fit_candidates(fml.Problem.of(data), (0.1, 15.0), orders=[4], pickup=False)
    assert result.order == 4
    assert compliance_error(result.best, truth, [0.5, 1.0, 2.0, 10.0]).max() < 1e-7
    A_c, B_c, C, F = result.best.structure.matrices(result.best.model_theta)
    assert np.all(C @ B_c == 0) and np.all(F == 0)                # the structure, exactly
    _, _, C_acc, D_acc, _ = result.best.discrete(TS)
    np.testing.assert_allclose(C_acc, C @ A_c @ A_c)
    np.testing.assert_allclose(D_acc, truth.D_acc, rtol=1e-7, atol=1e-9)   # D_acc = C A B


def test_the_gauge_is_invisible_to_the_cost():
    """The change of basis of z moves the parameters along directions the whitened
    residual does not see: they are in the Jacobian's null space."""
    rng = np.random.default_rng(2)
    structure = fml.Structure(6, 2, 2, integral=True)
    A, B, C_pos = two_mass()
    data = synthetic(model_of(A, B, C_pos), 0.03)
    problem = fml.Problem.of(data)
    theta = np.concatenate([rng.standard_normal(structure.size), rng.standard_normal(6)])
    J = fml.numerical_jacobian(lambda th: fml.residual(structure, problem, th), theta)
    Q = fml.gauge_directions(structure, theta)
    assert Q.shape[1] == structure.r * structure.n
    leak = np.linalg.norm(J @ (Q / np.linalg.norm(Q, axis=0)), axis=0) / np.linalg.norm(J, 2)
    assert leak.max() < 1e-6


def test_the_cost_at_the_truth_is_chi_square():
    """With the noise covariance known, 2 V at the true parameters is chi-square with
    2 p L degrees of freedom: over seeds, its mean is 2 p L within its spread."""
    A, B, C_pos = two_mass()
    truth = model_of(A, B, C_pos)
    structure = fml.Structure(4, 2, 2)
    theta = np.concatenate([uncertainty.true_parameters(truth, structure), np.zeros(4)])
    costs = []
    for seed in range(20):
        data = synthetic(truth, 0.03, seed=seed)
        problem = fml.Problem.of(data)
        r = fml.residual(structure, problem, theta)
        costs.append(2 * r @ r * (problem.covariance_dof - 2) / problem.covariance_dof)
    expected = problem.residuals
    assert abs(np.mean(costs) - expected) < 4 * np.sqrt(2 * expected / 20)


@pytest.mark.parametrize("sigma, seeds, rtol", [
    (0.03, 8, 0.45), pytest.param(0.3, 40, 0.25, marks=pytest.mark.slow)])
def test_the_estimates_scatter_as_the_cramer_rao_bound_says(sigma, seeds, rtol):
    """The estimator is efficient: over repeated experiments, the RMS of the compliance's
    error at the commands equals the CRB of the experiment, computed at the truth, within
    the Monte Carlo spread (``rtol``: about 2.5 / sqrt(2 seeds) relative); and the estimate's
    own uncertainty states it, seed after seed."""
    A, B, C_pos = two_mass()
    truth = model_of(A, B, C_pos)
    errors, stated = [], []
    for seed in range(seeds):
        data = synthetic(truth, sigma, seed=seed)
        result = ip.fit_candidates(fml.Problem.of(data), (0.1, 15.0), orders=[4], pickup=False)
        errors.append(compliance_error(result.best, truth, [1.0, 2.0]))
        stated.append(fml.relative_error_quantiles(result.best, [1.0, 2.0], TS)["rms"])
    problem = fml.Problem.of(synthetic(truth, sigma, seed=99))
    bound = uncertainty.cramer_rao(truth, result.best, problem, [1.0, 2.0])
    crb = np.array([v["rms"] for v in bound["at"].values()])
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    np.testing.assert_allclose(rms, crb, rtol=rtol)
    np.testing.assert_allclose(np.mean(stated, axis=0), crb, rtol=0.15)


def test_the_chi_square_test_finds_the_order():
    """A fourth-order plant: order 4 passes, and the search stops there (with its check of
    order 5); fixed at a lower structure the cost would fail."""
    A, B, C_pos = two_mass()
    data = synthetic(model_of(A, B, C_pos), 0.03, seed=4)
    result = ip.fit_candidates(fml.Problem.of(data), (0.1, 15.0), pickup=False)
    assert result.order == 4 and result.passed, result.reason
    assert list(result.fits)[:2] == ["4", "5"]


# ------------------------------------------------------------------ residual tests

def test_white_residuals_pass_and_coloured_ones_fail():
    rng = np.random.default_rng(0)
    e, u = rng.standard_normal((4000, 2)), rng.standard_normal((4000, 2))
    assert residuals.tests(e, u)["passed"]
    coloured = e + 0.5 * np.roll(e, 1, axis=0)
    result = residuals.tests(coloured, u)
    assert not result["whiteness"]["y1"]["passed"] and not result["passed"]
    leaking = e + 0.3 * np.roll(u, 2, axis=0)
    assert not residuals.tests(leaking, u)["cross_correlation"]["y1 x u1"]["passed"]
