"""Independent truths about the plants: the two-mass model from the paper's printed
equations (2.3)-(2.7) with an exact ZOH, and a plain fmpy Co-Simulation runner.

The runner uses fmpy's list-based calls through cosim.fmi.fmi2.Instance: slow but
obviously right, which is what a test wants.
"""
import numpy as np
from scipy.linalg import expm

from cosim.fmi.base import read_fmu
from cosim.fmi.fmi2 import Instance


def printed_model(p):
    """(A_ct, B_ct, C_acc, D_acc) of (2.5) and (2.7)."""
    m1, m2, k1, k2, c1, c2 = (p[n] for n in ("m1", "m2", "k1", "k2", "c1", "c2"))
    lower = np.array([[-(k1 + k2) / m1, k2 / m1, -(c1 + c2) / m1, c2 / m1],
                      [k2 / m2, -k2 / m2, c2 / m2, -c2 / m2]])
    D_acc = np.array([[-1 / m1, 0.0], [1 / m2, 1 / m2]])
    A = np.vstack([np.hstack([np.zeros((2, 2)), np.eye(2)]), lower])
    B = np.vstack([np.zeros((2, 2)), D_acc])
    return A, B, lower, D_acc


def zoh(A, B, ts):
    """Exact ZOH discretization by the block matrix exponential."""
    n, m = B.shape
    E = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * ts)
    return E[:n, :n], E[:n, n:]


def start_values(path):
    """The parameters' start values from the model description: {name: float}."""
    return {v.name: float(v.start) for v in read_fmu(path).modelVariables
            if v.causality == "parameter" and v.type == "Real"}


def run_cs(path, h, n_steps, outputs, parameters=None, inputs=None):
    """Step an FMU n_steps times at h [s] and record outputs at every point.

    Parameters
    ----------
    inputs : callable, optional
        ``inputs(k) -> dict`` of input values held over step k.

    Returns
    -------
    ndarray, shape (n_steps + 1, len(outputs)); row k is at t = k h.
    """
    with Instance(path) as inst:
        inst.initialize(parameters)
        out_vr = [inst.vr(n) for n in outputs]
        rows = np.empty((n_steps + 1, len(outputs)))
        for k in range(n_steps):
            if inputs is not None:
                inst.set(inputs(k))
            rows[k] = inst.fmu.getReal(out_vr)
            with inst.errors(f"step {k}"):
                inst.fmu.doStep(k * h, h)
        rows[n_steps] = inst.fmu.getReal(out_vr)
    return rows
