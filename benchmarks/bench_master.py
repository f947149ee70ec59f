"""Cost per step of the master on the closed loop of issue 3: TwoBarLinkage.fmu, the
(6.14) rotation, a 16-state StateSpaceBlock and references, h = 1e-4 s, with and
without an MCAP trace of every port (lz4 chunks; zstd once), stepped in C
(cosim.master.native) under both couplings (Gauss-Seidel and Jacobi) and in Python,
against fmpy.simulate_fmu on the plant alone (output every step), all in this
process.  Each figure is the best of --repeat runs (the machine is shared).

A run is timed from the FMU file to the result, as simulate_fmu is: building
the blocks (FMU unzip, instantiation) and simulate() (initialization, steps,
trace, close).  The per-step profile subtracts variants of the native loop:
the FMU's own compute in a bare C loop (step_linkage.py's fmu_loop.c, in a
subprocess), the plant alone fed from a table in our C loop (adding the loop's
dispatch, copies and record), then the controller and rotation, the run's
fixed costs, and the trace.

Then, as whole processes (what a user waits for): `cosim run` of the bundled
linkage closed loop for 10 s, traced, against a process running
fmpy.simulate_fmu of the plant alone for 10 s; and the peak RSS of `cosim run`
traced every 10th step for 36 s and for 600 s.

Usage: python benchmarks/bench_master.py [--seconds 10] [--repeat 3]
"""
import argparse
import functools
import json
import subprocess
import sys
import tempfile
import time
import unittest.mock
from pathlib import Path

import fmpy
import numpy as np

from cosim.fmi import fmus
from cosim.master import native
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock, StateSpaceBlock, accelerometer_rotation, chunk_rows
from cosim.master.diagram import Diagram
from cosim.master.program import step_program
from cosim.master.simulator import simulate
import traces.writer
from traces.writer import TraceWriter
from step_linkage import c_loop

H = 1e-4


def controller(n=16, seed=0):
    """A stable, weak, dense 16-state controller: the loop stays near equilibrium."""
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    A = Q @ np.diag(rng.uniform(0.9, 0.999, n)) @ Q.T
    return A, 1e-3 * rng.standard_normal((n, 4)), 1e-3 * rng.standard_normal((2, n))


def closed_loop(coupling="gauss-seidel"):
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
    return Diagram(blocks, wires, coupling)


def jacobi_loop():
    return closed_loop("jacobi")


def plant_from_table():
    """The plant alone, its torques from a table: the FMI calls and the loop's copies."""
    torque = {"kind": "sines", "amplitudes": [1e-3], "frequencies": [6.36]}
    blocks = [FmuBlock("plant", fmus.path("TwoBarLinkage")),
              SignalBlock("torque", {"u1": torque, "u2": torque})]
    return Diagram(blocks, [("torque.u1", "plant.u1"), ("torque.u2", "plant.u2")])


def whole_run(make_diagram, n_steps, use_native, trace, background=True, compression="lz4"):
    """us/step of building the diagram and simulate(), FMU file to result; ``background``:
    the trace compressed on the writer thread (else on the stepping thread)."""
    with tempfile.TemporaryDirectory() as tmp, unittest.mock.patch.object(
            traces.writer, "TraceWriter", functools.partial(TraceWriter, background=background)):
        start = time.perf_counter()
        simulate(make_diagram(), H, n_steps * H, use_native=use_native, keep=None,
                 trace=Path(tmp, "run.mcap") if trace else None, trace_compression=compression)
        return 1e6 * (time.perf_counter() - start) / n_steps


def native_steps_only(make_diagram, n_steps):
    """us/step of the native stepper's calls alone (and the signals' chunks), in simulate()'s
    chunks."""
    diagram = make_diagram()
    blocks = diagram.order
    chunk = chunk_rows(H)
    values = np.empty((chunk, sum(len(b.outputs) for b in blocks)))
    for b in blocks:
        b.initialize(H, n_steps)
    stepper = native.build(step_program(diagram, values), n_steps, H)
    try:
        start = time.perf_counter()
        for k in range(0, n_steps + 1, chunk):
            k1 = min(k + chunk, n_steps + 1)
            for b in blocks:
                b.prepare(k, k1)
            stepper(k, k1)
        return 1e6 * (time.perf_counter() - start) / n_steps
    finally:
        for b in blocks:
            b.close()


def simulate_fmu(n_steps):
    start = time.perf_counter()
    fmpy.simulate_fmu(str(fmus.path("TwoBarLinkage")), stop_time=n_steps * H, step_size=H,
                      output_interval=H)
    return 1e6 * (time.perf_counter() - start) / n_steps


#: VmHWM is this process's own peak RSS; ru_maxrss would keep the parent's RSS at fork.
_MEASURED = """
import json, re, sys, time
from pathlib import Path
start = time.perf_counter()
exec(sys.argv[1])
peak_kb = int(re.search(r"VmHWM:\\s+(\\d+) kB", Path("/proc/self/status").read_text()).group(1))
print(json.dumps({"wall_s": time.perf_counter() - start, "max_rss_mb": peak_kb / 1024}))
"""


def process(code):
    """Run ``code`` in a fresh Python: (wall time of the whole process [s], peak RSS [MB])."""
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _MEASURED, code], capture_output=True,
                         text=True, check=True)
    return time.perf_counter() - start, json.loads(out.stdout.strip().splitlines()[-1])["max_rss_mb"]


def cosim_run(seconds, every, trace):
    argv = ["run", "linkage_closed_loop", "--stop-time", str(seconds), "--trace", str(trace),
            "--trace-every", str(every)]
    return process(f"from cosim.cli import main; main({argv!r})")


def whole_processes(repeat):
    """Best-of wall times of `cosim run` 10 s traced and of simulate_fmu 10 s, run in turn
    (as ``best_of`` does), and the peak RSS of 36 s and 600 s runs."""
    plant = str(fmus.path("TwoBarLinkage"))
    fmpy_code = (f"import fmpy; fmpy.simulate_fmu({plant!r}, stop_time=10.0, step_size={H}, "
                 f"output_interval={H})")
    with tempfile.TemporaryDirectory() as tmp:
        trace = Path(tmp, "run.mcap")
        walls = best_of(repeat, {"ours": (lambda: cosim_run(10.0, 1, trace)[0],),
                                 "peer": (lambda: process(fmpy_code)[0],)})
        rss = {s: cosim_run(s, 10, trace)[1] for s in (36.0, 600.0)}
    return walls["ours"], walls["peer"], rss


def best_of(repeat, variants):
    """{name: best us/step} of ``variants`` ({name: (measure, *args)}), run in turn.

    The rounds interleave the variants, so a burst of load from the machine's
    other users slows one run of each rather than every run of one.
    """
    times = {name: [] for name in variants}
    for _ in range(repeat):
        for name, (measure, *args) in variants.items():
            times[name].append(measure(*args))
    return {name: min(t) for name, t in times.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument("--repeat", type=int, default=5, help="runs per figure; the best counts")
    args = parser.parse_args()
    n = int(round(args.seconds / H))
    if native.library() is None or native.numpy_dgemv() is None:
        print("cosim.master.native cannot step this diagram in C here (no compiled loop, or numpy's "
              "cblas_dgemv not found); `pip install .` builds the loop.")
        return 1
    print(f"TwoBarLinkage closed loop, 16-state controller, h = {H} s, {n} steps, "
          f"best of {args.repeat} interleaved runs", flush=True)
    path = fmus.path("TwoBarLinkage")
    loops = {(c, trace, coupling): (whole_run, make, n, c, trace)
             for c in (True, False) for trace in (False, True)
             for coupling, make in (("gauss-seidel", closed_loop), ("jacobi", jacobi_loop))
             if c or coupling == "gauss-seidel"}
    us = best_of(args.repeat, {
        "simulate_fmu": (simulate_fmu, n), **loops,
        "trace on the stepping thread": (whole_run, closed_loop, n, True, True, False),
        "zstd chunks": (whole_run, closed_loop, n, True, True, True, "zstd"),
        "bare C loop": (c_loop, path, fmpy.read_model_description(str(path)), n),
        "plant steps": (native_steps_only, plant_from_table, n),
        "loop steps": (native_steps_only, closed_loop, n)})
    peer = us["simulate_fmu"]
    print(f"  fmpy.simulate_fmu, plant alone      {peer:8.3f} us/step   1.000 x")
    for key in loops:
        c, trace, coupling = key
        label = (f"cosim, {'C' if c else 'Python'} loop, {'trace' if trace else 'no trace'}, "
                 f"{coupling}")
        print(f"  {label:48s} {us[key]:8.3f} us/step   {us[key] / peer:.3f} x "
              f"simulate_fmu, {H * 1e6 / us[key]:5.1f} x real time")
    single = us["trace on the stepping thread"]
    print(f"  {'cosim, C loop, trace on the stepping thread':48s} {single:8.3f} us/step   "
          f"{single / peer:.3f} x simulate_fmu (the writer thread saves "
          f"{single - us[True, True, 'gauss-seidel']:.3f} us/step)")
    zstd = us["zstd chunks"]
    print(f"  {'cosim, C loop, trace in zstd chunks':48s} {zstd:8.3f} us/step   "
          f"{zstd / peer:.3f} x simulate_fmu (lz4, the default: "
          f"{us[True, True, 'gauss-seidel']:.3f})")
    print("Per-step profile of the traced C loop (differences of the variants above) [us]:")
    for what, cost in [
            ("FMU compute: set/get/step in a bare C loop", us["bare C loop"]),
            ("our loop around it: dispatch, copies, table, record",
             us["plant steps"] - us["bare C loop"]),
            ("controller (18 x 20 gemv) + rotation", us["loop steps"] - us["plant steps"]),
            ("run setup: FMU unzip, init, close, signal tables",
             us[True, False, "gauss-seidel"] - us["loop steps"]),
            ("MCAP trace", us[True, True, "gauss-seidel"] - us[True, False, "gauss-seidel"])]:
        print(f"  {what:50s} {cost:7.3f}")
    print(f"  {'total':50s} {us[True, True, 'gauss-seidel']:7.3f}")
    ours, peer, rss = whole_processes(args.repeat)
    print(f"Whole processes: `cosim run` linkage closed loop 10 s traced {ours:.2f} s, "
          f"fmpy.simulate_fmu plant alone 10 s {peer:.2f} s: ratio {ours / peer:.3f}")
    print(f"Peak RSS of `cosim run`, traced every 10th step: 36 s {rss[36.0]:.0f} MB, "
          f"600 s {rss[600.0]:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
