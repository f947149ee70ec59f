"""A campaign's results folder: one Parquet file per finished sample, readable as a dataset.

    OUTDIR/campaign.json            which campaign the folder is for (its digest) and its size
    OUTDIR/samples/part-<id>.parquet     the rows of one Dask task (<id>: its first sample)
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


class ResultsFolder:
    """OUTDIR for ``campaign``, locked for this process; refuses another campaign's folder."""

    def __init__(self, outdir, campaign):
        self.outdir, self.campaign = Path(outdir), campaign
        self.schema = schema(campaign)
        self.samples = self.outdir / SAMPLES
        self._claim()
        self._lock = open(self.outdir / ".lock", "w")
        exclusive_lock(self._lock, self.outdir)
        self.samples.mkdir(exist_ok=True)
        for stale in self.samples.glob(".*.partial"):  # a write a killed campaign left
            stale.unlink()

    def _claim(self):
        manifest = self.outdir / MANIFEST
        mine = {"campaign_file": str(self.campaign.path), "digest": self.campaign.digest,
                "samples": self.campaign.n_samples, "campaign_text": self.campaign.text}
        if manifest.is_file():
            theirs = json.loads(manifest.read_text())
            if theirs.get("digest") != mine["digest"]:
                raise OutputError(
                    f"-o {self.outdir}: this folder holds the results of another campaign "
                    f"({theirs.get('campaign_file')}, digest {str(theirs.get('digest'))[:12]}; "
                    f"this one's {mine['digest'][:12]}: the campaign or its system file "
                    f"differs). Give a new folder, or remove this one to start over.")
            return
        if self.outdir.exists() and (not self.outdir.is_dir() or any(self.outdir.iterdir())):
            raise OutputError(f"-o {self.outdir}: exists and is not a campaign's results "
                              f"folder (no {MANIFEST}); give a new or empty folder.")
        if not self.outdir.parent.is_dir():
            raise OutputError(f"-o {self.outdir}: the folder {self.outdir.parent} does not "
                              f"exist.")
        self.outdir.mkdir(exist_ok=True)
        with atomic_output(manifest) as tmp:
            tmp.write_text(json.dumps(mine, indent=1))

    def done(self):
        """The ids of the samples whose rows are on disk."""
        return set(ds.dataset(self.samples, format="parquet", schema=self.schema).to_table(
            columns=["sample"]).column("sample").to_pylist())

    def write(self, rows):
        """Write the rows of one task, atomically, as ``samples/part-<first id>.parquet``."""
        columns = {f.name: [cell(row.get(f.name), f.type) for row in rows] for f in self.schema}
        table = pa.table(columns, schema=self.schema)
        with atomic_output(self.samples / f"part-{rows[0]['sample']:08d}.parquet") as tmp:
            pq.write_table(table, tmp)

    def table(self):
        """Every row on disk, sorted by sample id."""
        return read(self.outdir, self.schema)

    def close(self):
        self._lock.close()


def read(outdir, table_schema=None):
    """The rows of a results folder as a ``pyarrow.Table`` sorted by sample."""
    dataset = ds.dataset(Path(outdir) / SAMPLES, format="parquet", schema=table_schema)
    return dataset.to_table().sort_by("sample")
