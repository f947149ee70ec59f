"""The cost of the 3D scene in a trace: the bundled linkage loop traced with its
``[scene]`` (``/tf`` and ``/scene`` at 60 Hz, as ``cosim run linkage_closed_loop --trace``
records them) against the same run traced without it (``--no-trace-scene``), the C loop,
in one process, ``--repeat`` interleaved rounds, the best of each counting.  The traces
go to memory (/dev/shm) where it can, since a disk's flush times vary by more.

    python benchmarks/scene_cost.py [--duration 100] [--repeat 5]
"""
import argparse
import os
import tempfile
import time
from pathlib import Path

from cosim.files.examples import load_system, resolve_system
from cosim.master.simulator import simulate


def one_run(folder, duration, scene):
    """Wall time [s] of a traced run of ``duration`` simulated seconds, the blocks built
    before it starts."""
    system = load_system(resolve_system("linkage_closed_loop"))
    diagram = system.build()
    start = time.perf_counter()
    simulate(diagram, system.step_size, duration, trace=Path(folder) / "run.mcap",
             keep=None, scene=system.trace_scene() if scene else None)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0, help="simulated s per run")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--folder", default="/dev/shm" if os.path.isdir("/dev/shm") else None)
    args = parser.parse_args()
    best = {False: float("inf"), True: float("inf")}
    with tempfile.TemporaryDirectory(dir=args.folder) as folder:
        one_run(folder, 0.5, True)  # load the FMUs and the SDK once
        for _ in range(args.repeat):
            for scene in best:
                best[scene] = min(best[scene], one_run(folder, args.duration, scene))
    steps = args.duration / 1e-4
    for scene, seconds in best.items():
        name = "traced, with the scene" if scene else "traced, without it"
        print(f"{name:24s} {seconds:7.3f} s  {1e6 * seconds / steps:6.2f} us/step")
    print(f"ratio with / without the scene: {best[True] / best[False]:.3f}")


if __name__ == "__main__":
    main()
