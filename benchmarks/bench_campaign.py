"""cosim campaign on Dask against a bare loop of the same runs, in one process.

32 samples of the linkage closed loop (linkage_closed_loop.toml, 2 s at h = 1e-4 s, the
C loop, no trace; m2 and the accelerometer scale error drawn): first a bare loop
calling ``cosim.workflows.campaign.run_sample`` one after the other, then a LocalCluster with 1
and with 2 single-threaded worker processes running the same samples through
``cosim.workflows.campaign_runner.run``, each row written to a Parquet file as the CLI does.

Each cluster runs alone, started afresh for each repetition, and is timed on its
second campaign (the first pays a fresh cluster's one-time costs).  Printed: the
one-time costs (cluster start; a first sample per worker, which imports the package),
then per campaign the wall time from the first submission to the last row on disk
[s] and the per-sample overhead against the bare loop [ms and %]; for one worker also
the overhead within each run (the campaign's wall time beyond the samples' own
runtimes on the worker, which the machine's drift between runs does not touch); and
the speed-up of 2 workers over 1 and over the bare loop, next to the speed-up of two
plain processes splitting the same samples (what this shared machine gives at the
time).  Targets: speed-up >= 1.7 on 2 cores, overhead <= 5 %.

    python benchmarks/bench_campaign.py [--samples 32] [--stop-time 2.0] [--repeat 5]
"""
import argparse
import contextlib
import multiprocessing
import shutil
import tempfile
import time
from pathlib import Path

from cosim.workflows import campaign as campaigns
from cosim.workflows.campaign_runner import local_cluster, run
from cosim.workflows.campaign_results import ResultsFolder
from cosim.files.examples import EXAMPLES


def write_campaign(folder, samples, stop):
    shutil.copy(EXAMPLES / "linkage_closed_loop.toml", folder)
    shutil.copy(EXAMPLES / "linkage_controller.json", folder)
    path = folder / "bench.toml"
    path.write_text(f'system = "linkage_closed_loop.toml"\nstop_time = {stop}\n'
                    f'samples = {samples}\nseed = 1\n[vary]\n'
                    '"blocks.plant.parameters.m2" = { uniform = [1.9, 2.1] }\n'
                    '"blocks.plant.parameters.acc_n_scale_error" = { uniform = [-0.05, 0.05] }\n'
                    '[metrics]\ntracking = { positions = ["plant.X", "plant.Y"], references = '
                    '["reference.r1", "reference.r2"], last = 1.0 }\n')
    return path


def bare_loop(campaign, samples):
    """(wall [s], CPU [s]) of the samples one after the other in this process."""
    start, cpu = time.perf_counter(), time.process_time()
    rows = [campaigns.run_sample(campaign, i, v) for i, v in enumerate(samples)]
    assert all(r["finished"] for r in rows)
    return time.perf_counter() - start, time.process_time() - cpu


def _half(args):
    """In a plain worker process: the samples ``indices`` of the campaign at ``path``;
    their wall time [s] (after a first sample, as on the Dask workers)."""
    path, indices = args
    campaign = campaigns.load_campaign(path)
    samples = campaign.samples()
    campaigns.run_sample(campaign, 0, samples[0])
    start = time.perf_counter()
    for i in indices:
        campaigns.run_sample(campaign, i, samples[i])
    return time.perf_counter() - start


def two_processes(pool, path, n):
    """Wall time [s] of the samples split between two plain processes running at once:
    the parallelism this machine gives at the moment, without Dask."""
    return max(pool.map(_half, [(path, range(0, n, 2)), (path, range(1, n, 2))]))


def on_cluster(client, campaign, samples, folder):
    """(wall [s], CPU [s], the samples' own runtimes on the workers [s]) of the campaign.
    CPU is the workers' and this process's (the client writing the rows, and the
    LocalCluster's scheduler, which runs here)."""
    out = Path(tempfile.mkdtemp(dir=folder))
    results = ResultsFolder(out / "out", campaign)
    results.open()
    runtimes = []

    def write(rows):
        results.write(rows)
        runtimes.extend(row["runtime_s"] for row in rows)
    workers = client.run(time.process_time)
    start, cpu = time.perf_counter(), time.process_time()
    run(client, campaign, list(range(len(samples))), write)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    cpu += sum(t - workers[w] for w, t in client.run(time.process_time).items())
    assert len(results.done()) == len(samples)
    results.close()
    return wall, cpu, sum(runtimes)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--stop-time", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=5, help="best of this many")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        folder = Path(tmp)
        path = write_campaign(folder, args.samples, args.stop_time)
        campaign = campaigns.load_campaign(path)
        samples = campaign.samples()
        campaigns.run_sample(campaign, 0, samples[0])  # imports, first FMU load
        pool = stack.enter_context(multiprocessing.get_context("spawn").Pool(2))
        # interleaved, so that a busy spell of this shared machine hits every variant; each
        # cluster runs alone (a second one idling beside it costs its scheduler's and
        # workers' chatter), started afresh and warmed up outside the timing
        walls = {"bare": [], 1: [], 2: [], "two processes": []}
        for repeat in range(args.repeat):
            walls["bare"].append(bare_loop(campaign, samples))
            for n in (1, 2):
                with contextlib.ExitStack() as cluster:
                    client = start_cluster(cluster, n, campaign, samples[0], say=repeat == 0)
                    on_cluster(client, campaign, samples, folder)  # a fresh cluster's first run
                    walls[n].append(on_cluster(client, campaign, samples, folder))
            walls["two processes"].append((two_processes(pool, path, args.samples), None))
        best = {k: min(w[0] for w in v) for k, v in walls.items()}
        cpu = {k: min(w[1] for w in v) for k, v in walls.items() if k != "two processes"}
        # Dask's own cost, within each run: the campaign's wall time beyond its samples'
        # runtimes on the worker (this machine's speed drifts by +-10 % between runs,
        # which the bare-loop comparison cannot tell from overhead)
        own = min((wall - ran) / ran for wall, _, ran in walls[1])
        bare, n_s = best["bare"], args.samples
        print(f"{n_s} samples of {args.stop_time:g} s, best of {args.repeat} (interleaved)")
        print(f"bare loop: {bare:.3f} s, {1e3 * bare / n_s:.1f} ms/sample "
              f"(CPU {1e3 * cpu['bare'] / n_s:.1f} ms/sample)")
        for n in (1, 2):
            extra, extra_cpu = best[n] - bare / n, cpu[n] - cpu["bare"]
            print(f"LocalCluster, {n} worker{'s' * (n > 1)}: campaign {best[n]:.3f} s; overhead "
                  f"per sample, wall {1e3 * extra * n / n_s:+.2f} ms ({100 * extra * n / bare:+.1f} "
                  f"%{'' if n == 1 else ', against a perfect split'}), CPU "
                  f"{1e3 * extra_cpu / n_s:+.2f} ms ({100 * extra_cpu / cpu['bare']:+.1f} %)")
        print(f"LocalCluster, 1 worker, within each run: campaign wall beyond the samples' own "
              f"runtimes on the worker {100 * own:+.1f} % (best of {args.repeat}), "
              f"{1e3 * own * bare / n_s:+.2f} ms/sample")
        print(f"speed-up, 2 workers: {best[1] / best[2]:.2f}x over 1 worker, "
              f"{bare / best[2]:.2f}x over the bare loop; two plain processes splitting the "
              f"same samples (the machine's parallelism now): {bare / best['two processes']:.2f}x")


def start_cluster(stack, n, campaign, sample, say=True):
    """A client of a new LocalCluster of ``n`` workers, each of which has run one sample
    (imports, first FMU load); prints the one-time costs if ``say``."""
    from distributed import Client
    start = time.perf_counter()
    client = stack.enter_context(Client(stack.enter_context(local_cluster(n))))
    up = time.perf_counter() - start
    start = time.perf_counter()
    client.run(campaigns.run_sample, campaign, 0, sample)  # on every worker
    if say:
        print(f"LocalCluster of {n}: start {up:.2f} s, first sample per worker "
              f"{time.perf_counter() - start:.2f} s (once per cluster, not timed)")
    return client


if __name__ == "__main__":
    main()
