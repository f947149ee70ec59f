"""The compliance and the inertance's DC of an identified acceleration model (Sec. IV).

An identified model gives the inertance G_inrt (torques -> accelerations) directly; the
compliance (torques -> positions) needs its output matrix C_pos:

- ``compliance_printed``: the paper's Markov-parameter least squares, (4.3)-(4.11), with
  ``double_integrator`` the G_dint of (4.3);
- ``compliance_exact``: C_pos = C_acc A_c^-2, exact for a ZOH model;
- ``zero_dc_inertance``: the feedthrough D_acc [m/s^2 per input unit] that makes the
  inertance zero at DC, as a stable mechanism's is.

Matrices are those of a discrete model x(k+1) = A x + B u, y_acc = C_acc x + D_acc u at
the sample time ts [s].
"""
import numpy as np

from controllers.zoh import d2c

#: Number of Markov parameters in (4.11).
MARKOV_PARAMETERS = 6
COMPLIANCE_METHODS = ("printed", "exact")


def double_integrator(ts, channels):
    """A minimal realization (A (2c, 2c), B (2c, c), C (c, 2c)) of G_dint = ts^2/(z-1)^2 I_c, (4.3)."""
    A1 = np.array([[1.0, 1.0], [0.0, 1.0]])
    B1 = np.array([[0.0], [ts ** 2]])
    C1 = np.array([[1.0, 0.0]])
    eye = np.eye(channels)
    return np.kron(eye, A1), np.kron(eye, B1), np.kron(eye, C1)


def compliance_printed(A, B, C_acc, D_acc, ts, n_markov=MARKOV_PARAMETERS):
    """C_pos,id by the paper's Markov-parameter least squares, (4.3)-(4.11).

    Forms G_comp = G_dint G_inrt, (4.4)-(4.6), with G_dint = ts^2/(z-1)^2 I,
    the Markov parameters F = [C_comp B_comp ... C_comp A_comp^5 B_comp] and
    G = [B ... A^5 B], and solves F = C_pos,id G in least squares.  The paper
    prints C_pos,id = (G^+ F)^T, which does not conform (G^+ is 6m x n, F is
    q x 6m); the least-squares solution it describes is C_pos,id = F G^+ =
    ((G^T)^+ F^T)^T, computed here by ``numpy.linalg.lstsq`` (SVD).

    This G_dint is not the ZOH double integrator, so the result carries a
    half-sample error: C_pos,id is about C_pos (I - (ts/2) A_c), and the
    relative compliance error grows like pi f ts.

    Returns
    -------
    (C_pos (q, n), relative_residual)
    """
    n, q = A.shape[0], C_acc.shape[0]
    A_di, B_di, C_di = double_integrator(ts, q)
    A_comp = np.block([[A, np.zeros((n, A_di.shape[0]))], [B_di @ C_acc, A_di]])
    B_comp = np.vstack([B, B_di @ D_acc])
    C_comp = np.hstack([np.zeros((q, n)), C_di])
    F, G = [], []
    x_comp, x = B_comp, B
    for _ in range(n_markov):
        F.append(C_comp @ x_comp)
        G.append(x)
        x_comp, x = A_comp @ x_comp, A @ x
    F, G = np.hstack(F), np.hstack(G)
    C_pos = np.linalg.lstsq(G.T, F.T, rcond=None)[0].T
    residual = np.linalg.norm(C_pos @ G - F) / np.linalg.norm(F)
    return C_pos, float(residual)


def compliance_exact(A, B, C_acc, ts):
    """C_pos,id = C_acc A_c^-2, exact for a ZOH model whose accelerations are d^2/dt^2 of the positions.

    With y_pos = C_pos x, y_acc = C_pos A_c^2 x + C_pos A_c B_c u, so C_acc =
    C_pos A_c^2 in any state basis; A_c = d2c(A, B, ts) through the matrix logarithm.
    Needs A_c nonsingular (no integrator or rigid-body mode in the model).
    """
    A_c, _ = d2c(A, B, ts)
    cond = np.linalg.cond(A_c)
    if cond > 1e12:
        raise ValueError(f"compliance_exact: A_c is singular to working precision (condition "
                         f"{cond:.3g}); a rigid-body or integrator mode has no finite compliance "
                         f"from accelerations. Use the printed method.")
    return np.linalg.solve(A_c.T, np.linalg.solve(A_c.T, C_acc.T)).T


def zero_dc_inertance(A, B, C_acc):
    """D_acc = -C_acc (I - A)^-1 B: the feedthrough that makes the inertance zero at DC.

    A stable mechanism held at a constant torque does not accelerate: G_inrt(z = 1) =
    C_acc (I - A)^-1 B + D_acc = 0 (for the ZOH model as for the continuous one, where
    it reads D_acc = C_acc A_c^-1 B_c, as relative degree two of the positions says).
    N4SID fits D_acc on its own, a little off (1e-4 relative on the linkage), and a
    controller that double-integrates accelerations turns that DC error into a slow
    drift (docs/identification.md).
    """
    return -C_acc @ np.linalg.solve(np.eye(A.shape[0]) - A, B)
