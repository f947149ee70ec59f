"""Our N4SID against exact systems and against nfoursid; its checks on bad input.

Data here come from discrete systems simulated by scipy (no FMU), so the
truth is the system that generated them.
"""
import numpy as np
import pytest
import scipy.signal

from controllers.n4sid import OrderWarning, lq_factor, n4sid, suggest_order
from controllers.progress import quarters


def _system():
    """A stable 4th-order, 2-in 2-out discrete system with two lightly damped modes."""
    poles = [0.95 * np.exp(0.3j), 0.9 * np.exp(1.1j)]
    A = np.zeros((4, 4))
    for k, p in enumerate(poles):
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[p.real, -p.imag], [p.imag, p.real]]
    rng = np.random.default_rng(7)
    B, C, D = rng.standard_normal((4, 2)), rng.standard_normal((2, 4)), rng.standard_normal((2, 2))
    return A, B, C, D


def _data(A, B, C, D, n_samples, seed=0):
    u = np.random.default_rng(seed).standard_normal((n_samples, B.shape[1]))
    _, y, _ = scipy.signal.dlsim((A, B, C, D, 1.0), u)
    return u, y


def _response(A, B, C, D, w):
    n = A.shape[0]
    return np.stack([C @ np.linalg.solve(np.exp(1j * wk) * np.eye(n) - A, B) + D for wk in w])


W = np.linspace(1e-3, np.pi, 400)


def _relative_error(sys_id, sys_true):
    G_id, G = _response(*sys_id, W), _response(*sys_true, W)
    return np.max(np.abs(G_id - G)) / np.max(np.abs(G))


@pytest.mark.parametrize("weighting", ["N4SID", "MOESP", "CVA"])
def test_noise_free_data_give_the_system_and_its_order(weighting):
    truth = _system()
    u, y = _data(*truth, 3000)
    r = n4sid(u, y, horizon=8, weighting=weighting)
    assert r.order == r.suggested_order == 4, r.order_reason
    assert "s_4" in r.order_reason
    assert _relative_error((r.A, r.B, r.C, r.D), truth) < 1e-8
    assert np.max(np.abs(r.D - truth[3])) < 1e-9


def test_same_response_as_nfoursid_on_noise_free_data():
    import pandas as pd  # nfoursid's dependency; both come with the [test] extra
    from nfoursid import nfoursid
    truth = _system()
    u, y = _data(*truth, 1500, seed=3)
    frame = pd.DataFrame(np.hstack([u, y]), columns=["u1", "u2", "y1", "y2"])
    other = nfoursid.NFourSID(frame, output_columns=["y1", "y2"], input_columns=["u1", "u2"],
                              num_block_rows=8)
    other.subspace_identification()
    ss, _ = other.system_identification(rank=4)
    ours = n4sid(u, y, order=4, horizon=8)
    G_theirs = _response(ss.a, ss.b, ss.c, ss.d, W)
    G_ours = _response(ours.A, ours.B, ours.C, ours.D, W)
    assert np.max(np.abs(G_ours - G_theirs)) / np.max(np.abs(G_theirs)) < 1e-6


def test_chunked_lq_factor_equals_one_block():
    rng = np.random.default_rng(1)
    u, y = rng.standard_normal((900, 2)), rng.standard_normal((900, 2))
    L_one = lq_factor(u, y, 5, chunk=10_000)
    L_chunked = lq_factor(u, y, 5, chunk=50)
    # The factor is unique up to column signs: compare L L^T = H H^T / j.
    assert np.allclose(L_one @ L_one.T, L_chunked @ L_chunked.T, rtol=0, atol=1e-12)
    assert np.allclose(np.tril(L_chunked), L_chunked)


def test_the_qr_reports_its_columns_and_quarters_says_them():
    """lq_factor reports (Hankel columns done, columns) after each update; ``quarters``
    speaks when another quarter is done since it last spoke, and once at the end."""
    rng = np.random.default_rng(1)
    u, y = rng.standard_normal((900, 2)), rng.standard_normal((900, 2))
    calls = []
    lq_factor(u, y, 5, chunk=50, progress=lambda done, total: calls.append((done, total)))
    columns = 900 - 2 * 5 + 1
    assert calls == [(min(start + 50, columns), columns) for start in range(0, columns, 50)]
    lines = []
    progress = quarters(lines.append, lambda done, total: f"{done}/{total}")
    for done in [*range(1, 11), 10]:
        progress(done, 10)
    assert lines == ["3/10", "6/10", "9/10", "10/10"]


def test_quarters_says_a_second_pass_afresh():
    """A count that falls (a reader's second pass over a file) is said again by quarters."""
    lines = []
    progress = quarters(lines.append, lambda done, total: f"{done}/{total}")
    for done in [*range(1, 5), *range(1, 5)]:
        progress(done, 4)
    assert lines == ["1/4", "2/4", "3/4", "4/4"] * 2


def test_noisy_data_converge_with_more_samples():
    truth = _system()
    errors = []
    for n_samples in (2000, 32000):
        u, y = _data(*truth, n_samples, seed=5)
        y = y + 0.05 * y.std(axis=0) * np.random.default_rng(9).standard_normal(y.shape)
        r = n4sid(u, y, order=4, horizon=10)
        errors.append(_relative_error((r.A, r.B, r.C, r.D), truth))
        assert r.R.shape == (2, 2) and np.all(np.linalg.eigvalsh(r.R) > 0)
    # Consistent estimator: 16 x the data, about 4 x smaller error (allow 2 x).
    assert errors[1] < errors[0] / 2, errors


def test_stability_enforcement_makes_an_unstable_estimate_stable():
    A, B, C, D = _system()
    A = A / 0.95 * 1.002        # first mode just outside the unit circle
    u, y = _data(A, B, C, D, 1500, seed=2)
    free = n4sid(u, y, order=4, horizon=8)
    assert free.spectral_radius > 1.0 and not free.stability_enforced
    forced = n4sid(u, y, order=4, horizon=8, enforce_stability=True)
    assert forced.stability_enforced and forced.spectral_radius < 1.0


def test_suggestion_is_at_the_largest_drop():
    n, reason, _ = suggest_order(np.array([3.0, 2.0, 1.0, 1e-3, 5e-4, 4e-4]), 5)
    assert n == 3 and "s_3/s_4 = 1e+03" in reason


@pytest.mark.parametrize("bad, message", [(np.nan, "NaN or Inf"), (np.inf, "NaN or Inf")])
def test_non_finite_data_are_refused(bad, message):
    u, y = _data(*_system(), 400)
    y[17, 1] = bad
    with pytest.raises(ValueError, match=f"y holds 1 {message}.*sample 17, channel 1"):
        n4sid(u, y, horizon=5)


def test_too_few_samples_for_the_horizon():
    u, y = _data(*_system(), 100)
    with pytest.raises(ValueError, match="too few for horizon 20.*N >= 199"):
        n4sid(u, y, horizon=20)


def test_order_larger_than_the_horizon_allows():
    u, y = _data(*_system(), 400)
    with pytest.raises(ValueError, match=r"order 9 is not allowed with horizon 5.*\(i - 1\) p = 8"):
        n4sid(u, y, order=9, horizon=5)


def test_input_that_is_not_persistently_exciting():
    A, B, C, D = _system()
    t = np.arange(2000)
    u = np.column_stack([np.sin(0.2 * t), np.cos(0.7 * t)])   # rank 4 of the 32 needed
    _, y, _ = scipy.signal.dlsim((A, B, C, D, 1.0), u)
    with pytest.raises(ValueError, match="not persistently exciting of order 16"):
        n4sid(u, y, horizon=8)


def test_order_far_from_the_gap_warns():
    u, y = _data(*_system(), 2000)
    with pytest.warns(OrderWarning, match="order 2 is far from the singular-value gap"):
        n4sid(u, y, order=2, horizon=8)


@pytest.mark.slow
def test_a_million_samples_fit_in_little_memory():
    import tracemalloc
    truth = _system()
    u, y = _data(*truth, 1_000_000, seed=11)
    y = y + 0.01 * y.std(axis=0) * np.random.default_rng(12).standard_normal(y.shape)
    tracemalloc.start()
    r = n4sid(u, y, order=4, horizon=20)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # The Hankel matrix itself would be 160 x 10^6 doubles = 1.3 GB.
    assert peak < 200 * 2**20, f"peak {peak / 2**20:.0f} MB"
    assert _relative_error((r.A, r.B, r.C, r.D), truth) < 1e-3
