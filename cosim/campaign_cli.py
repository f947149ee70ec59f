"""``cosim campaign``: run a campaign file's samples on Dask, resumably, and report.

    cosim campaign CAMPAIGN.toml -o OUTDIR [--scheduler tcp://host:port] [--workers N]
                   [--batch N] [--timeout S] [--json]
    cosim campaign CAMPAIGN.toml --sample ID [--trace run.mcap]   one sample, here, traced

Without ``--scheduler`` a ``dask.distributed.LocalCluster`` runs one single-threaded
worker process per core (or ``--workers``); with it, the samples go to that cluster
and nothing is started (its workers need linkage-cosim and the campaign's files at
the same paths).  Results go to OUTDIR as each sample finishes
(``cosim.campaign_results``); a rerun with the same OUTDIR runs only the samples
missing there.  Progress (done, failed, rate [samples/s], ETA [s]) is on stderr;
OUTDIR/report.md and its figures are written at the end (``cosim.campaign_report``).
"""
import contextlib
import json
import logging
import os
import sys
import time

import numpy as np

from traces.arguments import COUNT, NONNEGATIVE_WHOLE, POSITIVE
from traces.files import check_outputs

from . import campaign as campaigns
from .simulator import sigterm_as_interrupt  # SIGTERM -> Terminated: the cluster is shut down


def register(sub):
    p = sub.add_parser("campaign")
    p.add_argument("campaign", help="a campaign file (TOML; see docs/campaigns.md)")
    p.add_argument("-o", "--out", metavar="OUTDIR",
                   help="results folder (created; an existing one of the same campaign resumes)")
    p.add_argument("--sample", type=NONNEGATIVE_WHOLE, metavar="ID",
                   help="instead of the campaign: run sample ID here, print its row as JSON "
                        "(exit 1 if it did not finish)")
    p.add_argument("--trace", metavar="FILE", help="with --sample: an MCAP file to record its run to")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786 (default: a local "
                        "cluster)")
    p.add_argument("--workers", type=COUNT, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--batch", type=COUNT, metavar="N",
                   help="samples per Dask task (default: 1 for samples of 0.25 s and more, "
                        "else as many as take 0.25 s); a killed campaign loses the running "
                        "tasks")
    p.add_argument("--timeout", type=POSITIVE, default=10.0, metavar="S",
                   help="[s] to wait for --scheduler to answer (default 10)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    p.set_defaults(func=cmd_campaign)


def cmd_campaign(args):
    from .campaign_results import ResultsFolder
    start = time.perf_counter()
    campaign = campaigns.load(args.campaign)
    if args.sample is not None or args.trace:
        return cmd_sample(args, campaign)
    if not args.out:
        raise campaigns.CampaignFileError("cosim campaign: give -o OUTDIR, the results folder "
                                          "(or --sample ID to run one sample).")
    folder = ResultsFolder(args.out, campaign)
    try:
        already, ran, where = _run_missing(args, campaign, folder)
        table = folder.table()
        report = folder.outdir / "report.md"
        if ran or not report.is_file():  # a rerun with nothing to run keeps the report
            from .campaign_report import write_report
            write_report(folder.outdir, campaign, table)
    finally:
        folder.close()
    summary = _summary(campaign, args.out, table, already, ran, where, report,
                       time.perf_counter() - start)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{campaign.path.name}: {summary['samples']} samples ({ran} run now), "
              f"{summary['finished']} finished, {summary['stable']} stable -> {args.out} "
              f"(report: {report})")
    return 0


def _run_missing(args, campaign, folder):
    """Run the samples without a row in ``folder``: (how many were there, how many ran,
    the cluster they ran on)."""
    done = folder.done()
    todo = [i for i in range(campaign.n_samples) if i not in done]
    if not todo:
        return len(done), 0, "none needed"
    with sigterm_as_interrupt(), _client(args) as (client, where):
        print(f"cosim campaign: {len(done)} of {campaign.n_samples} samples already in "
              f"{args.out}; running {len(todo)} on {where}", file=sys.stderr)
        progress = RowProgress(len(todo))
        run(client, campaign, campaign.samples(), todo, folder.write, progress, args.batch)
        progress.finish()
    return len(done), len(todo), where


def cmd_sample(args, campaign):
    """One sample of the campaign, in this process, optionally traced: to look into a row."""
    if args.sample is None or args.out:
        raise campaigns.CampaignFileError("cosim campaign --sample ID [--trace FILE]: one "
                                          "sample, without -o (its row is printed).")
    if args.sample >= campaign.n_samples:
        raise campaigns.CampaignFileError(f"--sample {args.sample}: {campaign.path} has samples "
                                          f"0 to {campaign.n_samples - 1}.")
    check_outputs({"--trace": args.trace}, [campaign.path, campaign.system_path])
    row = campaigns.run_sample(campaign, args.sample, campaign.samples()[args.sample],
                               args.trace)
    print(json.dumps(row, indent=1))
    return 0 if row["finished"] else 1


@contextlib.contextmanager
def _client(args):
    """(client, description) of the cluster the samples run on; a local one is shut down
    on leaving."""
    from distributed import Client
    if args.scheduler:
        try:
            client = Client(args.scheduler, timeout=args.timeout)
        except (OSError, ValueError, TypeError) as e:
            raise campaigns.CampaignFileError(
                f"--scheduler {args.scheduler}: no Dask scheduler answered within "
                f"{args.timeout:g} s ({e}). Start one (`dask scheduler`, then `dask worker "
                f"ADDRESS`), give its tcp://host:port, or leave --scheduler out for a local "
                f"cluster.") from None
        with client:
            yield client, f"the cluster at {args.scheduler}"
        return
    n = args.workers or len(os.sched_getaffinity(0))
    with local_cluster(n) as cluster, Client(cluster) as client:
        yield client, f"a local cluster of {n} worker process{'es' * (n > 1)}"


#: Dask settings of the local cluster, which shares the cores with the samples: no
#: statistical profiler in the workers (it samples the running sample's stack every
#: 10 ms), the event-loop health tick every 1 s instead of 20 ms, the system and memory
#: monitors polled less often.  Idle CPU per second, measured on the 2-core development
#: machine: a worker 44 -> 5 ms, the scheduler and client process 42 -> 8 ms.
QUIET_CLUSTER = {"distributed.worker.profile.enabled": False,
                 "distributed.admin.tick.interval": "1s",
                 "distributed.admin.system-monitor.interval": "2s",
                 "distributed.worker.memory.monitor-interval": "1s"}


@contextlib.contextmanager
def local_cluster(n):
    """A LocalCluster on 127.0.0.1 of ``n`` single-threaded worker processes: samples are
    CPU-bound, and an FMU need not be thread-safe."""
    import dask
    from distributed import LocalCluster
    with dask.config.set(QUIET_CLUSTER), LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=":0", silence_logs=logging.CRITICAL) as cluster:
        yield cluster


#: [s] the shortest task worth sending: a Dask task costs the scheduler, client and
#: worker about 5 ms of CPU on the 2-core development machine (8 % of a 2 s linkage
#: sample), so samples shorter than this travel together.
TASK_S = 0.25
MAX_BATCH = 16
IN_FLIGHT = 2  # tasks per worker: one running, one waiting, none piling up in the scheduler


def run(client, campaign, samples, todo, write, on_row=None, batch=None):
    """Run the samples ``todo`` on ``client`` and ``write`` the rows of each task (a list)
    as they arrive; ``on_row(row)``, if given, sees each row after it is written.

    At most IN_FLIGHT tasks per worker are out at once.  A task holds ``batch``
    samples, or by default as many as last about TASK_S seconds by the median runtime
    so far (one sample per task at first, at most MAX_BATCH, and no more than an even
    share of what is left, so the last tasks end together): a killed campaign
    loses the running samples and at most about TASK_S of finished work per worker.
    A task that raises (a worker killed three times) is a failed row per sample with
    the error, so one sample never fails the campaign.
    """
    from distributed import as_completed
    pending, runtimes, futures = list(todo), [], {}
    done, workers = as_completed(), _WorkerCount(client)

    def top_up():
        while pending and len(futures) < IN_FLIGHT * workers():
            # near the end, smaller tasks, so that no worker idles while another runs a batch
            size = batch or min(_batch_size(runtimes),
                                -(-len(pending) // (IN_FLIGHT * workers())))
            chunk, pending[:size] = pending[:size], []
            future = client.submit(campaigns.run_samples, campaign,
                                   [(i, samples[i]) for i in chunk], pure=False)
            futures[future] = chunk
            done.add(future)
    top_up()
    for future in done:
        chunk = futures.pop(future)
        try:
            rows = future.result()
        except Exception as e:  # noqa: BLE001 - any task error is its samples' rows
            rows = [campaigns.failed_row(i, samples[i], f"task failed: {type(e).__name__}: {e}")
                    for i in chunk]
        write(rows)
        for row in rows:
            runtimes.append(row.get("runtime_s") or 0.0)
            if on_row:
                on_row(row)
        top_up()


class _WorkerCount:
    """The cluster's number of workers, asked of the scheduler at most every 5 s (each
    question is a round trip costing milliseconds)."""

    def __init__(self, client):
        self.client, self.count, self.asked = client, 1, -np.inf

    def __call__(self):
        if time.perf_counter() - self.asked > 5.0:
            self.count = max(1, len(self.client.scheduler_info()["workers"]))
            self.asked = time.perf_counter()
        return self.count


def _batch_size(runtimes):
    """Samples per task: enough to last TASK_S by the median runtime [s] so far."""
    if not runtimes:
        return 1
    median = max(float(np.median(runtimes)), 1e-6)
    return int(min(MAX_BATCH, max(1, np.ceil(TASK_S / median))))


class RowProgress:
    """Samples done, failed, rate [samples/s] and ETA [s] on one stderr line: an ``on_row``
    of ``run``, with ``finish`` to end the line."""

    def __init__(self, total, stream=None):
        self.total, self.stream = total, stream or sys.stderr
        self.done = self.failed = 0
        self.start = self.last = time.perf_counter()

    def __call__(self, row):
        self.done += 1
        self.failed += not row["finished"]
        now = time.perf_counter()
        if now - self.last < 0.5 and self.done < self.total:
            return
        self.last = now
        rate = self.done / (now - self.start)
        eta = (self.total - self.done) / rate
        self.stream.write(f"\r  {self.done}/{self.total} done, {self.failed} failed, "
                          f"{rate:.3g} samples/s, ETA {eta:.0f} s ")
        self.stream.flush()

    def finish(self):
        self.stream.write("\n")


def _summary(campaign, out, table, already, ran, where, report, wall):
    finished = table.column("finished").to_pylist()
    stable = table.column("stable").to_pylist()
    return {"campaign": str(campaign.path), "digest": campaign.digest, "outdir": str(out),
            "samples": campaign.n_samples, "rows": table.num_rows, "already_done": already,
            "ran": ran, "cluster": where, "finished": sum(finished), "stable": sum(stable),
            "report": str(report), "wall_s": wall}
