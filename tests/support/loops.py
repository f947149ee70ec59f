"""A small closed loop of the master and its numpy twin, and a plant with inputs only.

``closed_loop_numpy`` steps the TwoMass plant from its printed model
(``support.models``) with the strictly proper controller (AC, BC, CC) on
[x1, x2, acc1, acc2, r]; its loop is stable, so a test of the master against it is
about the master, not luck.  ``loop`` is the TwoMass FMU driven by white noise and a
sine: a run of any length with a known diagram.
"""
import numpy as np

from cosim.fmi import fmus
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock
from cosim.master.diagram import Diagram

from .models import printed_model, start_values, zoh

H = 1e-4
AC = np.diag([0.999, 0.998])
BC = np.array([[-0.01, 0.0, 0.0, 0.0, 0.02], [0.0, -0.01, 1e-5, 0.0, 0.01]])
CC = np.array([[0.5, 0.0], [0.0, 0.8]])


def closed_loop_numpy(plant, r):
    A_ct, B_ct, C_acc, D_acc = printed_model(start_values(plant))
    Ad, Bd = zoh(A_ct, B_ct, H)
    C = np.vstack([np.hstack([np.eye(2), np.zeros((2, 2))]), C_acc])
    D = np.vstack([np.zeros((2, 2)), D_acc])
    x, xc = np.zeros(4), np.zeros(2)
    out = np.empty((r.size, 4))
    for k in range(r.size):
        u = CC @ xc
        y = C @ x + D @ u
        out[k] = y
        xc = AC @ xc + BC @ np.concatenate([y, [r[k]]])
        x = Ad @ x + Bd @ u
    A_cl = np.block([[Ad, Bd @ CC], [BC[:, :4] @ C, AC + BC[:, :4] @ D @ CC]])
    return out, max(abs(np.linalg.eigvals(A_cl)))



def loop(coupling="gauss-seidel"):
    blocks = [FmuBlock("plant", fmus.path("TwoMass"), inputs=["u1", "u2"],
                       outputs=["x1", "x2", "acc1", "acc2"]),
              SignalBlock("u", {"u1": {"kind": "white", "std": 1.0, "seed": 2, "hold": 7},
                                "u2": {"kind": "sines", "amplitudes": [1.0], "frequencies": [3.0]}})]
    return Diagram(blocks, [("u.u1", "plant.u1"), ("u.u2", "plant.u2")], coupling)
