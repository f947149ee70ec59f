"""An FMU run alone, as ``fmpy simulate`` runs it: ``cosim run MODEL.fmu``.

The System has one block, the FMU (named after its model), with every output
recorded; each scalar input (Real, Integer, Boolean, ...) is held at its start value
by a constant signal block (``<input>`` of the block ``inputs``), as fmpy holds an
input it is given no signal for (a String input keeps its start value).  The times follow fmpy's defaults:

- ``stop_time``: the DefaultExperiment's stopTime, else 1 s;
- ``step_size``: the DefaultExperiment's stepSize where it is given and positive,
  else 10^(round(log10(stop_time)) - 3) s (fmpy's step for a run without one).

The run starts at t = 0, as every run of the master does.  ``start_values``
({name: value}) set parameters and start values, checked as a system file's are.
"""
import math
from pathlib import Path

from ..fmi.base import read_fmu, variable
from .system import System, SystemFileError

#: The block name of the constant inputs.
INPUTS = "inputs"
_REAL = ("Real", "Float64")


def load(path, stop_time=None, step_size=None, start_values=None):
    """The System of the FMU at ``path`` run alone (module docstring)."""
    path = Path(path)
    md = read_fmu(path, versions=("2.0", "3.0"))
    experiment = md.defaultExperiment
    stop = stop_time or (float(experiment.stopTime) if experiment and experiment.stopTime
                         else 1.0)
    given = float(experiment.stepSize) if experiment and experiment.stepSize else 0.0
    step = step_size or (given if given > 0 else 10 ** (round(math.log10(stop)) - 3))
    name = md.modelName if md.modelName.isidentifier() else "fmu"
    # String, Binary and Clock inputs cannot be ports: they keep their start values
    inputs = [v for v in md.modelVariables if v.causality == "input"
              and v.type not in ("String", "Binary", "Clock") and not v.dimensions]
    blocks = {name: {"type": "fmu", "file": str(path.resolve()), "parameters": {
        key: _typed(path, md, key, text) for key, text in (start_values or {}).items()}}}
    connections = [(f"{INPUTS}.{v.name}", f"{name}.{v.name}") for v in inputs]
    if inputs:
        blocks[INPUTS] = {"type": "signal", **{
            v.name: {"kind": "constant", "value": _number(v.start)} for v in inputs}}
    text = f"# {path.name} run alone (cosim.files.fmu_alone)\n"
    return System(path, text, step, stop, connections, blocks, {}, "gauss-seidel", {})


def _number(start):
    """An input's start value (text in the model description) as a port value."""
    text = str(start or 0).strip().lower()
    return {"true": 1.0, "false": 0.0}.get(text, float(text) if text else 0.0)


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
