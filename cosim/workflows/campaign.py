"""Campaign files (TOML) and the run of one sample: Monte Carlo and grid studies over
co-simulations.  ``cosim campaign`` (``cosim.cli.campaign``) runs the samples on Dask.

Example::

    system = "linkage_closed_loop.toml"   # the closed loop each sample runs (relative to this file)
    stop_time = 2.0                       # [s] simulated per sample
    samples = 200                         # Monte Carlo draws; or kind = "grid"
    seed = 1
    [vary]                                # a path in the system file -> a distribution
    "blocks.plant.parameters.m2" = { uniform = [1.8, 2.2] }
    "blocks.plant.parameters.acc_n_scale_error" = { normal = [0.0, 0.05] }
    "design.timing" = { choice = ["paper", "delayed"] }
    [design]                              # optional: each sample designs its controller
    block = "controller"                  # the block the designed controller replaces
    model = "TwoBarLinkage"               # a model file (relative to this file) or a plant's true model
    R = 1e-6
    [metrics]
    max_abs = ["controller.u1", "controller.u2"]   # default: the outputs of the controllers
    stable_below = 1.0                    # default 1: tracking error ratio a stable loop stays under
    [metrics.tracking]
    positions = ["plant.X", "plant.Y"]
    references = ["reference.r1", "reference.r2"]
    last = 1.0

A ``[vary]`` path starts with ``blocks.`` (a key of a block's table, e.g. an FMU
parameter; missing tables such as ``parameters`` are created), is ``coupling``, or
starts with ``design.`` (a key of the ``[design]`` table, ``DESIGN_KEYS``).  With
``kind = "grid"`` each path maps to a list of values and the samples are every
combination, the first path varying slowest.

Sample i of a Monte Carlo campaign draws its values, path by path in the file's
order, from ``numpy.random.default_rng(SeedSequence(seed).spawn(samples)[i])``,
so its values (and its result) depend neither on the worker nor on the order.

Metrics of a sample (``run_sample``), with e = (p - p(0)) - r for position port
p and reference port r (the plant starts at rest, so p(0) is its equilibrium):

- ``tracking.<p>``: RMS(e) / RMS(r) over the last M = round(last / step_size)
  recorded steps, k = N - M + 1 .. N (N = stop_time / step_size) [1];
- ``finished``: the run reached stop_time; ``stopped_at_s`` [s]; ``message``: why
  not (the FMU's log, e.g. a diverged state), or why the sample was refused (e.g. a
  design its own analysis finds unstable under the system's coupling: it is not run);
- ``stable``: finished and every ``tracking`` below ``stable_below``;
- ``max_abs.<port>``: max |value| over the recorded steps (the controller's torques
  [N.m] by default);
- ``gain_tolerance_low``, ``gain_tolerance_high`` [1]: when designed, the accelerometer
  gain errors d (C_acc, D_acc x (1 + d)) the design's own analysis predicts the loop
  survives under the system's coupling (``controllers.robustness``, "strict");
- ``runtime_s`` [s]: the sample's wall time on its worker (design, build, run).
"""
import functools
import hashlib
import json
import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import examples
from ..files import system as systems
from ..files.examples import CAMPAIGNS
from ..master.diagram import COUPLINGS
from ..fmi.base import FmuError
from ..master.simulator import SimulationStopped, simulate, step_count
from controllers.timing import TIMINGS
from controllers.weights import POSITION_UNITS

#: the bundled campaigns (cosim campaign NAME finds them by name)
_TOP_KEYS = {"system", "stop_time", "samples", "kind", "seed", "vary", "design", "metrics"}
KINDS = ("monte-carlo", "grid")
DISTRIBUTIONS = {"uniform": "[low, high]", "normal": "[mean, std]", "choice": "[v1, v2, ...]"}
def _number(low=-math.inf, above=False):
    """A check of a finite number >= ``low`` (> with ``above``), booleans excluded."""
    return lambda v: not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(
        v) and (v > low if above else v >= low)


def _one_of(*values):
    return lambda v: any(v == x and type(v) is type(x) for x in values)


_ANY_NUMBER, _POSITIVE = _number(), _number(0.0, above=True)
_TEXT = lambda v: isinstance(v, str)  # noqa: E731 - one of the checks of the table below
#: The [design] table's keys (where the controller goes and ``cosim design``'s options):
#: the values each takes, and its check; "block" must also be a state_space block.
DESIGN_KEYS = {"block": ("a state_space block of the system", _TEXT),
               "model": ("a model file or a plant name", _TEXT),
               "ts": ("a positive number of seconds", _POSITIVE),
               "timing": (" or ".join(map(repr, TIMINGS)), _one_of(*TIMINGS)),
               "mixed": ("true or false", _one_of(True, False)),
               "mixed_robust": ("true or false", _one_of(True, False)),
               "R": ("a positive number", _POSITIVE),
               "D2": ("a positive number [m/s^2]", _POSITIVE),
               "eps": ("a positive number", _POSITIVE),
               "wcs_gain": ("a number >= 0", _number(0.0)),
               "ws_zero": ("a finite number", _ANY_NUMBER),
               "position_unit": (" or ".join(map(repr, POSITION_UNITS)),
                                 _one_of(*POSITION_UNITS))}
#: The most samples a campaign may have: its table of rows (about 1 kB each) and the
#: list of samples to run stay within a few GB.
MAX_SAMPLES = 1_000_000
ROW_BYTES = 1000
_METRIC_KEYS = {"tracking", "max_abs", "stable_below"}
_TRACKING_KEYS = {"positions", "references", "last"}


class CampaignFileError(systems.SystemFileError):
    """A campaign file that cannot run; the message names the file, the field and the fix."""


@dataclass(frozen=True)
class Distribution:
    """One [vary] entry: ``kind`` in DISTRIBUTIONS (or "grid") and its ``args``."""

    kind: str
    args: tuple

    def draw(self, rng):
        """One value from ``rng`` (a numpy Generator), as a plain Python value."""
        if self.kind == "uniform":
            return float(rng.uniform(*self.args))
        if self.kind == "normal":
            return float(rng.normal(*self.args))
        return self.args[int(rng.integers(len(self.args)))]

    @property
    def values(self):
        """The values a sample can take, for a choice or a grid (None otherwise)."""
        return self.args if self.kind in ("choice", "grid") else None


@dataclass
class Campaign:
    """A checked campaign file; ``samples()`` lists every sample's drawn values."""

    path: Path
    text: str
    system_path: Path
    stop_time: float
    kind: str
    n_samples: int
    seed: int
    vary: dict
    design: dict = None
    #: {"positions": [...], "references": [...], "last": s} or None
    tracking: dict = None
    max_abs: list = field(default_factory=list)
    stable_below: float = 1.0

    #: SHA-256 of the campaign file and of every file it reads (``input_digest``): an
    #: OUTDIR's identity
    digest: str = ""

    def sample(self, i):
        """{path: value} of sample ``i`` (0 .. n_samples - 1), computed on its own: the
        i-th combination of a grid, or the draws of SeedSequence(seed).spawn(n)[i]."""
        if self.kind == "grid":
            combo = []
            for d in reversed(self.vary.values()):  # the first path varies slowest
                i, j = divmod(i, len(d.values))
                combo.append(d.values[j])
            return dict(zip(self.vary, reversed(combo)))
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(i,)))
        return {p: d.draw(rng) for p, d in self.vary.items()}

    def samples(self):
        """[{path: value}] for samples 0 .. n_samples - 1."""
        return [self.sample(i) for i in range(self.n_samples)]

    def input_files(self):
        """The files a sample reads: the system file, its blocks' files, the design's
        model file."""
        files = systems.load_system_file(self.system_path).input_files()
        if self.design and Path(self.design["model"]).is_file():
            files.append(Path(self.design["model"]))
        return files


def input_digest(text, files):
    """SHA-256 of a campaign's ``text`` and the paths and contents of its input ``files``:
    a resume runs only where every input is the same, byte for byte."""
    h = hashlib.sha256(text.encode())
    for f in files:
        h.update(str(Path(f).resolve()).encode() + b"\0")
        h.update(hashlib.sha256(Path(f).read_bytes()).digest())
    return h.hexdigest()


def resolve(name):
    """A campaign file's path, or a bundled campaign's name (``cosim.files.examples.resolve``)."""
    return examples.resolve(name, CAMPAIGNS, "Campaign file", CampaignFileError)


def load_campaign(path):
    """Parse and check a campaign file (a path or a bundled name); the system is built once
    per [vary] path to check it."""
    path = resolve(path).resolve()  # absolute: workers elsewhere (another cwd) find the files
    try:
        text, data = systems.read_toml(path, "Campaign file")
        systems.no_unknown_keys(path, "the top level", data, _TOP_KEYS)
    except systems.SystemFileError as e:
        raise CampaignFileError(str(e)) from None
    system_path = _system_path(path, data)
    system = systems.load_system_file(system_path)
    kind = data.get("kind", "monte-carlo")
    if kind not in KINDS:
        raise CampaignFileError(f"{path}: kind = {kind!r}; valid: {', '.join(map(repr, KINDS))}.")
    vary = _vary_table(path, data.get("vary"), kind)
    campaign = Campaign(path, text, system_path, _stop_time(path, data, system), kind,
                        _sample_count(path, data, kind, vary), _seed(path, data), vary,
                        _design_table(path, data.get("design"), system, vary))
    _metrics_table(path, campaign, data.get("metrics", {}), system.step_size)
    _check_against_system(campaign)
    campaign.digest = input_digest(text, campaign.input_files())
    return campaign


def _system_path(path, data):
    if not isinstance(data.get("system"), str):
        raise CampaignFileError(f"{path}: system = {data.get('system')!r}; give the system "
                                f"file each sample runs, e.g. system = \"closed_loop.toml\" "
                                f"(relative to the campaign file), or a bundled example name.")
    candidate = path.parent / data["system"]
    if candidate.is_file():
        return candidate
    from ..files.examples import resolve_system
    try:
        return resolve_system(data["system"])
    except systems.SystemFileError as e:
        raise CampaignFileError(f"{path}: system: {e}") from None


def _stop_time(path, data, system):
    if system.start_time != 0:
        raise CampaignFileError(f"{path}: its system {system.path.name} has start_time = "
                                f"{system.start_time:g} s; a campaign's samples run from t = 0 "
                                f"(stop_time is the simulated time of each), so remove it.")
    stop = data.get("stop_time", system.stop_time)
    if isinstance(stop, bool) or not isinstance(stop, (int, float)):
        raise CampaignFileError(f"{path}: stop_time = {stop!r}; give the simulated time of each "
                                f"sample, a positive number of seconds.")
    try:
        step_count(stop, system.step_size)
    except ValueError as e:
        raise CampaignFileError(f"{path}: {e}") from None
    return float(stop)


def _sample_count(path, data, kind, vary):
    if kind == "grid":
        if "samples" in data:
            raise CampaignFileError(f"{path}: samples with kind = \"grid\"; a grid runs every "
                                    f"combination of the [vary] lists once, remove samples.")
        n = math.prod(len(d.values) for d in vary.values())  # Python ints: no wrap-around
        sizes = " x ".join(str(len(d.values)) for d in vary.values())
        return _bounded(path, n, f"the grid has {sizes} = {n} combinations",
                        "give fewer values, or split the grid into campaigns")
    n = data.get("samples")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise CampaignFileError(f"{path}: samples = {n!r}; give the number of Monte Carlo "
                                f"draws, a whole number from 1 to {MAX_SAMPLES}.")
    return _bounded(path, n, f"samples = {n}", "give fewer, or split the campaign")


def _bounded(path, n, what, fix):
    """``n`` if at most MAX_SAMPLES and its rows fit in half the memory free now."""
    free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if n > MAX_SAMPLES or n * ROW_BYTES > free / 2:
        raise CampaignFileError(f"{path}: {what}; at most {MAX_SAMPLES} samples run in one "
                                f"campaign, and their rows (about {ROW_BYTES} bytes each) must "
                                f"fit in half the {free / 1e9:.3g} GB of memory free now: "
                                f"{fix}.")
    return n


def _seed(path, data):
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CampaignFileError(f"{path}: seed = {seed!r}; give a whole number >= 0.")
    return seed


def _vary_table(path, table, kind):
    if not isinstance(table, dict) or not table:
        raise CampaignFileError(f"{path}: no [vary] table; map system-file paths to "
                                f"distributions, e.g. \"blocks.plant.parameters.m2\" = "
                                f"{{ uniform = [1.8, 2.2] }}.")
    out = {}
    for key, spec in table.items():
        if not (key == "coupling" or key.startswith(("blocks.", "design."))) or key.endswith(
                ".") or key == "design.":
            raise CampaignFileError(f"{path}: [vary] \"{key}\": a path starts with blocks.<name>. "
                                    f"(a key of a block's table), is coupling, or starts with "
                                    f"design. (a key of the [design] table).")
        out[key] = _grid(path, key, spec) if kind == "grid" else _distribution(path, key, spec)
    return out


def _grid(path, key, values):
    if not isinstance(values, list) or not values:
        raise CampaignFileError(f"{path}: [vary] \"{key}\" = {values!r}; with kind = \"grid\" "
                                f"give the list of values, e.g. [1e-6, 1e-5].")
    return Distribution("grid", tuple(values))


def _distribution(path, key, spec):
    valid = ", ".join(f"{{ {k} = {v} }}" for k, v in DISTRIBUTIONS.items())
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise CampaignFileError(f"{path}: [vary] \"{key}\" = {spec!r}; give one of {valid}.")
    kind, args = next(iter(spec.items()))
    if not isinstance(args, list) or not args:
        raise CampaignFileError(f"{path}: [vary] \"{key}\": {kind} = {args!r}; give "
                                f"{DISTRIBUTIONS[kind]}.")
    if kind == "choice":
        return Distribution(kind, tuple(args))
    numbers = len(args) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                     and np.isfinite(a) for a in args)
    if not numbers or (kind == "uniform" and not args[0] < args[1]) or (
            kind == "normal" and args[1] < 0):
        rule = "low < high" if kind == "uniform" else "std >= 0"
        raise CampaignFileError(f"{path}: [vary] \"{key}\": {kind} = {args!r}; give "
                                f"{DISTRIBUTIONS[kind]}, two finite numbers with {rule}.")
    return Distribution(kind, tuple(float(a) for a in args))


def _design_table(path, table, system, vary):
    varied = [k for k in vary if k.startswith("design.")]
    if table is None:
        if varied:
            raise CampaignFileError(f"{path}: [vary] \"{varied[0]}\" but no [design] table; "
                                    f"add one with model (a model file or a plant name) and "
                                    f"the design options.")
        return None
    if not isinstance(table, dict):
        raise CampaignFileError(f"{path}: design = {table!r}; it is a table, [design].")
    for key in list(table) + [k.removeprefix("design.") for k in varied]:
        if key not in DESIGN_KEYS:
            raise CampaignFileError(f"{path}: [design] key {key!r} is unknown; valid keys: "
                                    f"{', '.join(sorted(DESIGN_KEYS))}.")
    design = {"block": "controller", "ts": system.step_size, **table}
    for key, value in {"block": design["block"], **table}.items():
        _check_design_value(path, f"[design] {key}", key, value, system)
    for key in varied:
        _check_design_distribution(path, key, vary[key], system)
    if "model" not in design:
        raise CampaignFileError(f"{path}: [design] has no model; give a model file (relative "
                                f"to the campaign file) or a bundled plant name, e.g. "
                                f"model = \"TwoBarLinkage\" (its true linear model).")
    from controllers.model import load_model

    from ..files.study import is_plant_name
    try:  # once here, so that a wrong model is one message, not a refused row per sample
        if not is_plant_name(design["model"], path.parent):  # made on the workers
            design["model"] = str(path.parent / design["model"])
            load_model(design["model"])
    except (ValueError, OSError) as e:
        raise CampaignFileError(f"{path}: [design] model = {table['model']!r}: {e}") from None
    return design


def _check_design_value(path, where, key, value, system):
    rule, check = DESIGN_KEYS[key]
    ok = check(value)
    if ok and key == "block":
        blocks = [n for n, b in system.blocks.items() if b["type"] == "state_space"]
        ok, rule = value in blocks, f"a state_space block of {system.path}: {', '.join(blocks)}"
    if ok and key == "ts":  # the master steps a state-space block once per step
        ok = abs(value - system.step_size) <= 1e-12 * system.step_size
        rule = f"{system.step_size} s, the step_size of {system.path}"
    if not ok:
        raise CampaignFileError(f"{path}: {where} = {value!r}; valid: {rule}.")


def _check_design_distribution(path, key, dist, system):
    """Every value a design.* path can take is valid: each choice or grid value, both
    bounds of a uniform; a normal only where any finite number is."""
    name = key.removeprefix("design.")
    rule, check = DESIGN_KEYS[name]
    if dist.kind == "normal" and check is not _ANY_NUMBER:
        raise CampaignFileError(f"{path}: [vary] \"{key}\": a normal draws any number, but "
                                f"{name} must be {rule}; give a uniform or a choice.")
    for value in dist.values or dist.args:
        _check_design_value(path, f"[vary] \"{key}\": value", name, value, system)


def _metrics_table(path, campaign, table, step_size):
    if not isinstance(table, dict):
        raise CampaignFileError(f"{path}: metrics = {table!r}; it is a table, [metrics].")
    unknown = sorted(set(table) - _METRIC_KEYS)
    if unknown:
        raise CampaignFileError(f"{path}: unknown key(s) {', '.join(unknown)} in [metrics]; "
                                f"valid keys: {', '.join(sorted(_METRIC_KEYS))}.")
    tracking = table.get("tracking")
    if tracking is not None:
        ok = isinstance(tracking, dict) and set(tracking) == _TRACKING_KEYS and all(
            isinstance(tracking[k], list) and tracking[k] and all(isinstance(p, str)
                                                                  for p in tracking[k])
            for k in ("positions", "references")) and len(tracking["positions"]) == len(
            tracking["references"])
        last = tracking.get("last") if isinstance(tracking, dict) else None
        if not ok or isinstance(last, bool) or not isinstance(last, (int, float)) or not (
                step_size <= last <= campaign.stop_time):
            raise CampaignFileError(
                f"{path}: [metrics] tracking = {tracking!r}; give positions and references (as "
                f"many \"block.port\" names each) and last, the seconds at the end the RMS is "
                f"taken over (from one step, {step_size:g} s, to stop_time = "
                f"{campaign.stop_time:g} s).")
        campaign.tracking = {**tracking, "last": float(last)}
    max_abs = table.get("max_abs")
    if max_abs is not None and (not isinstance(max_abs, list) or not all(
            isinstance(p, str) for p in max_abs)):
        raise CampaignFileError(f"{path}: [metrics] max_abs = {max_abs!r}; give a list of "
                                f"\"block.port\" names.")
    campaign.max_abs = max_abs
    stable = table.get("stable_below", 1.0)
    if isinstance(stable, bool) or not isinstance(stable, (int, float)) or not stable > 0:
        raise CampaignFileError(f"{path}: [metrics] stable_below = {stable!r}; give a positive "
                                f"tracking error ratio (1: the error as large as the command).")
    campaign.stable_below = float(stable)


def _check_against_system(campaign):
    """Before any sample runs: each [vary] path on its own, with its first possible value,
    must give a system that builds and runs one step, and all the design.* paths' first
    values together a controller that designs and builds into it (``prepare``, as a
    sample does) and runs one step; the metrics' ports must exist.  Fills the default
    ``max_abs``."""
    first = campaign.sample(0) if campaign.kind == "grid" else {
        p: (d.values[0] if d.values else d.args[0]) for p, d in campaign.vary.items()}
    design = {k: v for k, v in first.items() if k.startswith("design.")}
    checks = [({key: value}, f"[vary] \"{key}\"") for key, value in first.items()
              if not key.startswith("design.")]
    checks.append((design, "[design]" + "".join(f", {k} = {v!r}" for k, v in design.items())))
    for values, where in checks:
        try:
            system, _, _, diagram = prepare(campaign, values)
            simulate(diagram, system.step_size, system.step_size, keep=None)  # one step
        except (systems.SystemFileError, ValueError, FmuError) as e:
            raise CampaignFileError(f"{campaign.path}: {where}: {e}") from None
        except SimulationStopped as e:  # the FMU refused its start values or first step
            raise CampaignFileError(f"{campaign.path}: {where}: {e.__cause__ or e}") from None
    columns = [f"{b.name}.{p}" for b in diagram.order for p in b.outputs]
    if campaign.max_abs is None:
        campaign.max_abs = [f"{n}.{p}" for n, spec in system.blocks.items()
                            if spec["type"] == "state_space"
                            for p in _outputs(diagram, n)]
    ports = campaign.max_abs + (campaign.tracking["positions"] + campaign.tracking["references"]
                                if campaign.tracking else [])
    missing = [p for p in ports if p not in columns]
    if missing:
        raise CampaignFileError(f"{campaign.path}: [metrics]: no output port "
                                f"{', '.join(missing)} in {campaign.system_path.name}; its "
                                f"outputs: {', '.join(columns)}.")


def _outputs(diagram, name):
    return next(b.outputs for b in diagram.order if b.name == name)


def apply(system, values):
    """Set the drawn ``values`` ({path: value}) in the loaded ``system`` (its dicts), in
    place; design.* paths are left to ``design_options``.  Returns the blocks touched."""
    touched = []
    for key, value in values.items():
        if key == "coupling":
            if value not in COUPLINGS:
                raise systems.SystemFileError(f"coupling = {value!r}; valid: "
                                              f"{', '.join(map(repr, COUPLINGS))}")
            system.coupling = value
            continue
        if not key.startswith("blocks."):
            continue
        name, *keys = key.removeprefix("blocks.").split(".")
        if name not in system.blocks:
            raise systems.SystemFileError(f"blocks.{name}: no such block in {system.path} "
                                          f"(blocks: {', '.join(system.blocks)})")
        if not keys:
            raise systems.SystemFileError(f"{key} is a block; give a key of its table, e.g. "
                                          f"{key}.parameters.<name> for an FMU parameter")
        table = system.blocks[name]
        for k in keys[:-1]:
            table = table.setdefault(k, {})
            if not isinstance(table, dict):
                raise systems.SystemFileError(f"{key}: {k} is not a table in {system.path}")
        table[keys[-1]] = value
        touched.append(name)
    return touched


def design_options(campaign, values):
    """The [design] table with the sample's design.* values (None without a design)."""
    if campaign.design is None:
        return None
    return {**campaign.design, **{k.removeprefix("design."): v for k, v in values.items()
                                  if k.startswith("design.")}}


def run_samples(campaign, items):
    """``run_sample`` for each (sample, values) of ``items``: one Dask task's rows.  An
    unexpected error in one sample is that sample's failed row, not the batch's."""
    rows = []
    for sample, values in items:
        try:
            rows.append(run_sample(campaign, sample, values))
        except Exception as e:  # noqa: BLE001 - a bug in one sample must not lose the others
            rows.append(failed_row(sample, values, f"error: {type(e).__name__}: {e}"))
    return rows


def failed_row(sample, values, message):
    """The row of a sample that produced nothing but ``message``."""
    return {"sample": sample, **values, "finished": False, "stable": False,
            "stopped_at_s": 0.0, "message": message}


def run_sample(campaign, sample, values, trace=None):
    """Run sample ``sample`` with its drawn ``values``; never raises for a failed run.

    ``trace``: an MCAP file to record every step of the run to (``cosim campaign
    --sample``); campaigns run without.

    Returns
    -------
    dict
        One result row (module docstring): the id, the values, the metrics, the worker,
        host and versions.  A run the FMU stopped (e.g. a diverged state) or a design
        that was refused is a row with ``finished`` False and the ``message``.
    """
    start = time.perf_counter()
    row = failed_row(sample, values, None)
    try:
        system, _, controller, diagram = prepare(campaign, values)
        row.update(_run(campaign, system, controller, diagram, trace))
    except (systems.SystemFileError, ValueError, FmuError) as e:  # refused before running
        row["message"] = f"refused: {e}"
    row.update(runtime_s=time.perf_counter() - start, **_where())
    return row


def prepare(campaign, values):
    """What a sample with ``values`` runs: (the system with them applied, the design
    options, the designed controller or None, the built diagram)."""
    system = systems.load_system_file(campaign.system_path)
    apply(system, values)
    options = design_options(campaign, values)
    controller = _designed(**options) if options else None
    return system, options, controller, _build(system, options, controller)


def _run(campaign, system, controller, diagram, trace):
    """Simulate the built ``diagram`` and measure."""
    out = {}
    if controller is not None:
        _refuse_unstable(controller, system.coupling)
        out.update(_tolerance(controller, system.coupling))
    try:
        result = simulate(diagram, system.step_size, campaign.stop_time, keep="all", trace=trace,
                          metadata={"campaign_file": campaign.text,
                                    "campaign_path": str(campaign.path)},
                          scene=system.trace_scene() if trace else None)
        out.update(finished=True)
    except SimulationStopped as e:
        if isinstance(e.__cause__, KeyboardInterrupt):  # Ctrl-C or SIGTERM: not a result
            raise
        result = e.result
        out.update(message=str(e.__cause__ or e))
    out["stopped_at_s"] = float(result.time[-1]) if len(result.time) else 0.0
    out.update(_metrics(campaign, system, result, out.get("finished", False)))
    return out


def _build(system, options, controller):
    if controller is None:
        return system.build()
    from ..master.blocks import controller_block
    from ..master.diagram import Diagram
    name = options["block"]
    blocks = system.build(only=[n for n in system.blocks if n != name])
    blocks[name] = controller_block(controller, name)
    return Diagram([blocks[n] for n in system.blocks], system.connections, system.coupling)


def _metrics(campaign, system, result, finished):
    out = {f"max_abs.{p}": float(np.max(np.abs(result[p]))) if len(result.time) else None
           for p in campaign.max_abs}
    if campaign.tracking is None:
        out["stable"] = finished
        return out
    ratios = tracking_errors(result, campaign.tracking, system.step_size) if finished else \
        [None] * len(campaign.tracking["positions"])
    out.update({f"tracking.{p}": r for p, r in zip(campaign.tracking["positions"], ratios)})
    out["stable"] = finished and all(r < campaign.stable_below for r in ratios)
    return out


def tracking_errors(result, tracking, step_size):
    """RMS(e) / RMS(r) per position port over the last round(last / step_size) steps, with
    e = (p - p(0)) - r (module docstring)."""
    from controllers.analysis import tracking_ratio
    m = int(round(tracking["last"] / step_size))
    return [float(tracking_ratio((result[p] - result[p][0]) - result[r], result[r], m))
            for p, r in zip(tracking["positions"], tracking["references"])]


def _refuse_unstable(controller, coupling):
    """A design whose own analysis finds the loop unstable under the system's ``coupling``
    is refused (its run would only diverge): ValueError, the sample's "refused" row."""
    from controllers import robustness_report
    loop = robustness_report.of(controller).couplings[coupling]
    if not loop.stable:
        raise ValueError(f"the design's own analysis finds the loop unstable under {coupling} "
                         f"coupling, the system's (rho(A_cl) = 1 + "
                         f"{loop.closed_loop_spectral_radius - 1:.3g}); a run would diverge.")


def _tolerance(controller, coupling):
    """The accelerometer gain-error range the design predicts under ``coupling`` (None,
    None where the design's own loop is unstable there)."""
    from controllers import robustness_report
    gains = robustness_report.of(controller).couplings[coupling].acc_gain_error_range
    low, high = (None, None) if gains is None else gains.strict
    return {"gain_tolerance_low": low, "gain_tolerance_high": high}


@functools.lru_cache(maxsize=64)
def _designed(block, model, ts, **options):
    """The controller of these design options; cached, as many samples share a design."""
    from .design import design_controller
    plant, source = _model(model, ts)
    return design_controller(plant, source, **options)


@functools.lru_cache(maxsize=8)
def _model(model, ts):
    from .design import model_for
    return model_for(model, ts)


def _where():
    """The worker and host that ran the sample, and the versions that took part."""
    try:
        from distributed import get_worker
        worker = get_worker().address
    except (ImportError, ValueError):  # not on a Dask worker (a bare loop, a test)
        worker = "local"
    return {"worker": worker, "host": socket.gethostname(), "versions": _versions()}


@functools.cache
def _versions():
    """JSON of the versions of Python and the packages a sample runs on (looked up once per
    process: importlib.metadata takes a tenth of a second)."""
    from importlib.metadata import PackageNotFoundError, version
    out = {"python": sys.version.split()[0]}
    for package in ("linkage-cosim", "numpy", "fmpy", "scipy", "control", "distributed"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "not installed"
    return json.dumps(out)
