"""Acceleration-based identification of a bundled plant FMU (Sec. IV), end to end: the
excitation experiment through the master (``cosim.experiment``), N4SID and the
compliance on its record (``controllers.identify``), and the validation against the
FMU's own linearization (``cosim.linearize.true_model``).
"""
import time

from controllers import identify as ident
from controllers.progress import quarters

from . import study as studies
from .experiment import SYSTEM_DEFAULTS, run_excitation, run_system_excitation
from .linearize import NoLinearization, true_model


def identify(plant, duration=None, hold=None, amplitude=None, seed=1, ts=None,
             start_values=None, trace=None, say=None, **options):
    """Run the excitation experiment on ``plant`` and identify its inertance and compliance.

    Parameters
    ----------
    plant : str
        A bundled plant (``cosim.study.for_plant``).
    duration : float, optional
        Length of the excitation [s].
    hold : int, optional
        Steps each white-noise value is held; 1 is the paper's path, > 1 the multi-rate path.
    amplitude : float, optional
        Excitation std, in the plant inputs' units.
    seed : int
    ts : float, optional
        The master step and the model's sample time [s].  ``duration``, ``hold``,
        ``amplitude`` and ``ts`` default to the plant's study file (its experiment's
        settings and step_size; ``cosim.experiment.SYSTEM_DEFAULTS`` where it gives none).
    start_values : dict, optional
        FMU parameters for the experiment.
    trace : str or Path, optional
        MCAP file for the experiment.
    say : callable(str), optional
        Receives a line per stage, and at each quarter of the simulation and of the QR.
    **options
        Passed to ``controllers.identify.identify_experiment``.

    Returns
    -------
    (Model, N4sidResult)
    """
    say = say or (lambda text: None)
    experiment = studies.for_plant(plant).experiment
    table = {**SYSTEM_DEFAULTS, **experiment.identification}
    duration, hold, amplitude = (table[k] if v is None else v for k, v in (
        ("duration", duration), ("hold", hold), ("amplitude", amplitude)))
    ts = experiment.step_size if ts is None else ts
    start = time.perf_counter()
    say(f"simulating {duration:g} s of {plant} at ts = {ts:g} s, white excitation std "
        f"{amplitude:g}, hold {hold} ...")
    record = run_excitation(plant, duration, amplitude, seed=seed, hold=hold, ts=ts,
                            start_values=start_values, trace=trace,
                            progress=_simulated(say, ts))
    elapsed = time.perf_counter() - start
    say(f"  done in {elapsed:.1f} s; preprocessing and N4SID ...")
    model, result = ident.identify_experiment(record, say=say, **options)
    model.provenance["runtime_s"]["simulation"] = elapsed
    return model, result


def _simulated(say, ts):
    """A simulator ``progress(k, n_steps)`` that says how much of the run is simulated,
    each quarter and at the end (``controllers.progress.quarters``), for a step of ``ts`` [s]."""
    return quarters(say, lambda k, n_steps: f"  simulated {k * ts:.1f} s of "
                                            f"{n_steps * ts:.1f} s")


def validate(model, plant, parameters=None):
    """``controllers.identify.validate`` of ``model`` against the true linearization of the
    bundled ``plant`` with FMU ``parameters``, at model.ts, with pointwise errors at its
    study's command frequencies."""
    return ident.validate(model, true_model(plant, model.ts, parameters), plant,
                          studies.for_plant(plant).commands["frequencies"])


#: The validation experiment is this fraction of the identification's length, with
#: another seed (cosim.identification.identify_system).
HOLDOUT_FRACTION = 0.2


def identify_system(system, trace=None, say=None, **options):
    """Identify what a system file's [identification] table describes, and validate it on
    a held-back experiment with another seed (no Model Exchange needed).

    ``options`` override the table's settings (experiment: duration, hold, amplitude,
    seed, rest; identification: noise, order, horizon, weighting, decimation, compliance,
    enforce_stability).  ``say`` (callable(str), optional) receives a line per stage.

    Returns
    -------
    (Model, N4sidResult, controllers.identify.HoldoutFit)
        The model, the N4SID result and the hold-out fit (``identify.holdout_fit``).
    """
    say = say or (lambda text: None)
    model, result, record = identify_experiment_of(system, trace, say, **options)
    experiment = {k: record.settings.get(k) for k in _EXPERIMENT}
    holdout = {**experiment, "seed": record.settings["seed"] + 1,
               "duration": _holdout_duration(record)}
    say(f"validation experiment (seed {holdout['seed']}, {holdout['duration']:g} s) ...")
    fit = ident.holdout_fit(model, run_system_excitation(system, **holdout))
    model.provenance["validation"] = {"holdout": fit.summary(),
                                      **linearization_check(model, system)}
    return model, result, fit


def linearization_check(model, system):
    """{"linearization": the ``ValidationReport.summary()`` of ``model`` against the
    system's exact linear model (``cosim.linearize.true_model``)} when its plant FMU offers
    Model Exchange, else {"linearization_skipped": why not}."""
    try:
        truth = true_model(system, model.ts)
    except NoLinearization as e:
        return {"linearization_skipped": str(e)}
    return {"linearization": ident.validate(model, truth, truth.provenance["source"]).summary()}


#: The experiment's settings of an [identification] table; the rest are N4SID's.
_EXPERIMENT = ("duration", "hold", "amplitude", "seed", "rest")
_N4SID = ("noise", "order", "horizon", "weighting", "decimation", "compliance",
          "enforce_stability")


def identify_experiment_of(system, trace=None, say=None, **options):
    """The experiment a system file's [identification] table describes, and N4SID on it.

    ``options`` override the table's settings (see ``identify_system``); ``say``
    (callable(str), optional) receives a line per stage.

    Returns
    -------
    (Model, N4sidResult, controllers.experiment.Experiment)
    """
    say = say or (lambda text: None)
    table = {**(system.identification or {}), **{k: v for k, v in options.items()
                                                 if v is not None}}
    start = time.perf_counter()
    say(f"simulating the experiment of {system.path.name} ...")
    record = run_system_excitation(system, trace=trace,
                                   progress=_simulated(say, system.step_size),
                                   **{k: table.get(k) for k in _EXPERIMENT})
    elapsed = time.perf_counter() - start
    say(f"  done in {elapsed:.1f} s; preprocessing and N4SID ...")
    model, result = ident.identify_experiment(record, say=say,
                                              **{k: table[k] for k in _N4SID if k in table})
    model.provenance["runtime_s"]["simulation"] = elapsed
    return model, result, record


def _holdout_duration(record):
    """HOLDOUT_FRACTION of the experiment, in whole hold intervals (at least 100)."""
    interval = record.ts * record.hold
    intervals = max(100, int(HOLDOUT_FRACTION * record.settings["duration"] / interval))
    return intervals * interval
