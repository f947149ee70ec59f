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
from pathlib import Path

from controllers.timing import TS_PAPER

from . import fmus
from .fmi import FmuError, Instance, read_fmu
from .fmu3 import Instance3
from .simulator import SimulationStopped, interrupted_status


#: Each subcommand: the module whose ``register(subparsers)`` adds its parser and
#: sets ``func(args) -> exit code`` on it, and its line in ``cosim --help``.  Only
#: the module of the command given is imported, so no command pays for the
#: others' imports (control, scipy.signal and matplotlib take seconds).
COMMANDS = {
    "paper": ("cosim.paper", "reproduce the paper end to end (Figs. 4, 8, 9 and a report)"),
    "examples": ("cosim.run_cli", "list the bundled system and study files"),
    "run": ("cosim.run_cli", "co-simulate a system file"),
    "replay": ("cosim.run_cli", "feed a block's recorded inputs to a fresh instance"),
    "trace": ("traces.cli", "info, plot, export, compare and recover MCAP traces"),
    "identify": ("cosim.identify_cli",
                 "identify a plant's inertance and compliance from acceleration data (Sec. IV)"),
    "design": ("cosim.design_cli", "LQG controller from a model (Sec. III, V, VII)"),
    "analyse": ("cosim.design_cli", "closed loop, sensitivities and robustness"),
    "export-controller": ("cosim.export_cli",
                          "compile a controller file into an FMI 2.0 Co-Simulation FMU"),
    "export-ssp": ("cosim.export_cli", "write a system as an SSP 1.0 package for other tools"),
    "campaign": ("cosim.campaign_cli", "Monte Carlo and grid campaigns of co-simulations, on Dask"),
}


def _resolve(name_or_path):
    """A bundled model name or a path to any FMU."""
    p = Path(name_or_path)
    return p if p.suffix == ".fmu" or p.exists() else fmus.path(name_or_path)


def cmd_list(args):
    print(f"FMUs in {fmus.folder()}:")
    for name in fmus.names():
        md = read_fmu(fmus.path(name), versions=("2.0", "3.0"))
        print(f"  {name:15s} FMI {md.fmiVersion}  {md.description}")
    return 0


def cmd_info(args):
    path = _resolve(args.fmu)
    md = read_fmu(path, versions=("2.0", "3.0"))
    kinds = [k for k, v in (("CoSimulation", md.coSimulation),
                            ("ModelExchange", md.modelExchange)) if v is not None]
    print(f"{md.modelName}  (FMI {md.fmiVersion}, {' + '.join(kinds)})\n  {md.description}")
    print(f"  file: {path}\n  guid: {md.guid}")
    groups = {"parameter": "Parameters", "input": "Inputs", "output": "Outputs"}
    for causality, title in groups.items():
        print(f"\n{title}:")
        for v in md.modelVariables:
            if v.causality == causality:
                start = "" if v.start is None else f"= {v.start}"
                print(f"  {v.name:18s} {start:22s} [{v.unit or '1'}]  {v.description or ''}")
    if md.modelExchange is not None:
        states = [d.variable.derivative.name for d in md.derivatives]
        print(f"\nStates (Model Exchange): {', '.join(states)}")
    return 0


def cmd_validate(args):
    from fmpy.validation import validate_fmu
    path = _resolve(args.fmu)
    problems = validate_fmu(str(path))
    for p in problems:
        print(f"  problem: {p}")
    md = read_fmu(path, versions=("2.0", "3.0"))
    fmi3 = md.fmiVersion.startswith("3.")
    offered = [i for i, kind in (("CoSimulation", md.coSimulation),
                                 ("ModelExchange", md.modelExchange)) if kind is not None]
    # a sampled-data FMU (an exported controller) takes only multiples of its sample time
    h = float(md.defaultExperiment.stepSize) if md.defaultExperiment and \
        md.defaultExperiment.stepSize else TS_PAPER
    for interface in offered:
        try:
            with Instance3(path) if fmi3 else Instance(path, interface) as inst:
                inst.initialize()
                if interface == "CoSimulation":
                    with inst.errors("fmi3DoStep" if fmi3 else "fmi2DoStep"):
                        for k in range(10):
                            inst.fmu.doStep(k * h, h)
            print(f"  {interface}: instantiates, initializes{' and steps' * (interface == 'CoSimulation')}")
        except FmuError as e:
            problems.append(str(e))
            print(f"  {interface}: FAILED\n{e}")
    print(f"{path.name}: {'valid' if not problems else f'{len(problems)} problem(s)'}")
    return 0 if not problems else 1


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
    fmu = sub.add_parser("fmu", help="list, describe and validate FMUs").add_subparsers(
        dest="action", required=True)
    fmu.add_parser("list", help="the bundled plant FMUs").set_defaults(func=cmd_list)
    for action, func, text in (("info", cmd_info, "describe an FMU"),
                               ("validate", cmd_validate, "validate an FMU")):
        p = fmu.add_parser(action, help=text)
        p.add_argument("fmu", help="a bundled model name (see `cosim fmu list`) or an .fmu path")
        p.set_defaults(func=func)
    args = parser.parse_args(argv)
    try:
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
