"""Mixed weighted sensitivity as an LQG standard problem, Sec. VII, (7.1)-(7.7).

State x~ = [x; x_s; x_cs; x_r].  The weights see

    x_s(k+1)  = A_s x_s + B_s (y_pos - r),     z_s  = C_s x_s + D_s (y_pos - r)      (7.2)
    x_cs(k+1) = A_cs x_cs + B_cs y_acc,        z_cs = C_cs x_cs + D_cs y_acc         (7.3)

with y_acc = C_acc x + D_acc u (noise-free, as the zero x_cs rows of D1 in (7.5)
say) and y_pos - r = C_pos x - C_r x_r - D_r w_r.  Hence, in full,

    E1 = [D_s C_pos    C_s  0     -D_s C_r]        E2 = [0          ]
         [D_cs C_acc   0    C_cs   0      ]             [D_cs D_acc ]
         [0            0    0      0      ]             [R          ]

The printed (7.6) has E1 rows [0 C_s 0 0], [0 0 C_cs 0] and E2 = [D_s; D_cs; R],
which drops the D_cs C_acc and D_cs D_acc terms (7.3) implies and puts D_s,
which multiplies a position error, on u.  With the paper's W_s = W_r (D_s = 0)
only the z_cs row matters; with its W_cs (D_cs = 0.2 I) the terms are needed.
"""
import numpy as np

from controllers import weights
from controllers.h2 import StandardProblem, check_settings, noise_inputs


def augmented_problem(model, R=weights.R_GAIN, D1=None, D2=weights.D2_GAIN, eps=weights.EPS, W_r=None,
                      W_s=None, W_cs=None):
    """The standard problem (7.4)-(7.7), with the corrections above.

    Parameters
    ----------
    model : controllers.model.Model
    W_s, W_cs : python-control discrete systems (SISO, applied diagonally, or square)
        Sensitivity weight on y_pos - r and model-error weight on y_acc;
        defaults weights.w_s() and weights.w_cs() (the paper's, gain 0.2),
        moved to the model's ts.  Other arguments as in ``h2.standard_problem``.
    """
    D1_setting = "B" if D1 is None else np.asarray(D1, dtype=float).tolist()
    R, D1, D2, eps = check_settings(model, R, D1, D2, eps)
    ts = model.ts
    W_r = weights.w_r(ts) if W_r is None else W_r
    W_s = weights.w_s(ts) if W_s is None else W_s
    W_cs = weights.w_cs(ts=ts) if W_cs is None else W_cs
    q, p, m, n = model.C_pos.shape[0], model.C_acc.shape[0], model.B.shape[1], model.n_states
    A_r, B_r, C_r, D_r = weights.realization(W_r, q, ts, "W_r")
    A_s, B_s, C_s, D_s = weights.realization(W_s, q, ts, "W_s")
    A_cs, B_cs, C_cs, D_cs = weights.realization(W_cs, p, ts, "W_cs")
    ns, ncs, nr = A_s.shape[0], A_cs.shape[0], A_r.shape[0]
    zero = np.zeros
    A = np.block([
        [model.A, zero((n, ns)), zero((n, ncs)), zero((n, nr))],
        [B_s @ model.C_pos, A_s, zero((ns, ncs)), -B_s @ C_r],
        [B_cs @ model.C_acc, zero((ncs, ns)), A_cs, zero((ncs, nr))],
        [zero((nr, n + ns + ncs)), A_r]])
    B = np.vstack([model.B, zero((ns, m)), B_cs @ model.D_acc, zero((nr, m))])
    D1_all, D2_all = noise_inputs(D1, D2, eps, B_r, D_r, ns + ncs)
    nw, nwr = D1_all.shape[1], B_r.shape[1]
    D1_all[n:n + ns, :nwr] = -B_s @ D_r
    E1 = np.block([
        [D_s @ model.C_pos, C_s, zero((q, ncs)), -D_s @ C_r],
        [D_cs @ model.C_acc, zero((p, ns)), C_cs, zero((p, nr))],
        [zero((m, n + ns + ncs + nr))]])
    E2 = np.vstack([zero((q, m)), D_cs @ model.D_acc, R])
    Dzw = zero((q + p + m, nw))
    Dzw[:q, :nwr] = -D_s @ D_r
    C = np.block([[model.C_acc, zero((p, ns + ncs + nr))],
                  [zero((q, n + ns + ncs)), C_r]])
    D = np.vstack([model.D_acc, zero((q, m))])
    return StandardProblem(
        ts=ts, A=A, D1=D1_all, B=B, E1=E1, Dzw=Dzw, E2=E2, C=C, D2=D2_all, D=D,
        states={"x": slice(0, n), "x_s": slice(n, n + ns), "x_cs": slice(n + ns, n + ns + ncs),
                "x_r": slice(n + ns + ncs, n + ns + ncs + nr)},
        settings={"problem": "mixed weighted sensitivity (7.4)-(7.7), with D_cs C_acc and "
                             "D_cs D_acc in E1, E2", "R": R.tolist(), "D1": D1_setting,
                  "D2": D2.tolist(), "eps": eps, "W_r": weights.describe(W_r),
                  "W_s": weights.describe(W_s), "W_cs": weights.describe(W_cs)})
