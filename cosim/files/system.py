"""System files: a diagram, its FMUs, parameters and wiring, in TOML.

A user swaps our plant for a vendor's by editing only this file.  Example::

    step_size = 1e-4                      # [s], the master's step
    start_time = 0.0                      # [s], optional; the FMUs' t_0 (signals count from it)
    stop_time = 10.0                      # [s], default for `cosim run`
    coupling = "gauss-seidel"             # or "jacobi", as libcosim and ecos (cosim.master.diagram)
    connections = ["reference.r1 -> controller.r1", "plant.acc_n -> rotation.acc_n"]

    [blocks.plant]
    file = "TwoBarLinkage.fmu"            # a path (relative to this file) or a bundled FMU
    parameters = { acc_noise_std = 0.01 } # parameter and start values
    [blocks.plant.mapping]                # port = scale * variable + offset
    acc_n = { variable = "tipAccel.n", scale = 1.0, offset = 0.0 }
    theta1 = "q1"                         # another name only

    [blocks.rotation]
    type = "rotation"                     # (6.14): acc_n, acc_t, theta1, theta2 -> y_acc1, y_acc2

    [blocks.controller]
    file = "controller.json"              # a controller file; or "LqgController.fmu"

    [blocks.reference]
    type = "signal"
    r1 = { kind = "sines", amplitudes = [1e-3], frequencies = [6.36], unit = "m" }

    [trace]
    path = "run.mcap"                     # optional; `cosim run --trace` overrides it
    every = 10                            # optional: record every 10th step (long runs)
    channels = ["plant", "controller"]    # optional: only these blocks' outputs
    compression = "zstd"                  # optional: smaller files; default "lz4", faster

    [identification]                      # optional: what `cosim identify` drives and measures
    excite = ["plant.u1", "plant.u2"]
    accelerations = ["plant.acc1", "plant.acc2"]
    amplitude = 1.0                       # std of the held white excitation, the ports' units

The block type follows from ``file`` (``.fmu``: an FMU, ``.json``: a
controller file run by a StateSpaceBlock) unless ``type`` says otherwise.  An
FMU block's ports are the FMU's inputs and outputs, renamed by ``mapping``;
``inputs``/``outputs`` lists choose a subset.  Paths, including the trace's,
are relative to the system file's folder.  Every error names the file, the
block and the valid choices.
"""
import contextlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..fmi import fmus
from ..fmi.fmi2 import FmuBlock
from ..master.blocks import SignalBlock, accelerometer_rotation, controller_block
from ..master.diagram import COUPLINGS, Diagram
from ..master.simulator import check_times
from ..fmi.base import FmuError, read_fmu, variable
from ..fmi.fmi3 import Fmu3Block
from ..fmi.model_exchange import FmuMeBlock, Solver
from traces.files import note_input
from traces.naming import split_port

from . import input_csv

_TOP_KEYS = {"step_size", "start_time", "stop_time", "scene", "coupling", "connections", "blocks", "trace",
             "identification"}
#: The [identification] table: the ports the experiment drives and measures (lists of
#: "block.port"), the excitation (cosim.files.excitations), the experiment's and the
#: estimators' settings (controllers.estimator), and the frequencies [Hz] the compliance
#: is reported at.
IDENTIFICATION_KEYS = {"excite", "accelerations", "positions", "excitation", "amplitude", "hold",
                       "duration", "rest", "seed", "noise", "order", "horizon", "weighting",
                       "decimation", "compliance", "integral", "pickup", "frequencies"}


class SystemFileError(ValueError):
    """A system file that cannot be built; the message names the file and the fix."""


@dataclass
class System:
    """A parsed system file: ``build()`` makes a fresh Diagram of new block instances."""

    path: Path
    text: str
    step_size: float
    stop_time: float
    connections: list
    blocks: dict
    trace: dict
    coupling: str = "gauss-seidel"
    #: the [identification] table, checked for its keys and port lists ({} if none)
    identification: dict = None
    #: [s] t_0 of a run: the FMUs are given start_time + k step_size
    start_time: float = 0.0
    #: the [scene] table: which ports and parameters draw the mechanism in 3D ({} if none)
    scene: dict = None

    def scene_spec(self):
        """The ``traces.scene.SceneSpec`` of the [scene] table, its lengths read from the
        blocks' parameters, else their FMUs' start values; None without a table."""
        if not self.scene:
            return None
        from traces.scene import DEFAULT_RATE_HZ, SceneSpec
        where = f"{self.path}: [scene]"
        lengths = []
        for entry in self.scene["lengths"]:
            block, _, name = entry.partition(".")
            spec = self.blocks.get(block, {})
            if spec.get("type") != "fmu":
                raise SystemFileError(f"{where} lengths: {entry!r}; give block.parameter of an "
                                      f"FMU block.")
            value = spec.get("parameters", {}).get(name)
            if value is None:
                value = variable(read_fmu(self.file_of(block), versions=("2.0", "3.0")),
                                 name).start
            lengths.append(float(value))
        return SceneSpec(tuple(self.scene["angles"]), tuple(lengths),
                         tuple(self.scene.get("reference", ())),
                         float(self.scene.get("rate", DEFAULT_RATE_HZ)))

    def trace_scene(self):
        """The SceneSpec a trace of this system records (None: no [scene] table, or
        ``[trace] scene = false``)."""
        return self.scene_spec() if self.trace.get("scene", True) else None

    def __post_init__(self):
        try:  # the one check of a run's length, whichever file format gave it
            check_times(self.start_time, self.stop_time, self.step_size)
        except ValueError as e:
            raise SystemFileError(f"{self.path}: {e}") from None

    def input_files(self):
        """The files a run reads: this system file and its blocks' files (FMUs, controller
        files) that exist."""
        files = [self.path]
        for name, spec in self.blocks.items():
            if "file" in spec:
                with contextlib.suppress(SystemFileError):  # reported when the block is built
                    files.append(self.file_of(name))
            if spec["type"] == "signal":
                files += [self._table_file(name, signal, s) for signal, s in spec.items()
                          if _is_table_file(s)]
        return files

    def signals(self, name):
        """The signal specs of the signal block ``name``, each ``table`` with a ``file`` and
        ``column`` read into its ``times`` and ``values`` (``cosim.files.input_csv``)."""
        out = {}
        for signal, spec in self.blocks[name].items():
            if signal == "type":
                continue
            if _is_table_file(spec):
                spec = _table_from_file(self._table_file(name, signal, spec), spec,
                                        f"{self.path}: blocks.{name}.{signal}")
            out[signal] = spec
        return out

    def _table_file(self, name, signal, spec):
        file = spec["file"]
        if not isinstance(file, str) or "column" not in spec:
            raise SystemFileError(f"{self.path}: blocks.{name}.{signal}: a table from a file "
                                  f"needs file = \"in.csv\" and column = \"<its name>\".")
        return (self.path.parent / file).resolve()

    def file_of(self, name):
        """The file of block ``name``: its path (relative to this file's folder), or a
        bundled FMU; SystemFileError if neither exists."""
        return _resolve_file(self, name, str(self.blocks[name]["file"]))

    def build(self, only=None):
        """Instantiate the blocks (all, or the names in ``only``) and wire them with the
        file's ``coupling``.

        With ``only``, the blocks are returned as a dict and not wired.
        """
        names = list(self.blocks) if only is None else list(only)
        built, name = {}, None
        try:
            for name in names:
                built[name] = _build_block(self, name)
            name = None
            if only is not None:
                return built
            return Diagram(list(built.values()), self.connections, self.coupling)
        except (ValueError, FmuError) as e:
            for b in built.values():
                b.close()
            if isinstance(e, SystemFileError):
                raise
            where = f"{self.path}: blocks.{name}" if name else f"{self.path}"
            raise SystemFileError(f"{where}: {e}") from None


def load_system_file(path):
    """Parse and check a system file (TOML); FMUs are opened only by ``System.build``."""
    path = Path(path)
    text, data = read_toml(path, "System file")
    no_unknown_keys(path, "the top level", data, _TOP_KEYS)
    if "step_size" not in data:
        raise SystemFileError(f"{path}: no step_size; give the master's step in s, e.g. "
                          f"step_size = 1e-4.")
    step = _positive(path, "step_size", data["step_size"])
    stop = _positive(path, "stop_time", data.get("stop_time", 1.0))
    start = _time(path, "start_time", data.get("start_time", 0.0))
    blocks = data.get("blocks", {})
    if not isinstance(blocks, dict):
        raise SystemFileError(f"{path}: blocks = {blocks!r}; blocks are tables, "
                              f"[blocks.<name>], one per block.")
    if not blocks:
        raise SystemFileError(f"{path}: no [blocks.<name>] tables; a system needs blocks.")
    for name, spec in blocks.items():
        if not isinstance(spec, dict):
            raise SystemFileError(f"{path}: blocks.{name} must be a table.")
        if "type" not in spec:
            spec["type"] = _type_from_file(path, name, spec)
    coupling = data.get("coupling", "gauss-seidel")
    if coupling not in COUPLINGS:
        raise SystemFileError(f"{path}: coupling = {coupling!r}; valid: "
                              f"{', '.join(map(repr, COUPLINGS))}.")
    connections = data.get("connections", [])
    if not isinstance(connections, list):
        raise SystemFileError(f"{path}: connections = {connections!r}; give a list of "
                              f"\"block.output -> block.input\" strings.")
    connections = [_connection(path, c) for c in connections]
    trace = data.get("trace", {})
    if not isinstance(trace, dict):
        raise SystemFileError(f"{path}: trace = {trace!r}; the trace options are a table, "
                              f"[trace], with path, every, channels, compression, scene.")
    trace = dict(trace)
    no_unknown_keys(path, "[trace]", trace, {"path", "every", "channels", "compression",
                                             "scene"})
    if "path" in trace:  # like every path in the file, relative to its folder
        if not isinstance(trace["path"], str) or not trace["path"]:
            raise SystemFileError(f"{path}: [trace] path = {trace['path']!r}; give a file "
                                  f"name, e.g. \"run.mcap\".")
        trace["path"] = str(path.parent / trace["path"])
    _check_trace_options(path, trace, blocks)
    identification = identification_table(path, data.get("identification", {}), blocks)
    return System(path, text, step, stop, connections, blocks, trace, coupling, identification,
                  start, _scene_table(path, data.get("scene", {})))


def _scene_table(path, table):
    """The [scene] table, checked: angles and lengths, two "block.name" each; reference
    optional, two more."""
    if not isinstance(table, dict):
        raise SystemFileError(f"{path}: scene = {table!r}; [scene] is a table with angles, "
                              f"lengths and reference.")
    if not table:
        return {}
    no_unknown_keys(path, "[scene]", table, {"angles", "lengths", "reference", "rate"})
    rate = table.get("rate", 1.0)  # checked here; its default is traces.scene's
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 < rate < 1e6:
        raise SystemFileError(f"{path}: [scene] rate = {rate!r}; give the frames a trace "
                              f"records per second [Hz], e.g. 60.")
    for key in ("angles", "lengths", "reference"):
        value = table.get(key, [] if key == "reference" else None)
        if not (isinstance(value, list) and len(value) in ((0, 2) if key == "reference" else (2,))
                and all(isinstance(v, str) and "." in v for v in value)):
            raise SystemFileError(f"{path}: [scene] {key} = {value!r}; give two \"block.name\" "
                                  f"strings, e.g. [\"plant.theta1\", \"plant.theta2\"].")
    return dict(table)


def read_toml(path, what):
    """(text, table) of the TOML file ``path``, a ``what`` ("System file", "Study file")."""
    if not path.is_file():
        raise SystemFileError(f"{what} not found: {path}")
    note_input(path)
    try:
        text = path.read_text(encoding="utf-8")  # TOML is UTF-8, whatever the locale
    except UnicodeDecodeError as e:
        raise SystemFileError(f"{path}: not a TOML file: it is not UTF-8 text ({e}).") from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SystemFileError(f"{path}: not valid TOML ({e}).") from None


def identification_table(path, table, blocks, where="[identification]"):
    """The [identification] table (or a study file's ``where`` = [experiment]) with its
    port lists checked for form and block names (the ports themselves are checked against
    the built blocks by the experiment)."""
    if not isinstance(table, dict):
        raise SystemFileError(f"{path}: {where[1:-1]} = {table!r}; it is a table, "
                              f"{where}, with excite, accelerations and settings.")
    no_unknown_keys(path, where, table, IDENTIFICATION_KEYS)
    if not table:
        return {}
    if not {"excite", "accelerations"} <= set(table):
        raise SystemFileError(f"{path}: {where} needs excite (the input ports the "
                              f"experiment drives) and accelerations (the measured output "
                              f"ports), as lists of \"block.port\".")
    _check_settings(path, where, table)
    for key in ("excite", "accelerations", "positions"):
        ports = table.get(key, [])
        if not isinstance(ports, list) or not all(isinstance(p, str) for p in ports) or (
                key != "positions" and not ports):
            raise SystemFileError(f"{path}: {where} {key} = {ports!r}; give a list of "
                                  f"\"block.port\" names.")
        for port in ports:
            block = port.partition(".")[0]
            if "." not in port or block not in blocks:
                raise SystemFileError(f"{path}: {where} {key}: {port!r} is not "
                                      f"\"block.port\" of a block in the file ({', '.join(blocks)}).")
    return dict(table)


def _number(low, above=False, whole=False):
    """A check of a finite number (a whole one with ``whole``) >= ``low`` (> with
    ``above``), booleans excluded."""
    def check(v):
        return (not isinstance(v, bool) and isinstance(v, int if whole else (int, float))
                and math.isfinite(v) and (v > low if above else v >= low))
    return check


#: The [identification] settings that are numbers or flags: their check, and what is valid.
_SETTINGS = {"amplitude": (_number(0, above=True), "a positive number (the excited ports' unit)"),
             "duration": (_number(0, above=True), "a positive number of seconds"),
             "rest": (_number(0), "a number of seconds >= 0"),
             "noise": (_number(0), "a number >= 0 (relative to each channel's std)"),
             "hold": (_number(1, whole=True), "a whole number of steps >= 1"),
             "seed": (_number(0, whole=True), "a whole number >= 0"),
             "order": (_number(1, whole=True), "a whole number >= 1"),
             "horizon": (_number(1, whole=True), "a whole number >= 1"),
             "integral": (lambda v: isinstance(v, bool), "true or false"),
             "frequencies": (lambda v: isinstance(v, list) and v and all(
                 _number(0, above=True)(f) for f in v), "a list of positive numbers [Hz]")}


def _check_settings(path, where, table):
    for key, (check, valid) in _SETTINGS.items():
        if key in table and not check(table[key]):
            raise SystemFileError(f"{path}: {where} {key} = {table[key]!r}; give {valid}.")


def coupling_warnings(system):
    """Warnings for controller files whose own analysis finds them unstable under the
    system's coupling (a paper-timing design in a Jacobi master), with the numbers."""
    from controllers import robustness_report
    from controllers.controller_file import load_controller
    out = []
    for name, spec in system.blocks.items():
        if spec["type"] != "state_space" or "file" not in spec:
            continue
        file = _resolve_file(system, name, str(spec["file"]))
        controller = load_controller(file)
        report = robustness_report.of(controller, file)
        sampling = _sampling(system, name)
        verdict = report.couplings.get(sampling) if report else None
        if verdict is not None and not verdict.stable:
            out.append(f"{system.path}: blocks.{name}: {file.name} has '{controller.timing}' "
                       f"timing; its design analysis finds the loop UNSTABLE under "
                       f"{robustness_report.COUPLING_LABELS[sampling]} (rho(A_cl) = "
                       f"{verdict.closed_loop_spectral_radius:.4g}): expect the run to "
                       f"diverge. " + _SAMPLING_HINTS[sampling])
        elif verdict is None and controller.timing == "paper" and system.coupling == "jacobi":
            out.append(f"{system.path}: blocks.{name}: {file.name} has 'paper' timing and no "
                       f"analysis under jacobi coupling; such designs are usually unstable "
                       f"there (check with `cosim analyse`).")
    return out


#: What fits each sampling, for a design found unstable there.
_SAMPLING_HINTS = {"gauss-seidel": "`cosim design --timing paper` fits this coupling.",
                   "jacobi": "`cosim design --timing delayed` fits this coupling.",
                   "jacobi-rotation-block": "Choose a design stable at every sample age (`cosim "
                                            "analyse` reports each; the default delayed design "
                                            "of the bundled plants is), or Gauss-Seidel "
                                            "coupling."}


def _sampling(system, name):
    """How the controller block ``name`` is sampled (``controllers.timing.SAMPLINGS``): by
    the coupling, and under Jacobi a step older where a rotation block feeds it."""
    if system.coupling != "jacobi":
        return system.coupling
    feeders = {split_port(src)[0] for src, dst in system.connections
               if split_port(dst)[0] == name}
    through = any(system.blocks.get(b, {}).get("type") == "rotation" for b in feeders)
    return "jacobi-rotation-block" if through else "jacobi"


def _check_trace_options(path, trace, blocks):
    every = trace.get("every", 1)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise SystemFileError(f"{path}: [trace] every = {every!r}; give a whole number of steps "
                              f">= 1 (1 records every step).")
    from traces.writer import COMPRESSORS
    compression = trace.get("compression", "lz4")
    if compression not in COMPRESSORS:
        raise SystemFileError(f"{path}: [trace] compression = {compression!r}; valid: "
                              f"{', '.join(map(repr, COMPRESSORS))}.")
    if not isinstance(trace.get("scene", True), bool):
        raise SystemFileError(f"{path}: [trace] scene = {trace['scene']!r}; give true (record "
                              f"the [scene] table's 3D mechanism, the default) or false.")
    channels = trace.get("channels")
    if channels is not None:
        unknown = [c for c in channels if c not in blocks] if isinstance(channels, list) else None
        if unknown is None or unknown or not channels:
            raise SystemFileError(f"{path}: [trace] channels = {channels!r}; give a list of "
                                  f"block names from: {', '.join(blocks)}.")


def _time(path, key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
        raise SystemFileError(f"{path}: {key} = {value!r}; it must be a number of seconds, "
                              f">= 0.")
    return float(value)


def _positive(path, key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise SystemFileError(f"{path}: {key} = {value!r}; it must be a positive number of seconds.")
    return float(value)


def no_unknown_keys(path, where, table, valid):
    unknown = sorted(set(table) - set(valid))
    if unknown:
        raise SystemFileError(f"{path}: unknown key(s) {', '.join(unknown)} in {where}; valid keys: "
                          f"{', '.join(sorted(valid))}.")


def _type_from_file(path, name, spec):
    file = str(spec.get("file", ""))
    for suffix, kind in ((".fmu", "fmu"), (".json", "state_space")):
        if file.endswith(suffix):
            return kind
    raise SystemFileError(f"{path}: blocks.{name} needs a type ({', '.join(BLOCK_TYPES)}) "
                      f"or a file ending in .fmu or .json.")


def _connection(path, text):
    src, arrow, dst = str(text).partition("->")
    if not arrow or not src.strip() or not dst.strip():
        raise SystemFileError(f"{path}: connection {text!r} is not of the form "
                          f"\"block.output -> block.input\".")
    return src.strip(), dst.strip()


def _resolve_file(system, name, file):
    candidate = Path(file)
    if not candidate.is_absolute():
        candidate = system.path.parent / candidate
    if candidate.exists():
        return candidate
    if file.endswith(".fmu") and Path(file).stem in fmus.names():
        return fmus.path(Path(file).stem)
    bundled = f" or a bundled FMU ({', '.join(fmus.names())})" if file.endswith(".fmu") else ""
    raise SystemFileError(f"{system.path}: blocks.{name}: file '{file}' not found (relative paths "
                      f"start at the system file's folder){bundled}.")


def _build_block(system, name):
    spec = system.blocks[name]
    kind = BLOCK_TYPES.get(spec["type"])
    if kind is None:
        raise SystemFileError(f"{system.path}: blocks.{name}: unknown type {spec['type']!r}; "
                              f"valid types: {', '.join(BLOCK_TYPES)}.")
    if kind.keys is not None:
        no_unknown_keys(system.path, f"blocks.{name}", spec, kind.keys)
    if kind.file and "file" not in spec:
        raise SystemFileError(f"{system.path}: blocks.{name} ({spec['type']}) needs a file.")
    file = _resolve_file(system, name, str(spec["file"])) if kind.file else None
    return kind.build(system, name, spec, file)


def _signal_block(system, name, spec, file):
    return SignalBlock(name, system.signals(name))


def _is_table_file(spec):
    return isinstance(spec, dict) and spec.get("kind") == "table" and "file" in spec


def _table_from_file(path, spec, where):
    """A ``table`` signal's times and values from its ``column`` of the input file ``path``."""
    if not path.is_file():
        raise SystemFileError(f"{where}: file '{spec['file']}' not found (relative paths start "
                              f"at the system file's folder).")
    table = input_csv.read(path)
    column = spec["column"]
    if column not in table.columns or isinstance(table.columns[column], list):
        numbers = [c for c, v in table.columns.items() if not isinstance(v, list)]
        raise SystemFileError(f"{where}: {path.name} has no column of numbers named "
                              f"{column!r}; its columns: {', '.join(numbers) or 'none'}.")
    rest = {k: v for k, v in spec.items() if k not in ("file", "column")}
    return {**rest, "times": table.times.tolist(), "values": table.columns[column].tolist()}


def _rotation_block(system, name, spec, file):
    return accelerometer_rotation(name)


def _state_space_block(system, name, spec, file):
    from controllers.controller_file import load_controller
    controller = load_controller(file)
    if abs(controller.ts - system.step_size) > 1e-12 * system.step_size:
        raise SystemFileError(f"{system.path}: blocks.{name}: {file.name} has the sample time "
                              f"{controller.ts} s, but step_size is {system.step_size} s; "
                              f"set step_size = {controller.ts} or resample the controller.")
    return controller_block(controller, name)


def _fmu_block(system, name, spec, file):
    md = read_fmu(file, versions=("2.0", "3.0"))
    _check_fmu_keys(system, name, spec)
    solver = _model_exchange(system, name, spec, md, file)
    if solver is None:
        _check_step(system, name, md, file)
    _check_parameters(system, name, md, spec.get("parameters", {}))
    mapping = {port: mapping_entry(system, name, port, m)
               for port, m in spec.get("mapping", {}).items()}
    renamed = {m[0]: port for port, m in mapping.items()}

    def ports(causality):
        return [renamed.get(v.name, v.name) for v in md.modelVariables
                if v.causality == causality]
    options = dict(inputs=spec.get("inputs", ports("input")),
                   outputs=spec.get("outputs", ports("output")),
                   start_values=spec.get("parameters", {}), mapping=mapping)
    if solver is not None:
        return FmuMeBlock(name, file, solver=solver, **options)
    return fmu_block(name, file, md, **options)


#: The keys of an FMU block that choose Model Exchange and its solver.
_ME_KEYS = ("solver", "rtol", "max_step")


def _model_exchange(system, name, spec, md, file):
    """The ``Solver`` of an FMU block run as Model Exchange, or None for Co-Simulation:
    ``interface = "ModelExchange"``, or an FMU that offers Model Exchange only."""
    where = f"{system.path}: blocks.{name}"
    interface = spec.get("interface", "CoSimulation" if md.coSimulation else "ModelExchange")
    offered = {"CoSimulation": md.coSimulation, "ModelExchange": md.modelExchange}
    if interface not in offered:
        raise SystemFileError(f"{where}.interface = {interface!r}; valid: CoSimulation, "
                              f"ModelExchange.")
    if offered[interface] is None:
        raise SystemFileError(f"{where}: {file.name} offers no {interface} interface.")
    given = [k for k in _ME_KEYS if k in spec]
    if interface == "CoSimulation":
        if given:
            raise SystemFileError(f"{where}: {', '.join(given)}: keys of a Model Exchange "
                                  f"solver, but the block runs as Co-Simulation; add "
                                  f"interface = \"ModelExchange\" or remove them.")
        return None
    try:
        return Solver(spec.get("solver", "cvode"), **{k: spec[k] for k in given if k != "solver"})
    except ValueError as e:
        raise SystemFileError(f"{where}: {e}") from None


def fmu_block(name, file, md=None, **options):
    """An ``FmuBlock`` (FMI 2.0) or ``Fmu3Block`` (FMI 3.0) for ``file``, by its version."""
    md = md or read_fmu(file, versions=("2.0", "3.0"))
    return (FmuBlock if md.fmiVersion == "2.0" else Fmu3Block)(name, file, **options)


@dataclass(frozen=True)
class BlockType:
    """A block type of the system files: its keys (None: any, e.g. a signal block's signal
    names), whether it needs a ``file``, and ``build(system, name, spec, file)``."""

    keys: frozenset
    build: object
    file: bool = False


#: Every block type a system file may name; a new type is a block class and one line here.
BLOCK_TYPES = {
    "fmu": BlockType(frozenset({"type", "file", "parameters", "mapping", "inputs", "outputs",
                                "interface", *_ME_KEYS}), _fmu_block, file=True),
    "state_space": BlockType(frozenset({"type", "file"}), _state_space_block, file=True),
    "rotation": BlockType(frozenset({"type"}), _rotation_block),
    "signal": BlockType(None, _signal_block),
}


def _check_fmu_keys(system, name, spec):
    """The shapes of an FMU block's tables: ``parameters`` and ``mapping`` are tables,
    ``inputs`` and ``outputs`` lists of port names."""
    where = f"{system.path}: blocks.{name}"
    for key, kind in (("parameters", "a table of start values, { m2 = 2.0 }"),
                      ("mapping", "a table of port = variable or { variable, scale, "
                                  "offset, unit }")):
        if key in spec and not isinstance(spec[key], dict):
            raise SystemFileError(f"{where}.{key} = {spec[key]!r}; give {kind}.")
    for key in ("inputs", "outputs"):
        names = spec.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
            raise SystemFileError(f"{where}.{key} = {names!r}; give a list of port names, "
                                  f"e.g. [\"u1\", \"u2\"].")


def _check_parameters(system, name, md, parameters):
    """Names of start values must be parameters or inputs of the FMU (with close matches)."""
    for key in parameters:
        try:
            var = variable(md, key)
        except FmuError as e:
            raise SystemFileError(f"{system.path}: blocks.{name}.parameters: {e}") from None
        if var.causality not in ("parameter", "input"):
            raise SystemFileError(f"{system.path}: blocks.{name}.parameters: '{key}' has "
                                  f"causality '{var.causality}'; only parameters and inputs "
                                  f"take start values.")


def mapping_variable(system, name, port):
    """(variable, scale, offset[, unit]) behind ``port`` of FMU block ``name``: port = scale *
    variable + offset (the variable of the same name, unscaled, when the mapping is silent)."""
    entry = system.blocks[name].get("mapping", {}).get(port, port)
    return mapping_entry(system, name, port, entry)


def mapping_entry(system, name, port, entry):
    """(variable, scale, offset[, unit]) of a mapping entry of block ``name``, checked."""
    if isinstance(entry, str):
        return (entry, 1.0, 0.0)
    if not isinstance(entry, dict) or "variable" not in entry:
        raise SystemFileError(f"{system.path}: blocks.{name}.mapping.{port} must be a variable "
                              f"name or a table with variable, and optionally scale, offset and unit.")
    where = f"{system.path}: blocks.{name}.mapping.{port}"
    no_unknown_keys(system.path, f"blocks.{name}.mapping.{port}", entry,
                    {"variable", "scale", "offset", "unit"})
    scale, offset = entry.get("scale", 1.0), entry.get("offset", 0.0)
    for key, value in (("scale", scale), ("offset", offset)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
                value) or (key == "scale" and value == 0):
            raise SystemFileError(f"{where}: {key} = {value!r}; give a finite number"
                                  + (", not 0" if key == "scale" else "") + ".")
    for key in ("variable", "unit"):
        if key in entry and not (isinstance(entry[key], str) and entry[key]):
            raise SystemFileError(f"{where}: {key} = {entry[key]!r}; give a name.")
    base = (entry["variable"], float(scale), float(offset))
    return base + ((entry["unit"],) if "unit" in entry else ())


def _check_step(system, name, md, file):
    """An FMU with a fixed step refuses any other; say so before the run starts."""
    cs = md.coSimulation
    fixed = md.defaultExperiment.stepSize if md.defaultExperiment else None
    if cs.canHandleVariableCommunicationStepSize is False and fixed is not None:
        if abs(float(fixed) - system.step_size) > 1e-12 * float(fixed):
            raise SystemFileError(f"{system.path}: blocks.{name}: {file.name} cannot vary its step "
                              f"and declares stepSize {fixed} s, but step_size is "
                              f"{system.step_size} s. Set step_size = {fixed}.")
