"""``cosim fmu list|info|validate``: the bundled plant FMUs, their variables, a validation."""
from pathlib import Path

from controllers.timing import TS_PAPER

from ..fmi import fmus
from ..fmi.base import FmuError, read_fmu
from ..fmi.fmi2 import Instance
from ..fmi.fmi3 import Instance3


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
    md = read_fmu(path, versions=("2.0", "3.0"))  # a clear error for a file that is no FMU
    problems = validate_fmu(str(path))
    for p in problems:
        print(f"  problem: {p}")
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


def register(subparsers):
    fmu = subparsers.add_parser("fmu", help="list, describe and validate FMUs").add_subparsers(
        dest="action", required=True)
    fmu.add_parser("list", help="the bundled plant FMUs").set_defaults(func=cmd_list)
    for action, func, text in (("info", cmd_info, "describe an FMU"),
                               ("validate", cmd_validate, "validate an FMU")):
        p = fmu.add_parser(action, help=text)
        p.add_argument("fmu", help="a bundled model name (see `cosim fmu list`) or an .fmu path")
        p.set_defaults(func=func)
