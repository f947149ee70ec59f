"""The Cramer-Rao bound of the compliance for candidate multisine experiments (issue 30:
the bundled defaults "chosen by measurement").

For each plant's exact linearization (its FMU's Model Exchange Jacobians), each
candidate period, number of lines per input and spacing fills a budget of 120 s (the
periods, the settling one and one validation period, the rests), with white sensor
noise sigma per sample.  The bound needs no simulation: the Fisher information of the
frequency-domain likelihood at the true parameters, with the multisine's line spectra
and the noise of the mean of the periods (controllers.uncertainty.cramer_rao's
computation).  Printed: the RMS relative compliance error at the commands and its worst
over 0.5-10 Hz, and each design's crest factor.

    python benchmarks/excitation_design.py [--sigma 0.03]
"""
import argparse
import itertools

import numpy as np

from controllers import excitation, frequency_ml as fml, periodic, uncertainty
from cosim.files import study as studies
from cosim.workflows.linearize import true_model

TS = 1e-4
BUDGET_S = 120.0


def bound(truth, design, periods, sigma, integral, frequencies):
    """uncertainty.of at the truth for ``design`` averaged over ``periods``."""
    N = design.period_steps
    U_all = np.fft.rfft(design.samples, axis=0)
    bins = np.arange(1, 2 * int(max(k.max() for k in design.lines)) + 2)
    z = np.exp(2j * np.pi * bins / N)
    R = np.linalg.solve(z[:, None, None] * np.eye(truth.n_states) - truth.A, truth.B[None])
    Y = np.einsum("kij,kj->ki", truth.C_acc @ R + truth.D_acc, U_all[bins])
    lines = np.isin(bins, np.concatenate(design.lines))
    spread = np.broadcast_to(N * sigma ** 2 * np.eye(2), (bins.size, 2, 2)).astype(complex)
    data = periodic.PeriodicData(TS, N, periods, 1, bins, U_all[bins], Y, Y[None], lines,
                                 spread, np.full(2, sigma))
    problem = fml.Problem.of(data)
    structure = fml.Structure(truth.n_states, 2, 2, integral)
    theta = uncertainty.true_parameters(truth, structure)
    at_truth = fml.finished(structure, problem, np.concatenate([theta, np.zeros(structure.n)]),
                            "truth", 0)
    return uncertainty.of(at_truth, TS, frequencies)


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sigma", type=float, default=0.03, help="noise [m/s^2 per sample]")
    args = parser.parse_args()
    for study in studies.bundled():
        truth = true_model(study, TS)
        table = study.experiment.identification
        integral = bool(table.get("integral"))
        rms = table["excitation"]["rms"]
        frequencies = study.commands["frequencies"]
        print(f"\n{study.plant}: rms {rms:g}, sigma {args.sigma:g} m/s^2; CRB RMS [%]")
        print(f"{'period':>6} {'periods':>7} {'lines':>5} {'spacing':>7} | {'length s':>8} | "
              f"at {', '.join(f'{f:g}' for f in frequencies)} Hz | worst 0.5-10 Hz | crest")
        for period, lines, spacing in itertools.product([10.0, 16.0, 20.0], [10, 20, 31, 45],
                                                        ["log", "linear"]):
            periods = int((BUDGET_S - 0.2 - period) // period)   # a validation period too
            try:
                design = excitation.multisine((0.1, 15.0), lines, period, TS, rms, channels=2,
                                              spacing=spacing)
            except ValueError:
                continue
            b = bound(truth, design, periods - 1, args.sigma, integral, frequencies)
            at = ", ".join(f"{100 * v['rms']:.3f}" for v in b["at"].values())
            print(f"{period:6.0f} {periods:7d} {lines:5d} {spacing:>7} | "
                  f"{(periods + 1) * period + 0.2:8.1f} | {at:>12} | "
                  f"{100 * b['band']['max_rms']:.2f} ({b['band']['at_hz']:.2f} Hz) | "
                  f"{design.crest_factors().max():.2f}")


if __name__ == "__main__":
    main()
