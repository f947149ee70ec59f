"""``cosim identify``: excitation experiment -> N4SID -> model file, with the validation report.

    cosim identify PLANT|system.toml -o model.json [--hold N] [--duration S] [--amplitude A] [--seed K]
                   [--noise SIGMA] [--order N] [--horizon I] [--weighting N4SID|MOESP|CVA]
                   [--compliance exact|printed] [--decimation average|sample]
                   [--no-stability] [--set NAME=VALUE]
                   [--trace exp.mcap] [--plot sv.png] [--bode bode.png] [--json]
    cosim identify --from-trace rec.mcap --excite FIELD... --accelerations FIELD...
                   [--rotate-by FIELD FIELD] [--positions FIELD...] [--hold N] [--ts S]

PLANT is a bundled plant (the plant of a study file in cosim/examples), or a
system file with one; the file gives the plant's parameters and the step.  --hold 1 is the paper's
path (plain white noise at ts); --hold N > 1 holds each value N steps and
identifies at ts N (on interval means of y_acc, or on every N-th sample), then
maps the model exactly to ts.  The report compares the
model with the FMU's true linearization.
"""
import argparse
import json
import sys
import time
from pathlib import Path

from controllers import identify as ident
from controllers.n4sid import WEIGHTINGS
from traces.arguments import COUNT, NONNEGATIVE, NONNEGATIVE_WHOLE, POSITIVE
from traces.files import check_outputs

from . import identification
from . import study as studies
from . import system as systems
from .run_cli import resolve_system


def _assignment(text):
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise ValueError(f"--set {text!r}: give NAME=VALUE, e.g. acc_noise_std=0.01.")
    for convert in (int, float):
        try:
            return name, convert(value)
        except ValueError:
            pass
    if value.lower() in ("true", "false"):
        return name, value.lower() == "true"
    raise ValueError(f"--set {text!r}: VALUE must be a number, true or false.")


def _say(text):
    print(text, file=sys.stderr, flush=True)


def plant_from_system_file(path):
    """(plant, parameters, step_size [s]) of the one bundled plant FMU block in a system file.

    Identification drives the plant with its own experiment, so only the
    plant, its parameters and the step are taken from the file.
    """
    system = systems.load(path)
    known = studies.plants()
    plants = [(name, spec) for name, spec in system.blocks.items()
              if spec["type"] == "fmu" and Path(spec["file"]).stem in known
              and Path(spec["file"]).name == spec["file"]
              and not (system.path.parent / spec["file"]).exists()]
    if len(plants) != 1:
        raise ValueError(f"identify: {path} must have exactly one block with a bundled plant FMU "
                         f"({', '.join(f'{p}.fmu' for p in known)}); it has "
                         f"{len(plants)}.")
    name, spec = plants[0]
    if spec.get("mapping") or spec.get("inputs") or spec.get("outputs"):
        raise ValueError(f"identify: {path}: block {name} maps or selects ports; identification "
                         f"uses the bundled plant's own ports, so remove mapping/inputs/outputs.")
    return Path(spec["file"]).stem, dict(spec.get("parameters", {})), system.step_size


def cmd_identify(args):
    if args.from_trace:
        from .identify_recording import run
        if args.plant:
            raise ValueError(f"identify: give a plant ({args.plant}) or --from-trace, not both.")
        check_outputs({"-o": args.out}, [args.from_trace])
        return run(args, None if args.json else _say)
    if not args.plant:
        raise ValueError("identify: give a plant, a system file, or --from-trace REC.mcap.")
    check_outputs({"-o": args.out, "--trace": args.trace, "--plot": args.plot,
                   "--bode": args.bode}, [args.plant])
    start = time.perf_counter()
    plant, start_values, ts = args.plant, {}, args.ts
    known = studies.plants()
    if args.plant not in known:  # a system file, or a bundled example's name
        try:
            args.plant = str(resolve_system(args.plant))
        except systems.SystemFileError as e:
            raise ValueError(f"identify: unknown plant {args.plant!r}; known plants: "
                             f"{', '.join(known)}; or a system file. ({e})") from None
        system = systems.load(args.plant)
        if system.identification:
            return _identify_system(args, system, start)
    if args.plant.endswith(".toml"):
        plant, start_values, step = plant_from_system_file(args.plant)
        ts = step if ts is None else ts
    start_values.update(_assignment(s) for s in args.set)
    model, result = identification.identify(
        plant, **_options(args), ts=ts, start_values=start_values, trace=args.trace,
        say=None if args.json else _say)
    # The truth is linearized with the same FMU parameters as the experiment.
    report = identification.validate(model, plant, parameters=start_values or None)
    model.provenance["validation"] = report.summary()
    model.save(args.out)
    if args.plot:
        ident.plot_singular_values(result, args.plot)
    if args.bode:
        ident.plot_bode(report, args.bode)
    wall = time.perf_counter() - start
    if args.json:
        print(json.dumps({"model": str(args.out), "wall_s": wall, **report.summary(),
                          "singular_values": result.singular_values.tolist(),
                          "order": result.order, "suggested_order": result.suggested_order,
                          "order_reason": result.order_reason}, indent=1))
        return 0
    _print_report(plant, model, result, report, args, wall)
    return 0


#: The options of both routes, by name; None (not given) leaves the defaults.
_OPTIONS = ("duration", "hold", "amplitude", "seed", "noise", "order", "horizon", "weighting",
            "compliance", "decimation")


def _options(args):
    given = {k: getattr(args, k) for k in _OPTIONS if getattr(args, k) is not None}
    return {**given, **({"enforce_stability": False} if args.no_stability else {})}


def _identify_system(args, system, start):
    """The [identification] route: the file's experiment, validated on a held-back one."""
    if args.set or args.ts is not None or args.bode:
        raise ValueError(f"identify: {system.path} has an [identification] table; set the "
                         f"parameters in its blocks and the step in step_size, not with "
                         f"--set or --ts; and --bode compares with a bundled plant's "
                         f"linearization, which this route does not use (it reports a "
                         f"hold-out fit instead).")
    model, result, fit = identification.identify_system(
        system, trace=args.trace, say=None if args.json else _say, **_options(args))
    model.save(args.out)
    if args.plot:
        ident.plot_singular_values(result, args.plot)
    wall = time.perf_counter() - start
    summary = {"model": str(args.out), "wall_s": wall, "system": str(system.path),
               "order": result.order, "suggested_order": result.suggested_order,
               "order_reason": result.order_reason, "holdout": fit.summary(),
               "singular_values": result.singular_values.tolist(),
               **{k: v for k, v in model.provenance["validation"].items() if k != "holdout"}}
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    print(f"{system.path.name}: order {result.order} model at ts = {model.ts:g} s -> "
          f"{args.out}  ({wall:.1f} s)")
    print(f"  suggested order {result.suggested_order}: {result.order_reason}")
    print(f"  hold-out fit (seed {fit.seed}, {fit.samples} samples): " + ", ".join(
        f"{c} {v:.1f} %" for c, v in zip(fit.channels, fit.fit_percent)))
    if fit.positions:
        print("  compliance against the measured positions: " + ", ".join(
            f"{c} {v:.1f} %" for c, v in zip(fit.positions, fit.position_fit_percent)))
    if fit.etf_hinf_relative is not None:
        low, high = fit.etf_band_hz
        print(f"  H-inf error against the empirical transfer function, {low:.3g}-{high:.3g} Hz: "
              f"{fit.etf_hinf_relative:.2%}")
    if "linearization" in summary:
        print(f"  against the {summary['linearization']['plant']}:")
        _print_errors(summary["linearization"])
    else:
        print(f"  not compared with a linearization: {summary['linearization_skipped']}")
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0


def _print_report(plant, model, result, report, args, wall):
    s = result.singular_values
    print(f"{plant}: order {result.order} model at ts = {model.ts:g} s -> {args.out}  "
          f"({wall:.1f} s)")
    print(f"  suggested order {result.suggested_order}: {result.order_reason}")
    print("  singular values / s_1: " + " ".join(f"{v / s[0]:.2e}" for v in s[:10]))
    _print_errors(report.summary())
    for path in (args.plot, args.bode):
        if path:
            print(f"  plot: {path}")


def _print_errors(report):
    """The response, feedthrough and mode errors of a validation report's ``summary()``."""
    for kind in ("inertance", "compliance"):
        e = report[kind]
        at = "".join(f"; at {f} {v:.2e}" if i == 0 else f", {f} {v:.2e}"
                     for i, (f, v) in enumerate(e["at"].items()))
        print(f"  {kind:10s}: H-inf relative {e['hinf_relative']:.2e}, in {ident.BAND[0]:g}-"
              f"{ident.BAND[1]:g} Hz {e['band_relative']:.2e}{at}")
    print(f"  D error {report['D_error']:.2e}; max mode error {report['max_mode_error']:.2e}")
    for m in report["modes"]:
        print(f"    mode {m['f_true_hz']:8.4f} Hz (true) {m['f_identified_hz']:8.4f} Hz "
              f"(identified), relative error {m['relative_error']:.2e}")


def register(subparsers):
    p = subparsers.add_parser("identify", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plant", nargs="?", help=f"a bundled plant ({', '.join(studies.plants())}), or a system file "
                                 f"(.toml): with an [identification] table, the experiment it "
                                 f"describes (any FMU); else the one bundled plant in it, with "
                                 f"its parameters and step"),
    p.add_argument("-o", "--out", default="model.json", help="model file to write (JSON)")
    p.add_argument("--hold", type=COUNT, default=None,
                   help="steps each white-noise value is held; 1 is the paper's path (default 100)")
    p.add_argument("--duration", type=POSITIVE, default=None,
                   help="excitation length [s] (default 50)")
    p.add_argument("--amplitude", type=POSITIVE, default=None,
                   help="excitation std, in the plant inputs' units (default: the amplitude "
                        "of the plant's study file, or of the system file's [identification])")
    p.add_argument("--seed", type=NONNEGATIVE_WHOLE, default=None, help="(default 1)")
    p.add_argument("--noise", type=NONNEGATIVE, default=None,
                   help="white sensor noise on y_acc, relative to each channel's std (0.01 = 1 %%)")
    p.add_argument("--order", type=COUNT, default=None, help="model order (default: suggested)")
    p.add_argument("--horizon", type=COUNT, default=None, help="N4SID block rows (default 40)")
    p.add_argument("--weighting", choices=WEIGHTINGS, default=None, help="(default N4SID)")
    p.add_argument("--compliance", choices=ident.COMPLIANCE_METHODS, default=None,
                   help="C_pos: exact C_acc A_c^-2, or the paper's Markov least squares (4.11)")
    p.add_argument("--decimation", choices=("average", "sample"), default=None,
                   help="with --hold > 1: mean of y_acc over each hold interval (default), or "
                        "every hold-th sample")
    p.add_argument("--no-stability", action="store_true", help="do not enforce a stable A")
    p.add_argument("--ts", type=POSITIVE, default=None,
                   help="master step and model sample time [s] (default: the system file's "
                        "step_size, else the plant's study file's); with --from-trace, the "
                        "model's sample time (default: the recording's)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="FMU parameter for the experiment, e.g. acc_gravity=true (repeatable)")
    p.add_argument("--trace", default=None, help="record the experiment to this MCAP file")
    p.add_argument("--plot", default=None, help="singular-value plot (PNG)")
    p.add_argument("--bode", default=None, help="Bode magnitude plot, identified vs true (PNG)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    r = p.add_argument_group("from a recording (any MCAP: ROS 2 / CDR, JSON), fields as TOPIC:PATH")
    r.add_argument("--from-trace", metavar="REC.mcap", help="identify from this recording")
    r.add_argument("--excite", nargs="+", metavar="FIELD", help="the inputs, e.g. "
                   "/joint_states:effort[0] /joint_states:effort[1]")
    r.add_argument("--accelerations", nargs="+", metavar="FIELD",
                   help="the measured accelerations [m/s2], e.g. /imu:linear_acceleration.x")
    r.add_argument("--rotate-by", nargs=2, metavar="FIELD", help="the angles theta1, theta2 "
                   "[rad]: the accelerations are (acc_n, acc_t), rotated by (6.14)")
    r.add_argument("--positions", nargs="+", metavar="FIELD", help="evaluation positions [m]")
    p.set_defaults(func=cmd_identify)
