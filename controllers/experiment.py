"""Identification experiments: their record, and its preprocessing into identification data.

An experiment (run through the master by ``cosim.workflows.experiment``) drives a plant
with uncorrelated white torques (or forces), each value optionally held for
``hold`` steps, and records every plant output at the master step ``ts``.
Preprocessing turns the record into identification data:

1. the Cartesian accelerations y_acc: for the linkage, the rotation (6.14) of
   (acc_n, acc_t) by the measured angle theta1 + theta2, by
   ``controllers.rotation`` as the master's rotation block; for the two-mass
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

from controllers import rotation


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
    accelerations : list of str
        The names of the measured Cartesian accelerations: keys of ``outputs``, or, for
        a record of the linkage's raw accelerometer, the names (6.14) gives them.
    positions : list of str, optional
        The keys of ``outputs`` that are the evaluation positions, one per acceleration.
    """

    plant: str
    ts: float
    hold: int
    time: np.ndarray
    u: np.ndarray
    outputs: dict
    settings: dict = field(default_factory=dict)
    rest_steps: int = 0
    accelerations: list = None
    positions: list = None

    def __post_init__(self):
        if not self.accelerations:
            raise ValueError(f"experiment on {self.plant}: no accelerations named; give the "
                             f"measured Cartesian accelerations.")

    def acceleration_names(self):
        """The names the model gives its accelerations (its ``outputs``)."""
        return list(self.accelerations)

    def position_names(self):
        """The names the model gives its positions, one per acceleration."""
        given = list(self.positions or [])
        return given if len(given) == len(self.accelerations) else [
            f"position of {a}" for a in self.accelerations]


def cartesian_accelerations(experiment):
    """y_acc (N, p) [m/s^2] in the order of ``experiment.acceleration_names()``.

    Recorded directly when the FMU has those outputs; otherwise by (6.14) from
    acc_n, acc_t and the measured angles theta1, theta2.
    """
    names = experiment.acceleration_names()
    out = experiment.outputs
    if all(n in out for n in names):
        return np.column_stack([out[n] for n in names])
    inputs = [n for n, _, _ in rotation.INPUTS]
    missing = [n for n in inputs if n not in out]
    if missing:
        raise ValueError(f"experiment: {experiment.plant} records neither {', '.join(names)} nor "
                         f"the (6.14) inputs (missing {', '.join(missing)}).")
    y = np.empty((len(rotation.OUTPUTS), experiment.time.size))
    rotation.rotate(np.vstack([out[n] for n in inputs]), y)  # elementwise: whole columns
    return y.T


def rest_reading(experiment):
    """What the accelerometers read at rest [m/s^2], per Cartesian acceleration: the mean of
    the lead-in before the excitation starts (the 1 g a real accelerometer senses, its
    biases).  Designs carry it into the controller, which subtracts it."""
    return cartesian_accelerations(experiment)[:experiment.rest_steps].mean(axis=0)


def rest_noise(experiment):
    """The accelerometers' noise [m/s^2 per sample], per Cartesian acceleration: the
    standard deviation of the lead-in at rest."""
    return cartesian_accelerations(experiment)[:experiment.rest_steps].std(axis=0, ddof=1)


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
        ``controllers.rates.interval_average``) and has sqrt(hold) times less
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
