"""Cost of stepping TwoBarLinkage alone at h = 1e-4 s for 10 s of simulated time.

Prints microseconds per step, and ratios against fmpy.simulate_fmu run on the
same FMU in the same process, for:
  1. raw FMI calls through fmpy's loaded library, preallocated ctypes arrays
     (set u, read the outputs, step: what a controller loop does);
  2. fmpy.simulate_fmu(step_size=1e-4, output_interval=1e-4);
  3. the same loop as 1. in C (fmu_loop.c), i.e. the FMU's own compute.

Usage: python benchmarks/step_linkage.py [--seconds 10]
"""
import argparse
import ctypes
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import fmpy
from fmpy.fmi2 import FMU2Slave

from cosim.fmi import fmus

OUTPUTS = ["theta1", "theta2", "acc_n", "acc_t", "X", "Y"]
H = 1e-4


def raw_fmpy(path, md, n):
    unzip = fmpy.extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    u_vr = (ctypes.c_uint * 2)(vr["u1"], vr["u2"])
    y_vr = (ctypes.c_uint * len(OUTPUTS))(*(vr[n] for n in OUTPUTS))
    u, y = (ctypes.c_double * 2)(), (ctypes.c_double * len(OUTPUTS))()
    set_real, get_real, do_step = fmu.dll.fmi2SetReal, fmu.dll.fmi2GetReal, fmu.dll.fmi2DoStep
    c, n_u, n_y = fmu.component, 2, len(OUTPUTS)
    start = time.perf_counter()
    for k in range(n):
        u[0] = 1e-3 * (k % 100)
        u[1] = -u[0]
        if set_real(c, u_vr, n_u, u) or get_real(c, y_vr, n_y, y) or do_step(c, k * H, H, 1):
            raise RuntimeError(f"FMI call failed at step {k}")
    elapsed = time.perf_counter() - start
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzip, ignore_errors=True)
    return 1e6 * elapsed / n


def simulate_fmu(path, n):
    start = time.perf_counter()
    fmpy.simulate_fmu(str(path), stop_time=n * H, step_size=H, output_interval=H,
                      output=OUTPUTS)
    return 1e6 * (time.perf_counter() - start) / n


def c_loop(path, md, n):
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "fmu_loop"
        subprocess.run(["cc", "-O2", "-I", str(headers), str(Path(__file__).with_name("fmu_loop.c")),
                        "-o", str(exe), "-ldl"], check=True)
        unzip = fmpy.extract(str(path))
        library = next(Path(unzip, "binaries").glob(f"*/{md.coSimulation.modelIdentifier}.*"))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        args = [str(exe), str(library), md.guid, str(n), repr(H), str(vr["u1"]), str(vr["u2"]),
                *(str(vr[o]) for o in OUTPUTS)]
        out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
        shutil.rmtree(unzip, ignore_errors=True)
    return float(out.split()[0])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated time [s]")
    n = int(round(parser.parse_args().seconds / H))
    path = fmus.path("TwoBarLinkage")
    md = fmpy.read_model_description(str(path))
    print(f"TwoBarLinkage, h = {H} s, {n} steps, outputs {', '.join(OUTPUTS)}", flush=True)
    results = {"fmpy.simulate_fmu": simulate_fmu(path, n),
               "raw fmpy calls, ctypes arrays": raw_fmpy(path, md, n),
               "C loop (the FMU's own compute)": c_loop(path, md, n)}
    peer = results["fmpy.simulate_fmu"]
    for name, us in results.items():
        print(f"  {name:32s} {us:9.3f} us/step   {us / peer:7.4f} x simulate_fmu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
