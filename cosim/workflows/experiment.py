"""Identification experiments run through the master: an excitation after a lead-in at
rest, every measured output recorded (``controllers.experiment.Experiment``, which also
preprocesses the record).

The excitation (``cosim.files.excitations``, from an [identification] table's ``excitation``):

- ``white``: independent white noise per input, each value held ``hold`` steps, for
  ``duration`` s (the paper's experiment; also the table's plain ``amplitude``, ``hold``
  and ``duration`` keys);
- ``multisine``: the periodic multisine of ``controllers.excitation.multisine``, the
  inputs' lines interleaved, for ``periods`` periods, the first ``settle`` of which let
  the transient die out;
- ``prbs``: the periodic maximum-length sequence, input i shifted by i / m of a period.

The signals switch on after the rest lead-in by their ``start`` key, so the whole
experiment steps in the compiled loop.

- ``run_excitation``: held white noise on a bundled plant FMU on its own;
- ``run_system_excitation``: whatever a system file describes, driven and measured at
  the ports its [identification] table names (a vendor FMU with its mapping, a
  rotation block, anything in between).
"""
import numpy as np

from controllers.experiment import Experiment
from traces.naming import split_port

from ..files import study as studies
from ..fmi.fmi2 import FmuBlock
from ..master.blocks import SignalBlock
from ..master.diagram import Diagram
from ..files.excitations import EXCITATIONS, PERIODIC, duration_of, excitation_of, period_steps
from ..fmi.base import read_fmu
from ..master.simulator import SimulationStopped, simulate, step_count

def signals(spec, inputs, seed, start):
    """SignalBlock specs of ``spec`` for the inputs named ``inputs``, switched on at ``start``
    [s].  White noise streams are seeded from ``numpy.random.SeedSequence(seed)``, so they
    are uncorrelated for any seed; a multisine's phases come from ``seed``."""
    m, kind = len(inputs), spec["kind"]
    if kind == "white":
        seeds = np.random.SeedSequence(seed).generate_state(m)
        return {name: {"kind": "white", "std": float(spec["std"]), "seed": int(s),
                       "hold": int(spec["hold"]), "start": start}
                for name, s in zip(inputs, seeds)}
    if kind == "multisine":
        keys = ("band", "lines", "period", "rms", "spacing", "phases")
        return {name: {"kind": "multisine", **{k: spec[k] for k in keys}, "seed": int(seed),
                       "channel": i, "channels": m, "start": start}
                for i, name in enumerate(inputs)}
    return {name: {"kind": "prbs", "amplitude": float(spec["amplitude"]), "bits": spec["bits"],
                   "hold": int(spec["hold"]), "channel": i, "channels": m, "start": start}
            for i, name in enumerate(inputs)}


def run_excitation(plant, duration, amplitude, seed=0, hold=1, ts=None, rest=0.1,
                   start_values=None, trace=None, progress=None):
    """Drive ``plant`` with held white noise through the master and record it.

    The run is a lead-in of ``rest`` seconds at u = 0 (for the bias), then
    ``duration`` seconds of excitation.

    Parameters
    ----------
    plant : str
        A bundled plant (``cosim.files.study.for_plant``): its FMU, on its own, and the
        names of its accelerations and positions.
    duration : float
        Length of the excitation [s]; a whole multiple of ``ts * hold``.
    amplitude : float
        Standard deviation of each input [N.m or N].
    seed : int
    hold : int
        Steps each value is held (1: plain white noise at ts, as in the paper).
    ts : float, optional
        Master step [s]; default: the step_size of the plant's study's experiment.
    rest : float
        Lead-in at rest [s], rounded up to whole hold intervals.
    start_values : dict, optional
        FMU parameters (e.g. ``acc_noise_std``, ``acc_gravity``).
    trace : str or Path, optional
        MCAP file to record the run to; passed to the simulator only when given.
    progress : callable(k, n_steps), optional
        Passed to the simulator only when given.

    Returns
    -------
    Experiment
    """
    study = studies.for_plant(plant)
    ts = study.experiment.step_size if ts is None else ts
    hold = int(hold)
    spec = {"kind": "white", "std": amplitude, "hold": hold, "duration": duration}
    rest_steps = _check_timing(spec, ts, rest)
    md = read_fmu(study.plant_fmu())
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    source = SignalBlock("excitation", signals(spec, inputs, seed, rest_steps * ts))
    block = FmuBlock("plant", study.plant_fmu(), start_values=start_values)
    diagram = Diagram([source, block], [(f"excitation.{n}", f"plant.{n}") for n in inputs])
    result = _simulate(diagram, ts, rest_steps * ts + duration, trace, progress, plant)
    settings = {"plant": plant, "duration_s": duration, "amplitude": amplitude, "seed": seed,
                "hold": hold, "ts_s": ts, "rest_s": rest_steps * ts, "inputs": inputs,
                "excitation": spec, "start_values": dict(start_values or {}),
                "trace": None if trace is None else str(trace)}
    u = np.column_stack([result[f"excitation.{n}"] for n in inputs])
    return Experiment(plant, ts, hold, result.time, u,
                      {n: result[f"plant.{n}"] for n in block.outputs}, settings, rest_steps,
                      accelerations=studies.port_names(study.accelerations),
                      positions=studies.port_names(study.positions))


#: The experiment's own block in a system file's diagram (a name no system may use).
EXCITATION = "identification_excitation"
#: Experiment defaults where the [identification] table gives none.
SYSTEM_DEFAULTS = {"rest": 0.1, "seed": 1}


def run_system_excitation(system, trace=None, progress=None, **overrides):
    """The excitation experiment a system file's [identification] table describes, run
    through the master on the file's own blocks and wiring (any FMU, mapped or not, and
    any blocks between it and the measured ports).

    The ``excite`` ports get the excitation (``excitation_of``) in their own units after
    a lead-in at rest, instead of the signal blocks the file may connect to them (the
    replaced connections are listed in the settings; a port driven by any other block is
    refused); every ``accelerations`` and ``positions`` port is recorded.
    ``overrides`` replace settings of the table: seed, rest, and the excitation's kind,
    amplitude (its level), hold, duration and periods.

    Returns
    -------
    controllers.experiment.Experiment
        Outputs keyed by "block.port"; ``accelerations`` and ``positions`` name them.
    """
    table = system.identification or {}
    if not table:
        raise ValueError(f"{system.path} has no [identification] table; give excite, "
                         f"accelerations and the excitation there.")
    where = f"{system.path}: [identification]"
    settings = {**SYSTEM_DEFAULTS, **{k: table[k] for k in ("rest", "seed") if k in table},
                **{k: overrides.pop(k) for k in ("rest", "seed") if overrides.get(k) is not None}}
    spec = excitation_of(table, where, overrides)
    ts = system.step_size
    rest_steps = _check_timing(spec, ts, settings["rest"])
    blocks = system.build(only=list(system.blocks))
    try:
        excite = _check_ports(system, blocks, table)
        names = [f"u{i + 1}" for i in range(len(excite))]
        source = SignalBlock(EXCITATION, signals(spec, names, settings["seed"], rest_steps * ts))
        wires = [(src, dst) for src, dst in system.connections if dst not in excite]
        wires += [(f"{EXCITATION}.{n}", port) for n, port in zip(names, excite)]
        diagram = Diagram([source, *blocks.values()], wires, system.coupling)
    except BaseException:
        for b in blocks.values():
            b.close()
        raise
    duration = duration_of(spec, ts)
    result = _simulate(diagram, ts, rest_steps * ts + duration, trace, progress, system.path)
    recorded = [*table["accelerations"], *table.get("positions", [])]
    hold = spec["hold"] if spec["kind"] == "white" else 1
    settings.update(system=str(system.path), ts_s=ts, rest_s=rest_steps * ts, inputs=excite,
                    excitation=spec, duration=duration, hold=hold,
                    replaced={dst: src for src, dst in system.connections if dst in excite},
                    trace=None if trace is None else str(trace))
    if spec["kind"] in PERIODIC:
        settings["period_steps"] = period_steps(spec, ts)
    u = np.column_stack([result[f"{EXCITATION}.{n}"] for n in names])
    return Experiment(system.path.stem, ts, hold, result.time, u,
                      {p: result[p] for p in recorded}, settings, rest_steps,
                      accelerations=list(table["accelerations"]),
                      positions=list(table.get("positions", [])))


def _check_timing(spec, ts, rest):
    """The lead-in [steps], after checking the experiment's numbers: whole hold intervals
    (or periods) in the excitation and whole hold intervals in the lead-in."""
    level_key = EXCITATIONS[spec["kind"]][0]
    level = spec[level_key]
    if isinstance(level, bool) or not (isinstance(level, (int, float)) and np.isfinite(level)
                                       and level > 0):
        raise ValueError(f"experiment: the excitation's {level_key}: amplitude must be positive, "
                         f"not {level!r}.")
    hold = spec.get("hold", 1)
    if isinstance(hold, bool) or not (isinstance(hold, int) and hold >= 1):
        raise ValueError(f"experiment: hold must be at least 1 step (a whole number), not "
                         f"{hold!r}.")
    if spec["kind"] in PERIODIC:
        periods, settle = spec["periods"], spec["settle"]
        if not (isinstance(periods, int) and isinstance(settle, int) and 0 <= settle < periods):
            raise ValueError(f"experiment: periods = {periods!r} with settle = {settle!r}; "
                             f"give whole numbers, more periods than settling ones (an "
                             f"identification needs 2 after them, to measure the noise).")
        period_steps(spec, ts)  # refuses a period of no whole number of steps
        hold = 1
    else:
        step_count(spec["duration"], ts, "experiment: duration")  # finite, not too many steps
        n_held = spec["duration"] / (ts * hold)
        if abs(n_held - round(n_held)) > 1e-9 * max(1.0, n_held) or round(n_held) < 1:
            raise ValueError(f"experiment: duration {spec['duration']} s is not a whole multiple "
                             f"of the hold interval {ts * hold:g} s (ts {ts:g} s x hold {hold}).")
    return hold * max(1, int(np.ceil(rest / (ts * hold) - 1e-9)))


def _check_ports(system, blocks, table):
    """The excite ports, checked: distinct inputs; the measured ports must be outputs."""
    where = f"{system.path}: [identification]"
    if len(set(table["excite"])) < len(table["excite"]):
        raise ValueError(f"{where} excite = {table['excite']}: a port is listed twice.")
    for port in table["excite"]:
        block, name = split_port(port)
        if name not in blocks[block].inputs:
            raise ValueError(f"{where} excite: {port} is not an input; the inputs of {block}: "
                             f"{', '.join(blocks[block].inputs) or 'none'}.")
    _check_replaceable(where, system, blocks, table["excite"])
    for key in ("accelerations", "positions"):
        for port in table.get(key, []):
            block, name = split_port(port)
            if name not in blocks[block].outputs:
                raise ValueError(f"{where} {key}: {port} is not an output; the outputs of "
                                 f"{block}: {', '.join(blocks[block].outputs) or 'none'}.")
    return list(table["excite"])


def _check_replaceable(where, system, blocks, excite):
    """An excite port may be connected only from a signal block (a placeholder source,
    so that the file runs on its own): driven by any other block, the port is in a
    loop or a chain the experiment would silently cut."""
    for src, dst in system.connections:
        source = blocks[split_port(src)[0]]
        if dst in excite and not isinstance(source, SignalBlock):
            raise ValueError(f"{where} excite: {dst} is connected from {src} (a "
                             f"{type(source).__name__}); the experiment drives the excite "
                             f"ports itself and replaces only signal sources. Remove the "
                             f"connection \"{src} -> {dst}\", or excite another port.")


def _simulate(diagram, ts, stop_time, trace, progress, what):
    extra = {key: value for key, value in (("trace", None if trace is None else str(trace)),
                                           ("progress", progress)) if value is not None}
    try:
        return simulate(diagram, ts, stop_time, **extra)
    except SimulationStopped as e:  # an identification needs the whole experiment
        if isinstance(e.__cause__, KeyboardInterrupt):
            raise
        raise ValueError(f"experiment on {what}: {e}") from None
