"""LQG design (3.2)-(3.5) and mixed sensitivity (7.4)-(7.7) against independent routes.

The truths: an explicit step-by-step simulation of plant and controller,
python-control's dlqr / dlqe / frequency_response, a Lyapunov H2 norm, and the
weights' own transfer functions.
"""
import control
import numpy as np
import pytest
import scipy.linalg

from controllers import analysis, h2, lqg, mixed_sensitivity
from controllers import weights
from controllers.model import Model
from cosim.workflows.linearize import true_model

TS = weights.TS_PAPER


@pytest.fixture(scope="module")
def two_mass_model():
    return true_model("TwoMass", TS)


@pytest.fixture(scope="module")
def two_mass_design(two_mass_model):
    return lqg.design(two_mass_model, timing="paper")  # (3.2)-(3.5) as printed


def per_frequency(response):
    """python-control's (outputs, inputs, frequencies) response as (frequencies, outputs, inputs)."""
    return np.transpose(np.asarray(response.complex), (2, 0, 1))


def closed_loop_h2(problem, A_c, B_c, C_c):
    """H2 norm squared of w -> z, the standard problem closed with (A_c, B_c, C_c); inf if unstable."""
    P = problem
    A = np.block([[P.A, P.B @ C_c], [B_c @ P.C, A_c + B_c @ P.D @ C_c]])
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1:
        return np.inf
    Bw = np.vstack([P.D1, B_c @ P.D2])
    Cz = np.hstack([P.E1, P.E2 @ C_c])
    gram = scipy.linalg.solve_discrete_lyapunov(A, Bw @ Bw.T)
    return float(np.trace(Cz @ gram @ Cz.T) + np.trace(P.Dzw @ P.Dzw.T))


def test_closed_loop_matches_explicit_simulation(two_mass_model, two_mass_design):
    """(5.2) against plant and controller stepped separately, the controller seeing y_acc = C_acc x + D_acc u.

    The bound is 1e-12 m on e for 1 mm commands.  Relative to |e| it cannot be
    1e-12: A_c + B_c12 D_acc C_c in (5.2) cancels A_c's L D K term, which rounds
    at ~1e-16 ||L D K||; against a long-double run this explicit loop errs by
    ~1e-15 m and (5.2) by ~2e-14 m over these 400 steps.
    """
    m, c = two_mass_model, two_mass_design
    rng = np.random.default_rng(1)
    r = 1e-3 * rng.standard_normal((400, 2))
    x, xc = np.zeros(m.n_states), np.zeros(c.n_states)
    e = np.empty_like(r)
    for k, r_k in enumerate(r):
        u = c.C @ xc
        y_acc = m.C_acc @ x + m.D_acc @ u
        e[k] = m.C_pos @ x - r_k
        x, xc = m.A @ x + m.B @ u, c.A @ xc + c.B @ np.concatenate([y_acc, r_k])
    predicted = analysis.error_response(m, c, r)
    assert np.max(np.abs(predicted - e)) <= 1e-12  # [m]


def test_gains_match_python_control(two_mass_model):
    P = h2.standard_problem(two_mass_model)
    sol = h2.solve(P)
    K, _, _ = control.dlqr(P.A, P.B, P.E1.T @ P.E1, P.E2.T @ P.E2, P.E1.T @ P.E2)
    assert np.allclose(sol.K, K, rtol=1e-6, atol=1e-9 * np.max(np.abs(K)))
    assert np.allclose(P.D1 @ P.D2.T, 0)  # D_r = 0: no cross covariance, so dlqe applies
    L, _, _ = control.dlqe(P.A, P.D1, P.C, np.eye(P.D1.shape[1]), P.D2 @ P.D2.T)
    assert np.allclose(sol.L, L, rtol=1e-6, atol=1e-9 * np.max(np.abs(L)))
    assert sol.checks["regulator_residual"] < h2.RESIDUAL_TOL
    assert sol.checks["predictor_residual"] < h2.RESIDUAL_TOL


def test_controller_is_optimal(two_mass_model):
    """The closed-loop H2 norm equals the Riccati value and no small perturbation beats it.

    With the paper's W_r the loop has a pole at 1 - 1e-9 (W_r's zero at z = 1),
    so its Lyapunov Gramian has a condition number ~1e9 and the Lyapunov route
    itself errs by ~1e-6; the theorem does not depend on W_r, so a reference
    model without that zero is used here.
    """
    W_r = control.tf([1e-3], [1.0, -0.999], TS)
    P = h2.standard_problem(two_mass_model, W_r=W_r)
    sol = h2.solve(P)
    optimum = closed_loop_h2(P, sol.A_c, sol.B_c, sol.C_c)
    assert optimum == pytest.approx(h2.optimal_cost(P, sol), rel=1e-8)
    rng = np.random.default_rng(7)
    for _ in range(20):
        dA, dB, dC = (1e-5 * rng.standard_normal(M.shape) * np.max(np.abs(M))
                      for M in (sol.A_c, sol.B_c, sol.C_c))
        assert closed_loop_h2(P, sol.A_c + dA, sol.B_c + dB, sol.C_c + dC) >= optimum * (1 - 1e-12)


def test_two_mass_sensitivity_at_command_frequencies(two_mass_model, two_mass_design):
    """Issue 5's prototype values, |S11(1 Hz)| ~ 0.020 and |S22(2 Hz)| ~ 0.033, by two routes."""
    f = np.array([1.0, 2.0])
    ours = analysis.frequency_response(analysis.closed_loop(two_mass_model, two_mass_design), f, TS)
    theirs = control.frequency_response(analysis.sensitivity(two_mass_model, two_mass_design),
                                        2 * np.pi * f)
    assert np.allclose(ours, per_frequency(theirs), rtol=1e-9, atol=0)
    assert abs(ours[0, 0, 0]) == pytest.approx(0.020, rel=0.10)
    assert abs(ours[1, 1, 1]) == pytest.approx(0.033, rel=0.10)


def test_double_integrator_compliance_is_refused(two_mass_model):
    """The 8th-order G_dint G_inrt realization (4.4): x_dint is unobservable from y_acc."""
    m, n = two_mass_model, two_mass_model.n_states
    A_dint = np.kron(np.eye(2), [[1.0, 1.0], [0.0, 1.0]])
    B_dint = np.kron(np.eye(2), [[0.0], [1.0]])
    C_dint = np.kron(np.eye(2), [[TS ** 2, 0.0]])
    comp = Model(TS, np.block([[m.A, np.zeros((n, 4))], [B_dint @ m.C_acc, A_dint]]),
                 np.vstack([m.B, B_dint @ m.D_acc]), np.hstack([m.C_acc, np.zeros((2, 4))]),
                 m.D_acc, np.hstack([np.zeros((2, n)), C_dint]))
    with pytest.raises(ValueError, match="not detectable.*y = \\[y_acc; r\\].*z = 1"):
        lqg.design(comp)


def test_tiny_eps_is_refused(two_mass_model):
    with pytest.raises(ValueError, match="predictor.*essentially on it.*increase eps"):
        lqg.design(two_mass_model, eps=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    (dict(R=-1e-6), "R must be symmetric positive definite"),
    (dict(R=np.diag([1e-6, 0.0])), "R must be symmetric positive definite"),
    (dict(R=np.full((2, 2), np.nan)), "R holds NaN"),
    (dict(R=np.eye(3)), r"R has shape \(3, 3\), expected \(2, 2\)"),
    (dict(D2=np.eye(3)), r"D2 has shape \(3, 3\)"),
    (dict(D2=np.diag([1e-2, 0.0])), "D2 .* must be nonsingular"),
    (dict(D1=np.ones((3, 2))), r"D1 has shape \(3, 2\), expected \(4, any\)"),
    (dict(eps=0.0), "eps = 0.0"),
])
def test_bad_weights_name_the_weight(two_mass_model, kwargs, match):
    with pytest.raises(ValueError, match=match):
        lqg.design(two_mass_model, **kwargs)


def test_unstabilizable_and_undetectable_modes_are_named(two_mass_model):
    m = two_mass_model
    A = scipy.linalg.block_diag(m.A, [[1.01]])  # an unstable extra mode
    hidden_from_u = Model(TS, A, np.vstack([m.B, [0, 0]]), np.hstack([m.C_acc, [[1], [0]]]),
                          m.D_acc, np.hstack([m.C_pos, [[0], [0]]]))
    with pytest.raises(ValueError, match=r"not stabilizable.*z = 1.01"):
        lqg.design(hidden_from_u)
    hidden_from_y = Model(TS, A, np.vstack([m.B, [1, 0]]), np.hstack([m.C_acc, [[0], [0]]]),
                          m.D_acc, np.hstack([m.C_pos, [[0], [0]]]))
    with pytest.raises(ValueError, match=r"not detectable.*z = 1.01"):
        lqg.design(hidden_from_y)


def test_mixed_problem_weights_what_7_2_and_7_3_say(two_mass_model):
    """u -> z_s is W_s G_comp and u -> z_cs is W_cs G_inrt, D_cs C_acc and D_cs D_acc included."""
    m = two_mass_model
    W_cs = weights.w_cs(weights.W_CS_GAIN_WORKING)
    P = mixed_sensitivity.augmented_problem(m, W_cs=W_cs)
    f = np.array([0.3, 6.0, 300.0])
    z_u = analysis.frequency_response((P.A, P.B, P.E1, P.E2), f, TS)
    z = np.exp(2j * np.pi * f * TS)
    # products of responses: python-control's own W * G goes through a MIMO
    # TransferFunction, which loses the poles near z = 1 without slycot
    want_s = weights.w_s()(z)[:, None, None] * per_frequency(control.frequency_response(
        m.to_control("position"), 2 * np.pi * f))
    want_cs = W_cs(z)[:, None, None] * per_frequency(control.frequency_response(
        m.to_control("acceleration"), 2 * np.pi * f))
    # Normwise per frequency, relative to the size of the terms summed: at
    # 0.3 Hz, zI - A of the 14-state problem is near W_s's and the plant's poles
    # and its solve errs by 1.7e-9 of the norm (measured against a long-double
    # solve), and the inertance there is C_acc (zI - A)^-1 B + D_acc cancelling
    # to 1e-6 of either term.
    acc_terms = np.abs(W_cs(z)) * (np.max(np.abs(want_cs / W_cs(z)[:, None, None] - m.D_acc),
                                          axis=(1, 2)) + np.max(np.abs(m.D_acc)))
    for ours, want, size in ((z_u[:, :2], want_s, np.max(np.abs(want_s), axis=(1, 2))),
                             (z_u[:, 2:4], want_cs, acc_terms)):
        assert np.all(np.abs(ours - want) <= 1e-8 * size[:, None, None])
    assert np.allclose(z_u[:, 4:], weights.R_GAIN * np.eye(2))


@pytest.mark.parametrize("plant, commands, target", [
    ("TwoMass", ([1e-3, 1e-3], [1.0, 2.0]), 0.05),
    ("TwoBarLinkage", ([1e-3, 2e-3], [6.36, 3.18]), 0.10),
])
def test_working_mixed_design_beats_plain(plant, commands, target):
    """The paper job's targets, predicted on the true model; the printed W_cs in m fails them."""
    m = true_model(plant, TS)
    plain = analysis.tracking_error(m, lqg.design(m), *commands)
    mixed = analysis.tracking_error(m, lqg.design(m, mixed=True, **weights.mixed()), *commands)
    assert np.all(plain <= target)
    assert np.all(mixed < plain)
    if plant == "TwoBarLinkage":  # on TwoMass the printed weights are refused (docs/lqg.md)
        printed = analysis.tracking_error(m, lqg.design(m, mixed=True, **weights.paper_mixed()),
                                          *commands)
        assert printed[0] > 1  # worse than no control at all


def test_mm_reading_equals_a_1000x_smaller_w_cs_on_the_linkage():
    """Positions in mm with the printed W_cs give the S11, S22 of W_cs / 1000 in m (to 0.1 %).

    Not an identity: in mm the reference noise eps and W_r's output are in mm
    too; the cross terms S12, S21 (1e-3 of the diagonal) differ by a few %.
    """
    m = true_model("TwoBarLinkage", TS)
    f = np.array([6.36, 3.18])
    mm = lqg.design(m, mixed=True, position_unit="mm")
    small = lqg.design(m, mixed=True, W_cs=weights.w_cs(weights.W_CS_GAIN_PAPER / 1000))
    S_mm, S_small = (np.abs(np.diagonal(analysis.frequency_response(
        analysis.closed_loop(m, c), f, TS), axis1=1, axis2=2)) for c in (mm, small))
    assert np.allclose(S_mm, S_small, rtol=1e-3)


def test_mixed_problem_cross_term_is_optimal(two_mass_model):
    """With D_cs D_acc in E2 the regulator has a cross term S = E1' E2: dlqr and H2 agree."""
    W_r = control.tf([1e-3], [1.0, -0.999], TS)  # no zero at z = 1: a well-conditioned Gramian
    W_s = control.tf([1e-3], [1.0, -0.999], TS)
    P = mixed_sensitivity.augmented_problem(two_mass_model, W_r=W_r, W_s=W_s,
                                            W_cs=weights.w_cs(weights.W_CS_GAIN_WORKING))
    sol = h2.solve(P)
    S = P.E1.T @ P.E2
    assert np.max(np.abs(S)) > 0
    K, _, _ = control.dlqr(P.A, P.B, P.E1.T @ P.E1, P.E2.T @ P.E2, S)
    assert np.allclose(sol.K, K, rtol=1e-6, atol=1e-9 * np.max(np.abs(K)))
    optimum = closed_loop_h2(P, sol.A_c, sol.B_c, sol.C_c)
    assert optimum == pytest.approx(h2.optimal_cost(P, sol), rel=1e-8)
    rng = np.random.default_rng(3)
    for _ in range(5):
        dA, dB, dC = (1e-5 * rng.standard_normal(M.shape) * np.max(np.abs(M))
                      for M in (sol.A_c, sol.B_c, sol.C_c))
        assert closed_loop_h2(P, sol.A_c + dA, sol.B_c + dB, sol.C_c + dC) >= optimum * (1 - 1e-12)


def test_design_does_not_depend_on_the_state_basis(two_mass_model):
    """An identified model is the true one in an unknown basis; D_1 = B keeps the design invariant."""
    m = two_mass_model
    T = np.random.default_rng(5).standard_normal((4, 4)) + 3 * np.eye(4)
    Ti = np.linalg.inv(T)
    other = Model(TS, Ti @ m.A @ T, Ti @ m.B, m.C_acc @ T, m.D_acc, m.C_pos @ T)
    f = np.array([1.0, 2.0, 50.0])
    G_true, G_other = (analysis.frequency_response(analysis.closed_loop(m, lqg.design(model)), f, TS)
                       for model in (m, other))
    # G_sens = T - I cancels to ~0.02 at 1 Hz, so compare absolutely, against |T| ~ 1: the two
    # designs' DAREs (residuals ~1e-11, poles near z = 1) differ there by ~6e-8
    assert np.allclose(G_other, G_true, rtol=0, atol=1e-6)


@pytest.mark.parametrize("weight", [weights.w_r(), weights.w_s(2e-4, weights.W_S_ZERO_WORKING),
                                    weights.w_cs(weights.W_CS_GAIN_WORKING, 1e-3),
                                    weights.robust_mixed()["W_cs"]])
def test_numpy_weights_match_python_control(weight):
    """The numpy ``Discrete`` weights: the same realization, and the same values on the
    unit circle, as python-control's TransferFunction of the same coefficients."""
    reference = control.tf(list(weight.num), list(weight.den), weight.dt)
    mine, theirs = weight.realization(), control.ss(reference)
    for a, b in zip(mine, (theirs.A, theirs.B, theirs.C, theirs.D)):
        assert np.allclose(a, b, rtol=1e-14, atol=0)
    z = np.exp(2j * np.pi * np.array([0.1, 6.36, 1000.0]) * weight.dt)
    assert np.allclose(weight(z), reference(z), rtol=1e-12, atol=0)
    tf_design = weights.realization(reference, 2, weight.dt)
    for a, b in zip(weights.realization(weight, 2, weight.dt), tf_design):
        assert np.allclose(a, b, rtol=1e-14, atol=0)


def test_moved_weights_keep_their_corner_frequencies():
    """at_sample_time maps each pole p to p**(ts/dt): the continuous poles log(p)/dt stay."""
    at_paper, moved = weights.w_r(), weights.w_r(1e-3)
    assert np.allclose(np.sort(np.log(np.roots(moved.den)) / moved.dt),
                       np.sort(np.log(np.roots(at_paper.den)) / at_paper.dt), rtol=1e-9)
