"""Identification experiments run through the master: a bundled plant FMU driven by
held white noise after a lead-in at rest, every output recorded
(``controllers.experiment.Experiment``, which also preprocesses the record).
"""
import numpy as np

from controllers.experiment import Experiment
from controllers.model import PLANT_PORTS

from . import fmus
from .blocks import FmuBlock, FunctionBlock, SignalBlock
from .diagram import Diagram
from .fmi import read_fmu
from .simulator import SimulationStopped, simulate


def excitation_signals(inputs, amplitude, seed, hold):
    """SignalBlock specs: independent white noise of std ``amplitude`` per input, held ``hold`` steps.

    The streams are seeded from ``numpy.random.SeedSequence(seed)``, so they are
    uncorrelated for any seed.
    """
    seeds = np.random.SeedSequence(seed).generate_state(len(inputs))
    return {name: {"kind": "white", "std": float(amplitude), "seed": int(s), "hold": int(hold)}
            for name, s in zip(inputs, seeds)}


def run_excitation(plant, duration, amplitude, seed=0, hold=1, ts=1e-4, rest=0.1,
                   start_values=None, trace=None, progress=None):
    """Drive ``plant`` with held white noise through the master and record it.

    The run is a lead-in of ``rest`` seconds at u = 0 (for the bias), then
    ``duration`` seconds of excitation.

    Parameters
    ----------
    plant : str
        A bundled plant, a key of ``controllers.model.PLANT_PORTS``.
    duration : float
        Length of the excitation [s]; a whole multiple of ``ts * hold``.
    amplitude : float
        Standard deviation of each input [N.m or N].
    seed : int
    hold : int
        Steps each value is held (1: plain white noise at ts, as in the paper).
    ts : float
        Master step [s].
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
    if plant not in PLANT_PORTS:
        raise ValueError(f"experiment: unknown plant {plant!r}; known: {', '.join(PLANT_PORTS)}.")
    hold = int(hold)
    if hold < 1:
        raise ValueError(f"experiment: hold must be at least 1 step, not {hold}.")
    if not amplitude > 0:
        raise ValueError(f"experiment: amplitude must be positive, not {amplitude}.")
    n_held = duration / (ts * hold)
    if abs(n_held - round(n_held)) > 1e-9 * max(1.0, n_held) or round(n_held) < 1:
        raise ValueError(f"experiment: duration {duration} s is not a whole multiple of the hold "
                         f"interval {ts * hold:g} s (ts {ts:g} s x hold {hold}).")
    rest_steps = hold * max(1, int(np.ceil(rest / (ts * hold) - 1e-9)))
    md = read_fmu(fmus.path(plant))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    source = SignalBlock("excitation", {**excitation_signals(inputs, amplitude, seed, hold),
                                        "on": {"kind": "step", "time": (rest_steps - 0.5) * ts,
                                               "amplitude": 1.0}})
    gate = FunctionBlock("gate", _gate, [*inputs, "on"], inputs)
    block = FmuBlock("plant", fmus.path(plant), start_values=start_values)
    diagram = Diagram([source, gate, block],
                      [(f"excitation.{n}", f"gate.{n}") for n in inputs]
                      + [("excitation.on", "gate.on")]
                      + [(f"gate.{n}", f"plant.{n}") for n in inputs])
    extra = {key: value for key, value in (("trace", None if trace is None else str(trace)),
                                           ("progress", progress)) if value is not None}
    try:
        result = simulate(diagram, ts, rest_steps * ts + duration, **extra)
    except SimulationStopped as e:  # an identification needs the whole experiment
        if isinstance(e.__cause__, KeyboardInterrupt):
            raise
        raise ValueError(f"experiment on {plant}: {e}") from None
    settings = {"plant": plant, "duration_s": duration, "amplitude": amplitude, "seed": seed,
                "hold": hold, "ts_s": ts, "rest_s": rest_steps * ts, "inputs": inputs,
                "start_values": dict(start_values or {}),
                "trace": None if trace is None else str(trace)}
    u = np.column_stack([result[f"gate.{n}"] for n in inputs])
    return Experiment(plant, ts, hold, result.time, u,
                      {n: result[f"plant.{n}"] for n in block.outputs}, settings, rest_steps)


def _gate(u, y):
    """Pass the excitation (u[:-1]) once the switch u[-1] is on."""
    y[:] = u[:-1] * u[-1]
