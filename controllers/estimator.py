"""The estimator of an identification experiment's record, whichever its excitation.

- ``estimate``: the one entry, record -> model: frequency-domain maximum likelihood of
  the structured model on a periodic excitation (``controllers.identify_periodic``),
  N4SID on white noise (``controllers.identify``);
- ``refined``: an N4SID model's output-error refinement (``controllers.output_error``),
  kept only where data held out of the identification do not say it is worse.

What runs the experiments and compares the model with the FMU's linearization is
``cosim.workflows.identification``.
"""
import numpy as np

from controllers import identify_periodic, output_error
from controllers.holdout import holdout_fit, significantly_worse
from controllers.identify import estimate_n4sid

#: The N4SID path's options and their defaults, and the periodic path's (a periodic
#: record refuses the N4SID's options, and the other way round).
N4SID_OPTIONS = {"noise": 0.0, "horizon": 40, "weighting": "N4SID", "compliance": "exact",
                 "enforce_stability": True, "decimation": "average"}
PERIODIC_OPTIONS = {"integral": False, "pickup": "auto", "frequencies": ()}
#: Every option of either estimator.
OPTIONS = ("order", *N4SID_OPTIONS, *PERIODIC_OPTIONS)


def estimate(record, order=None, ts=None, say=None, **options):
    """The inertance and compliance of an experiment's record, by the estimator its
    excitation calls for: frequency-domain ML on a periodic one
    (``controllers.identify_periodic.estimate_periodic``), N4SID on white noise
    (``controllers.identify.estimate_n4sid``).

    Parameters
    ----------
    record : controllers.experiment.Experiment
        Periodic when its settings have ``period_steps``.
    order : int, optional
        The model order; default the estimator's choice.
    ts : float, optional
        The model's sample time [s]; default the record's.
    say : callable(str), optional
        Receives the estimator's progress lines.
    **options
        That estimator's (``PERIODIC_OPTIONS``, ``N4SID_OPTIONS``); None leaves its
        default, and the other estimator's are refused by name.

    Returns
    -------
    (controllers.model.Model, result)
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
        return identify_periodic.estimate_periodic(record, order=order, ts=ts, say=say, **given)
    return estimate_n4sid(record, order=order, ts=ts, say=say, **given)


def options_for(record, options):
    """``options`` (any of ``OPTIONS``, e.g. a command's and its system file's) without the
    periodic estimator's where ``record`` is not periodic: they mean nothing there."""
    if "period_steps" in record.settings:
        return dict(options)
    return {k: v for k, v in options.items() if k not in PERIODIC_OPTIONS}


def estimate_held_out(record, validation, say=None, **options):
    """``estimate`` of ``record`` with ``options_for`` it, then its fit on the
    ``validation`` record it was not identified from: (model, result, hold-out fit).  A
    periodic model's fit is ``identify_periodic.holdout``; an N4SID model is first refined
    (``refined``, with ``options``' ``integral``), judged by ``holdout.holdout_fit`` on
    ``validation``.  One call, so the records go through the estimator once."""
    model, result = estimate(record, say=say, **options_for(record, options))
    if "period_steps" in record.settings:
        return model, result, identify_periodic.holdout(model, validation)
    model, fit = refined(model, record, lambda m: holdout_fit(m, validation),
                         bool(options.get("integral")), say)
    return model, result, fit


def refined(model, record, holdout, integral=False, say=None):
    """(model, hold-out fit): the output-error refinement of an N4SID ``model`` on its white-
    noise ``record`` (``controllers.output_error.refine``), kept unless its fit on held-out
    data, ``holdout(model)`` (a ``controllers.holdout.HoldoutFit``), is worse than the
    N4SID model's by more than the noise explains (``holdout.significantly_worse``); the
    provenance's "refinement" says which was kept and why.

    Both hold-out fits are computed together, after the refinement (which does not
    change ``model``), so the held-out record is read in one place rather than before
    and after ``controllers.output_error``."""
    say = say or (lambda text: None)
    say("output-error refinement of the N4SID model ...")
    try:
        candidate, report = output_error.refine(model, record, integral)
    except (ValueError, np.linalg.LinAlgError) as e:
        model.provenance["refinement"] = {"kept": "N4SID", "why": f"the refinement failed: {e}"}
        return model, holdout(model)
    start, better = holdout(model), holdout(candidate)
    worse, z = significantly_worse(better, start)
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
