"""``cosim design`` and ``cosim analyse``: model -> LQG controller file, and its closed loop.

    cosim design MODEL -o controller.json [--timing delayed|paper] [--mixed | --mixed-robust] [--wcs-gain G]
                 [--ws-zero Z] [--position-unit m|mm] [--R rho] [--eps e] [--d2 s]
                 [--plot fig8.png] [--json]
    cosim analyse controller.json --plant PLANT|model.json [--before other.json]
                 [--plot fig8.png] [--commands A1,F1,A2,F2] [--json]

MODEL is a model file (JSON) or a bundled plant name, which means its true
linear model (the FMU's linearization) at --ts.  --timing says when the
accelerometer sample is taken (controllers.timing): ``delayed`` (default; it
holds the previous torque, as in every Jacobi FMI master and on hardware) or
``paper`` ((2.8) as printed; only our Gauss-Seidel master runs it).  --mixed
uses the working weights by default; ``--wcs-gain 0.2 --ws-zero 1`` gives the
paper's.  --mixed-robust is the mixed design that survives deployment
(weights.ROBUST_MIXED: its weights, R, D2, eps and D1).  ``cosim analyse``
reports the loop under both couplings.
"""
import json
import sys

import numpy as np
from pathlib import Path

from controllers import analysis, lqg, robustness, robustness_report, sensor_noise
from controllers import weights
from controllers.controller_file import load_controller
from controllers.matrix_file import plain
from controllers.timing import DEFAULT_TIMING, SAMPLINGS, TIMINGS
from .arguments import FINITE, NONNEGATIVE, POSITIVE, commands
from traces.files import check_outputs

from ..workflows.design import design_controller, model_for, robust_design


def cmd_design(args):
    check_outputs({"-o": args.out, "--plot": args.plot}, [args.model])
    model, source = model_for(args.model, args.ts)
    args.mixed = args.mixed or args.mixed_robust
    options = dict(timing=args.timing, mixed=args.mixed, mixed_robust=args.mixed_robust,
                   R=args.R, D2=args.d2, eps=args.eps, wcs_gain=args.wcs_gain,
                   ws_zero=args.ws_zero, position_unit=args.position_unit, commands=args.commands)
    if args.robust_timing:
        controller = robust_design(model, source, **options,
                                   say=lambda text: print(f"cosim: {text}", file=sys.stderr))
    else:
        controller = design_controller(model, source, **options)
    controller.save(args.out)
    rep = robustness_report.of(controller)
    _warn_unstable(rep)
    if args.plot:
        curves = {}
        if args.mixed:
            curves["plain LQG (before)"] = (model, lqg.design(model, timing=args.timing,
                                                              model_file=source))
        curves["mixed sensitivity" if args.mixed else "LQG"] = (model, controller)
        analysis.plot_sensitivity(curves, args.plot, model.ts, title=f"G_sens on {source}")
    if args.json:
        print(json.dumps(controller.provenance, indent=1, default=plain))
        return 0
    print(f"{'mixed-sensitivity' if args.mixed else 'plain'} LQG, '{args.timing}' timing, from "
          f"{source}: {controller.n_states} states -> {args.out}")
    offset = controller.provenance["acc_offset"]
    print(f"accelerometer rest reading subtracted by the controller: "
          f"{', '.join(f'{v:.6g}' for v in offset['m_s2'])} m/s^2 ({offset['source']})")
    ric = controller.provenance["riccati"]
    print(f"DARE residuals: regulator {ric['regulator_residual']:.2g}, predictor "
          f"{ric['predictor_residual']:.2g} (tolerance {ric['residual_tol']:g})")
    _print_noise(controller.provenance["sensor_noise"])
    for line in rep.lines():
        print("  " + line)
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def _warn_unstable(rep):
    """Loudly, on stderr: the couplings under which the design's own analysis finds the
    loop unstable (never the timing's own: ``lqg.design`` refuses that design)."""
    for coupling, loop in rep.couplings.items():
        if not loop.stable:
            print(f"cosim: warning: by its own analysis this design is UNSTABLE under "
                  f"{robustness_report.COUPLING_LABELS[coupling]} (rho(A_cl) = 1 + "
                  f"{loop.closed_loop_spectral_radius - 1:.3g}): a run sampled that way "
                  f"diverges. It is made for {rep.nominal_coupling} coupling "
                  f"('{rep.timing}' timing); run it only there.", file=sys.stderr)


def _print_noise(noise):
    """The design's sensor noise, and what the measured noise costs the loop."""
    if "sigma_m_s2" in noise:
        print(f"sensor noise: D_2 = diag({', '.join(f'{v:.3g}' for v in noise['sigma_m_s2'])}) "
              f"m/s^2 per sample ({noise['source']}); process noise D_1 = {noise['D1']}: "
              f"{noise['process_noise']}")
    else:
        print(f"sensor noise: D_2 = {noise['D2']} ({noise['source']})")
    if noise.get("effect"):
        _print_effect(noise["effect"])


def _print_effect(effect):
    """The jitter and tracking lines of a ``sensor_noise.report``."""
    for coupling, rms in effect["jitter_m"].items():
        print(f"  position jitter from the measured noise, {coupling}: "
              + ", ".join(f"{1e3 * v:.3g} mm" for v in rms) + " RMS")
    for coupling, t in effect.get("tracking", {}).items():
        print(f"  predicted tracking error, {coupling}: "
              + ", ".join(f"{100 * a:.3g} %" for a in t["without_noise"]) + " without noise, "
              + ", ".join(f"{100 * b:.3g} %" for b in t["with_noise"]) + " with it")


def cmd_analyse(args):
    if args.before and not args.plot:
        raise ValueError("analyse: --before draws a second controller in --plot's figure; "
                         "give --plot too, or leave --before out.")
    check_outputs({"--plot": args.plot}, [args.controller, args.plant, args.before])
    controller = load_controller(args.controller)
    plant, source = model_for(args.plant, controller.ts)
    rep = robustness.report(plant, controller)
    result = {"plant": source, "verdict": _verdict(rep), "robustness": rep}
    sigma = args.noise or controller.provenance.get("sensor_noise", {}).get("sigma_m_s2")
    if sigma is not None:
        sigma = [sigma] * plant.C_acc.shape[0] if np.isscalar(sigma) else sigma
        result["sensor_noise"] = sensor_noise.report(
            plant, controller, sigma, args.commands)
    if args.commands:
        amplitudes, frequencies = args.commands
        result["tracking_error"] = {
            "amplitudes_m": amplitudes, "frequencies_hz": frequencies,
            "rms_error_over_rms_command": {
                c: analysis.tracking_error(plant, controller, amplitudes, frequencies, c).tolist()
                for c in SAMPLINGS if rep.couplings[c].stable}}
    if args.plot:
        curves = {}
        if args.before:
            curves[f"before: {Path(args.before).name}"] = (plant, load_controller(args.before))
        curves[Path(args.controller).name] = (plant, controller)
        analysis.plot_sensitivity(curves, args.plot, plant.ts, title=f"G_sens on {source}")
    status = 0 if result["verdict"]["stable"] else 1
    if args.json:
        print(json.dumps(result, indent=1, default=plain))
        return status
    print(f"{args.controller} on {source}:")
    for line in rep.lines():
        print("  " + line)
    if "tracking_error" in result:
        for coupling, te in result["tracking_error"]["rms_error_over_rms_command"].items():
            print(f"  predicted steady-state tracking error RMS(e)/RMS(r), {coupling}: "
                  + ", ".join(f"channel {i + 1} {100 * v:.3g} %" for i, v in enumerate(te)))
    if "sensor_noise" in result:
        print(f"  with accelerometer noise of {result['sensor_noise']['sigma_m_s2']} m/s^2 per "
              f"sample (--noise, else the design's):")
        _print_effect(result["sensor_noise"])
    if args.plot:
        print(f"plot: {args.plot}")
    if not result["verdict"]["stable"]:
        print(f"cosim analyse: {result['verdict']['reason']}", file=sys.stderr)
    return status


def _verdict(rep):
    """Whether the loop of a ``robustness_report.RobustnessReport`` is stable under the
    coupling the controller's timing is for (its ``nominal_coupling``): what `analyse`'s
    exit code says, and why."""
    coupling = rep.nominal_coupling
    loop = rep.couplings[coupling]
    if loop.stable:
        return {"stable": True, "coupling": coupling, "reason": None}
    return {"stable": False, "coupling": coupling,
            "reason": f"the closed loop is UNSTABLE under {coupling} coupling, the one its "
                      f"'{rep.timing}' timing is for: rho(A_cl) = "
                      f"{loop.closed_loop_spectral_radius:.6g} >= 1"}


def register(subparsers):
    d = subparsers.add_parser("design")
    d.add_argument("model", help="model file (JSON) or a bundled plant name (its true model)")
    d.add_argument("-o", "--out", required=True, help="controller file to write (JSON)")
    d.add_argument("--timing", choices=TIMINGS, default=DEFAULT_TIMING,
                   help="when the accelerometer sample is taken: delayed (it holds u(k-1); "
                        "runs in Jacobi FMI masters such as libcosim and ecos; default) or paper "
                        "((2.8): it holds u(k); only in a Gauss-Seidel master)")
    d.add_argument("--mixed", action="store_true", help="mixed weighted sensitivity (Sec. VII)")
    d.add_argument("--mixed-robust", action="store_true",
                   help="mixed sensitivity with the settings that survive deployment "
                        "(weights.ROBUST_MIXED; replaces --wcs-gain, --ws-zero, --R, --eps, --d2)")
    d.add_argument("--wcs-gain", type=NONNEGATIVE, default=weights.W_CS_GAIN_WORKING,
                   help=f"gain of W_cs (default {weights.W_CS_GAIN_WORKING:g}, the working one; "
                        f"the paper prints {weights.W_CS_GAIN_PAPER:g})")
    d.add_argument("--ws-zero", type=FINITE, default=weights.W_S_ZERO_WORKING,
                   help=f"zero of W_s (default {weights.W_S_ZERO_WORKING!r}, the working one; "
                        f"the paper's W_s = W_r has 1)")
    d.add_argument("--position-unit", choices=list(weights.POSITION_UNITS), default="m",
                   help="unit positions are weighted in (default m)")
    d.add_argument("--R", type=POSITIVE, default=weights.R_GAIN, help="R = this times I")
    d.add_argument("--robust-timing", action="store_true",
                   help="hold at every sample age (0, 1, 2 steps: Gauss-Seidel, Jacobi, Jacobi "
                        "through a rotation block) with -50 %% .. +10 %% gain tolerance: R is "
                        "raised by sqrt(3) until it does (slower tracking; docs/lqg.md)")
    d.add_argument("--eps", type=POSITIVE, default=weights.EPS, help="noise on the measured reference")
    d.add_argument("--d2", type=POSITIVE, default=None,
                   help="D_2 = this times I, a fictitious sensor noise [m/s^2] (default: the "
                        "model's measured noise, with the process noise it allows; else "
                        f"{weights.D2_GAIN:g})")
    d.add_argument("--commands", type=commands,
                   help="sinusoidal commands A1,F1,A2,F2 [m, Hz] for the predicted tracking "
                        "error, with the noise's part")
    d.add_argument("--ts", type=POSITIVE, default=weights.TS_PAPER, help="sample time for a plant name [s]")
    d.add_argument("--plot", help="write the Fig. 8 style G_sens magnitude plot (PNG)")
    d.add_argument("--json", action="store_true", help="print the provenance as JSON")
    d.set_defaults(func=cmd_design)
    a = subparsers.add_parser("analyse")
    a.add_argument("controller", help="controller file (JSON)")
    a.add_argument("--plant", required=True, help="a bundled plant name or a model file")
    a.add_argument("--before", help="a second controller file drawn dashed as 'before'")
    a.add_argument("--commands", type=commands,
                   help="sinusoidal commands A1,F1,A2,F2 [m, Hz] for the predicted tracking "
                        "error")
    a.add_argument("--noise", type=NONNEGATIVE, default=None,
                   help="accelerometer noise [m/s^2 per sample] for the position jitter and the "
                        "tracking with it (default: the noise the controller was designed for)")
    a.add_argument("--plot", help="write the Fig. 8 style G_sens magnitude plot (PNG)")
    a.add_argument("--json", action="store_true", help="print the results as JSON")
    a.set_defaults(func=cmd_analyse)
