"""Cost per step of Fmu3Block (FMI 3.0) against FmuBlock (FMI 2.0), same two-mass model.

Usage::

    python benchmarks/fmu3_step.py

compares the bundled TwoMass3.fmu and TwoMass.fmu, the FMI 3.0 and FMI 2.0
builds of one model.c.  Prints, in µs per step of h = 1e-4 s: the block alone
(output + advance in a Python loop, the best of 40 runs of 2000 steps, so other
load on the machine inflates it least), and whole open-loop runs of 5 s through
``simulate``, in cosim.master.native's C loop when its library is built
(``LINKAGE_COSIM_NATIVE_LIB``, see cosim/master/native.py) and in the Python loop.  In
the C loop the FMI 3.0 calls are callbacks into Python (CALL ops).
"""
import sys
import time

import numpy as np

from cosim.fmi import fmus
from cosim.master import native
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock
from cosim.master.diagram import Diagram
from cosim.master.program import BlockSteps
from cosim.fmi.fmi3 import Fmu3Block
from cosim.master.simulator import simulate

H, RUNS, STEPS = 1e-4, 40, 2000
MAPPING = {"u1": ("u1", 2.0, 0.0), "x1": ("x1", 1e3, 0.0)}


def block_step(block):
    """Best µs per output(k) + advance(k) of one block with inputs held."""
    block.initialize(H, RUNS * STEPS)
    steps = BlockSteps(block, H)
    block.u[:] = [0.3, -0.2]
    best = np.inf
    for run in range(RUNS):
        start = time.perf_counter()
        for k in range(run * STEPS, (run + 1) * STEPS):
            steps.output(k)
            steps.advance(k)
        best = min(best, (time.perf_counter() - start) / STEPS)
    block.close()
    return 1e6 * best


def whole_run(block, use_native, stop_time=5.0):
    """µs per step of a whole simulate() run: white-noise forces into the plant."""
    source = SignalBlock("src", {"u1": {"kind": "white", "std": 1.0, "seed": 1},
                                 "u2": {"kind": "white", "std": 1.0, "seed": 2}})
    diagram = Diagram([block, source], [("src.u1", "plant.u1"), ("src.u2", "plant.u2")])
    start = time.perf_counter()
    simulate(diagram, H, stop_time, use_native=use_native)
    return 1e6 * (time.perf_counter() - start) / round(stop_time / H)


def main(fmu3):
    fmu2 = fmus.path("TwoMass")
    print(f"block, unmapped: FMI 2.0 {block_step(FmuBlock('plant', fmu2)):.2f} us, "
          f"FMI 3.0 {block_step(Fmu3Block('plant', fmu3)):.2f} us")
    print(f"block, mapped:   FMI 2.0 {block_step(FmuBlock('plant', fmu2, mapping=MAPPING)):.2f} us, "
          f"FMI 3.0 {block_step(Fmu3Block('plant', fmu3, mapping=MAPPING)):.2f} us")
    c_loop = "C loop" if native.library() else "C loop missing, so Python"
    for name, make in (("FMI 2.0", lambda: FmuBlock("plant", fmu2)),
                       ("FMI 3.0", lambda: Fmu3Block("plant", fmu3))):
        print(f"simulate 5 s, {name}: {c_loop} {whole_run(make(), True):.2f} us, "
              f"Python loop {whole_run(make(), False):.2f} us")


if __name__ == "__main__":
    if len(sys.argv) != 1:
        sys.exit(__doc__)
    main(fmus.path("TwoMass3"))
