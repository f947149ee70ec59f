"""controllers._distributions against scipy.stats, the implementation it stands in for."""
import numpy as np
import pytest
from scipy import stats

from controllers._distributions import chi2_isf, chi2_sf, norm_isf


@pytest.mark.parametrize("dof", [1, 2, 7, 40, 513])
def test_the_chi_square_tails_are_scipy_stats(dof):
    x = np.geomspace(1e-3, 10.0 * dof, 50)
    np.testing.assert_allclose(chi2_sf(x, dof), stats.chi2.sf(x, dof), rtol=1e-12, atol=1e-300)
    p = np.geomspace(1e-12, 0.999, 50)
    np.testing.assert_allclose(chi2_isf(p, dof), stats.chi2.isf(p, dof), rtol=1e-10)
    np.testing.assert_allclose(chi2_sf(chi2_isf(p, dof), dof), p, rtol=1e-9)


def test_the_normal_tail_is_scipy_stats():
    p = np.geomspace(1e-12, 0.999, 50)
    np.testing.assert_allclose(norm_isf(p), stats.norm.isf(p), rtol=1e-12)
