"""``cosim paper``: the paper reproduction, end to end as far as this release goes.

This release covers the plants (Sec. II and VI): both FMUs, their true
linearizations from the C models, the Jacobian J0 of (6.8) and the modes of the
PID-stabilized linkage.  Identification (Sec. IV), LQG design (Sec. III, V, VII)
and the co-simulated Figs. 4, 8 and 9 are not built yet; the output says so.
"""
import json

import numpy as np

from . import fmus
from .linearize import linearize

PAPER_J0 = [[0.933, 0.433], [1.116, 0.25]]  # (6.8) at Θ_eq = (-π/6, -π/6), 3 digits
NOT_YET = ["excitation experiment and N4SID identification (Sec. IV)",
           "compliance model (4.3)-(4.11)",
           "LQG and mixed-sensitivity design (Sec. III, V, VII)",
           "co-simulated tracking, Figs. 4, 8 and 9, and the report"]


def modes(A):
    """Oscillation frequency [Hz] and damping ratio of each eigenvalue pair or real pole."""
    eig = np.linalg.eigvals(A)
    eig = eig[eig.imag >= 0]
    order = np.argsort(np.abs(eig))
    return [{"hz": float(abs(s) / (2 * np.pi)), "damping": float(-s.real / abs(s))}
            for s in eig[order] if abs(s) > 0]


def plant_results():
    two_mass = linearize(fmus.path("TwoMass"))
    linkage = linearize(fmus.path("TwoBarLinkage"))
    idx = lambda names, of: [of.index(n) for n in names]
    J0 = linkage.C[np.ix_(idx(["X", "Y"], linkage.outputs), idx(["theta1", "theta2"], linkage.states))]
    tip = dict(zip(linkage.outputs, linkage.y0.tolist()))
    return {
        "two_mass": {"states": two_mass.states, "modes": modes(two_mass.A)},
        "linkage": {
            "theta_eq_rad": [float(v) for v in linkage.x0[:2]],
            "tip_m": [tip["X"], tip["Y"]],
            "J0": J0.round(6).tolist(),
            "J0_paper": PAPER_J0,
            "J0_matches_paper_to_3_digits": bool(np.all(np.round(J0, 3) == PAPER_J0)),
            "modes": modes(linkage.A),
            "stable": bool(np.all(np.linalg.eigvals(linkage.A).real < 0)),
        },
        "not_yet_in_this_release": NOT_YET,
    }


def run(args):
    print("linkage-cosim: reproducing Chandrasekar & Bernstein, plants first ...", flush=True)
    results = plant_results()
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    fmt = lambda ms: ", ".join(f"{m['hz']:.2f} Hz (zeta {m['damping']:.2f})" for m in ms)
    lk = results["linkage"]
    print(f"\nTwo-mass system (Sec. II), TwoMass.fmu\n  natural frequencies: {fmt(results['two_mass']['modes'])}")
    print("\nTwo-bar linkage with PID loops (Sec. VI), TwoBarLinkage.fmu")
    print(f"  equilibrium theta = ({lk['theta_eq_rad'][0]:.4f}, {lk['theta_eq_rad'][1]:.4f}) rad,"
          f" tip at (X, Y) = ({lk['tip_m'][0]:.4f}, {lk['tip_m'][1]:.4f}) m")
    print(f"  J0 (6.8) = {np.round(lk['J0'], 3).tolist()}; paper: {PAPER_J0}"
          f" -> {'match' if lk['J0_matches_paper_to_3_digits'] else 'MISMATCH'}")
    print(f"  closed-loop natural frequencies: {fmt(lk['modes'])}; {'stable' if lk['stable'] else 'UNSTABLE'}")
    print("\nNot in this release yet (the steps that follow in the paper):")
    for item in NOT_YET:
        print(f"  - {item}")
    return 0
