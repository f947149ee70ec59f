"""Acceleration-based identification end to end (Sec. IV): the excitation experiment an
[identification] table describes, run through the master (``cosim.workflows.experiment``), the
estimator it calls for on its record (``controllers.identify.identify``: frequency-domain
ML for a periodic excitation, N4SID for white noise), a validation experiment with
another seed, and the comparison with the plant FMU's own linearization
(``cosim.workflows.linearize.true_model``), with the Cramer-Rao bound of the experiment where that
linearization exists.

A bundled plant (``cosim identify TwoBarLinkage``) is identified through its study's
experiment system file, with the parameters and step asked for.
"""
import copy
import time

import numpy as np

from controllers import identify as ident
from controllers import identify_periodic, output_error, uncertainty
from controllers import frequency_ml
from controllers.progress import quarters

from ..files import study as studies
from ..files.excitations import EXCITATIONS, PERIODIC
from .experiment import run_system_excitation
from .linearize import NoLinearization, true_model

#: The N4SID path's options and their defaults, and the periodic path's (a periodic
#: experiment refuses the N4SID's options, and the other way round).
N4SID_OPTIONS = {"noise": 0.0, "horizon": 40, "weighting": "N4SID", "compliance": "exact",
                 "enforce_stability": True, "decimation": "average"}
PERIODIC_OPTIONS = {"integral": False, "pickup": "auto", "frequencies": ()}


def estimate(record, order=None, ts=None, say=None, **options):
    """The inertance and compliance of an experiment's record, by the estimator its
    excitation calls for: frequency-domain ML on a periodic one
    (``controllers.identify_periodic.identify_record``), N4SID on white noise
    (``controllers.identify.identify_experiment``).  ``options`` are that estimator's
    (``PERIODIC_OPTIONS``, ``N4SID_OPTIONS``); the other's are refused by name.

    Returns
    -------
    (Model, result)
        The model, and the estimator's result (``identify_periodic.PeriodicResult`` or
        ``controllers.n4sid.N4sidResult``).
    """
    periodic = "period_steps" in record.settings
    valid = PERIODIC_OPTIONS if periodic else N4SID_OPTIONS
    wrong = sorted(k for k, v in options.items() if k not in valid and v is not None)
    if wrong:
        kind = record.settings.get("excitation", {}).get("kind", "white")
        raise ValueError(f"identify: {', '.join(wrong)} do(es) not apply to a {kind} "
                         f"experiment; its estimator takes {', '.join(['order', *valid])}.")
    given = {k: v for k, v in options.items() if v is not None and k in valid}
    if periodic:
        model, result, _ = identify_periodic.identify_record(record, order=order, ts=ts,
                                                             say=say, **given)
        return model, result
    return ident.identify_experiment(record, order=order, ts=ts, say=say, **given)


#: The experiment's settings a caller may override (``cosim.workflows.experiment.run_system_excitation``),
#: and the estimator's, which an [identification] table may also give.
EXPERIMENT_OPTIONS = ("excitation", "amplitude", "hold", "duration", "periods", "seed", "rest")
ESTIMATOR_OPTIONS = ("order", *N4SID_OPTIONS, *PERIODIC_OPTIONS)
#: The validation experiment: a fraction of a white-noise identification's length; one
#: period of a periodic one (its transient fitted, so none to settle).
HOLDOUT_FRACTION = 0.2


def plant_system(plant, ts=None, parameters=None):
    """The experiment system of bundled ``plant``'s study, with the plant block's
    ``parameters`` merged in and the step ``ts`` [s] (default the file's)."""
    study = studies.for_plant(plant)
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
    estimator = {k: options.get(k, table.get(k)) for k in ESTIMATOR_OPTIONS}
    if not estimator.get("frequencies"):
        estimator["frequencies"] = studies.command_frequencies(system)
    return estimator


def identify_experiment_of(system, trace=None, say=None, **options):
    """The experiment a system file's [identification] table describes, and the estimator
    on its record.

    ``options`` override the table's settings: the experiment's (``EXPERIMENT_OPTIONS``;
    ``excitation`` is the kind) and the estimator's (``ESTIMATOR_OPTIONS``).  ``say``
    (callable(str), optional) receives a line per stage.

    Returns
    -------
    (Model, result, controllers.experiment.Experiment)
        ``result``: an ``identify_periodic.PeriodicResult`` or an ``n4sid.N4sidResult``.
    """
    say = say or (lambda text: None)
    unknown = sorted(set(options) - set(EXPERIMENT_OPTIONS) - set(ESTIMATOR_OPTIONS))
    if unknown:
        raise TypeError(f"identify: unknown option(s) {', '.join(unknown)}.")
    experiment = {("kind" if k == "excitation" else k): options.get(k)
                  for k in EXPERIMENT_OPTIONS}
    estimator = estimator_options(system, options)
    start = time.perf_counter()
    say(f"simulating the experiment of {system.path.name} ...")
    record = run_system_excitation(system, trace=trace, progress=_simulated(say, system.step_size),
                                   **experiment)
    elapsed = time.perf_counter() - start
    kind = record.settings["excitation"]["kind"]
    say(f"  done in {elapsed:.1f} s; the {kind} excitation's estimator ...")
    if kind not in PERIODIC:  # the periodic estimator's options mean nothing here
        estimator = {k: v for k, v in estimator.items() if k not in PERIODIC_OPTIONS}
    model, result = estimate(record, say=say, **estimator)
    model.provenance["runtime_s"]["simulation"] = elapsed
    return model, result, record


def identify_system(system, trace=None, say=None, **options):
    """Identify what a system file's [identification] table describes, and validate it on
    a held-back experiment with another seed (no Model Exchange needed), and against the
    plant's linearization where its FMU has one.

    ``options`` as ``identify_experiment_of``.

    Returns
    -------
    (Model, result, controllers.identify.HoldoutFit)
    """
    say = say or (lambda text: None)
    model, result, record = identify_experiment_of(system, trace, say, **options)
    holdout = _holdout_settings(record)
    say(f"validation experiment (seed {holdout['seed']}, {_length(record, holdout):g} s) ...")
    validation = run_system_excitation(system, **holdout)
    if "period_steps" in record.settings:
        fit = identify_periodic.holdout(model, validation)
    else:
        integral = options.get("integral")
        integral = (system.identification or {}).get("integral") if integral is None else integral
        model, fit = refined(model, record, lambda m: ident.holdout_fit(m, validation),
                             bool(integral), say)
    model.provenance["validation"] = {"holdout": fit.summary(),
                                      **linearization_check(model, system, result)}
    return model, result, fit


def refined(model, record, holdout, integral=False, say=None):
    """(model, hold-out fit): the output-error refinement of an N4SID ``model`` on its white-
    noise ``record`` (``controllers.output_error.refine``), kept unless its fit on held-out
    data, ``holdout(model)`` (a ``controllers.identify.HoldoutFit``), is worse than the
    N4SID model's by more than the noise explains (``identify.significantly_worse``); the
    provenance's "refinement" says which was kept and why."""
    say = say or (lambda text: None)
    start = holdout(model)
    say("output-error refinement of the N4SID model ...")
    try:
        candidate, report = output_error.refine(model, record, integral)
    except (ValueError, np.linalg.LinAlgError) as e:
        model.provenance["refinement"] = {"kept": "N4SID", "why": f"the refinement failed: {e}"}
        return model, start
    better = holdout(candidate)
    worse, z = ident.significantly_worse(better, start)
    report.update(holdout_n4sid=start.fit_percent, holdout_refined=better.fit_percent,
                  holdout_z=z, kept="N4SID" if worse else "output error",
                  why=(f"its hold-out residual is larger than N4SID's beyond the noise (z = "
                       f"{z:.2f}); the N4SID model stays" if worse else
                       f"its hold-out residual is no larger than N4SID's beyond the noise "
                       f"(z = {z:.2f})"))
    kept, fit = (model, start) if worse else (candidate, better)
    kept.provenance = {**model.provenance, "refinement": report}
    say(f"  order {report['order']}: hold-out fit " + ", ".join(
        f"{a:.1f} -> {b:.1f} %" for a, b in zip(start.fit_percent, better.fit_percent))
        + f"; kept the {report['kept']} model")
    return kept, fit


def identify(plant, ts=None, start_values=None, trace=None, say=None, **options):
    """``identify_system`` of a bundled ``plant``'s study experiment (``plant_system``) with
    FMU ``start_values`` and step ``ts`` [s].

    Returns
    -------
    (Model, result)
    """
    model, result, _ = identify_system(plant_system(plant, ts, start_values), trace, say,
                                       **options)
    model.provenance["experiment"]["start_values"] = dict(start_values or {})
    return model, result


def _simulated(say, ts):
    """A simulator ``progress(k, n_steps)`` that says how much of the run is simulated,
    each quarter and at the end (``controllers.progress.quarters``), for a step of ``ts`` [s]."""
    return quarters(say, lambda k, n_steps: f"  simulated {k * ts:.1f} s of "
                                            f"{n_steps * ts:.1f} s")


def validate_on_plant(model, plant, parameters=None):
    """``controllers.identify.validation_report`` of ``model`` against the true linearization of the
    bundled ``plant`` with FMU ``parameters``, at model.ts, with pointwise errors at its
    study's command frequencies."""
    return ident.validation_report(model, true_model(plant, model.ts, parameters), plant,
                          studies.for_plant(plant).commands["frequencies"])


def linearization_check(model, system, result=None):
    """{"linearization": the ``ValidationReport.summary()`` of ``model`` against the
    system's exact linear model (``cosim.workflows.linearize.true_model``), and, for a periodic
    experiment's ``result``, "cramer_rao": the bound of that experiment at the exact
    model (``controllers.uncertainty.cramer_rao``)} when the plant FMU offers Model
    Exchange, else {"linearization_skipped": why not}."""
    try:
        truth = true_model(system, model.ts)
    except NoLinearization as e:
        return {"linearization_skipped": str(e)}
    frequencies = studies.command_frequencies(system)
    check = {"linearization": ident.validation_report(model, truth, truth.provenance["source"],
                                             frequencies).summary()}
    if isinstance(result, identify_periodic.PeriodicResult):
        problem = frequency_ml.Problem.of(result.data)
        check["cramer_rao"] = uncertainty.cramer_rao(truth, result.best, problem, frequencies)
    return check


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
