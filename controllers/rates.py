"""Exact maps of a ZOH model between sample rates, and of outputs averaged over a hold.

- ``to_fast_rate``: (A, B) at ts_h [s] to ts [s], through the continuous model
  (``controllers.zoh``);
- ``interval_average``, ``output_map_from_average``: the outputs' means over a hold
  interval of N steps as a linear map of the interval's first state and held input, and
  C, D back from those identified on the means.

The multi-rate N4SID path (``controllers.identify``) and the output-error refinement
(``controllers.output_error``) use them.
"""
import numpy as np

from controllers.zoh import c2d, d2c


def to_fast_rate(A_h, B_h, ts_h, ts):
    """Map a ZOH model (A_h, B_h) at ts_h [s] exactly to ts [s], through A_c, B_c = d2c(A_h, B_h, ts_h)."""
    A_c, B_c = d2c(A_h, B_h, ts_h)
    return c2d(A_c, B_c, ts)


def interval_average(A, B, hold):
    """(M, P) with mean_k y(jN + k) = C M x_j + (D + C P) u_j over a hold interval of N = ``hold`` steps.

    For x(k+1) = A x + B u, y = C x + D u at the fast rate, u held over the
    interval: x(jN + k) = A^k x_j + S_k B u_j, S_k = I + A + ... + A^(k-1), so
    M = (1/N) sum_k A^k and P = (1/N) sum_k S_k B, k = 0 .. N-1.
    """
    n = A.shape[0]
    power, S = np.eye(n), np.zeros((n, n))
    M, P = np.zeros((n, n)), np.zeros_like(B)
    for _ in range(hold):
        M += power
        P += S @ B
        S = S + power
        power = power @ A
    return M / hold, P / hold


def output_map_from_average(A, B, C_avg, D_avg, hold):
    """C, D of the fast-rate model from those identified on interval-averaged outputs.

    Inverts ``interval_average``: C = C_avg M^-1, D = D_avg - C P.
    """
    M, P = interval_average(A, B, hold)
    C = np.linalg.solve(M.T, C_avg.T).T
    return C, D_avg - C @ P
