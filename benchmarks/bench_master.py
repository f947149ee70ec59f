"""Cost per step of the master on the closed loop the issue names, without a trace yet:
TwoBarLinkage.fmu + the (6.14) rotation + a 16-state StateSpaceBlock + references,
h = 1e-4 s, against fmpy.simulate_fmu on the plant alone (output every step),
run in the same process.

Usage: python benchmarks/bench_master.py [--seconds 10]
"""
import argparse
import sys
import time

import fmpy
import numpy as np

from cosim import fmus
from cosim.blocks import FmuBlock, SignalBlock, StateSpaceBlock, accelerometer_rotation
from cosim.diagram import Diagram
from cosim.simulator import simulate

H = 1e-4


def controller(n=16, seed=0):
    """A stable, weak 16-state controller: the loop stays near equilibrium."""
    rng = np.random.default_rng(seed)
    A = np.diag(rng.uniform(0.9, 0.999, n))
    return A, 1e-3 * rng.standard_normal((n, 4)), 1e-3 * rng.standard_normal((2, n))


def closed_loop(seconds):
    A, B, C = controller()
    blocks = [FmuBlock("plant", fmus.path("TwoBarLinkage")), accelerometer_rotation(),
              StateSpaceBlock("controller", A, B, C, np.zeros((2, 4)), H,
                              inputs=["y_acc1", "y_acc2", "r1", "r2"], outputs=["u1", "u2"]),
              SignalBlock("reference", {
                  "r1": {"kind": "sines", "amplitudes": [1e-3], "frequencies": [6.36]},
                  "r2": {"kind": "sines", "amplitudes": [2e-3], "frequencies": [3.18]}})]
    wires = [(f"plant.{p}", f"rotation.{p}") for p in ("acc_n", "acc_t", "theta1", "theta2")]
    wires += [("rotation.y_acc1", "controller.y_acc1"), ("rotation.y_acc2", "controller.y_acc2"),
              ("reference.r1", "controller.r1"), ("reference.r2", "controller.r2"),
              ("controller.u1", "plant.u1"), ("controller.u2", "plant.u2")]
    start = time.perf_counter()
    simulate(Diagram(blocks, wires), H, seconds)
    return 1e6 * (time.perf_counter() - start) / (seconds / H)


def plant_alone(seconds):
    start = time.perf_counter()
    fmpy.simulate_fmu(str(fmus.path("TwoBarLinkage")), stop_time=seconds, step_size=H,
                      output_interval=H)
    return 1e6 * (time.perf_counter() - start) / (seconds / H)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated time [s]")
    seconds = parser.parse_args().seconds
    peer, ours = plant_alone(seconds), closed_loop(seconds)
    print(f"fmpy.simulate_fmu, plant alone:      {peer:8.3f} us/step")
    print(f"cosim closed loop (no trace yet):    {ours:8.3f} us/step  {ours / peer:.3f} x fmpy, "
          f"{H * 1e6 / ours:.1f} x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
