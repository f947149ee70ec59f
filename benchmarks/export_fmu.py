"""Exporting the linkage controller (rotation built in) as an FMU, compiled by the system C
compiler: a cold build (the process's build cache emptied first) against a second export
of the same sources in the same process (no compile). Median of ``--repeat``.

    python benchmarks/export_fmu.py [--repeat 5]
"""
import argparse
import statistics
import tempfile
import time
from pathlib import Path

from cosim.fmi import export as export_module
from cosim.files.examples import EXAMPLES

CONTROLLER = EXAMPLES / "linkage_controller.json"


def timed(output):
    start = time.perf_counter()
    export_module.export(CONTROLLER, output, rotation=True)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    cold, warm = [], []
    with tempfile.TemporaryDirectory() as folder:
        for k in range(args.repeat):
            export_module._BUILT.clear()
            cold.append(timed(Path(folder) / f"cold{k}" / "LqgController.fmu"))
            warm.append(timed(Path(folder) / f"warm{k}" / "LqgController.fmu"))
    for k, (c, w) in enumerate(zip(cold, warm), 1):
        print(f"round {k}: cold {c:.3f} s, same sources again {w:.4f} s")
    c, w = statistics.median(cold), statistics.median(warm)
    print(f"\nexport, cold build: {c:.3f} s; again in the same process: {w:.4f} s; ratio {w / c:.3f}")


if __name__ == "__main__":
    main()
