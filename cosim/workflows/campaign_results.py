"""A campaign's results folder: one Parquet file per finished sample, readable as a dataset.

    OUTDIR/campaign.json            which campaign the folder is for (its digest) and its size
    OUTDIR/samples/part-<id>.parquet     the rows of one Dask task (<id>: its first sample;
                                    its metadata holds the campaign's digest)
    OUTDIR/.lock                    held while a campaign writes here

Each task's rows are written through ``traces.files.atomic_output`` as soon as they
arrive (one file per task, not per sample: a file costs about 3.7 ms here, 6 % of a
2 s sample), so a killed campaign loses only the tasks still running, and a rerun
finds exactly the samples done (a half-written file is a hidden ``.partial`` file,
never read); a sample is in one file only, as only samples without a row run.  The
schema is fixed by the campaign (``schema``), so files of finished and failed samples read as one table:
``pyarrow.dataset.dataset(OUTDIR / "samples", schema=schema(campaign))``.
"""
import json
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from traces.files import OutputError, atomic_output, exclusive_lock

MANIFEST = "campaign.json"
SAMPLES = "samples"


def schema(campaign):
    """The columns of a campaign's rows, in order (``cosim.workflows.campaign`` docstring)."""
    fields = [("sample", pa.int64())]
    fields += [(path, _value_type(d.values)) for path, d in campaign.vary.items()]
    fields += [("finished", pa.bool_()), ("stable", pa.bool_()), ("stopped_at_s", pa.float64()),
               ("message", pa.string())]
    if campaign.tracking:
        fields += [(f"tracking.{p}", pa.float64()) for p in campaign.tracking["positions"]]
    fields += [(f"max_abs.{p}", pa.float64()) for p in campaign.max_abs]
    fields += [("gain_tolerance_low", pa.float64()), ("gain_tolerance_high", pa.float64()),
               ("runtime_s", pa.float64()), ("worker", pa.string()), ("host", pa.string()),
               ("versions", pa.string())]
    return pa.schema(fields)


def _value_type(values):
    """float64 for drawn numbers; for choices and grids the type all values share
    (bool, int64, float64 or string), else a JSON string (e.g. lists)."""
    if values is None:
        return pa.float64()
    kinds = {type(v) for v in values}
    for types, arrow in (({bool}, pa.bool_()), ({int}, pa.int64()), ({int, float}, pa.float64()),
                         ({str}, pa.string())):
        if kinds <= types:
            return arrow
    return pa.string()


def cell(value, arrow_type):
    """A row's value as its column stores it (lists and tables as JSON text)."""
    if arrow_type == pa.string() and value is not None and not isinstance(value, str):
        return json.dumps(value)
    return value


#: The name of a file of rows this module writes; anything else in samples/ is refused.
PART = re.compile(r"part-(\d{8,})\.parquet")
#: The Parquet key-value metadata that ties a file of rows to its campaign's digest.
DIGEST_KEY = b"cosim.campaign_digest"


class ResultsFolder:
    """OUTDIR for ``campaign``: refuses another campaign's folder at once, and writes
    nothing until ``open`` (after the cluster answered), which creates and locks it.
    An existing folder of this campaign is opened at once."""

    def __init__(self, outdir, campaign):
        self.outdir, self.campaign = Path(outdir), campaign
        self.schema = schema(campaign)
        self.samples = self.outdir / SAMPLES
        self.manifest = self.outdir / MANIFEST
        self._lock = None
        self._check_claim()
        if self.manifest.is_file():
            self.open()

    def _check_claim(self):
        if self.manifest.is_file():
            try:
                theirs = json.loads(self.manifest.read_text())
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                theirs = f"not JSON ({e})"
            if not isinstance(theirs, dict):
                raise OutputError(f"-o {self.outdir}: {self.manifest} is not a campaign "
                                  f"manifest ({str(theirs)[:80]}); give a new folder.")
            if theirs.get("digest") != self.campaign.digest:
                raise OutputError(
                    f"-o {self.outdir}: this folder holds the results of another campaign "
                    f"({theirs.get('campaign_file')}, digest {str(theirs.get('digest'))[:12]}; "
                    f"this one's {self.campaign.digest[:12]}: the campaign or a file it reads "
                    f"differs). Give a new folder, or remove this one to start over.")
            return
        if self.outdir.exists() and (not self.outdir.is_dir() or any(self.outdir.iterdir())):
            raise OutputError(f"-o {self.outdir}: exists and is not a campaign's results "
                              f"folder (no {MANIFEST}); give a new or empty folder.")
        if not self.outdir.parent.is_dir():
            raise OutputError(f"-o {self.outdir}: the folder {self.outdir.parent} does not "
                              f"exist.")

    def open(self):
        """Create the folder and its manifest if new, and lock it for this process."""
        if self._lock is not None:
            return
        if not self.manifest.is_file():
            self.outdir.mkdir(exist_ok=True)
            mine = {"campaign_file": str(self.campaign.path), "digest": self.campaign.digest,
                    "samples": self.campaign.n_samples, "campaign_text": self.campaign.text}
            with atomic_output(self.manifest) as tmp:
                tmp.write_text(json.dumps(mine, indent=1))
        self._lock = open(self.outdir / ".lock", "w")
        exclusive_lock(self._lock, self.outdir)
        self.samples.mkdir(exist_ok=True)
        for stale in self.samples.glob(".*.partial"):  # a write a killed campaign left
            stale.unlink()

    def done(self):
        """The ids of the samples whose rows are on disk; a file this campaign did not
        write, or a sample in two files, is refused by name."""
        where = {}
        for f in sorted(self.samples.iterdir()) if self.samples.is_dir() else ():
            if f.name.startswith(".") and f.name.endswith(".partial"):
                continue
            for sample in self._samples_in(f):
                if sample in where:
                    raise OutputError(f"{self.samples}: sample {sample} is in both "
                                      f"{where[sample].name} and {f.name}; remove one.")
                where[sample] = f
        return set(where)

    def _samples_in(self, f):
        foreign = f"{f}: not a file of rows this campaign wrote"
        fix = f"move it out of {self.samples} (its files are part-<8 digits>.parquet)"
        if not PART.fullmatch(f.name) or not f.is_file():
            raise OutputError(f"{foreign}; {fix}.")
        try:
            written = pq.read_schema(f)
            rows = pq.read_table(f, columns=["sample"]).column("sample").to_pylist()
        except (pa.ArrowException, OSError, KeyError) as e:
            raise OutputError(f"{foreign} ({type(e).__name__}: {e}); {fix}.") from None
        digest = (written.metadata or {}).get(DIGEST_KEY, b"").decode(errors="replace")
        if digest != self.campaign.digest:
            raise OutputError(f"{foreign}: its campaign digest is {digest[:12] or 'missing'}, "
                              f"this one's {self.campaign.digest[:12]}; {fix}.")
        return rows

    def write(self, rows):
        """Write the rows of one task, atomically, as ``samples/part-<first id>.parquet``."""
        columns = {f.name: [cell(row.get(f.name), f.type) for row in rows] for f in self.schema}
        table = pa.table(columns, schema=self.schema.with_metadata(
            {DIGEST_KEY: self.campaign.digest.encode()}))
        with atomic_output(self.samples / f"part-{rows[0]['sample']:08d}.parquet") as tmp:
            pq.write_table(table, tmp)

    def table(self):
        """Every row on disk, sorted by sample id."""
        return read(self.outdir, self.schema)

    def close(self):
        if self._lock is not None:
            self._lock.close()


def read(outdir, table_schema=None):
    """The rows of a results folder as a ``pyarrow.Table`` sorted by sample."""
    dataset = ds.dataset(Path(outdir) / SAMPLES, format="parquet", schema=table_schema)
    return dataset.to_table().sort_by("sample")
