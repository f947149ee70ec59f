"""TwoBarLinkage against independent truths: an energy balance and its RK4
convergence order, the equilibrium, the mass matrix written out again here,
the paper's J0, and the tip kinematics by finite differences."""
import numpy as np
import pytest

from support.models import run_cs, start_values
from cosim import linearize


def mass_matrix(p, theta2):
    """M(Θ) of the point-mass two-link arm, written independently of the C model."""
    m1, m2, a1, a2 = p["m1"], p["m2"], p["a1"], p["a2"]
    c = np.cos(theta2)
    m12 = m2 * a2**2 + m2 * a1 * a2 * c
    return np.array([[(m1 + m2) * a1**2 + m2 * a2**2 + 2 * m2 * a1 * a2 * c, m12],
                     [m12, m2 * a2**2]])


FREE = {"Kp1": 0.0, "Kp2": 0.0, "Ki1": 0.0, "Ki2": 0.0, "Kd1": 0.0, "Kd2": 0.0, "g": 0.0,
        "omega1_0": 6.0, "omega2_0": -9.0}


def energy_drift(linkage, h, duration=1.0):
    """Largest relative deviation of E = 1/2 w' M(theta) w from E(0) over the run.

    The maximum over time, not the end value: RK4's energy error oscillates
    along the orbit, so an end value can sit near a zero crossing by chance.
    """
    params = {**FREE, "rk4_max_step": h}
    rows = run_cs(linkage, h, int(round(duration / h)), ["theta2", "omega1", "omega2"], params)
    p = start_values(linkage)
    energy = np.array([0.5 * r[1:] @ mass_matrix(p, r[0]) @ r[1:] for r in rows])
    return np.max(np.abs(energy - energy[0])) / energy[0]


def test_energy_drift_is_fourth_order(linkage):
    drifts = [energy_drift(linkage, h) for h in (1e-3, 5e-4, 2.5e-4)]
    orders = np.log2(np.array(drifts[:-1]) / np.array(drifts[1:]))
    assert drifts[-1] > 1e-12, f"drift {drifts} is near rounding: the test cannot see the order"
    assert np.all((orders >= 3.8) & (orders <= 4.2)), (drifts, orders)


def test_rests_at_equilibrium_for_10_s(linkage):
    rows = run_cs(linkage, 1e-4, 100_000, ["theta1", "theta2"])
    p = start_values(linkage)
    error = rows - np.array([p["theta1_eq"], p["theta2_eq"]])
    assert np.max(np.abs(error)) <= 1e-12


@pytest.fixture(scope="module")
def linear(linkage):
    return linearize(linkage)


def test_linearization_input_matrix_is_inverse_mass_matrix(linkage, linear):
    p = start_values(linkage)
    rows = [linear.states.index(n) for n in ("omega1", "omega2")]
    expected = np.linalg.inv(mass_matrix(p, p["theta2_eq"]))
    np.testing.assert_allclose(linear.B[rows], expected, rtol=1e-6)
    assert np.max(np.abs(linear.dx0)) < 1e-12  # it is an equilibrium


def test_jacobian_j0_matches_paper(linear):
    cols = [linear.states.index(n) for n in ("theta1", "theta2")]
    rows = [linear.outputs.index(n) for n in ("X", "Y")]
    J0 = linear.C[np.ix_(rows, cols)]
    np.testing.assert_array_equal(np.round(J0, 3), [[0.933, 0.433], [1.116, 0.25]])


def test_closed_loop_modes_are_stable_and_as_designed(linear):
    eig = np.linalg.eigvals(linear.A)
    assert np.all(eig.real < 0)
    # the four oscillation frequencies the issue gives for the default gains
    hz = np.unique(np.round(np.abs(eig) / (2 * np.pi), 2))
    for f in (0.73, 1.33, 2.04, 6.06):
        assert np.min(np.abs(hz - f)) <= 0.01, hz


def test_accelerometer_is_the_tip_acceleration_in_link_frame(linkage):
    """Rotating (acc_n, acc_t) by (6.14) gives the second difference of (X, Y).

    Constant torques and an initial deviation keep the motion smooth, so the
    central second difference is the acceleration to O(h^2 w^2 / 12), about
    1e-4 relative for the fastest (6 Hz) mode at h = 1e-3 s.
    """
    h = 1e-3
    start = {"u1": 0.5, "u2": -0.2, "theta1_dev0": 0.05, "omega2_0": 1.0}
    rows = run_cs(linkage, h, 1000, ["X", "Y", "acc_n", "acc_t", "theta1", "theta2"],
                  {**start, "rk4_max_step": 1e-5})
    X, Y, n, t, th = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4] + rows[:, 5]
    ax = (n * np.cos(th) - t * np.sin(th))[1:-1]
    ay = (n * np.sin(th) + t * np.cos(th))[1:-1]
    ddx = (X[2:] - 2 * X[1:-1] + X[:-2]) / h**2
    ddy = (Y[2:] - 2 * Y[1:-1] + Y[:-2]) / h**2
    scale = max(np.max(np.abs(ax)), np.max(np.abs(ay)))
    assert scale > 0.1
    assert np.max(np.abs(ddx - ax)) < 1e-3 * scale
    assert np.max(np.abs(ddy - ay)) < 1e-3 * scale


def test_gravity_pickup_bias_and_scale(linkage):
    p = start_values(linkage)
    clean = run_cs(linkage, 1e-4, 0, ["acc_n", "acc_t"], {"u1": 0.3})[0]
    sensed = run_cs(linkage, 1e-4, 0, ["acc_n", "acc_t"],
                    {"u1": 0.3, "acc_gravity": True, "acc_n_bias": 0.01, "acc_t_bias": -0.02,
                     "acc_n_scale_error": 0.05, "acc_t_scale_error": -0.1})[0]
    th12 = p["theta1_eq"] + p["theta2_eq"]
    specific = clean + p["g"] * np.array([np.sin(th12), np.cos(th12)])
    expected = np.array([1.05, 0.9]) * specific + np.array([0.01, -0.02])
    np.testing.assert_allclose(sensed, expected, rtol=1e-14, atol=1e-14)


def test_noise_is_seeded_white_with_the_given_std(linkage):
    noise = lambda seed: run_cs(linkage, 1e-4, 4000, ["acc_n", "acc_t"],
                                {"acc_noise_std": 0.5, "acc_noise_seed": seed})
    clean = run_cs(linkage, 1e-4, 4000, ["acc_n", "acc_t"])
    a, b, c = noise(1) - clean, noise(1) - clean, noise(2) - clean
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert abs(np.std(a) - 0.5) < 0.5 * 4 / np.sqrt(2 * a.size)  # 4 sigma of the estimate
    lag1 = np.corrcoef(a[1:, 0], a[:-1, 0])[0, 1]
    assert abs(lag1) < 4 / np.sqrt(a.shape[0])
