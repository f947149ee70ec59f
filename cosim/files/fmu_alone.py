"""An FMU run alone, as ``fmpy simulate`` runs it: ``cosim run MODEL.fmu``.

The System has one block, the FMU (named after its model), with every scalar output
recorded (String ones as text, on ``/<model>/strings``; not Binary or Clock ones).  Each
scalar input (Real, Integer, Boolean, ...) is fed by a signal block (``<input>`` of
the block ``inputs``): a ``table`` of its column of the input file
(``cosim.files.input_csv``), else a constant at its start value, as fmpy holds an input
it is given no signal for.  A String input keeps its start value, or the one value its
column holds.  The times follow fmpy's defaults:

- ``start_time``: the DefaultExperiment's startTime, else 0 s;
- ``stop_time``: the DefaultExperiment's stopTime, else 1 s;
- ``step_size``: in Co-Simulation the ``fixedInternalStepSize``, else the
  DefaultExperiment's stepSize, doubled until the run has at most 1000 steps; without
  either, ``fmpy.util.auto_interval`` of the run's length (500 to 1000 steps of a
  round number of seconds).  In Model Exchange 10^(round(log10(length)) - 3) s,
  doubled until the run has at most 1000 steps.

The interface is Co-Simulation where the FMU offers it, else Model Exchange
(``cosim.fmi.model_exchange``), or as ``fmi_type`` says; Model Exchange integrates with
``solver`` ("cvode", at ``rtol``: the DefaultExperiment's tolerance, else 1e-5, as
fmpy; or "rk4").

``start_values`` ({name: value}) set parameters and start values, checked as a system
file's are.
"""
import math
from pathlib import Path

from fmpy.util import auto_interval

from ..fmi.base import read_fmu, variable
from ..master.simulator import check_times
from . import input_csv
from .system import System, SystemFileError

#: The block name of the input signals.
INPUTS = "inputs"
_REAL = ("Real", "Float64")
#: Types no port of our master takes: their variables keep start values.
_NOT_PORTS = ("String", "Binary", "Clock")


def system_of(path, stop_time=None, step_size=None, start_values=None, start_time=None,
         input_file=None, fmi_type=None, solver="cvode", rtol=None):
    """The System of the FMU at ``path`` run alone (module docstring)."""
    path = Path(path)
    md = read_fmu(path, versions=("2.0", "3.0"))
    experiment = md.defaultExperiment
    start = start_time if start_time is not None else _given(experiment, "startTime", 0.0)
    stop = stop_time or _given(experiment, "stopTime", 1.0)
    if not stop > start:
        raise SystemFileError(f"{path}: the start time {start:g} s must be before the stop "
                              f"time {stop:g} s.")
    interface = fmi_type or ("CoSimulation" if md.coSimulation else "ModelExchange")
    if interface == "CoSimulation" and (solver != "cvode" or rtol is not None):
        raise SystemFileError(f"{path}: --solver and --relative-tolerance choose how Model "
                              f"Exchange is integrated, but the FMU runs as Co-Simulation; add "
                              f"--fmi-type ModelExchange.")
    step = step_size or (_fmpy_step(md, stop - start) if interface == "CoSimulation"
                         else _doubled(10 ** (round(math.log10(stop - start)) - 3), stop - start))
    if not step_size:
        try:
            check_times(start, stop, step)
        except ValueError as e:
            raise SystemFileError(f"{path}: the step {step:g} s that fmpy's rule gives does not "
                                  f"fit the run from {start:g} s to {stop:g} s ({e}); give "
                                  f"--step-size, or times it divides.") from None
    name = md.modelName if md.modelName.isidentifier() else "fmu"
    table = input_csv.read(input_file) if input_file else None
    parameters = {key: _typed(path, md, key, text) for key, text in (start_values or {}).items()}
    inputs = [v for v in md.modelVariables if v.causality == "input" and not v.dimensions]
    if table:
        parameters.update(_string_inputs(table, inputs))
        _check_columns(table, inputs)
    ports = [v for v in inputs if v.type not in _NOT_PORTS]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"
               and (v.type not in _NOT_PORTS or v.type == "String") and not v.dimensions]
    blocks = {name: {"type": "fmu", "file": str(path.resolve()), "parameters": parameters,
                     "inputs": [v.name for v in ports], "outputs": outputs,
                     "interface": interface}}
    if interface == "ModelExchange":
        blocks[name].update(solver=solver, rtol=rtol or _given(experiment, "tolerance", 1e-5))
    if ports:
        blocks[INPUTS] = {"type": "signal", **{v.name: _signal(v, table) for v in ports}}
    connections = [(f"{INPUTS}.{v.name}", f"{name}.{v.name}") for v in ports]
    text = f"# {path.name} run alone (cosim.files.fmu_alone)\n"
    return System(path, text, step, stop, connections, blocks, {}, "jacobi", {}, start)


def _given(experiment, key, default):
    value = getattr(experiment, key, None) if experiment else None
    return float(value) if value else default


def _fmpy_step(md, duration):
    """fmpy simulate's communication step [s] for a run of ``duration`` [s]."""
    fixed = md.coSimulation.fixedInternalStepSize if md.coSimulation else None
    given = fixed or (md.defaultExperiment.stepSize if md.defaultExperiment else None)
    if not given or float(given) <= 0:
        return float(auto_interval(duration))
    return _doubled(float(given), duration)


def _doubled(step, duration):
    """``step`` [s] doubled until ``duration`` [s] takes at most 1000 steps, as fmpy does."""
    while duration / step > 1000:
        step *= 2
    return step


def _signal(v, table):
    """The signal of input ``v``: its column of the input file, else its start value."""
    if table is None or v.name not in table.columns:
        return {"kind": "constant", "value": _number(v.start)}
    hold = v.type not in ("Real", "Float32", "Float64") or v.variability in ("discrete",
                                                                              "tunable")
    return table.signal(v.name, hold)


def _string_inputs(table, inputs):
    """String inputs' columns as start values: a column must hold one value throughout."""
    values = {}
    for v in inputs:
        column = table.texts.get(v.name)
        if v.type != "String" or column is None:
            continue
        if len(set(column)) > 1:
            raise SystemFileError(f"{table.path}: column '{v.name}' changes its text "
                                  f"({', '.join(dict.fromkeys(column))}); a String "
                                  f"input is not a port of this master, so it can only hold "
                                  f"one value for the run. Give one value, or drop the column.")
        values[v.name] = column[0]
    return values


def _check_columns(table, inputs):
    by_name = {v.name: v for v in inputs}
    unknown = [c for c in table.columns if c not in by_name]
    if unknown:
        raise SystemFileError(f"{table.path}: column(s) {', '.join(unknown)} are not inputs of "
                              f"the FMU; its inputs: {', '.join(by_name) or 'none'}.")
    text = [c for c, values in table.columns.items() if isinstance(values, list)
            and by_name[c].type != "String"]
    if text:
        raise SystemFileError(f"{table.path}: column(s) {', '.join(text)} hold text that is "
                              f"not a number, but the inputs are "
                              f"{', '.join(by_name[c].type for c in text)}.")


def _number(start):
    """An input's start value (text in the model description) as a port value."""
    text = str(start or 0).strip().lower()
    words = {"true": 1.0, "false": 0.0, "": 0.0}
    return words[text] if text in words else float(text)


def _typed(path, md, name, text):
    """A ``--start-values`` text as the variable ``name``'s type wants it."""
    kind = variable(md, name).type
    try:
        if kind in ("Boolean",):
            return {"true": True, "1": True, "false": False, "0": False}[text.strip().lower()]
        if kind in _REAL:
            return float(text)
        if kind == "String":
            return text
        return int(text)
    except (KeyError, ValueError):
        raise SystemFileError(f"{path}: --start-values {name} {text!r}: {name} is a {kind} "
                              f"variable; give " + ("true or false" if kind == "Boolean" else
                                                     "a number" if kind in _REAL else
                                                     "a whole number") + ".") from None
