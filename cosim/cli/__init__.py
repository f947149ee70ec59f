"""The ``cosim`` command line.

    cosim paper [--quick] [--json]   the paper reproduced end to end (Figs. 4, 8, 9 and a report)
    cosim fmu list|info|validate     the bundled plant FMUs, their variables, a validation
    cosim examples                   the bundled system files
    cosim run SYSTEM                 co-simulate a system file or SSP package, optionally traced
    cosim trace info|plot|export|compare|recover   look into and compare MCAP traces
    cosim replay TRACE --block NAME=FILE           rerun one block on its recorded inputs
    cosim identify PLANT -o model.json             acceleration-based identification (Sec. IV)
    cosim design MODEL -o controller.json          LQG / mixed sensitivity (Sec. III, VII)
    cosim analyse controller.json --plant P        closed loop, sensitivities, robustness (Sec. V)
    cosim export-controller controller.json -o C.fmu   the controller as an FMI 2.0 FMU
    cosim export-ssp SYSTEM -o SYSTEM.ssp          the whole system as an SSP 1.0 package
    cosim campaign CAMPAIGN.toml -o OUTDIR         Monte Carlo / grid studies on Dask, resumable
"""
import argparse
import importlib
import sys

from ..fmi.errors import FmuError
from ..master.simulator import SimulationStopped, interrupted_status
from traces.files import command_inputs


#: Each subcommand: the module whose ``register(subparsers)`` adds its parser and
#: sets ``func(args) -> exit code`` on it, and its line in ``cosim --help``.  Only
#: the module of the command given is imported, so no command pays for the
#: others' imports (control, scipy.signal and matplotlib take seconds).
COMMANDS = {
    "paper": ("cosim.cli.paper", "reproduce the paper end to end (Figs. 4, 8, 9 and a report)"),
    "examples": ("cosim.cli.run", "list the bundled system and study files"),
    "run": ("cosim.cli.run", "co-simulate a system file"),
    "replay": ("cosim.cli.run", "feed a block's recorded inputs to a fresh instance"),
    "trace": ("cosim.cli.trace", "info, plot, export, compare and recover MCAP traces"),
    "identify": ("cosim.cli.identify",
                 "identify a plant's inertance and compliance from acceleration data (Sec. IV)"),
    "design": ("cosim.cli.design", "LQG controller from a model (Sec. III, V, VII)"),
    "analyse": ("cosim.cli.design", "closed loop, sensitivities and robustness"),
    "export-controller": ("cosim.cli.export",
                          "compile a controller file into an FMI 2.0 Co-Simulation FMU"),
    "export-ssp": ("cosim.cli.export", "write a system as an SSP 1.0 package for other tools"),
    "campaign": ("cosim.cli.campaign", "Monte Carlo and grid campaigns of co-simulations, on Dask"),
    "fmu": ("cosim.cli.fmu", "list, describe and validate FMUs"),
}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    chosen = COMMANDS.get(next((a for a in argv if not a.startswith("-")), ""), (None,))[0]
    for name, (module, text) in COMMANDS.items():
        if module == chosen:
            continue
        sub.add_parser(name, help=text, add_help=False)  # listed; never run without its module
    if chosen:
        importlib.import_module(chosen).register(sub)
    args = parser.parse_args(argv)
    try:
        with command_inputs():  # no output of the command replaces a file it read
            return args.func(args)
    except (FmuError, OSError, ValueError, KeyError) as e:
        message = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"cosim: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print("cosim: interrupted", file=sys.stderr)
        return interrupted_status(e)
    except SimulationStopped as e:  # a run inside a command (identify, paper) stopped
        if isinstance(e.__cause__, KeyboardInterrupt):
            print(f"cosim: {e}", file=sys.stderr)
            return interrupted_status(e.__cause__)
        print(f"cosim: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
