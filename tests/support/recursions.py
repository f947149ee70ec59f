"""The controller's recursion in plain Python floats, as the exported FMU's C documents
it: the truth its outputs must equal bit for bit."""
import numpy as np


def plain_order_run(c, v):
    """u(k) = C x(k), x(k+1) = A x(k) + B v(k) from x = 0, summing A x + B v and C x term
    by term from the left: the FMU's documented order, so its results must be the same
    bits (a design without feedthrough, D = 0)."""
    A, B, C = c.A.tolist(), c.B.tolist(), c.C.tolist()
    x, u = [0.0] * c.n_states, []
    for vk in v.tolist():
        u.append([sum_in_order(row, x) for row in C])
        x = [sum_in_order(a + b, x + vk) for a, b in zip(A, B)]
    return np.array(u)


def sum_in_order(coefficients, values):
    total = 0.0
    for a, b in zip(coefficients, values):
        total += a * b
    return total
