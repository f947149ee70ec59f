"""Whole-process times of ``cosim identify`` and ``cosim design``, against peers in the same run.

- ``cosim identify linkage_identification`` against what it cannot avoid: ``cosim run``
  of the same system over the experiment's and the hold-out's lengths, plus the
  estimator alone (``controllers.estimator.estimate`` on the recorded
  experiment, in this process).  Target: ratio at most 2.
- ``cosim design`` on the model file the identification wrote (it carries the measured
  noise, so the design takes the noise-aware path), against ``python -c "import
  control"``, the import alone that a python-control design pays.  Target: at most
  1.5 s on the 2-core machine.

Each command runs ``--repeat`` times, interleaved with its peers; the median counts
and every round is printed.

    python benchmarks/commands.py [--repeat 3]
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from controllers.estimator import estimate
from cosim.files.examples import resolve
from cosim.files.system import load_system_file
from cosim.workflows.experiment import run_system_excitation
from cosim.workflows.identification import estimator_options

SYSTEM = "linkage_identification"


def wall(argv):
    """[s] of one whole process, which must succeed."""
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def estimator_alone(system):
    """[s] of the estimator on the system's experiment, run once beforehand."""
    record = run_system_excitation(system)
    start = time.perf_counter()
    estimate(record, **estimator_options(system, {}))
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    cosim = [sys.executable, "-m", "cosim.cli"]
    path = resolve(SYSTEM)
    system = load_system_file(path)
    with tempfile.TemporaryDirectory() as tmp:
        model = Path(tmp) / "model.json"
        identify = [*cosim, "identify", SYSTEM, "-o", str(model)]
        wall(identify)  # warms the caches and writes the model file
        # the experiment's length and the hold-out's, from what the command recorded
        made = json.loads(model.read_text())["provenance"]
        length = (made["experiment"]["rest_s"] + made["experiment"]["duration"]
                  + made["validation"]["holdout"]["samples"] * system.step_size)
        run = [*cosim, "run", SYSTEM, "--stop-time", f"{length:.6f}"]
        design = [*cosim, "design", str(model), "-o", str(Path(tmp) / "c.json")]
        peer_design = [sys.executable, "-c", "import control"]
        rows = {k: [] for k in ("identify", "run", "estimator", "design", "import control")}
        for i in range(args.repeat):
            rows["identify"].append(wall(identify))
            rows["run"].append(wall(run))
            rows["estimator"].append(estimator_alone(system))
            rows["design"].append(wall(design))
            rows["import control"].append(wall(peer_design))
            print(f"round {i + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in rows.items()))
    med = {k: statistics.median(v) for k, v in rows.items()}
    peer = med["run"] + med["estimator"]
    print(f"\ncosim identify {SYSTEM}: {med['identify']:.2f} s; cosim run over {length:g} s "
          f"{med['run']:.2f} s + estimator {med['estimator']:.2f} s = {peer:.2f} s; "
          f"ratio {med['identify'] / peer:.2f} (target <= 2)")
    print(f"cosim design MODEL: {med['design']:.2f} s (target <= 1.5 s); python -c 'import "
          f"control' {med['import control']:.2f} s; ratio {med['design'] / med['import control']:.2f}")


if __name__ == "__main__":
    main()
