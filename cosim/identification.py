"""Acceleration-based identification of a bundled plant FMU (Sec. IV), end to end: the
excitation experiment through the master (``cosim.experiment``), N4SID and the
compliance on its record (``controllers.identify``), and the validation against the
FMU's own linearization (``cosim.linearize.true_model``).
"""
import time

from controllers import identify as ident

from .experiment import run_excitation, run_system_excitation
from .linearize import true_model

#: Default experiment per plant: excitation std [N.m or N]. The linkage's
#: nonlinear distortion grows with the amplitude (see docs/identification.md).
DEFAULT_AMPLITUDE = {"TwoBarLinkage": 0.1, "TwoMass": 1.0}


def identify(plant, duration=50.0, hold=100, amplitude=None, seed=1, ts=1e-4,
             start_values=None, trace=None, progress=None, **options):
    """Run the excitation experiment on ``plant`` and identify its inertance and compliance.

    Parameters
    ----------
    plant : str
        A bundled plant, a key of ``PLANT_PORTS``.
    duration : float
        Length of the excitation [s].
    hold : int
        Steps each white-noise value is held; 1 is the paper's path, > 1 the multi-rate path.
    amplitude : float, optional
        Excitation std [N.m or N]; default ``DEFAULT_AMPLITUDE[plant]``.
    seed : int
    ts : float
        The master step and the model's sample time [s].
    start_values : dict, optional
        FMU parameters for the experiment.
    trace : str or Path, optional
        MCAP file for the experiment.
    progress : callable(str), optional
        Receives a line per stage.
    **options
        Passed to ``controllers.identify.identify_experiment``.

    Returns
    -------
    (Model, N4sidResult)
    """
    say = progress or (lambda text: None)
    if amplitude is None:
        amplitude = DEFAULT_AMPLITUDE.get(plant)
    start = time.perf_counter()
    say(f"simulating {duration:g} s of {plant} at ts = {ts:g} s, white excitation std "
        f"{amplitude:g}, hold {hold} ...")
    shown = [0.0]

    def sim_progress(k, n_steps):
        if k / n_steps - shown[0] >= 0.25:
            shown[0] = k / n_steps
            say(f"  simulated {k * ts:.1f} s of {n_steps * ts:.1f} s")
    record = run_excitation(plant, duration, amplitude, seed=seed, hold=hold, ts=ts,
                                start_values=start_values, trace=trace,
                                progress=sim_progress if progress else None)
    elapsed = time.perf_counter() - start
    say(f"  done in {elapsed:.1f} s; preprocessing and N4SID ...")
    model, result = ident.identify_experiment(record, progress=progress, **options)
    model.provenance["runtime_s"]["simulation"] = elapsed
    return model, result


def validate(model, plant, parameters=None):
    """``controllers.identify.validate`` of ``model`` against the true linearization of the
    bundled ``plant`` with FMU ``parameters``, at model.ts."""
    return ident.validate(model, true_model(plant, model.ts, parameters), plant)


#: The validation experiment is this fraction of the identification's length, with
#: another seed (cosim.identification.identify_system).
HOLDOUT_FRACTION = 0.2


def identify_system(system, trace=None, progress=None, **options):
    """Identify what a system file's [identification] table describes, and validate it on
    a held-back experiment with another seed (no Model Exchange needed).

    ``options`` override the table's settings (experiment: duration, hold, amplitude,
    seed, rest; identification: noise, order, horizon, weighting, decimation, compliance,
    enforce_stability).

    Returns
    -------
    (Model, N4sidResult, dict)
        The model, the N4SID result and the hold-out fit (``identify.holdout_fit``).
    """
    say = progress or (lambda text: None)
    table = {**(system.identification or {}), **{k: v for k, v in options.items()
                                                 if v is not None}}
    experiment = {k: table.get(k) for k in ("duration", "hold", "amplitude", "seed", "rest")}
    n4sid_options = {k: table[k] for k in ("noise", "order", "horizon", "weighting",
                                           "decimation", "compliance", "enforce_stability")
                     if k in table}
    start = time.perf_counter()
    say(f"simulating the experiment of {system.path.name} ...")
    record = run_system_excitation(system, trace=trace, **experiment)
    elapsed = time.perf_counter() - start
    say(f"  done in {elapsed:.1f} s; preprocessing and N4SID ...")
    model, result = ident.identify_experiment(record, progress=progress, **n4sid_options)
    model.provenance["runtime_s"]["simulation"] = elapsed
    holdout = {**experiment, "seed": record.settings["seed"] + 1,
               "duration": _holdout_duration(record)}
    say(f"validation experiment (seed {holdout['seed']}, {holdout['duration']:g} s) ...")
    fit = ident.holdout_fit(model, run_system_excitation(system, **holdout))
    model.provenance["validation"] = {"holdout": fit}
    return model, result, fit


def _holdout_duration(record):
    """HOLDOUT_FRACTION of the experiment, in whole hold intervals (at least 100)."""
    interval = record.ts * record.hold
    intervals = max(100, int(HOLDOUT_FRACTION * record.settings["duration"] / interval))
    return intervals * interval
