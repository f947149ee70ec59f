"""Tracking against the range of sample ages a design survives: the frontier behind
issue 27's robust-timing question.

For each delayed-timing LQG design of the linkage on its true model (a grid of the
control weight R and the assumed sensor noise D2), the analysis gives the closed loop at
each sample age (``controllers.timing.SAMPLINGS``: 0, 1, 2 steps), its accelerometer gain
tolerance ("strict") and the predicted steady tracking RMS(e)/RMS(r) of the paper's
commands.  Printed per design: the ages it is stable at, the narrowest gain tolerance
over them, and the worst tracking over them.  Nothing is co-simulated: the figures are
the linear loop's (docs/lqg.md shows they match the co-simulation).

    python benchmarks/delay_frontier.py
"""
import numpy as np

from controllers import analysis, lqg, robustness
from controllers.timing import SAMPLE_AGE, SAMPLINGS
from cosim.workflows.linearize import true_model

AMPLITUDES, FREQUENCIES = [1e-3, 2e-3], [6.36, 3.18]  # the paper's tip commands [m, Hz]


def row(plant, R, D2):
    try:
        controller = lqg.design(plant, R=R, D2=D2)
    except ValueError as e:  # lqg.design refuses a loop unstable at its own age
        return f"R = {R:g}, D2 = {D2:g}: refused ({str(e).splitlines()[0][:60]})"
    report = robustness.report(plant, controller)
    stable = [c for c in SAMPLINGS if report.couplings[c].stable]
    tolerance = [report.couplings[c].acc_gain_error_range.strict for c in stable]
    low = max(t[0] for t in tolerance)
    high = min(t[1] for t in tolerance)
    tracking = max(100 * np.max(analysis.tracking_error(plant, controller, AMPLITUDES,
                                                        FREQUENCIES, c)) for c in stable)
    ages = ",".join(str(SAMPLE_AGE[c]) for c in stable)
    return (f"R = {R:7.0e}, D2 = {D2:5.3f}: stable at ages {ages:5s}  gain "
            f"{100 * low:+6.0f} % .. {100 * high:+6.1f} %  worst tracking {tracking:6.2f} %")


def main():
    plant = true_model("TwoBarLinkage", 1e-4)
    for D2 in (1e-2, 3e-2, 1e-1):
        for R in (1e-6, 3e-6, 1e-5, 1e-4):
            print(row(plant, R, D2))


if __name__ == "__main__":
    main()
