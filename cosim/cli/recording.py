"""``cosim identify --from-trace REC.mcap``: identification from a rig's recording.

    cosim identify --from-trace rec.mcap --excite /joint_states:effort[0] /joint_states:effort[1]
                   --accelerations /imu:linear_acceleration.x /imu:linear_acceleration.y
                   [--rotate-by /joint_states:position[0] /joint_states:position[1]]
                   [--positions TOPIC:PATH ...] [--hold N] [--ts S] -o model.json

The fields are read by ``traces.recording`` (ROS 2 / CDR through the official
decoder, JSON), aligned and checked by ``controllers.recording`` (uniform
sampling, a common rate, a lead-in at rest, the hold), and identified as an
experiment of the master is.  The last ``HOLDOUT_FRACTION`` of the excitation is
held back: the model, run from rest through the whole recording, is scored on it.
"""
import dataclasses
import json
import time

from controllers.estimator import refined
from controllers.holdout import holdout_fit
from controllers.identify import estimate_n4sid
from controllers.progress import quarters
from controllers.rates import to_fast_rate
from controllers.recording import RecordingError, experiment_from_samples
from traces.recording import read_fields

#: The share of the excitation held back for validation.
HOLDOUT_FRACTION = 0.2


def run(args, say, plot):
    """Identify from ``args.from_trace``; prints the summary; returns the exit code.
    ``say`` (callable(str), or None for quiet) receives a line per stage; ``plot(model,
    result)`` draws ``--plot``."""
    say = say or (lambda text: None)
    start = time.perf_counter()
    groups = {"excite": args.excite, "accelerations": args.accelerations,
              "positions": args.positions, "rotate_by": args.rotate_by}
    if not args.excite or not args.accelerations:
        raise ValueError("identify --from-trace: give --excite (the inputs' fields) and "
                         "--accelerations (the measured accelerations' fields), as TOPIC:PATH.")
    _refuse_repeated_fields(groups)
    say(f"reading {args.from_trace} ...")
    series = read_fields(args.from_trace, [f for fields in groups.values() for f in fields or []],
                         progress=quarters(say, lambda done, total: f"  read {done / 1e6:.0f} "
                                           f"of {total / 1e6:.0f} MB"))
    read_s = time.perf_counter() - start
    try:
        record = experiment_from_samples(
            *({f: series[f] for f in groups[k] or []} for k in groups), hold=args.hold,
            source=str(args.from_trace))
    except RecordingError as e:
        raise RecordingError(f"{args.from_trace}: {e}") from None
    identified = _head(record, 1.0 - HOLDOUT_FRACTION)
    say(f"  {len(record.time)} samples at {record.ts:g} s, hold {record.hold}, "
        f"{record.rest_steps} at rest; identifying on the first "
        f"{1 - HOLDOUT_FRACTION:.0%} of the excitation ...")
    options = {k: getattr(args, k) for k in ("noise", "order", "horizon", "weighting",
                                              "compliance", "decimation")
               if getattr(args, k) is not None}
    model, result = estimate_n4sid(identified, say=None if args.json else say,
                                              ts=args.ts, **options)
    scored_from = (len(identified.time) - record.rest_steps) // record.hold
    scored = lambda m: holdout_fit(_at_rate(m, record), record, scored_from=scored_from)
    model, fit = refined(model, identified, scored, bool(args.integral), say)
    model.provenance["validation"] = {"holdout": fit.summary()}
    model.provenance["runtime_s"]["reading"] = read_s
    model.save(args.out)
    if args.plot:
        plot(model, result)
    summary = {"model": str(args.out), "recording": str(args.from_trace),
               "samples": len(record.time), "sample_time_s": record.ts, "hold": record.hold,
               "rest_samples": record.rest_steps, "order": result.order,
               "order_reason": result.order_reason, "holdout": fit.summary(),
               "plot": args.plot, "wall_s": time.perf_counter() - start, "reading_s": read_s}
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    print(f"{args.from_trace}: order {result.order} model at ts = {model.ts:g} s -> {args.out} "
          f"({summary['wall_s']:.1f} s, {read_s:.1f} s of it reading)")
    print(f"  hold-out fit (last {HOLDOUT_FRACTION:.0%}, {fit.samples} samples): " + ", ".join(
        f"{c} {v:.1f} %" for c, v in zip(fit.channels, fit.fit_percent)))
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0


def _refuse_repeated_fields(groups):
    """Each field is one input or output: a field given twice (a typo for another one)
    would silently make a model with fewer channels."""
    seen = {}
    for option, fields in groups.items():
        for field in fields or []:
            flag = "--" + option.replace("_", "-")
            if field in seen:
                where = f"in {flag}" if seen[field] == flag else f"({seen[field]} and {flag})"
                raise ValueError(f"identify --from-trace: the field {field} is given twice "
                                 f"{where}; each field is one input or output, so give each "
                                 f"once.")
            seen[field] = flag


def _head(record, fraction):
    """The record up to ``fraction`` of its excitation, in whole hold intervals."""
    intervals = int(fraction * (len(record.time) - record.rest_steps) // record.hold)
    n = record.rest_steps + intervals * record.hold
    return dataclasses.replace(record, time=record.time[:n], u=record.u[:n],
                               outputs={k: v[:n] for k, v in record.outputs.items()})


def _at_rate(model, record):
    """The model at the recording's rate, where the hold-out fit runs it."""
    if abs(model.ts - record.ts) <= 1e-12 * record.ts:
        return model
    A, B = to_fast_rate(model.A, model.B, model.ts, record.ts)
    return dataclasses.replace(model, ts=record.ts, A=A, B=B)
