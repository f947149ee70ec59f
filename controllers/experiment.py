"""Identification experiments run through the co-simulation master, and their preprocessing.

An experiment drives a bundled plant FMU with uncorrelated white torques (or
forces), each value optionally held for ``hold`` steps, and records every
plant output at the master step ``ts``.  Preprocessing turns the record into
identification data:

1. the Cartesian accelerations y_acc: for the linkage, the rotation (6.14) of
   (acc_n, acc_t) by the measured angle theta1 + theta2, evaluated by the same
   function as the master's ``accelerometer_rotation`` block; for the two-mass
   system, the accelerometer outputs as they are;
2. optional white sensor noise on y_acc, relative to each channel's standard
   deviation (for robustness studies; the linkage FMU also has its own noise
   parameters, set through ``start_values``);
3. removal of the bias of y_acc, measured at rest during a lead-in before the
   excitation starts: constant sensor biases and the 1 g a real accelerometer
   senses (a linear model has no offset); the rest samples are then dropped,
   and the data start from the equilibrium, x = 0;
4. decimation by the hold, from the start of the excitation: the samples
   k = 0, hold, 2 hold, ..., or the mean of y_acc over each hold interval
   (an exact linear map too, with sqrt(hold) times less white noise).  With the input
   constant over each hold interval, these samples obey the ZOH model at
   ts * hold exactly.
"""
from dataclasses import dataclass, field

import numpy as np

from cosim import fmus
from cosim.blocks import FmuBlock, FunctionBlock, SignalBlock, accelerometer_rotation
from cosim.diagram import Diagram
from cosim.fmi import read_fmu
from cosim.simulator import SimulationStopped, simulate

from .model import PLANT_PORTS

#: FMU outputs from which (6.14) forms the Cartesian accelerations.
_ROTATION_INPUTS = ["acc_n", "acc_t", "theta1", "theta2"]


@dataclass
class Experiment:
    """The record of one excitation run.

    Attributes
    ----------
    plant : str
    ts : float
        Master step [s].
    hold : int
        Steps each excitation value is held.
    time : ndarray (N,)
        t_k = k ts [s].
    u : ndarray (N, m)
        Applied inputs, in the FMU's input units ([N.m] for the linkage, [N] for the two-mass).
    outputs : dict of str -> ndarray (N,)
        Every recorded plant output, by FMU variable name.
    settings : dict
        The experiment's parameters, for provenance.
    rest_steps : int
        Steps of the lead-in at rest (u = 0) before the excitation starts.
    """

    plant: str
    ts: float
    hold: int
    time: np.ndarray
    u: np.ndarray
    outputs: dict
    settings: dict = field(default_factory=dict)
    rest_steps: int = 0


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


def cartesian_accelerations(experiment):
    """y_acc (N, p) [m/s^2] in the order of ``PLANT_PORTS[plant]["outputs"]``.

    Recorded directly when the FMU has those outputs; otherwise by (6.14) from
    acc_n, acc_t and the measured angles theta1, theta2.
    """
    names = PLANT_PORTS[experiment.plant]["outputs"]
    out = experiment.outputs
    if all(n in out for n in names):
        return np.column_stack([out[n] for n in names])
    missing = [n for n in _ROTATION_INPUTS if n not in out]
    if missing:
        raise ValueError(f"experiment: {experiment.plant} records neither {', '.join(names)} nor "
                         f"the (6.14) inputs (missing {', '.join(missing)}).")
    rotation = accelerometer_rotation()
    y = np.empty((len(rotation.outputs), experiment.time.size))
    # The block's function is elementwise, so it takes whole columns at once.
    rotation.function(np.vstack([out[n] for n in rotation.inputs]), y)
    return y.T


def rest_reading(experiment):
    """What the accelerometers read at rest [m/s^2], per Cartesian acceleration: the mean of
    the lead-in before the excitation starts (the 1 g a real accelerometer senses, its
    biases).  Designs carry it into the controller, which subtracts it."""
    return cartesian_accelerations(experiment)[:experiment.rest_steps].mean(axis=0)


def preprocess(experiment, noise=0.0, noise_seed=None, decimation="sample"):
    """Identification data from an experiment: (u (M, m), y_acc (M, p), ts [s]).

    Parameters
    ----------
    experiment : Experiment
    noise : float
        Standard deviation of white noise added to each y_acc channel, relative
        to that channel's standard deviation (0.01 is 1 %).
    noise_seed : int, optional
        Default: derived from the experiment's seed.
    decimation : {"sample", "average", "none"}
        With a hold > 1: ``"sample"`` keeps every ``hold``-th sample (k = 0,
        hold, ...), which obeys the ZOH model (A_h, B_h, C, D) at ts * hold;
        ``"average"`` keeps u at those samples and the mean of y_acc over each
        hold interval, which obeys (A_h, B_h, C M, D + C P) exactly (see
        ``controllers.identify.interval_average``) and has sqrt(hold) times less
        white noise; ``"none"`` keeps every sample at ts.  Incomplete last
        intervals are dropped.  The sample time returned is ts * hold unless
        ``"none"``.
    """
    y = cartesian_accelerations(experiment)
    if not np.all(np.isfinite(y)):
        raise ValueError("experiment: the recorded accelerations hold NaN or Inf; the run "
                         "diverged. Lower the excitation amplitude.")
    rest = experiment.rest_steps
    if noise:
        seed = experiment.settings.get("seed", 0) + 1_000_003 if noise_seed is None else noise_seed
        rng = np.random.default_rng(seed)
        y = y + noise * y[rest:].std(axis=0) * rng.standard_normal(y.shape)
    # The bias is what the accelerometers read at rest, before the excitation
    # starts.  Not the mean over the run: the true acceleration averages to
    # (v(T) - v(0)) / T, not zero, and at ts = 1e-4 s that offset is as large
    # as the order-revealing singular values (a spurious constant mode).  u is
    # the applied excitation, known exactly, and is not centred for the same reason.
    y = y[rest:] - y[:rest].mean(axis=0)
    u = experiment.u[rest:]
    hold = experiment.hold
    if decimation not in ("sample", "average", "none"):
        raise ValueError(f"preprocess: decimation must be 'sample', 'average' or 'none', not "
                         f"{decimation!r}.")
    if decimation == "none" or hold == 1:
        return u, y, experiment.ts
    intervals = u.shape[0] // hold
    u, y = u[:intervals * hold], y[:intervals * hold]
    if decimation == "average":
        return u[::hold], y.reshape(intervals, hold, -1).mean(axis=1), experiment.ts * hold
    return u[::hold], y[::hold], experiment.ts * hold
