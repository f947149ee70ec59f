"""``cosim identify``: excitation experiment -> estimator -> model file, with the validation report.

    cosim identify PLANT|system.toml -o model.json [--excitation white|multisine|prbs]
                   [--amplitude A] [--periods P] [--hold N] [--duration S] [--seed K]
                   [--order N] [--integral | --no-integral] [--pickup auto|true|false]
                   [--noise SIGMA] [--horizon I] [--weighting N4SID|MOESP|CVA]
                   [--compliance exact|printed] [--decimation average|sample]
                   [--no-stability] [--set NAME=VALUE] [--ts S]
                   [--trace exp.mcap] [--plot id.png] [--bode bode.png] [--json]
    cosim identify --from-trace rec.mcap --excite FIELD... --accelerations FIELD...
                   [--rotate-by FIELD FIELD] [--positions FIELD...] [--hold N] [--ts S]

A system file's [identification] table describes the experiment (cosim.files.excitations):
a periodic excitation (multisine, prbs) is identified by the frequency-domain maximum
likelihood of the structured model (controllers.identify_periodic), white noise by
N4SID (--hold 1 is the paper's path; --hold N > 1 identifies at ts N and maps the
model exactly to ts).  PLANT is a bundled plant, identified through its study's
experiment file with the parameters --set and the step --ts; the report compares the
model with the FMU's true linearization.  A system file's experiment is validated on a
held-back experiment with another seed, and against the linearization when its plant
FMU offers Model Exchange.
"""
import argparse
import json
import sys
import time
from pathlib import Path

from controllers import uncertainty
from controllers.compliance import COMPLIANCE_METHODS
from controllers.identification_plots import plot_bode, plot_periodic, plot_singular_values
from controllers.matrix_file import plain
from controllers.n4sid import WEIGHTINGS
from controllers.validation import BAND
from .arguments import COUNT, NONNEGATIVE, NONNEGATIVE_WHOLE, POSITIVE
from traces.files import check_outputs

from ..workflows import identification
from ..files import study as studies
from ..files import system as systems
from ..files.excitations import EXCITATIONS
from ..files.examples import resolve_system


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


def plant_from_system_file(system):
    """(plant, parameters, step_size [s]) of the one bundled plant FMU block in a loaded
    system file.

    Identification drives the plant with its own experiment, so only the
    plant, its parameters and the step are taken from the file.
    """
    path = system.path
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


#: Options of the experiment the master runs, which a recording (--from-trace) does not
#: take; and the options of a recording, which an experiment does not take.
_EXPERIMENT_ONLY = {"excitation": "the recording's excitation is what it holds",
                    "amplitude": "the recording's excitation is what it holds",
                    "periods": "the recording's excitation is what it holds",
                    "duration": "the recording's excitation is what it holds",
                    "seed": "no excitation is drawn", "set": "no FMU runs",
                    "pickup": "it is a periodic fit's option", "no_stability": "",
                    "trace": "no experiment runs to record; the recording is the trace",
                    "bode": "a recording has no true model to compare with"}
_RECORDING_ONLY = ("excite", "accelerations", "rotate_by", "positions")


def _refuse_unused_options(args):
    """No option is silently ignored: one that the chosen route does not take is refused."""
    def given(key):
        return getattr(args, key) not in (None, False, [])
    if args.from_trace:
        unused = [k for k in _EXPERIMENT_ONLY if given(k)]
        why = "; ".join(f"--{k.replace('_', '-')}: {_EXPERIMENT_ONLY[k]}" for k in unused
                        if _EXPERIMENT_ONLY[k])
        where = f"with --from-trace ({why})" if why else "with --from-trace"
    else:
        unused, where = [k for k in _RECORDING_ONLY if given(k)], "without --from-trace REC.mcap"
    if unused:
        raise ValueError(f"identify: {', '.join('--' + k.replace('_', '-') for k in unused)} "
                         f"{'is' if len(unused) == 1 else 'are'} not used {where}; remove "
                         f"{'it' if len(unused) == 1 else 'them'}.")


def cmd_identify(args):
    _refuse_unused_options(args)
    if args.from_trace:
        from .recording import run
        if args.plant:
            raise ValueError(f"identify: give a plant ({args.plant}) or --from-trace, not both.")
        check_outputs({"-o": args.out, "--plot": args.plot}, [args.from_trace])
        return run(args, None if args.json else _say,
                   plot=lambda model, result: _plots(args, model, result, None))
    if not args.plant:
        raise ValueError("identify: give a plant, a system file, or --from-trace REC.mcap.")
    check_outputs({"-o": args.out, "--trace": args.trace, "--plot": args.plot,
                   "--bode": args.bode}, [args.plant])
    start = time.perf_counter()
    if studies.is_plant_name(args.plant):
        return _plant(args, start)
    try:
        path = resolve_system(args.plant)
    except systems.SystemFileError as e:
        raise ValueError(f"identify: unknown plant {args.plant!r}; known plants: "
                         f"{', '.join(studies.plants())}; or a system file. ({e})") from None
    system = systems.load_system_file(path)
    if system.identification:
        return _system(args, system, start)
    args.plant, parameters, step = plant_from_system_file(system)
    args.set = [f"{k}={v}" for k, v in parameters.items()] + list(args.set)
    args.ts = step if args.ts is None else args.ts
    return _plant(args, start)


#: The options of both routes, by name; None (not given) leaves the table's settings.
_OPTIONS = ("excitation", "amplitude", "periods", "hold", "duration", "seed", "order",
            "integral", "pickup", "noise", "horizon", "weighting", "compliance", "decimation")


def _options(args):
    given = {k: getattr(args, k) for k in _OPTIONS if getattr(args, k) is not None}
    if "pickup" in given:
        given["pickup"] = {"true": True, "false": False, "auto": "auto"}[given["pickup"]]
    return {**given, **({"enforce_stability": False} if args.no_stability else {})}


def _plant(args, start):
    """A bundled plant: its study's experiment with --set and --ts, against its linearization."""
    model, result, _, report = identification.identify(
        args.plant, ts=args.ts, start_values=dict(_assignment(s) for s in args.set),
        trace=args.trace, say=None if args.json else _say, **_options(args))
    model.save(args.out)
    _plots(args, model, result, report)
    wall = time.perf_counter() - start
    summary = {"model": str(args.out), "wall_s": wall, **model.provenance["validation"],
               **_estimator_summary(model, result)}
    if args.json:
        print(json.dumps(summary, indent=1, default=plain))
        return 0
    print(f"{args.plant}: order {model.n_states} model at ts = {model.ts:g} s -> {args.out}  "
          f"({wall:.1f} s)")
    _print_estimator(model, result)
    _print_errors(model.provenance["validation"])
    _print_plots(args)
    return 0


def _system(args, system, start):
    """The [identification] route: the file's experiment, validated on a held-back one."""
    if args.set or args.ts is not None:
        raise ValueError(f"identify: {system.path} has an [identification] table; set the "
                         f"parameters in its blocks and the step in step_size, not with "
                         f"--set or --ts.")
    model, result, fit, report = identification.identify(
        system, trace=args.trace, say=None if args.json else _say, **_options(args))
    model.save(args.out)
    validation = model.provenance["validation"]
    _plots(args, model, result, report)
    if args.bode and report is None:
        raise ValueError(f"identify --bode: {validation['linearization_skipped']} (the model is "
                         f"saved in {args.out}).")
    wall = time.perf_counter() - start
    summary = {"model": str(args.out), "wall_s": wall, "system": str(system.path),
               "holdout": fit.summary(), **_estimator_summary(model, result),
               **{k: v for k, v in validation.items() if k != "holdout"}}
    if args.json:
        print(json.dumps(summary, indent=1, default=plain))
        return 0
    print(f"{system.path.name}: order {model.n_states} model at ts = {model.ts:g} s -> "
          f"{args.out}  ({wall:.1f} s)")
    _print_estimator(model, result)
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
        _print_bound(summary.get("cramer_rao"), "the Cramer-Rao bound of this experiment")
    else:
        print(f"  not compared with a linearization: {summary['linearization_skipped']}")
    _print_plots(args)
    return 0


def _estimator_summary(model, result):
    """JSON-ready: what the estimator found, for either estimator."""
    p = model.provenance
    if "estimator" in p:  # periodic
        return {"order": result.order, "order_reason": result.reason, "noise_m_s2": model.noise,
                "noise": p["noise"], "distortion": p["distortion"],
                "uncertainty": p["uncertainty"], "residual_tests": p["residual_tests"],
                "estimator": p["estimator"]}
    return {"order": result.order, "suggested_order": result.suggested_order,
            "order_reason": result.order_reason,
            "singular_values": result.singular_values.tolist()}


def _print_estimator(model, result):
    p = model.provenance
    if "estimator" not in p:
        s = result.singular_values
        print(f"  N4SID: suggested order {result.suggested_order}: {result.order_reason}")
        print("  singular values / s_1: " + " ".join(f"{v / s[0]:.2e}" for v in s[:10]))
        return
    e = p["estimator"]
    print(f"  frequency-domain ML, {e['lines']} lines, {e['periods_averaged']} periods averaged; "
          f"order {result.order}: {result.reason}")
    structure = ", ".join(k for k in ("integral_action", "pickup") if e["structure"][k])
    if structure:
        print(f"  structure with {structure.replace('_', ' ')}")
    noise = p["noise"]
    print("  accelerometer noise [m/s^2 per sample]: " + ", ".join(
        f"{name} {band:.3g} (rest {rest:.3g})" for name, band, rest in zip(
            model.outputs, noise["band_std_m_s2"], noise["rest_std_m_s2"])))
    for d in p["distortion"]:
        parts = [f"{parity} {e['over_noise_db']:+.1f} dB" + (
                     f" (distortion {e['distortion_db']:.0f} dB of the excited lines)"
                     if e["significant"] else " (not significant)")
                 for parity, e in ((k, d[k]) for k in ("odd", "even")) if e["lines"]]
        if parts:
            print(f"  {d['output']}: empty lines over the noise: " + ", ".join(parts))
    tests = p["residual_tests"]
    print(f"  residual tests ({tests['samples']} samples, {tests['level']:.0%} band "
          f"+-{tests['band']:.3f}): " + ("white and independent of the inputs" if tests["passed"]
                                       else "FAILED: " + ", ".join(
            k for k, v in {**tests["whiteness"], **tests["cross_correlation"]}.items()
            if not v["passed"])))
    _print_bound(p["uncertainty"], "its own 95 % uncertainty (RMS)", quantile=True)


def _print_bound(bound, what, quantile=False):
    """One line of a compliance uncertainty or bound (``controllers.uncertainty.of``)."""
    if not bound:
        return
    key = "q95" if quantile else "rms"
    at = ", ".join(f"{f} {100 * v[key]:.3g} %" + (f" ({100 * v['rms']:.3g} %)" if quantile else "")
                   for f, v in bound["at"].items())
    band = bound["band"]
    print(f"  compliance, {what}: {at + '; ' if at else ''}at most "
          f"{100 * band['max_' + key]:.3g} % over {band['hz'][0]:g}-{band['hz'][1]:g} Hz")


def _plots(args, model, result, report):
    if args.plot:
        if "estimator" in model.provenance:
            plot_periodic(result, model, args.plot)
        else:
            plot_singular_values(result, args.plot)
    if args.bode and report is not None:
        plot_bode(report, args.bode)


def _print_plots(args):
    for path in (args.plot, args.bode):
        if path:
            print(f"  plot: {path}")


def _print_errors(report):
    """The response, feedthrough and mode errors of a validation report's ``summary()``."""
    for kind in ("inertance", "compliance"):
        e = report[kind]
        at = "".join(f"; at {f} {v:.2e}" if i == 0 else f", {f} {v:.2e}"
                     for i, (f, v) in enumerate(e["at"].items()))
        print(f"  {kind:10s}: H-inf relative {e['hinf_relative']:.2e}, in {BAND[0]:g}-"
              f"{BAND[1]:g} Hz {e['band_relative']:.2e}{at}; pointwise at most "
              f"{e['pointwise_max']:.2e} over {uncertainty.BAND[0]:g}-{uncertainty.BAND[1]:g} Hz")
    print(f"  D error {report['D_error']:.2e}; max mode error {report['max_mode_error']:.2e}")
    for m in report["modes"]:
        print(f"    mode {m['f_true_hz']:8.4f} Hz (true) {m['f_identified_hz']:8.4f} Hz "
              f"(identified), relative error {m['relative_error']:.2e}")


def register(subparsers):
    p = subparsers.add_parser("identify", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("plant", nargs="?", help=f"a bundled plant ({', '.join(studies.plants())}), or a "
                                 f"system file (.toml): with an [identification] table, the experiment it "
                                 f"describes (any FMU); else the one bundled plant in it, with "
                                 f"its parameters and step"),
    p.add_argument("-o", "--out", default="model.json", help="model file to write (JSON)")
    p.add_argument("--excitation", choices=list(EXCITATIONS), default=None,
                   help="the excitation's kind (default: the [identification] table's)")
    p.add_argument("--amplitude", type=POSITIVE, default=None,
                   help="the excitation's RMS in the excited ports' units: white noise's std, "
                        "a multisine's rms, a PRBS's amplitude (default: the table's)")
    p.add_argument("--periods", type=COUNT, default=None,
                   help="periods of a periodic excitation, the settling one(s) included")
    p.add_argument("--hold", type=COUNT, default=None,
                   help="steps each white-noise (PRBS) value is held; 1 is the paper's path")
    p.add_argument("--duration", type=POSITIVE, default=None,
                   help="white-noise excitation length [s]")
    p.add_argument("--seed", type=NONNEGATIVE_WHOLE, default=None, help="(default 1)")
    p.add_argument("--noise", type=NONNEGATIVE, default=None,
                   help="white sensor noise on y_acc, relative to each channel's std (0.01 = 1 %%)")
    p.add_argument("--order", type=COUNT, default=None,
                   help="model order (default: the chi-square test's, or N4SID's suggestion)")
    p.add_argument("--integral", action=argparse.BooleanOptionalAction, default=None,
                   help="periodic: the compliance is zero at DC, as joint loops with integral "
                        "action make it (default: the table's integral)")
    p.add_argument("--pickup", choices=("auto", "true", "false"), default=None,
                   help="periodic: fit an acceleration reading proportional to position (a "
                        "bias turning with the sensor); auto: where the chi-square test asks "
                        "for it (default)")
    p.add_argument("--horizon", type=COUNT, default=None, help="N4SID block rows (default 40)")
    p.add_argument("--weighting", choices=WEIGHTINGS, default=None, help="(default N4SID)")
    p.add_argument("--compliance", choices=COMPLIANCE_METHODS, default=None,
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
    p.add_argument("--plot", default=None,
                   help="plot (PNG): periodic, the FRF with its 95 %% band, the model and the "
                        "residual tests; N4SID, the singular values")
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
