"""Study files: everything ``cosim paper`` and ``cosim identify PLANT`` know of a plant, in TOML.

A plant is an FMU and a study file; no plant appears in the Python code.  The
bundled studies are ``cosim/files/examples/studies/*.toml``, one per plant.  Example::

    # TwoMass.fmu (Sec. II-V): identified from its accelerometers, tracked under LQG
    key = "two_mass"              # results key and prefix of every file `cosim paper` writes
    order = 1                     # `cosim paper` runs and reports the studies in this order
    designs = ["lqg", "lqg_delayed"]   # the designs to make (cosim.workflows.paper_steps.DESIGNS)
    figures = ["fig4"]            # the paper's figures drawn from it (cosim.workflows.paper_report.FIGURES)

    [experiment]                  # the identification experiment (Sec. IV)
    system = "../two_mass_open_loop.toml"   # its system file (relative to this file)
    excite = ["plant.u1", "plant.u2"]    # the inputs it drives, their sources replaced
    accelerations = ["plant.acc1", "plant.acc2"]   # the measured Cartesian accelerations
    positions = ["plant.x1", "plant.x2"] # their positions: evaluation, tracking, the truth
    excitation = { kind = "multisine", rms = 1.0 }   # its RMS in the excited ports' units,
                                  # and any other key of a system file's [identification]

    [closed_loop]
    system = "../two_mass_closed_loop.toml" # the wiring: plant, [rotation,] controller, commands
    amplitudes = [1e-3, 1e-3]     # one sine command per position, in the positions' units
    frequencies = [1.0, 2.0]      # [Hz]
    tracking_bound = 0.05         # the paper's claim for plain LQG: RMS(e)/RMS(r), last 1 s
    linear_agreement = 1e-5       # co-simulation against the linear closed loop (paper_steps)

    [jacobian]                    # optional: d(positions)/d(states) at the equilibrium,
    states = ["theta1", "theta2"] # reported and checked against the paper's print
    paper = [[0.933, 0.433], [1.116, 0.25]]

The [experiment] keys complete (and override) the experiment system file's own
[identification] table, in the loaded ``System`` (the bundled studies name
``*_identification.toml`` files, whose tables hold everything).  The closed-loop system has one
controller block (a controller file); the signal ports wired to its inputs
r1, r2, ... take the commands.  ``cosim paper`` edits these loaded systems
(``closed_loop_system``) and writes them next to their traces (``save``); the
units are the FMU's.  The positions are one FMU block's outputs (the plant), and
the accelerations measure their second derivatives, channel by channel: that is
how the true model is taken from the FMU (``cosim.workflows.linearize.true_model``).  Every
error names the file, the field and what is valid.
"""
import copy
import dataclasses
import functools
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from traces.naming import split_port

from . import system as systems
from .examples import STUDIES
from .excitations import excitation_of
from .system import SystemFileError

_TOP_KEYS = {"key", "order", "designs", "figures", "experiment", "closed_loop", "jacobian",
             "real_sensor"}
_REAL_SENSOR_KEYS = {"parameters", "noise", "sigmas", "sensor", "error_bound"}
_EXPERIMENT_KEYS = {"system"} | systems.IDENTIFICATION_KEYS
_CLOSED_LOOP_KEYS = {"system", "amplitudes", "frequencies", "tracking_bound",
                     "linear_agreement"}
_JACOBIAN_KEYS = {"states", "paper"}


@dataclass
class Study:
    """A parsed study file; ``experiment`` and ``closed_loop`` are loaded system files."""

    path: Path
    key: str
    order: int
    designs: list
    figures: list
    #: the experiment's system, its ``identification`` the study's [experiment] over its own
    experiment: systems.System
    closed_loop: systems.System
    #: {"amplitudes": [...] in the positions' units, "frequencies": [...] [Hz]}
    commands: dict
    tracking_bound: float
    linear_agreement: float
    #: {"states": [...], "paper": [[...]]}, or {} without a [jacobian] table
    jacobian: dict
    #: the closed loop's controller block, and the "block.port" signals feeding its r1, r2, ...
    controller: str
    references: list
    #: {"parameters": {...}, "noise": name, "sigmas": [...], "sensor": ..., "error_bound": ...}
    #: of [real_sensor], or {} without one
    real_sensor: dict = dataclasses.field(default_factory=dict)

    @property
    def positions(self):
        return list(self.experiment.identification["positions"])

    @property
    def accelerations(self):
        return list(self.experiment.identification["accelerations"])

    @property
    def plant_block(self):
        """The FMU block whose outputs the positions are."""
        return split_port(self.positions[0])[0]

    @property
    def plant(self):
        """The plant's name: its FMU's file name without .fmu."""
        return Path(str(self.experiment.blocks[self.plant_block]["file"])).stem
    def plant_fmu(self):
        """The plant's FMU file."""
        return self.experiment.file_of(self.plant_block)

    def plant_parameters(self):
        """The plant block's parameters in the experiment."""
        return dict(self.experiment.blocks[self.plant_block].get("parameters", {}))

    def plant_variables(self, ports):
        """The FMU variables behind ``ports`` of the plant block, and their scales
        (the block's mapping: port = scale * variable + offset)."""
        return [systems.mapping_variable(self.experiment, self.plant_block, port)[:2]
                for port in port_names(ports)]


def load_study(path):
    """Parse and check a study file and the system files it names (FMUs are not opened)."""
    path = Path(path)
    data = systems.read_toml(path, "Study file")[1]
    systems.no_unknown_keys(path, "the top level", data, _TOP_KEYS)
    for key in ("key", "experiment", "closed_loop"):
        if key not in data:
            raise SystemFileError(f"{path}: no {key}; a study needs key (a name for its files), "
                                  f"[experiment] and [closed_loop].")
    key = data["key"]
    if not isinstance(key, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", key):
        raise SystemFileError(f"{path}: key = {key!r}; give a lower-case name of letters, digits "
                              f"and _, e.g. key = \"two_mass\" (it prefixes the output files).")
    order = data.get("order", 0)
    if isinstance(order, bool) or not isinstance(order, int):
        raise SystemFileError(f"{path}: order = {order!r}; give a whole number.")
    designs, figures = (_names(path, k, data.get(k, [])) for k in ("designs", "figures"))
    experiment = _experiment(path, _table(path, "experiment", data, _EXPERIMENT_KEYS))
    loop = _table(path, "closed_loop", data, _CLOSED_LOOP_KEYS)
    closed_loop = _system(path, "closed_loop", loop)
    positions = experiment.identification["positions"]
    controller, references = _controller(path, closed_loop, len(positions))
    commands = {k: _numbers(path, f"[closed_loop] {k}", loop, k, len(positions))
                for k in ("amplitudes", "frequencies")}
    bounds = [_number(path, "[closed_loop]", loop, k) for k in ("tracking_bound",
                                                                "linear_agreement")]
    # the compliance is reported at the commands, unless the experiment names frequencies
    experiment.identification.setdefault("frequencies", list(commands["frequencies"]))
    study = Study(path, key, order, designs, figures, experiment, closed_loop, commands, *bounds,
                  _jacobian(path, data.get("jacobian", {}), len(positions)), controller,
                  references, _real_sensor(path, data.get("real_sensor", {})))
    if study.plant_block not in closed_loop.blocks:
        raise SystemFileError(f"{path}: [closed_loop] {closed_loop.path.name} has no block "
                              f"{study.plant_block!r}, whose outputs the positions are.")
    return study


def bundled():
    """The studies shipped with the examples, in their ``order``."""
    return sorted((load_study(p) for p in STUDIES.glob("*.toml")), key=lambda s: s.order)


@functools.cache
def _bundled_plants():
    """{plant name: its study file}, in the studies' ``order``.  Parsed once: a command
    asks for the names for its help text, to tell a plant from a file and to find the
    plant's study, and the bundled files do not change while it runs."""
    return {s.plant: s.path for s in bundled()}


def plants():
    """The names of the bundled plants, one per bundled study."""
    return list(_bundled_plants())


def is_plant_name(text, folder="."):
    """Whether ``text`` means a bundled plant (True) or a file in ``folder`` (False).

    A bare word (no folder, no suffix) that is both a plant's name and a file there is
    refused with ValueError: which was meant cannot be told, and taking either silently
    would run the wrong thing."""
    path = Path(folder) / text
    if text not in plants():
        return False
    if path.is_file():
        raise ValueError(f"{text} is both a bundled plant and the file {path.resolve()}; give "
                         f"the file as ./{text} (or its full path), or the plant from a "
                         f"folder without that file.")
    return True


def for_plant(name):
    """The bundled study of the plant ``name`` (its FMU's name without .fmu), parsed
    afresh: the caller may edit it."""
    path = _bundled_plants().get(name)
    if path is None:
        raise ValueError(f"unknown plant {name!r}; known plants: {', '.join(plants())} "
                         f"({STUDIES}).")
    return load_study(path)


def port_names(names):
    """The port parts of "block.port" names (a model's names for its plant's ports)."""
    return [split_port(n)[1] for n in names]


def rotation_blocks(system):
    """The names of the system's (6.14) rotation blocks."""
    return [name for name, spec in system.blocks.items() if spec.get("type") == "rotation"]


def with_plant_parameters(study, system, parameters):
    """A copy of ``system`` (the study's experiment or closed loop) with ``parameters``
    merged into its plant block's."""
    system = dataclasses.replace(system, blocks=copy.deepcopy(system.blocks),
                                 connections=list(system.connections),
                                 identification=copy.deepcopy(system.identification))
    block = system.blocks[study.plant_block]
    block["parameters"] = {**block.get("parameters", {}), **parameters}
    return system


def closed_loop_system(study, controller_file, stop_time, coupling, commands=None,
                       rotation_built_in=False, plant_parameters=None):
    """A copy of the study's closed loop with ``controller_file`` (a controller file or an
    FMU) as its controller, sine ``commands`` (default: the study's), and the run's stop
    time [s] and coupling.

    ``rotation_built_in``: the controller FMU has (6.14) built in (``export(...,
    rotation=True)``), so the rotation block goes and the controller takes its inputs.
    ``plant_parameters`` are merged into the plant block's (a real sensor's).
    """
    system = with_plant_parameters(study, study.closed_loop, plant_parameters or {})
    system = dataclasses.replace(system, stop_time=float(stop_time), coupling=coupling, trace={})
    system.blocks[study.controller] = {"file": str(Path(controller_file).resolve())}
    commands = commands or study.commands
    for port, amplitude, frequency in zip(study.references, commands["amplitudes"],
                                          commands["frequencies"]):
        block, signal = split_port(port)
        unit = system.blocks[block][signal].get("unit")
        system.blocks[block][signal] = {"kind": "sines", "amplitudes": [amplitude],
                                        "frequencies": [frequency],
                                        **({"unit": unit} if unit else {})}
    if rotation_built_in:
        for rotation in rotation_blocks(system):
            _bypass(system, rotation, study.controller)
    return system


def _bypass(system, rotation, controller):
    """Take the block ``rotation`` out: what fed its inputs feeds the same-named inputs of
    ``controller`` (a controller FMU with (6.14) built in)."""
    del system.blocks[rotation]
    connections = []
    for src, dst in system.connections:
        if split_port(src)[0] == rotation:
            continue  # its outputs go with it
        block, port = split_port(dst)
        connections.append((src, f"{controller}.{port}" if block == rotation else dst))
    system.connections = connections


def save(system, path, comment):
    """Write ``system`` as a system file at ``path``, headed by the line ``# comment``.

    Block files that exist are written relative to the new file's folder; names of
    bundled FMUs stay as they are.
    """
    path = Path(path)
    lines = [f"# {comment}", f"step_size = {_value(system.step_size)}",
             f"stop_time = {_value(system.stop_time)}", f"coupling = {_value(system.coupling)}"]
    if system.start_time:
        lines.append(f"start_time = {_value(system.start_time)}")
    lines.append("connections = [")
    lines += [f"    {_value(f'{src} -> {dst}')}," for src, dst in system.connections] + ["]"]
    for name, spec in system.blocks.items():
        spec = dict(spec)
        if "file" in spec:
            spec["file"] = _relative_file(system, name, path.parent)
        lines += ["", f"[blocks.{_key(name)}]"] + [f"{_key(k)} = {_value(v)}"
                                                   for k, v in spec.items()]
    for table in ("trace", "scene", "identification"):
        content = getattr(system, table) or {}
        if content:
            lines += ["", f"[{table}]"] + [f"{_key(k)} = {_value(v)}" for k, v in content.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def _relative_file(system, name, folder):
    file = str(system.blocks[name]["file"])
    candidate = Path(file) if Path(file).is_absolute() else system.path.parent / file
    return os.path.relpath(candidate.resolve(), folder.resolve()) if candidate.exists() else file


def _key(name):
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


def _value(value):
    """A TOML value: strings, booleans, numbers, lists and (inline) tables."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML value for {value!r}")


def _table(path, name, data, valid):
    table = data[name]
    if not isinstance(table, dict):
        raise SystemFileError(f"{path}: {name} = {table!r}; it is a table, [{name}].")
    systems.no_unknown_keys(path, f"[{name}]", table, valid)
    return table


def _system(path, name, table):
    """The system file a table's ``system`` names, loaded."""
    file = table.get("system")
    if not isinstance(file, str) or not file:
        raise SystemFileError(f"{path}: [{name}] needs system, the system file (relative to "
                              f"this file), e.g. system = \"two_mass_open_loop.toml\".")
    return systems.load_system_file(path.parent / file)


def _experiment(path, table):
    """The experiment's system, its [identification] table completed by the study's."""
    system = _system(path, "experiment", table)
    merged = {**(system.identification or {}),
              **{k: v for k, v in table.items() if k != "system"}}
    merged = systems.identification_table(path, merged, system.blocks, "[experiment]")
    where = f"{path}: [experiment] (with {system.path.name}'s [identification])"
    try:
        excitation_of(merged, where)
    except ValueError as e:
        raise SystemFileError(str(e)) from None
    positions = merged.get("positions", [])
    if len(positions) != len(merged["accelerations"]):
        raise SystemFileError(f"{where}: positions = {positions!r}; give one position per "
                              f"acceleration ({len(merged['accelerations'])}), the outputs "
                              f"whose second derivatives they measure.")
    plant = {split_port(p)[0] for p in positions}
    if len(plant) != 1 or system.blocks[next(iter(plant))]["type"] != "fmu":
        raise SystemFileError(f"{where}: positions = {positions!r}; they must be outputs of one "
                              f"FMU block, the plant.")
    return dataclasses.replace(system, identification=merged)


def _controller(path, system, channels):
    """The closed loop's controller block and the signal ports wired to its r1, r2, ..."""
    where = f"{path}: [closed_loop] {system.path.name}"
    controllers = [n for n, spec in system.blocks.items() if spec["type"] == "state_space"]
    if len(controllers) != 1:
        raise SystemFileError(f"{where} needs exactly one controller block (a controller file, "
                              f"file = \"....json\"), which `cosim paper` replaces; it has "
                              f"{len(controllers)}.")
    controller = controllers[0]
    sources = {dst: src for src, dst in system.connections}
    references = []
    for i in range(channels):
        source = sources.get(f"{controller}.r{i + 1}")
        block, signal = split_port(source) if source else (None, None)
        if source is None or system.blocks.get(block, {}).get("type") != "signal" or (
                not isinstance(system.blocks[block].get(signal), dict)):
            raise SystemFileError(f"{where}: {controller}.r{i + 1} must be connected to a signal "
                                  f"block's port (one command per position, {channels}); it is "
                                  f"connected to {source or 'nothing'}.")
        references.append(source)
    return controller, references


def _names(path, key, value):
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SystemFileError(f"{path}: {key} = {value!r}; give a list of names.")
    return list(value)


def _number(path, where, table, key):
    value = table.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise SystemFileError(f"{path}: {where} {key} = {value!r}; give a positive number.")
    return float(value)


def _numbers(path, where, table, key, size):
    values = table.get(key)
    if not isinstance(values, list) or len(values) != size or not all(
            not isinstance(v, bool) and isinstance(v, (int, float)) and v > 0 for v in values):
        raise SystemFileError(f"{path}: {where} = {values!r}; give {size} positive numbers, one "
                              f"per position.")
    return [float(v) for v in values]


def _real_sensor(path, table):
    """The [real_sensor] table: the plant's parameters of a real accelerometer
    (``parameters``), the name of its noise parameter (``noise``, the std [m/s^2 per
    sample]), the noise levels of the study's table (``sigmas``), the level of the sensor
    it is about (``sensor``), and how far, in CRBs, the compliance error may be
    (``error_bound``, default 3)."""
    if not table:
        return {}
    if not isinstance(table, dict):
        raise SystemFileError(f"{path}: real_sensor = {table!r}; it is a table, [real_sensor].")
    systems.no_unknown_keys(path, "[real_sensor]", table, _REAL_SENSOR_KEYS)
    for key in ("parameters", "noise", "sigmas", "sensor"):
        if key not in table:
            raise SystemFileError(f"{path}: [real_sensor] needs {key} (of "
                                  f"{', '.join(sorted(_REAL_SENSOR_KEYS))}).")
    if not isinstance(table["parameters"], dict) or not isinstance(table["noise"], str):
        raise SystemFileError(f"{path}: [real_sensor] parameters is a table of the plant's "
                              f"parameters and noise the name of its noise parameter.")
    sigmas = table["sigmas"]
    if not isinstance(sigmas, list) or not sigmas or not all(
            not isinstance(v, bool) and isinstance(v, (int, float)) and v >= 0 for v in sigmas):
        raise SystemFileError(f"{path}: [real_sensor] sigmas = {sigmas!r}; give a list of noise "
                              f"levels >= 0 [m/s^2 per sample].")
    sensor = _number(path, "[real_sensor]", table, "sensor")
    bound = _number(path, "[real_sensor]", {"error_bound": 3.0, **table}, "error_bound")
    return {"parameters": dict(table["parameters"]), "noise": table["noise"],
            "sigmas": [float(v) for v in sigmas], "sensor": sensor, "error_bound": bound}


def _jacobian(path, table, rows):
    """The [jacobian] table: states, and the printed matrix, ``rows`` x len(states)."""
    if not isinstance(table, dict):
        raise SystemFileError(f"{path}: jacobian = {table!r}; it is a table, [jacobian].")
    systems.no_unknown_keys(path, "[jacobian]", table, _JACOBIAN_KEYS)
    if not table:
        return {}
    states = _names(path, "[jacobian] states", table.get("states"))
    paper = table.get("paper")
    if not states or not isinstance(paper, list) or len(paper) != rows or not all(
            isinstance(row, list) and len(row) == len(states) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
            for row in paper):
        raise SystemFileError(f"{path}: [jacobian] needs states (FMU state names) and paper, "
                              f"the printed matrix: {rows} rows (one per position) of "
                              f"{len(states) or 'len(states)'} numbers.")
    return dict(table)
