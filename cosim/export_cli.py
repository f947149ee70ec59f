"""``cosim export-controller``: a controller file as an FMI 2.0 Co-Simulation FMU."""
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
    p.add_argument("--rotation", action="store_true",
                   help="build the accelerometer rotation (6.14) in: the inputs y_acc1, y_acc2 "
                        "become TwoBarLinkage's acc_n, acc_t, theta1, theta2")
    p.set_defaults(func=run)


def run(args):
    from controllers.export import export
    start = time.perf_counter()
    try:
        result = export(args.controller, args.output, rotation=args.rotation)
    except RuntimeError as e:  # the compiler failed, or an unsupported platform
        print(f"cosim export-controller: error: {e}", file=sys.stderr)
        return 2
    print(f"{result.path}: {result.model_identifier}, {result.n_states} states, sample time "
          f"{result.ts:g} s, built in {time.perf_counter() - start:.2f} s\n"
          f"  inputs:  {', '.join(result.inputs)}\n  outputs: {', '.join(result.outputs)}")
    return 0
