"""The campaign runner: a Dask client (a LocalCluster by default), and the samples run on
it in batches, as they finish (``cosim.workflows.campaign`` says what a sample is)."""
import contextlib
import logging
import os
import threading
import time

import numpy as np

from . import campaign as campaigns


@contextlib.contextmanager
def client(args):
    """(client, description) of the cluster the samples run on; a local one is shut down
    on leaving."""
    from distributed import Client
    if args.scheduler:
        with _remote(args.scheduler, args.timeout) as client:
            yield client, f"the cluster at {args.scheduler}"
        return
    n = args.workers or len(os.sched_getaffinity(0))
    with local_cluster(n) as cluster, Client(cluster) as client:
        yield client, f"a local cluster of {n} worker process{'es' * (n > 1)}"


@contextlib.contextmanager
def _remote(address, timeout):
    """A client of the scheduler at ``address`` that answered within ``timeout`` [s] and
    has a worker within ``timeout`` more; CampaignFileError otherwise."""
    from distributed import Client
    hint = ("Start one (`dask scheduler`, then `dask worker ADDRESS`), give its "
            "tcp://host:port, or leave --scheduler out for a local cluster.")
    # Client's own timeout does not cover a server that accepts the connection and never
    # answers: the wait is bounded here, in a thread left behind if it hangs.
    box = {}

    def connect():
        try:
            box["client"] = Client(address, timeout=timeout)
        except Exception as e:  # noqa: BLE001 - whatever answered there, it is no scheduler
            box["error"] = f"{type(e).__name__}: {e}"
    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(timeout + 1.0)
    if "client" not in box:
        why = box.get("error", "no answer")
        raise campaigns.CampaignFileError(f"--scheduler {address}: no Dask scheduler answered "
                                          f"within {timeout:g} s ({why}). {hint}")
    with box["client"] as client:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise campaigns.CampaignFileError(
                f"--scheduler {address}: the scheduler answered but has no worker after "
                f"{timeout:g} s; start one (`dask worker {address}`) or give --timeout "
                f"longer.") from None
        yield client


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


def run(client, campaign, todo, write, on_row=None, batch=None):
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
                                   [(i, campaign.sample(i)) for i in chunk], pure=False)
            futures[future] = chunk
            done.add(future)
    top_up()
    for future in done:
        chunk = futures.pop(future)
        try:
            rows = future.result()
        except Exception as e:  # noqa: BLE001 - any task error is its samples' rows
            rows = [campaigns.failed_row(i, campaign.sample(i), f"task failed: {type(e).__name__}: {e}")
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
