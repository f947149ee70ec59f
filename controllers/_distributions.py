"""The chi-square and normal tail functions the identification tests use.

They come from ``scipy.special`` (the Cephes routines behind ``scipy.stats``) because
importing ``scipy.stats`` takes about a second, longer than many commands that only
need these four numbers; ``tests/unit/test_distributions.py`` checks them against
``scipy.stats``.
"""
from scipy import special


def chi2_sf(x, dof):
    """P(X > x) for X chi-square with ``dof`` degrees of freedom."""
    return special.chdtrc(dof, x)


def chi2_isf(p, dof):
    """The x with P(X > x) = p, X chi-square with ``dof`` degrees of freedom."""
    return special.chdtri(dof, p)


def norm_isf(p):
    """The z with P(Z > z) = p, Z standard normal."""
    return -special.ndtri(p)
