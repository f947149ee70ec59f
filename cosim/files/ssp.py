"""SSP 1.0 packages (System Structure and Parameterization) as systems of our master.

``load_package("system.ssp")`` reads a package written by ``cosim export-ssp`` or by
another tool into a ``cosim.files.system.System``, so ``cosim run``, ``replay`` and
``export-ssp`` take it as they take a system file.  It reads:

- the ``Component`` elements of the root ``System`` (FMUs in the package), with
  their ``Connectors``;
- parameter bindings, inline (``ParameterValues``) or in ``.ssv`` files of the
  package, as parameter and start values;
- ``Connection`` elements, with an optional ``ssc:LinearTransformation``
  (``end = factor * start + offset``), applied to the input it feeds; without
  one, connectors of one dimension but other units (``ssd:Units``, else the
  FMU's unit names read by ``cosim.fmi.units``) are converted linearly, and
  connectors of other dimensions are refused;
- ``DefaultExperiment``: the stop time, and the step size from the OSP
  ``FixedStepAlgorithm`` annotation (libcosim's), OMSimulator's ``FixedStepMaster``
  or our own (``MASTER_ANNOTATION``, which also gives the coupling); where several
  are given they must agree.  Without a coupling, Jacobi, as libcosim and FMPy
  couple (OMSimulator propagates within a step in dependency order, as our
  ``gauss-seidel`` does).

Anything else that changes the meaning of the system (nested systems, signal
dictionaries, parameter mappings, other transformations, Model Exchange or
non-FMU components, connections to the system's own connectors) is refused with
the element named.  The FMUs are extracted to a temporary folder that lives as
long as the System.
"""
import shutil
import tempfile
import weakref
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path, PurePosixPath

from ..master.diagram import COUPLINGS
from ..fmi import archive
from ..fmi.base import FmuError, read_fmu
from .system import System, SystemFileError
from ..fmi.units import BASE, Unit, parse
from traces.files import note_input

NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "lc": "urn:linkage-cosim:ssp",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
#: The SSD's name at the package root, as the standard fixes it.
SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
#: Annotation types: libcosim's fixed-step algorithm, OMSimulator's fixed-step master (on
#: the ssd:System), and our master's step and coupling.
OSP_ANNOTATION = "com.opensimulationplatform"
OMS_ANNOTATION = "org.openmodelica"
MASTER_ANNOTATION = "org.linkage-cosim.master"
#: SSP value types our master's FMU blocks take as start values.
def _xs_boolean(text):
    """An XML Schema boolean: true, false, 1 or 0 (ValueError for anything else)."""
    words = {"true": True, "1": True, "false": False, "0": False}
    if text.strip() not in words:
        raise ValueError(text)
    return words[text.strip()]


_VALUE_TYPES = {"Real": float, "Integer": int, "Boolean": _xs_boolean, "String": str}


def tag(prefix, name):
    """The qualified tag ``{namespace}name``."""
    return f"{{{NAMESPACES[prefix]}}}{name}"


def xml_value(kind, value):
    """A start value as the text of an ``ssv:<kind> value`` attribute."""
    if kind == "Boolean":
        return "true" if value else "false"
    return repr(float(value)) if kind == "Real" else str(value)


def load_package(path):
    """Read the SSP package ``path`` into a System (see the module docstring)."""
    path = Path(path)
    package = _Package(path)
    root = package.xml(SSD_NAME)
    if root.tag != tag("ssd", "SystemStructureDescription"):
        package.fail(f"the root element is {_local(root.tag)}, not ssd:SystemStructureDescription "
                     f"of SSP 1.0 ({NAMESPACES['ssd']})")
    system = root.find(tag("ssd", "System"))
    if system is None:
        package.fail("it has no ssd:System element")
    _refuse_unsupported(package, system)
    components = _components(package, system)
    folder = tempfile.mkdtemp(prefix="cosim-ssp-")
    try:
        blocks, connectors = {}, {}
        for name, component in components.items():
            blocks[name], connectors[name] = _block(package, name, component, Path(folder))
        units = _units(package, root)
        connections = [_connection(package, c, blocks, connectors, units)
                       for c in system.iter(tag("ssd", "Connection"))]
        step, start, stop, coupling = _experiment(package, root)
        loaded = System(path, package.text(SSD_NAME), step, stop, connections, blocks, {},
                        coupling, {}, start)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    weakref.finalize(loaded, shutil.rmtree, folder, True)  # the FMUs live as long as the System
    return loaded


class _Package:
    """The zip, with errors that name the package and the element."""

    def __init__(self, path):
        self.path = path
        if not path.is_file():
            raise SystemFileError(f"SSP package not found: {path}")
        note_input(path)
        try:
            self.zip = zipfile.ZipFile(path)
        except zipfile.BadZipFile:
            self.fail("it is not a zip file; an SSP package is a zip holding SystemStructure.ssd "
                      "and its resources")
        archive.check(path, self.zip)

    def fail(self, message):
        raise SystemFileError(f"{self.path}: {message.rstrip('.')}.")

    def text(self, member):
        try:
            return archive.read_text(self.path, self.zip, member).decode("utf-8")
        except KeyError:
            self.fail(f"it has no {member}" + (" at its root" if member == SSD_NAME else "")
                      + f"; it holds: {', '.join(self.zip.namelist()) or 'nothing'}")
        except UnicodeDecodeError as e:
            self.fail(f"{member} is not UTF-8 text ({e})")
        except archive.ArchiveError as e:
            raise SystemFileError(str(e)) from None

    def xml(self, member):
        try:
            return ET.fromstring(self.text(member))
        except ET.ParseError as e:
            self.fail(f"{member} is not well-formed XML: {e}")

    def member(self, source, where):
        """The zip member a relative URI of the SSD names."""
        name = PurePosixPath(source.removeprefix("./"))
        if ":" in source or name.is_absolute() or ".." in name.parts:
            self.fail(f"{where}: source {source!r} is not a path inside the package; "
                      f"this master reads resources from the package only")
        if str(name) not in self.zip.namelist():
            resources = [n for n in self.zip.namelist() if n.startswith("resources/")]
            self.fail(f"{where}: the resource {source!r} is missing; the package's resources: "
                      f"{', '.join(resources) or 'none'}")
        return str(name)


def _components(package, system):
    """{name: ssd:Component}, every name checked before anything is extracted."""
    components = {}
    for component in system.iter(tag("ssd", "Component")):
        name = component.get("name")
        try:
            archive.component_name(name, "ssd:Component")
        except ValueError as e:
            package.fail(str(e))
        if name in components:
            package.fail(f"ssd:Component: two components are named {name!r}; each needs its "
                         f"own name")
        components[name] = component
    return components


def _refuse_unsupported(package, system):
    for element, what in (("System", "a nested ssd:System (subsystem)"),
                          ("SignalDictionaryReference", "a signal dictionary reference")):
        found = system.find(f"{tag('ssd', 'Elements')}/{tag('ssd', element)}")
        if found is not None:
            package.fail(f"ssd:System: {what}, '{found.get('name')}', is not supported; "
                         f"flatten the system to FMU components and connections")
    if system.find(tag("ssd", "SignalDictionaries")) is not None:
        package.fail("ssd:SignalDictionaries are not supported")


def _block(package, name, component, folder):
    """The system-file form of one ssd:Component (an FMU block), and its connectors."""
    where = f"ssd:Component '{name}'"
    kind = component.get("type", FMU_TYPE)
    if kind != FMU_TYPE:
        package.fail(f"{where}: type {kind!r} is not supported; components must be FMUs "
                     f"({FMU_TYPE})")
    if component.get("implementation", "any") == "ModelExchange":
        package.fail(f"{where}: implementation 'ModelExchange' is not supported; the master "
                     f"runs Co-Simulation FMUs (implementation 'CoSimulation' or 'any')")
    member = package.member(component.get("source", ""), where)
    file = folder / name / PurePosixPath(member).name
    file.parent.mkdir()
    archive.extract(package.path, package.zip, member, file)
    try:
        md = read_fmu(file, versions=("2.0", "3.0"))
    except FmuError as e:
        package.fail(f"{where}: {member}: {e}")
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    spec = {"type": "fmu", "file": str(file), "parameters": _parameters(package, where, component),
            "mapping": {}, "inputs": [], "outputs": outputs}  # inputs: the connected ones
    return spec, _connectors(package, where, component, md)


def _connectors(package, where, component, md):
    """{name: (kind, type, unit)} of the component's FMU variables, with its connectors'
    declarations checked against them (a connector's unit overrides the variable's)."""
    variables = {v.name: v for v in md.modelVariables}
    out = {v.name: (v.causality, v.type, v.unit) for v in md.modelVariables}
    for c in component.iter(tag("ssd", "Connector")):
        name, kind = c.get("name"), c.get("kind")
        types = [_local(child.tag) for child in c if child.tag.startswith(f"{{{NAMESPACES['ssc']}}}")]
        v = variables.get(name)
        if v is None:
            package.fail(f"{where}: connector '{name}' is not a variable of its FMU "
                         f"{md.modelName}")
        if types and types[0] != v.type:
            package.fail(f"{where}: connector '{name}' is declared ssc:{types[0]}, but the FMU's "
                         f"variable is {v.type}; the types must agree")
        unit = c.find(tag("ssc", v.type))
        out[name] = (kind, v.type, unit.get("unit", v.unit) if unit is not None else v.unit)
    return out


def _parameters(package, where, component):
    """{variable: value} from the component's parameter bindings, in order (later wins)."""
    values = {}
    for binding in component.iter(tag("ssd", "ParameterBinding")):
        if binding.find(tag("ssd", "ParameterMapping")) is not None:
            package.fail(f"{where}: ssd:ParameterMapping is not supported; give the values "
                         f"under their variable names")
        source = binding.get("source")
        if source:
            parameter_set = package.xml(package.member(source, where))
        else:
            inline = binding.find(tag("ssd", "ParameterValues"))
            parameter_set = None if inline is None else inline.find(tag("ssv", "ParameterSet"))
        if parameter_set is None or parameter_set.tag != tag("ssv", "ParameterSet"):
            package.fail(f"{where}: a ParameterBinding holds no ssv:ParameterSet")
        prefix = binding.get("prefix", "")
        for parameter in parameter_set.iter(tag("ssv", "Parameter")):
            name = parameter.get("name", "")
            values[name.removeprefix(prefix)] = _parameter_value(package, where, parameter)
    return values


def _parameter_value(package, where, parameter):
    name = parameter.get("name")
    for child in parameter:
        kind = _local(child.tag)
        if kind in _VALUE_TYPES and child.get("value") is not None:
            try:
                return _VALUE_TYPES[kind](child.get("value"))
            except ValueError:
                valid = " (true, false, 1 or 0)" if kind == "Boolean" else ""
                package.fail(f"{where}: parameter '{name}' = {child.get('value')!r} is not "
                             f"a valid {kind}{valid}")
    package.fail(f"{where}: parameter '{name}' has no value of a type this master sets "
                 f"({', '.join('ssv:' + t for t in _VALUE_TYPES)})")


def _units(package, root):
    """{name: Unit} of the SSD's ssd:Units (ssc:BaseUnit exponents, factor and offset)."""
    out = {}
    for unit in root.iter(tag("ssc", "Unit")):
        base = unit.find(tag("ssc", "BaseUnit"))
        try:
            exponents = tuple(int(base.get(b, 0)) for b in BASE) if base is not None else None
            factor, offset = (float(base.get(k, d)) for k, d in (("factor", 1), ("offset", 0)))
        except (ValueError, AttributeError):
            package.fail(f"ssc:Unit '{unit.get('name')}': its ssc:BaseUnit needs integer "
                         f"exponents and numbers for factor and offset")
        if factor == 0.0:
            package.fail(f"ssc:Unit '{unit.get('name')}': BaseUnit factor = 0; give the "
                         f"unit's size in SI units")
        out[unit.get("name")] = Unit(exponents, factor, offset)
    return out


def _connection(package, connection, blocks, connectors, units):
    """"start -> end" for one ssd:Connection; a linear transformation, explicit or from
    the connectors' units, goes to the input."""
    ends = [connection.get(k) for k in ("startElement", "startConnector", "endElement",
                                        "endConnector")]
    where = "ssd:Connection " + " -> ".join(f"{e}.{c}" for e, c in (ends[:2], ends[2:]))
    if None in (ends[0], ends[2]):
        package.fail(f"{where}: a connection to the system's own connectors is not supported; "
                     f"connect component to component")
    for element, connector, kind in ((*ends[:2], "output"), (*ends[2:], "input")):
        if element not in blocks:
            package.fail(f"{where}: no component '{element}'; components: "
                         f"{', '.join(blocks)}")
        declared = connectors[element].get(connector)
        if declared is None:
            package.fail(f"{where}: '{connector}' is not a variable of {element}'s FMU")
        if declared[0] not in (kind, "inout"):
            package.fail(f"{where}: {element}.{connector} is '{declared[0]}', so it cannot be "
                         f"the {'start' if kind == 'output' else 'end'} of a connection")
    start, end = connectors[ends[0]][ends[1]], connectors[ends[2]][ends[3]]
    if start[1] != end[1]:
        package.fail(f"{where}: connector types differ ({start[1]} -> {end[1]}); connect "
                     f"variables of one type")
    explicit = _transformation(package, where, connection)
    conversion = explicit or _unit_conversion(package, where, start[2], end[2], units)
    if conversion is not None:
        _map_input(blocks[ends[2]], ends[3], *conversion)
    blocks[ends[2]]["inputs"].append(ends[3])
    return f"{ends[0]}.{ends[1]}", f"{ends[2]}.{ends[3]}"


def _transformation(package, where, connection):
    """(factor, offset) of the connection's ssc:LinearTransformation, or None."""
    for child in connection:
        kind = _local(child.tag)
        if kind == "ConnectionGeometry":
            continue
        if kind != "LinearTransformation":
            package.fail(f"{where}: ssc:{kind} is not supported; only ssc:LinearTransformation")
        try:
            factor, offset = float(child.get("factor", 1.0)), float(child.get("offset", 0.0))
        except ValueError:
            package.fail(f"{where}: LinearTransformation factor/offset must be numbers")
        if factor == 0.0:
            package.fail(f"{where}: LinearTransformation factor = 0 loses the signal; give a "
                         f"nonzero factor")
        return factor, offset
    return None


def _unit_conversion(package, where, start, end, units):
    """(factor, offset) converting the start connector's unit into the end's, or None when
    they are the same or either is unknown; a difference of dimension is refused."""
    if start is None or end is None or start == end:
        return None
    a, b = (units.get(u) or parse(u) for u in (start, end))
    if a is None or b is None:
        return None
    conversion = a.converts_to(b)
    if conversion is None:
        package.fail(f"{where}: the units {start!r} and {end!r} are of other dimensions; add an "
                     f"ssc:LinearTransformation if the connection is meant")
    return None if conversion == (1.0, 0.0) else conversion


def _map_input(block, port, factor, offset):
    """The input's mapping for variable = factor * port + offset, that is
    port = (1 / factor) * variable - offset / factor (FmuBlock's form)."""
    block["mapping"][port] = {"variable": port, "scale": 1.0 / factor, "offset": -offset / factor}


#: Where a package may give its step size [s]: libcosim's, OMSimulator's and our own annotation.
_STEP_ANNOTATIONS = [("osp", "FixedStepAlgorithm", "baseStepSize"),
                     ("oms", "FixedStepMaster", "stepSize"), ("lc", "Master", "stepSize")]


def _experiment(package, root):
    """(step size [s], start time [s], stop time [s], coupling) from the DefaultExperiment."""
    experiment = root.find(tag("ssd", "DefaultExperiment"))
    start = _seconds(package, experiment, "startTime", 0.0)
    stop = _seconds(package, experiment, "stopTime", 1.0)
    steps = {f"{prefix}:{name} {attribute}": _seconds(package, root.find(f".//{tag(prefix, name)}"),
                                                     attribute)
             for prefix, name, attribute in _STEP_ANNOTATIONS}
    given = {where: value for where, value in steps.items() if value is not None}
    if len(set(given.values())) > 1:
        package.fail("its step sizes differ: " + ", ".join(f"{w} = {v!r} s" for w, v in
                                                            given.items()))
    step = next(iter(given.values()), None)
    coupling = "jacobi"
    ours = root.find(f".//{tag('lc', 'Master')}")
    if ours is not None:
        coupling = ours.get("coupling", coupling)
        if coupling not in COUPLINGS:
            package.fail(f"lc:Master coupling = {coupling!r}; valid: {', '.join(COUPLINGS)}")
    if step is None:
        package.fail("it gives no step size: add <osp:FixedStepAlgorithm baseStepSize=\"1e-4\"/> "
                     "(xmlns:osp=\"" + NAMESPACES["osp"] + "\") in an ssc:Annotation of type "
                     f"'{OSP_ANNOTATION}' under ssd:DefaultExperiment, as libcosim reads it")
    if not step > 0 or not stop > 0:
        package.fail(f"DefaultExperiment: step size {step} s and stop time {stop} s must be "
                     f"positive")
    return step, start, stop, coupling


def _seconds(package, element, attribute, default=None):
    """A time attribute [s] of ``element`` (None: absent), checked to be a number."""
    text = None if element is None else element.get(attribute)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        package.fail(f"{_local(element.tag)} {attribute} = {text!r}; give a number of seconds")


def _local(qualified):
    return qualified.rpartition("}")[2]
