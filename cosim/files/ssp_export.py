"""``cosim export-ssp``: a system as one SSP 1.0 package that other toolchains open and run.

The package is a zip holding ``SystemStructure.ssd`` and, in ``resources/``, one
FMU per block:

- an FMU block's FMU, copied as it is;
- a controller file, exported as by ``cosim export-controller`` (no built-in
  rotation: the rotation is a block of its own);
- a rotation or signal block, as the small generated FMUs of ``cosim.files.ssp_fmus``.

Any other block type is refused by name.  In the SSD:

- every block is a ``Component`` with a typed connector (``ssc:Real``, ...) for
  each input and output variable of its FMU, with its unit where ``cosim.fmi.units``
  reads it, defined in ``ssd:Units`` by its SI base-unit exponents;
- a mapping's scale and offset become an ``ssc:LinearTransformation`` on each
  connection through the mapped port (the SSP form of ``port = scale * variable
  + offset``);
- ``parameters`` (parameter and start values) become inline parameter bindings,
  typed as the FMU declares the variable;
- ``DefaultExperiment`` carries the stop time and the step size twice: as the OSP
  ``FixedStepAlgorithm`` annotation libcosim reads, and as our own annotation
  that also gives the system's coupling (``cosim.files.ssp``); the ``ssd:System``
  carries it a third time, as the ``oms:FixedStepMaster`` annotation OMSimulator
  reads (it reads no other; without it the command aborts, its Python API runs at 1e-3 s).
"""
import dataclasses
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from traces.files import atomic_output, check_folder, refuse_inputs
from traces.naming import split_port

from . import ssp
from ..fmi import archive, units
from ..master.blocks import SignalBlock
from ..fmi.base import read_fmu, variable
from .ssp_fmus import rotation_fmu, signal_fmu
from .system import SystemFileError, coupling_warnings


@dataclasses.dataclass
class Package:
    """What ``export`` wrote: the package and, per component, its FMU resource."""

    path: Path
    components: dict
    warnings: list


def export(system, output):
    """Write ``system`` (a loaded ``cosim.files.system.System``) as the SSP package ``output``.

    Returns
    -------
    Package
    """
    output = Path(output)
    if output.suffix != ".ssp":
        raise SystemFileError(f"-o {output}: an SSP package is a .ssp file, e.g. "
                              f"{system.path.stem}.ssp.")
    refuse_inputs(output, system.input_files(), "-o")
    check_folder(output, "-o")  # before the compiling, not after it
    for name in system.blocks:  # each becomes a component, and a file name in the package
        archive.component_name(name, f"{system.path}: blocks.{name}")
    with tempfile.TemporaryDirectory(prefix="export-ssp-") as tmp:
        resources = Path(tmp) / "resources"
        resources.mkdir()
        fmus = {name: _component_fmu(system, name, resources) for name in system.blocks}
        notes = _warnings(system)
        ssd = _description(system, {name: read_fmu(f) for name, f in fmus.items()},
                           {name: f.name for name, f in fmus.items()}, notes)
        with atomic_output(output) as partial, zipfile.ZipFile(partial, "w",
                                                               zipfile.ZIP_DEFLATED) as z:
            z.writestr(ssp.SSD_NAME, ssd)
            for f in sorted(set(fmus.values())):
                z.write(f, f"resources/{f.name}")
    return Package(output, {n: f"resources/{f.name}" for n, f in fmus.items()}, notes)


def _warnings(system):
    """libcosim and FMPy couple Jacobi-style: what would go wrong there.  (OMSimulator
    propagates in dependency order, as our gauss-seidel coupling does.)"""
    out = []
    if system.coupling != "jacobi":
        out.append(f"{system.path}: coupling is {system.coupling!r}; the package records it for "
                   f"our master, and OMSimulator couples so too, but libcosim and FMPy run "
                   f"Jacobi coupling. Check it first: cosim run {system.path} --coupling jacobi")
    return out + coupling_warnings(dataclasses.replace(system, coupling="jacobi"))


def _component_fmu(system, name, resources):
    """The FMU file standing for block ``name`` in ``resources``."""
    spec = system.blocks[name]
    build = _BUILDERS.get(spec["type"])
    if build is None:
        raise SystemFileError(f"{system.path}: blocks.{name}: a {spec['type']!r} block has no "
                              f"FMU form, so it cannot go into an SSP package; blocks that can: "
                              f"{', '.join(_BUILDERS)}.")
    return build(system, name, spec, resources)


def _copied_fmu(system, name, spec, resources):
    source = system.file_of(name)
    target = resources / source.name
    if target.exists() and not _same_file(target, source):
        target = resources / f"{name}_{source.name}"  # two FMUs of one name: keep both
    shutil.copyfile(source, target)
    return target


def _same_file(a, b):
    return a.stat().st_size == b.stat().st_size and a.read_bytes() == b.read_bytes()


def _controller_fmu(system, name, spec, resources):
    from ..fmi.export import export as export_controller
    target = resources / f"{_identifier(name)}.fmu"
    export_controller(system.file_of(name), target)
    return target


def _rotation_fmu(system, name, spec, resources):
    target = resources / "Rotation.fmu"  # one FMU for every rotation block
    if not target.exists():
        rotation_fmu(target, system.step_size, system.stop_time)
    return target


def _signal_fmu(system, name, spec, resources):
    target = resources / f"Signal_{_identifier(name)}.fmu"
    signal_fmu(SignalBlock(name, system.signals(name)), target, system.step_size,
               system.stop_time, system.start_time)
    return target


def _identifier(name):
    """A C identifier (FMU model identifier) from a block name."""
    text = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    return text if text[:1].isalpha() else f"B_{text}"


#: How each block type becomes an FMU of the package; a block type missing here is refused.
_BUILDERS = {"fmu": _copied_fmu, "state_space": _controller_fmu, "rotation": _rotation_fmu,
             "signal": _signal_fmu}


def _description(system, models, resources, notes):
    """The text of SystemStructure.ssd; what other tools should know goes to ``notes``."""
    for prefix, uri in ssp.NAMESPACES.items():
        ET.register_namespace(prefix, uri)
    root = ET.Element(ssp.tag("ssd", "SystemStructureDescription"),
                      {"name": system.path.stem, "version": "1.0",
                       "generationTool": "linkage-cosim (cosim export-ssp)"})
    top = ET.SubElement(root, ssp.tag("ssd", "System"), {"name": system.path.stem})
    elements = ET.SubElement(top, ssp.tag("ssd", "Elements"))
    for name, md in models.items():
        _component(elements, name, md, f"resources/{resources[name]}",
                   system.blocks[name].get("parameters", {}))
    if system.connections:
        connections = ET.SubElement(top, ssp.tag("ssd", "Connections"))
        for src, dst in system.connections:
            _connection(connections, system, models, src, dst, notes)
    _omsimulator_master(top, system)
    _units(root, models)
    _default_experiment(root, system)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _omsimulator_master(top, system):
    annotations = ET.SubElement(top, ssp.tag("ssd", "Annotations"))
    oms = ET.SubElement(annotations, ssp.tag("ssc", "Annotation"), {"type": ssp.OMS_ANNOTATION})
    information = ET.SubElement(ET.SubElement(oms, ssp.tag("oms", "Annotations")),
                                ssp.tag("oms", "SimulationInformation"))
    ET.SubElement(information, ssp.tag("oms", "FixedStepMaster"),
                  {"description": "oms-ma", "stepSize": repr(system.step_size)})


def _units(root, models):
    """ssd:Units: every unit a connector names, as SSP base-unit exponents and factor."""
    names = sorted({v.unit for md in models.values() for v in md.modelVariables
                    if v.causality in ("input", "output") and v.type == "Real"
                    and units.parse(v.unit) is not None})
    if not names:
        return
    listed = ET.SubElement(root, ssp.tag("ssd", "Units"))
    for name in names:
        unit = units.parse(name)
        base = {b: str(e) for b, e in zip(units.BASE, unit.exponents) if e}
        if unit.factor != 1.0:
            base["factor"] = repr(unit.factor)
        ET.SubElement(ET.SubElement(listed, ssp.tag("ssc", "Unit"), {"name": name}),
                      ssp.tag("ssc", "BaseUnit"), base)


def _component(elements, name, md, source, parameters):
    component = ET.SubElement(elements, ssp.tag("ssd", "Component"),
                              {"name": name, "type": ssp.FMU_TYPE, "source": source,
                               "implementation": "CoSimulation"})
    connectors = ET.SubElement(component, ssp.tag("ssd", "Connectors"))
    for v in md.modelVariables:
        if v.causality in ("input", "output"):
            connector = ET.SubElement(connectors, ssp.tag("ssd", "Connector"),
                                      {"name": v.name, "kind": v.causality})
            known = v.type == "Real" and units.parse(v.unit) is not None
            ET.SubElement(connector, ssp.tag("ssc", v.type), {"unit": v.unit} if known else {})
    if parameters:
        bindings = ET.SubElement(component, ssp.tag("ssd", "ParameterBindings"))
        values = ET.SubElement(ET.SubElement(bindings, ssp.tag("ssd", "ParameterBinding")),
                               ssp.tag("ssd", "ParameterValues"))
        parameter_set = ET.SubElement(values, ssp.tag("ssv", "ParameterSet"),
                                      {"version": "1.0", "name": f"{name} parameters"})
        listed = ET.SubElement(parameter_set, ssp.tag("ssv", "Parameters"))
        for key, value in parameters.items():
            kind = variable(md, key).type
            parameter = ET.SubElement(listed, ssp.tag("ssv", "Parameter"), {"name": key})
            ET.SubElement(parameter, ssp.tag("ssv", kind), {"value": ssp.xml_value(kind, value)})


def _connection(connections, system, models, src, dst, notes):
    (src_block, src_var, src_scale, src_offset) = _endpoint(system, src)
    (dst_block, dst_var, dst_scale, dst_offset) = _endpoint(system, dst)
    connection = ET.SubElement(connections, ssp.tag("ssd", "Connection"),
                               {"startElement": src_block, "startConnector": src_var,
                                "endElement": dst_block, "endConnector": dst_var})
    if (src_scale, src_offset, dst_scale, dst_offset) == (1.0, 0.0, 1.0, 0.0):
        units_differ = [variable(models[b], v).unit for b, v in ((src_block, src_var),
                                                                  (dst_block, dst_var))]
        if units_differ[0] != units_differ[1] and None not in map(units.parse, units_differ):
            # the system file copies the value as it is; an identity transformation keeps
            # SSP tools from converting between the connectors' units
            ET.SubElement(connection, ssp.tag("ssc", "LinearTransformation"),
                          {"factor": "1.0", "offset": "0.0"})
            notes.append(f"{system.path}: {src} [{units_differ[0]}] -> {dst} "
                         f"[{units_differ[1]}]: the units differ and the system file copies "
                         f"the value unconverted; the package says so with an identity "
                         f"LinearTransformation. Use a mapping to convert.")
        return
    # source port = s * variable + o_s; destination variable = (port - o_d) / d.  With one
    # side mapped these are the very gain and bias the master's FmuBlock applies.
    if (dst_scale, dst_offset) == (1.0, 0.0):
        factor, offset = src_scale, src_offset
    elif (src_scale, src_offset) == (1.0, 0.0):
        factor, offset = 1.0 / dst_scale, -dst_offset / dst_scale
    else:
        factor, offset = src_scale / dst_scale, (src_offset - dst_offset) / dst_scale
    ET.SubElement(connection, ssp.tag("ssc", "LinearTransformation"),
                  {"factor": repr(factor), "offset": repr(offset)})


def _endpoint(system, endpoint):
    """(block, FMU variable, scale, offset) of a "block.port" of the system."""
    block, port = split_port(endpoint)
    entry = system.blocks.get(block, {}).get("mapping", {}).get(port, port)
    if isinstance(entry, str):
        return block, entry, 1.0, 0.0
    return (block, entry["variable"], float(entry.get("scale", 1.0)),
            float(entry.get("offset", 0.0)))


def _default_experiment(root, system):
    experiment = ET.SubElement(root, ssp.tag("ssd", "DefaultExperiment"),
                               {"startTime": repr(system.start_time),
                                "stopTime": repr(system.stop_time)})
    annotations = ET.SubElement(experiment, ssp.tag("ssd", "Annotations"))
    osp = ET.SubElement(annotations, ssp.tag("ssc", "Annotation"), {"type": ssp.OSP_ANNOTATION})
    ET.SubElement(ET.SubElement(osp, ssp.tag("osp", "Algorithm")),
                  ssp.tag("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(system.step_size)})
    ours = ET.SubElement(annotations, ssp.tag("ssc", "Annotation"), {"type": ssp.MASTER_ANNOTATION})
    ET.SubElement(ours, ssp.tag("lc", "Master"), {"stepSize": repr(system.step_size),
                                                  "coupling": system.coupling})

