"""The figures of docs/identification.md: both paths on both plants, against the true linearization.

    PYTHONPATH=. python benchmarks/identification_figures.py

Warnings (orders forced far from the singular-value gap) are silenced: those
cases are there to show the failure.
"""
import time
import warnings

import numpy as np

from cosim.workflows.identification import identify, validate_on_plant

RAW_NOISY = dict(duration=10.0, hold=1, horizon=20, noise=0.01, compliance="printed",
                 enforce_stability=False)
RAW_LINKAGE = dict(duration=20.0, hold=1, horizon=20, order=6, compliance="printed",
                   enforce_stability=False)
SAMPLED = dict(decimation="sample")
CASES = [
    ("TwoMass raw noise-free 10 s", "TwoMass", dict(duration=10.0, hold=1, horizon=10)),
    ("TwoMass raw 1% noise 10 s, order 4", "TwoMass", dict(RAW_NOISY, order=4)),
    ("TwoMass raw 1% noise 10 s, suggested order", "TwoMass", RAW_NOISY),
    ("TwoMass hold 100, 1% noise, 50 s, every 100th sample", "TwoMass",
     dict(SAMPLED, duration=50.0, hold=100, horizon=40, noise=0.01)),
    ("TwoMass hold 100, 1% noise, 50 s, every 100th sample, printed compliance", "TwoMass",
     dict(SAMPLED, duration=50.0, hold=100, horizon=40, noise=0.01, compliance="printed")),
    ("TwoMass hold 100, 1% noise, 50 s, interval means", "TwoMass",
     dict(duration=50.0, hold=100, horizon=40, noise=0.01)),
    ("Linkage raw noise-free 20 s, 0.1 N.m", "TwoBarLinkage", RAW_LINKAGE),
    ("Linkage raw noise-free 20 s, 1 N.m", "TwoBarLinkage", dict(RAW_LINKAGE, amplitude=1.0)),
    ("Linkage hold 100, 100 s, 0.1 N.m, every 100th sample", "TwoBarLinkage",
     dict(SAMPLED, duration=100.0, hold=100, horizon=40)),
    ("Linkage hold 100, 100 s, 0.1 N.m, every 100th sample, printed compliance",
     "TwoBarLinkage", dict(SAMPLED, duration=100.0, hold=100, horizon=40, compliance="printed")),
    ("Linkage hold 100, 100 s, 1 N.m, every 100th sample (order 6)", "TwoBarLinkage",
     dict(SAMPLED, duration=100.0, hold=100, horizon=40, amplitude=1.0, order=6)),
    ("Linkage hold 100, 100 s, 0.1 N.m, 1% noise, every 100th sample (order 6)",
     "TwoBarLinkage", dict(SAMPLED, duration=100.0, hold=100, horizon=40, noise=0.01, order=6)),
    ("Linkage hold 100, 100 s, 0.1 N.m, interval means", "TwoBarLinkage",
     dict(duration=100.0, hold=100, horizon=40)),
    ("Linkage hold 100, 100 s, 0.1 N.m, 1% noise, interval means", "TwoBarLinkage",
     dict(duration=100.0, hold=100, horizon=40, noise=0.01)),
    ("Linkage hold 50, 20 s, 0.1 N.m, interval means", "TwoBarLinkage",
     dict(duration=20.0, hold=50, horizon=40)),
]


def main():
    warnings.simplefilter("ignore")
    for name, plant, settings in CASES:
        start = time.perf_counter()
        model, result, _, _ = identify(plant, **settings)
        rep = validate_on_plant(model, plant)
        s = result.singular_values / result.singular_values[0]
        at = ", ".join(f"{k} {v:.2e}" for k, v in rep.compliance.at.items())
        print(f"{name}: order {result.order} (suggested {result.suggested_order}), "
              f"s/s1 {np.array2string(s[:8], precision=2)}\n"
              f"    inertance H-inf {rep.inertance.hinf_relative:.2e}, compliance H-inf "
              f"{rep.compliance.hinf_relative:.2e}, at {at}\n"
              f"    D error {rep.D_error:.1e}, modes {rep.max_mode_error:.2e}, "
              f"wall {time.perf_counter() - start:.1f} s", flush=True)


if __name__ == "__main__":
    main()
