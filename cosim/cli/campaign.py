"""``cosim campaign``: run a campaign file's samples on Dask, resumably, and report.

    cosim campaign CAMPAIGN.toml -o OUTDIR [--scheduler tcp://host:port] [--workers N]
                   [--batch N] [--timeout S] [--json]
    cosim campaign CAMPAIGN.toml --sample ID [--trace run.mcap]   one sample, here, traced

Without ``--scheduler`` a ``dask.distributed.LocalCluster`` runs one single-threaded
worker process per core (or ``--workers``); with it, the samples go to that cluster
and nothing is started (its workers need linkage-cosim and the campaign's files at
the same paths).  Results go to OUTDIR as each sample finishes
(``cosim.workflows.campaign_results``); a rerun with the same OUTDIR runs only the samples
missing there.  Progress (done, failed, rate [samples/s], ETA [s]) is on stderr;
OUTDIR/report.md, report.html and their figures are written at the end (``cosim.workflows.campaign_report``).
"""
import json
import sys
import time

from .arguments import COUNT, NONNEGATIVE_WHOLE, number
from traces.files import check_outputs

from ..workflows import campaign as campaigns
from ..master.simulator import sigterm_as_interrupt
from ..workflows import campaign_runner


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
    p.add_argument("--timeout", type=number(0.0, above=True, maximum=3600.0), default=10.0,
                   metavar="S", help="[s] to wait for --scheduler to answer, and then for its "
                                     "first worker (default 10, at most 3600)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    p.set_defaults(func=cmd_campaign)


def cmd_campaign(args):
    from ..workflows.campaign_results import ResultsFolder
    start = time.perf_counter()
    campaign = campaigns.load_campaign(args.campaign)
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
        folder.open()
        if ran or not report.is_file():  # a rerun with nothing to run keeps the report
            from ..workflows.campaign_report import write_report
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
    if len(done) == campaign.n_samples:
        return len(done), 0, "none needed"
    with sigterm_as_interrupt(), campaign_runner.client(args) as (client, where):
        folder.open()  # only now that a cluster answered: a failed connection leaves nothing
        done = folder.done()
        todo = [i for i in range(campaign.n_samples) if i not in done]
        print(f"cosim campaign: {len(done)} of {campaign.n_samples} samples already in "
              f"{args.out}; running {len(todo)} on {where}", file=sys.stderr)
        progress = RowProgress(len(todo))
        campaign_runner.run(client, campaign, todo, folder.write, progress, args.batch)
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
    row = campaigns.run_sample(campaign, args.sample, campaign.sample(args.sample), args.trace)
    print(json.dumps(row, indent=1))
    return 0 if row["finished"] else 1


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
