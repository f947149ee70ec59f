"""TwoMass against the ZOH discretization (2.8) of (2.3)-(2.7), built here from
the printed equations and the FMU's own parameter start values."""
import numpy as np
import pytest

from support.models import printed_model, run_cs, start_values, zoh
from cosim import linearize


@pytest.mark.parametrize("h", [1e-4, 1e-3])
def test_outputs_match_zoh_model(two_mass, h):
    A_ct, B_ct, C_acc, D_acc = printed_model(start_values(two_mass))
    Ad, Bd = zoh(A_ct, B_ct, h)
    n_steps = int(round(1.0 / h))
    u = np.random.default_rng(7).normal(size=(n_steps, 2))
    rows = run_cs(two_mass, h, n_steps, ["x1", "x2", "acc1", "acc2"],
                  inputs=lambda k: {"u1": u[k, 0], "u2": u[k, 1]})
    x = np.zeros(4)
    expected = np.empty((n_steps, 4))
    for k in range(n_steps):
        expected[k] = np.concatenate([x[:2], C_acc @ x + D_acc @ u[k]])
        x = Ad @ x + Bd @ u[k]
    for cols in (slice(0, 2), slice(2, 4)):  # positions and accelerations separately
        error = np.max(np.abs(rows[:-1, cols] - expected[:, cols]))
        assert error <= 1e-9 * np.max(np.abs(expected[:, cols])), error


def test_linearization_is_the_printed_model(two_mass):
    A_ct, B_ct, C_acc, D_acc = printed_model(start_values(two_mass))
    lin = linearize(two_mass, outputs=["x1", "x2", "acc1", "acc2"])
    assert lin.states == ["x1", "x2", "v1", "v2"]
    np.testing.assert_allclose(lin.A, A_ct, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(lin.B, B_ct, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(lin.C[2:], C_acc, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(lin.D[2:], D_acc, rtol=1e-8, atol=1e-12)
