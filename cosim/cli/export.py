"""``cosim export-controller`` and ``cosim export-ssp``: FMUs and SSP packages for other
FMI toolchains.

    cosim export-controller controller.json -o LqgController.fmu [--rotation]
                            [--fmi-version 3 [--clocked]]
    cosim export-ssp SYSTEM.toml|SYSTEM.ssp -o SYSTEM.ssp
"""
import sys
import time


def register(subparsers):
    p = subparsers.add_parser(
        "export-controller",
        description="Generate C for the controller on the shared FMI glue, compile it with the "
                    "system C compiler ($CC, else cc) and pack the FMU with its sources.")
    p.add_argument("controller", help="controller file (JSON: ts, A, B, C, D, inputs, outputs)")
    p.add_argument("-o", "--output", default="LqgController.fmu",
                   help="the FMU to write; its name is the model identifier "
                        "(default: LqgController.fmu)")
    p.add_argument("--fmi-version", type=int, choices=[2, 3], default=2,
                   help="the FMU's FMI version: 2 (default) or 3, Co-Simulation, from the same "
                        "C")
    p.add_argument("--clocked", action="store_true",
                   help="FMI 3.0: sample at the ticks of a periodic input clock at the sample "
                        "time, in Event Mode (needs a master with clocks)")
    p.add_argument("--rotation", action="store_true",
                   help="build the accelerometer rotation (6.14) in: the inputs y_acc1, y_acc2 "
                        "become TwoBarLinkage's acc_n, acc_t, theta1, theta2")
    p.set_defaults(func=run)
    p = subparsers.add_parser(
        "export-ssp",
        description="Write the system as an SSP 1.0 package: SystemStructure.ssd and one FMU per "
                    "block in resources/ (FMUs copied; controller files, signal and rotation "
                    "blocks compiled from C with $CC, else cc). libcosim, FMPy and other SSP "
                    "tools open it; so does `cosim run`.")
    p.add_argument("system", help="a system file (TOML), a bundled example name, or an .ssp")
    p.add_argument("-o", "--output", required=True, help="the .ssp package to write")
    p.set_defaults(func=run_ssp)


def run(args):
    from ..fmi.export import export
    start = time.perf_counter()
    try:
        result = export(args.controller, args.output, rotation=args.rotation,
                        fmi_version=args.fmi_version, clocked=args.clocked)
    except RuntimeError as e:  # the compiler failed, or an unsupported platform
        print(f"cosim export-controller: error: {e}", file=sys.stderr)
        return 2
    for warning in result.warnings:
        print(f"cosim: warning: {warning}", file=sys.stderr)
    print(f"{result.path}: {result.model_identifier}, FMI {args.fmi_version}.0 "
          f"Co-Simulation{' with a sample clock' if args.clocked else ''}, "
          f"{result.n_states} states, sample time "
          f"{result.ts:g} s, built in {time.perf_counter() - start:.2f} s\n"
          f"  inputs:  {', '.join(result.inputs)}\n  outputs: {', '.join(result.outputs)}")
    return 0


def run_ssp(args):
    from ..files.examples import load_system, resolve_system
    from ..files.ssp_export import export
    start = time.perf_counter()
    system = load_system(resolve_system(args.system))
    try:
        package = export(system, args.output)
    except RuntimeError as e:  # a compiler failed, or an unsupported platform
        print(f"cosim export-ssp: error: {e}", file=sys.stderr)
        return 2
    for warning in package.warnings:
        print(f"cosim: warning: {warning}", file=sys.stderr)
    print(f"{package.path}: SSP 1.0 package, {len(package.components)} components, step "
          f"{system.step_size:g} s, stop time {system.stop_time:g} s, written in "
          f"{time.perf_counter() - start:.2f} s")
    for name, source in package.components.items():
        print(f"  {name:16s} {source}")
    return 0
