"""Acceleration-based identification end to end (Sec. IV): ``identify``, the one entry.

A bundled plant (``cosim identify TwoBarLinkage``) is identified through its study's
experiment system file, with the FMU parameters and the step asked for; a system file
with an [identification] table (``cosim identify linkage_identification``) through that
table.  Either way, in this order:

1. the excitation experiment the table describes, run through the master
   (``cosim.workflows.experiment``), and a validation experiment held back: the same
   excitation with the next seed;
2. the estimator the record calls for (``controllers.estimator``: frequency-domain ML
   for a periodic excitation, N4SID for white noise);
3. the model's fit on the held-back record (for white noise, the output-error
   refinement is kept where this fit does not say it is worse), and the model's
   comparison with the plant FMU's own linearization
   (``cosim.workflows.linearize.true_model``), with the Cramer-Rao bound of the
   experiment where that linearization exists.

Each stage is done once and hands on what it made, so the data go one way: the system
file into the experiments, the records into the estimator, the model into the checks
(``benchmarks/data_flow.py`` follows them).

``run_and_estimate`` is the experiment and the estimator alone: ``cosim paper``
compares its model with the linearization itself.
"""
import copy
import time

from controllers import estimator
from controllers import identify_periodic, uncertainty
from controllers import frequency_ml
from controllers.progress import quarters
from controllers.validation import validation_report

from ..files import study as studies
from ..files.excitations import EXCITATIONS
from .experiment import run_system_excitation
from .linearize import NoLinearization, true_model

#: The experiment's settings a caller may override (``cosim.workflows.experiment.run_system_excitation``);
#: the estimator's (``controllers.estimator.OPTIONS``) an [identification] table may also give.
EXPERIMENT_OPTIONS = ("excitation", "amplitude", "hold", "duration", "periods", "seed", "rest")
#: The validation experiment: a fraction of a white-noise identification's length; one
#: period of a periodic one (its transient fitted, so none to settle).
HOLDOUT_FRACTION = 0.2


def plant_system(plant, ts=None, parameters=None):
    """The experiment system of a bundled plant's study (``plant``: its name or its
    ``cosim.files.study.Study``), with the plant block's ``parameters`` merged in and the
    step ``ts`` [s] (default the file's)."""
    study = studies.for_plant(plant) if isinstance(plant, str) else plant
    system = copy.deepcopy(study.experiment)
    block = system.blocks[study.plant_block]
    block["parameters"] = {**block.get("parameters", {}), **(parameters or {})}
    if ts is not None:
        system.step_size = float(ts)
    return system


def estimator_options(system, options):
    """The estimator's options for ``system``'s experiment: ``options`` over its
    [identification] table's, the frequencies of its commands where neither gives them."""
    table = system.identification or {}
    # an option given as None (not on the command line) leaves the table's value
    chosen = {k: options[k] if options.get(k) is not None else table.get(k)
              for k in estimator.OPTIONS}
    if not chosen.get("frequencies"):
        chosen["frequencies"] = _command_frequencies(system)
    return chosen


def identify(target, ts=None, start_values=None, trace=None, say=None, **options):
    """Identify a bundled plant or what a system file's [identification] table describes,
    and validate the model (module docstring).

    Parameters
    ----------
    target : str, cosim.files.study.Study or cosim.files.system.System
        A bundled plant, by its name or its study: its study's experiment
        (``plant_system``) with the FMU ``start_values`` and the step ``ts`` [s], the model
        compared with the FMU's linearization with those parameters
        (``validate_on_plant``).  Or a system file with an [identification] table, which
        gives its parameters and step itself: the model compared with its plant's
        linearization where the FMU offers Model Exchange (``linearization_check``).
    trace : str or Path, optional
        MCAP file the experiment (not the validation experiment) is recorded to.
    say : callable(str), optional
        Receives a line per stage.
    **options
        Override the table's settings: the experiment's (``EXPERIMENT_OPTIONS``;
        ``excitation`` is the kind) and the estimator's (``controllers.estimator.OPTIONS``).

    Returns
    -------
    (Model, result, controllers.holdout.HoldoutFit, ValidationReport or None)
        ``result``: an ``identify_periodic.PeriodicResult`` or an ``n4sid.N4sidResult``;
        the report of the comparison with the linearization, None where there is none.
        The model's provenance has the "validation": for a bundled plant the report's
        summary, for a system file the hold-out fit's and the comparison's.
    """
    say = say or (lambda text: None)
    study = studies.for_plant(target) if isinstance(target, str) else target
    if isinstance(study, studies.Study):
        system = plant_system(study, ts, start_values)
    elif ts is not None or start_values:
        raise TypeError(f"identify: {target.path} gives its parameters in its blocks and its "
                        f"step in step_size; ts and start_values are a bundled plant's.")
    else:
        system, study = target, None
    experiment, chosen = _split(system, options)
    record, elapsed = _experiment(system, trace, say, experiment)
    # the validation experiment's settings follow from the record alone, so both run
    # before the estimator: the records go on together, not back to the master later
    holdout = _holdout_settings(record)
    say(f"  done in {elapsed:.1f} s; validation experiment (seed {holdout['seed']}, "
        f"{_length(record, holdout):g} s) ...")
    validation = run_system_excitation(system, **holdout)
    say(f"the {_kind(record)} excitation's estimator ...")
    model, result, fit = estimator.estimate_held_out(record, validation, say, **chosen)
    model.provenance["runtime_s"]["simulation"] = elapsed
    if study is None:
        report, check = _compared(model, system, result)
        model.provenance["validation"] = {"holdout": fit.summary(), **check}
    else:
        model.provenance["experiment"]["start_values"] = dict(start_values or {})
        report = validate_on_plant(model, study, start_values or None)
        model.provenance["validation"] = report.summary()
    return model, result, fit, report


def run_and_estimate(system, trace=None, say=None, **options):
    """The experiment a system file's [identification] table describes, and the estimator
    on its record, without a validation experiment.

    ``trace``, ``say`` and ``options`` as ``identify``'s.

    Returns
    -------
    (Model, result, controllers.experiment.Experiment)
        ``result``: an ``identify_periodic.PeriodicResult`` or an ``n4sid.N4sidResult``.
    """
    say = say or (lambda text: None)
    experiment, chosen = _split(system, options)
    record, elapsed = _experiment(system, trace, say, experiment)
    say(f"  done in {elapsed:.1f} s; the {_kind(record)} excitation's estimator ...")
    model, result = _estimate(record, chosen, elapsed, say)
    return model, result, record


def _split(system, options):
    """(the experiment's overrides, the estimator's options) of ``options``."""
    unknown = sorted(set(options) - set(EXPERIMENT_OPTIONS) - set(estimator.OPTIONS))
    if unknown:
        raise TypeError(f"identify: unknown option(s) {', '.join(unknown)}.")
    experiment = {("kind" if k == "excitation" else k): options.get(k)
                  for k in EXPERIMENT_OPTIONS}
    return experiment, estimator_options(system, options)


def _experiment(system, trace, say, overrides):
    """(record, seconds it took) of the system's experiment."""
    start = time.perf_counter()
    say(f"simulating the experiment of {system.path.name} ...")
    record = run_system_excitation(system, trace=trace, progress=_simulated(say, system.step_size),
                                   **overrides)
    return record, time.perf_counter() - start


def _kind(record):
    """The excitation's kind ("white", "multisine", "prbs") of an experiment's record."""
    return record.settings["excitation"]["kind"]


def _estimate(record, options, elapsed, say):
    """(model, result) of ``controllers.estimator.estimate`` on ``record``, the
    experiment's ``elapsed`` [s] in the provenance."""
    model, result = estimator.estimate(record, say=say, **estimator.options_for(record, options))
    model.provenance["runtime_s"]["simulation"] = elapsed
    return model, result


def _simulated(say, ts):
    """A simulator ``progress(k, n_steps)`` that says how much of the run is simulated,
    each quarter and at the end (``controllers.progress.quarters``), for a step of ``ts`` [s]."""
    return quarters(say, lambda k, n_steps: f"  simulated {k * ts:.1f} s of "
                                            f"{n_steps * ts:.1f} s")


def validate_on_plant(model, plant, parameters=None):
    """``controllers.validation.validation_report`` of ``model`` against the true linearization
    of a bundled plant (``plant``: its name or its study) with FMU ``parameters``, at
    model.ts, with pointwise errors at its study's command frequencies."""
    study = studies.for_plant(plant) if isinstance(plant, str) else plant
    return validation_report(model, true_model(study, model.ts, parameters), study.plant,
                                   study.commands["frequencies"])


def linearization_check(model, system, result=None):
    """{"linearization": the ``ValidationReport.summary()`` of ``model`` against the
    system's exact linear model (``cosim.workflows.linearize.true_model``), and, for a periodic
    experiment's ``result``, "cramer_rao": the bound of that experiment at the exact
    model (``controllers.uncertainty.cramer_rao``)} when the plant FMU offers Model
    Exchange, else {"linearization_skipped": why not}."""
    return _compared(model, system, result)[1]


def _compared(model, system, result):
    """(the ValidationReport or None, ``linearization_check``'s dict)."""
    try:
        truth = true_model(system, model.ts)
    except NoLinearization as e:
        return None, {"linearization_skipped": str(e)}
    frequencies = _command_frequencies(system)
    report = validation_report(model, truth, truth.provenance["source"], frequencies)
    check = {"linearization": report.summary()}
    if isinstance(result, identify_periodic.PeriodicResult):
        problem = frequency_ml.Problem.of(result.data)
        check["cramer_rao"] = uncertainty.cramer_rao(truth, result.best, problem, frequencies)
    return report, check


def _command_frequencies(system):
    """[Hz] where the compliance of ``system``'s identification is reported: its
    [identification] table's ``frequencies`` (a study's experiment inherits its commands'),
    or none."""
    return list((system.identification or {}).get("frequencies", []))


def _holdout_settings(record):
    """The validation experiment's overrides: the identification's excitation with the next
    seed; one period of a periodic excitation, HOLDOUT_FRACTION of a white one in whole
    hold intervals (at least 100)."""
    spec = dict(record.settings["excitation"])
    kind = spec.pop("kind")
    level = spec.pop(EXCITATIONS[kind][0])
    settings = {**spec, "kind": kind, "amplitude": level, "seed": record.settings["seed"] + 1,
                "rest": record.settings["rest"]}
    if "period_steps" in record.settings:
        return {**settings, "periods": 1, "settle": 0}
    interval = record.ts * record.hold
    intervals = max(100, int(HOLDOUT_FRACTION * record.settings["duration"] / interval))
    return {**settings, "duration": intervals * interval}


def _length(record, holdout):
    """The validation experiment's excitation [s]."""
    if "periods" in holdout:
        return holdout["periods"] * record.settings["period_steps"] * record.ts
    return holdout["duration"]
