"""SSP 1.0 packages: `cosim export-ssp` for other toolchains, and SSP packages as input.

The truths: another master (libcosim reading the package with its own SSP
parser, FMPy's SSP support), our master on the system file, the SSP 1.0 XML
schema, and the SignalBlock / (6.14) the generated FMUs stand for.
"""
import dataclasses
import json
import re
import subprocess
import sys
import tempfile
import textwrap
import zipfile

from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import xmlschema

from controllers import rotation
from cosim.files import ssp
from cosim.files import system as systems
from cosim.master.blocks import SignalBlock
from cosim.master.diagram import Diagram
from cosim.master.program import BlockSteps
from cosim.master.simulator import simulate
from cosim.files.ssp_export import export
from cosim.files.ssp_fmus import rotation_fmu, signal_fmu
from cosim.files.system import SystemFileError, fmu_block
from support import DATA
from support.external_masters import omsimulator, run_libcosim_ssp, run_omsimulator_ssp

SCHEMA = DATA / "ssp_schema" / "SystemStructureDescription.xsd"
EXAMPLES = Path(systems.__file__).with_name("examples")
TIP = ["plant.X", "plant.Y"]
H = 1e-4


def _export(tmp_path, name, edit=None):
    system = systems.load_system_file(EXAMPLES / name)
    if edit:
        edit(system)
    package = export(system, tmp_path / f"{system.path.stem}.ssp")
    return system, package.path


@pytest.fixture(scope="module")
def linkage_package(tmp_path_factory):
    return _export(tmp_path_factory.mktemp("ssp"), "linkage_closed_loop.toml")


def _ours(system, stop, coupling):
    return simulate(dataclasses.replace(system, coupling=coupling).build(), system.step_size, stop)


@pytest.mark.parametrize("name", ["linkage_closed_loop.toml",
                                  pytest.param("two_mass_closed_loop.toml", marks=pytest.mark.slow)])
def test_every_bundled_closed_loop_exports_a_schema_valid_package(tmp_path, name):
    system, package = _export(tmp_path, name)
    with zipfile.ZipFile(package) as z:
        names = z.namelist()
        text = z.read(ssp.SSD_NAME).decode()
    xmlschema.XMLSchema(str(SCHEMA)).validate(text)
    assert ssp.SSD_NAME in names
    assert len([n for n in names if n.startswith("resources/")]) == len(system.blocks)


def test_libcosim_runs_the_package_as_our_master_runs_the_system_file_jacobi(linkage_package):
    system, package = linkage_package
    stop = 2.0
    n = int(round(stop / H))
    theirs = run_libcosim_ssp(package, n, TIP)
    ours = _ours(system, stop, "jacobi")
    for i, port in enumerate(TIP):
        assert np.max(np.abs(theirs[:, i] - ours[port])) <= 1e-9, port
    # and the loop tracks: the tip moves by the commanded millimetres, not by nothing
    assert np.ptp(ours["plant.X"][n // 2:]) > 1e-3


def test_our_master_runs_the_package_as_the_system_file(linkage_package):
    system, package = linkage_package
    loaded = ssp.load_package(package)
    assert loaded.coupling == system.coupling and loaded.step_size == system.step_size
    assert loaded.stop_time == system.stop_time
    stop = 1.0
    from_ssp = simulate(loaded.build(), loaded.step_size, stop)
    from_toml = _ours(system, stop, system.coupling)
    for port in TIP:
        # the controller runs as its exported FMU (C sums) instead of the StateSpaceBlock
        assert np.max(np.abs(from_ssp[port] - from_toml[port])) <= 1e-12, port


def test_cosim_run_takes_a_package_on_the_command_line(linkage_package, tmp_path):
    _, package = linkage_package
    out = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(package), "--stop-time",
                          "0.2", "--coupling", "jacobi", "--json"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["complete"] and summary["coupling"] == "jacobi" and summary["steps"] == 2000


@pytest.mark.slow
def test_fmpy_ssp_runs_the_package_as_our_master_jacobi(linkage_package):
    """FMPy's SSP master (``fmpy.ssp.simulation``) steps every FMU, then copies outputs to
    inputs, starting from inputs of 0: our Jacobi coupling, whose inputs also start at 0.
    Its row i holds the values after the step from t_i, i.e. our step i + 1."""
    from fmpy.ssp.simulation import simulate_ssp
    system, package = linkage_package
    stop = 1.0
    theirs = simulate_ssp(str(package), stop_time=stop, step_size=H)
    ours = _ours(system, stop, "jacobi")
    n = int(round(stop / H))
    for port in TIP:
        assert np.max(np.abs(theirs[port][:n] - ours[port][1:n + 1])) <= 1e-9, port


@pytest.mark.skipif(omsimulator() is None, reason="no OMSimulator executable on the PATH "
                    "(docs/ssp.md, 'OMSimulator': how to build one)")
def test_omsimulator_runs_the_package_as_our_master_gauss_seidel(linkage_package, tmp_path):
    """OMSimulator reads the step from its own annotation only, and the stop time from
    its command line only; it propagates within a step in dependency order."""
    system, package = linkage_package
    n = int(round(system.stop_time / H))  # 5 s: its time is a sum, its last step cut
    theirs = run_omsimulator_ssp(package, H, n, TIP, folder=tmp_path)
    ours = _ours(system, system.stop_time, "gauss-seidel")
    for i, port in enumerate(TIP):
        assert np.max(np.abs(theirs[:, i] - ours[port])) <= 1e-9, port


@pytest.mark.skipif(omsimulator() is None, reason="no OMSimulator executable on the PATH "
                    "(docs/ssp.md, 'OMSimulator': how to build one)")
def test_without_its_annotation_omsimulator_cannot_open_the_package(linkage_package, tmp_path):
    """Why export writes oms:FixedStepMaster: the package without it, as export wrote it
    before, aborts OMSimulator (the failure the users met)."""
    _, package = linkage_package
    bare = tmp_path / "bare.ssp"
    with zipfile.ZipFile(package) as zin, zipfile.ZipFile(bare, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == ssp.SSD_NAME:
                data = re.sub(rb"<ssd:Annotations>\s*<ssc:Annotation type=\"org.openmodelica\">"
                              rb".*?</ssd:Annotations>", b"", data, count=1, flags=re.S)
                assert b"FixedStepMaster" not in data
            zout.writestr(item, data)
    with pytest.raises(RuntimeError, match=r"\[NewSystem\] internal error"):
        run_omsimulator_ssp(bare, H, 100, TIP, folder=tmp_path)


def test_a_parameter_binding_changes_libcosim_and_our_master_alike(tmp_path):
    def heavier_tip(system):
        system.blocks["plant"].setdefault("parameters", {})["m2"] = 2.2
    system, package = _export(tmp_path, "linkage_closed_loop.toml", heavier_tip)
    with zipfile.ZipFile(package) as z:
        assert 'name="m2"' in z.read(ssp.SSD_NAME).decode()
    stop = 1.0
    n = int(round(stop / H))
    theirs = run_libcosim_ssp(package, n, TIP)
    loaded = ssp.load_package(package)
    assert loaded.blocks["plant"]["parameters"] == {"m2": 2.2}
    ours = _ours(loaded, stop, "jacobi")
    default = _ours(systems.load_system_file(EXAMPLES / "linkage_closed_loop.toml"), stop, "jacobi")
    for i, port in enumerate(TIP):
        assert np.max(np.abs(theirs[:, i] - ours[port])) <= 1e-9, port
        assert np.max(np.abs(ours[port] - default[port])) > 1e-5, port  # m2 matters


def test_a_mapped_vendor_port_becomes_a_linear_transformation(tmp_path):
    """Ports in other units (the tip in mm from an origin, a torque input at half scale
    and offset) go into the SSD as LinearTransformations, which libcosim applies as our
    FmuBlock applies the mapping; both propagate the input offset into the plant before
    the first step."""
    def vendor_units(system):
        system.blocks["plant"]["mapping"] = {
            "X": {"variable": "X", "scale": 1000.0, "offset": -1000.0, "unit": "mm"},
            "u1": {"variable": "u1", "scale": 2.0, "offset": 0.01}}
        system.blocks["monitor"] = {"type": "fmu", "file": "TwoMass.fmu"}
        system.blocks["zero"] = {"type": "signal", "f": {"kind": "constant", "value": 0.0}}
        system.connections += [("plant.X", "monitor.u1"),  # a mapped output, mm -> N
                               ("zero.f", "monitor.u2")]
        system.coupling = "jacobi"
    system, package = _export(tmp_path, "linkage_closed_loop.toml", vendor_units)
    with zipfile.ZipFile(package) as z:
        text = z.read(ssp.SSD_NAME).decode()
    assert text.count("LinearTransformation") == 2
    stop = 0.5
    n = int(round(stop / H))
    record = ["plant.X", "plant.Y", "monitor.x1"]
    theirs = run_libcosim_ssp(package, n, record)
    ours = simulate(system.build(), H, stop)
    assert np.max(np.abs(theirs[:, 0] * 1000.0 - 1000.0 - ours["plant.X"])) <= 1e-6  # mm
    assert np.max(np.abs(theirs[:, 1] - ours["plant.Y"])) <= 1e-9
    assert np.max(np.abs(theirs[:, 2] - ours["monitor.x1"])) <= 1e-9


def test_generated_signal_fmu_equals_the_signal_block_bit_for_bit(tmp_path):
    specs = {"sines": {"kind": "sines", "amplitudes": [1e-3, 0.5], "frequencies": [6.36, 1.3],
                       "phases": [0.1, -2.0], "unit": "m"},
             "step": {"kind": "step", "time": 0.0123, "amplitude": -2, "offset": 0.5},
             "chirp": {"kind": "chirp", "amplitude": 0.3, "f0": 1, "f1": 40.0, "duration": 0.5},
             "constant": {"kind": "constant", "value": 3},
             "white": {"kind": "white", "std": 0.1, "seed": 3, "hold": 7},
             "prbs": {"kind": "prbs", "amplitude": 2.0, "seed": 5},
             "samples": {"kind": "samples", "values": list(np.linspace(-1, 1, 3001) ** 3)}}
    stop = 0.3
    signal_fmu(SignalBlock("reference", specs), tmp_path / "Signals.fmu", H, stop)
    generated = fmu_block("generated", tmp_path / "Signals.fmu")
    assert generated.units == {"sines": "m"}
    theirs = simulate(Diagram([generated], []), H, stop)
    ours = simulate(Diagram([SignalBlock("reference", specs)], []), H, stop)
    for out in specs:
        assert np.array_equal(theirs[f"generated.{out}"], ours[f"reference.{out}"]), out


def test_a_tabulated_signal_refuses_to_run_past_its_table(tmp_path):
    specs = {"noise": {"kind": "white", "std": 1.0, "seed": 1}}
    signal_fmu(SignalBlock("s", specs), tmp_path / "Noise.fmu", H, 0.01)
    with pytest.raises(Exception, match=r"tabulated for \(the stop time|tabulated for"):
        simulate(Diagram([fmu_block("noise", tmp_path / "Noise.fmu")], []), H, 0.02)


def test_generated_rotation_fmu_equals_the_python_rotation(tmp_path):
    rotation_fmu(tmp_path / "Rotation.fmu", H, 1.0)
    block = fmu_block("rotation", tmp_path / "Rotation.fmu")
    assert block.inputs == [n for n, _, _ in rotation.INPUTS]
    assert block.outputs == list(rotation.OUTPUTS) and block.feedthrough
    rng = np.random.default_rng(7)
    u = rng.normal(scale=[20.0, 20.0, 3.0, 3.0], size=(200, 4))
    block.initialize(H, 1)
    steps = BlockSteps(block, H)
    expected = np.empty((2, len(u)))
    rotation.rotate(u.T, expected)
    for row, want in zip(u, expected.T):
        block.u[:] = row
        steps.output(0)
        assert np.array_equal(block.y, want)
    block.close()


# ---- SSP packages from other tools, and bad packages --------------------------------------

def _package(tmp_path, ssd, resources=(), ssv=None, name="hand.ssp"):
    """An SSP package written by hand, as another tool would."""
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as z:
        z.writestr(ssp.SSD_NAME, textwrap.dedent(ssd).strip())
        for member, file in resources:
            z.write(file, member)
        if ssv:
            z.writestr("resources/values.ssv", textwrap.dedent(ssv).strip())
    return path


_HAND_SSD = """
    <?xml version="1.0" encoding="UTF-8"?>
    <ssd:SystemStructureDescription name="hand" version="1.0"
        xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
        xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
        xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
        xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">
      <ssd:System name="loop">
        <ssd:Elements>
          <ssd:Component name="mass" source="resources/TwoMass.fmu">
            <ssd:Connectors>
              <ssd:Connector name="u1" kind="input"><ssc:{u1_type}/></ssd:Connector>
              <ssd:Connector name="x1" kind="output"><ssc:Real/></ssd:Connector>
            </ssd:Connectors>
            <ssd:ParameterBindings>
              <ssd:ParameterBinding source="resources/values.ssv"/>
            </ssd:ParameterBindings>
          </ssd:Component>
          <ssd:Component name="twin" source="resources/TwoMass.fmu">
            <ssd:Connectors>
              <ssd:Connector name="u1" kind="input"><ssc:Real/></ssd:Connector>
              <ssd:Connector name="x1" kind="output"><ssc:Real/></ssd:Connector>
            </ssd:Connectors>
          </ssd:Component>
        </ssd:Elements>
        <ssd:Connections>
          <ssd:Connection startElement="twin" startConnector="x1" endElement="mass" endConnector="u1">
            <ssc:LinearTransformation factor="-40.0" offset="0.5"/>
          </ssd:Connection>
          <ssd:Connection startElement="mass" startConnector="x1" endElement="twin" endConnector="u1">
            <ssc:LinearTransformation factor="1.0"/>
          </ssd:Connection>
        </ssd:Connections>
      </ssd:System>
      <ssd:DefaultExperiment startTime="0" stopTime="0.5">{annotations}</ssd:DefaultExperiment>
    </ssd:SystemStructureDescription>
"""
_OSP_STEP = """
        <ssd:Annotations>
          <ssc:Annotation type="com.opensimulationplatform">
            <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="1e-4"/></osp:Algorithm>
          </ssc:Annotation>
        </ssd:Annotations>"""
_SSV = """
    <?xml version="1.0" encoding="UTF-8"?>
    <ssv:ParameterSet version="1.0" name="heavy"
        xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
      <ssv:Parameters>
        <ssv:Parameter name="m1"><ssv:Real value="1.5"/></ssv:Parameter>
      </ssv:Parameters>
    </ssv:ParameterSet>
"""


def _hand(tmp_path, two_mass, u1_type="Real", annotations=_OSP_STEP, **kw):
    return _package(tmp_path, _HAND_SSD.format(u1_type=u1_type, annotations=annotations),
                    [("resources/TwoMass.fmu", two_mass)], ssv=_SSV, **kw)


def test_a_hand_written_package_runs_in_libcosim_and_our_master_alike(tmp_path, two_mass):
    """Another tool's package: an .ssv binding, a LinearTransformation, no coupling given
    (Jacobi, as SSP tools run it) and the step only in the OSP annotation."""
    package = _hand(tmp_path, two_mass)
    xmlschema.XMLSchema(str(SCHEMA)).validate(zipfile.ZipFile(package).read(ssp.SSD_NAME).decode())
    loaded = ssp.load_package(package)
    assert (loaded.coupling, loaded.step_size, loaded.stop_time) == ("jacobi", 1e-4, 0.5)
    assert loaded.blocks["mass"]["parameters"] == {"m1": 1.5}
    n = 5000
    record = ["mass.x1", "twin.x1"]
    theirs = run_libcosim_ssp(package, n, record)
    ours = simulate(loaded.build(), loaded.step_size, n * loaded.step_size)
    for i, port in enumerate(record):
        assert np.max(np.abs(ours[port])) > 1e-7  # the offset moves the pair
        assert np.max(np.abs(theirs[:, i] - ours[port])) <= 1e-9, port


_OMS_STEP = """
        <ssd:Annotations>
          <ssc:Annotation type="org.openmodelica">
            <oms:Annotations><oms:SimulationInformation>
              <oms:FixedStepMaster description="oms-ma" stepSize="{step}"/>
            </oms:SimulationInformation></oms:Annotations>
          </ssc:Annotation>
        </ssd:Annotations>"""


def _with_oms_step(ssd, step):
    """The SSD with OMSimulator's step annotation on its ssd:System, as OMSimulator writes it."""
    ssd = ssd.replace("<ssd:SystemStructureDescription", "<ssd:SystemStructureDescription "
                      f'xmlns:oms="{ssp.NAMESPACES["oms"]}"', 1)
    return ssd.replace("</ssd:Connections>", "</ssd:Connections>" + _OMS_STEP.format(step=step), 1)


def test_export_writes_omsimulator_s_step_annotation(linkage_package):
    """OMSimulator reads only its own annotation; without it, its command aborts with
    "[NewSystem] internal error" (measured with v3.0.0-111) and its API runs at 1e-3 s."""
    system, package = linkage_package
    root = ElementTree.fromstring(zipfile.ZipFile(package).read(ssp.SSD_NAME))
    top = root.find(ssp.tag("ssd", "System"))
    master = top.find(f"./{ssp.tag('ssd', 'Annotations')}/{ssp.tag('ssc', 'Annotation')}"
                      f"[@type='org.openmodelica']//{ssp.tag('oms', 'FixedStepMaster')}")
    assert float(master.get("stepSize")) == system.step_size


def test_a_package_with_omsimulator_s_step_alone_reads_it(tmp_path, two_mass):
    ssd = _with_oms_step(textwrap.dedent(_HAND_SSD.format(u1_type="Real", annotations="")),
                         "2e-4")
    package = _package(tmp_path, ssd, [("resources/TwoMass.fmu", two_mass)], ssv=_SSV)
    xmlschema.XMLSchema(str(SCHEMA)).validate(zipfile.ZipFile(package).read(ssp.SSD_NAME).decode())
    assert ssp.load_package(package).step_size == 2e-4


def test_step_annotations_that_disagree_are_refused(tmp_path, two_mass):
    ssd = _with_oms_step(textwrap.dedent(_HAND_SSD.format(u1_type="Real", annotations=_OSP_STEP)),
                         "1e-3")
    package = _package(tmp_path, ssd, [("resources/TwoMass.fmu", two_mass)], ssv=_SSV)
    with pytest.raises(SystemFileError, match=r"its step sizes differ: osp:FixedStepAlgorithm "
                                              r"baseStepSize = 0.0001 s, oms:FixedStepMaster "
                                              r"stepSize = 0.001 s"):
        ssp.load_package(package)


def test_export_ssp_of_a_loaded_package_round_trips(tmp_path, two_mass):
    loaded = ssp.load_package(_hand(tmp_path, two_mass))
    again = ssp.load_package(export(loaded, tmp_path / "again.ssp").path)
    assert again.blocks["mass"]["parameters"] == loaded.blocks["mass"]["parameters"]
    a = simulate(loaded.build(), 1e-4, 0.2)
    b = simulate(again.build(), 1e-4, 0.2)
    assert np.max(np.abs(a["mass.x1"] - b["mass.x1"])) <= 1e-12


@pytest.mark.parametrize("change, message", [
    (lambda ssd: ssd.replace("</ssd:System>\n", "", 1), r"SystemStructure.ssd is not well-formed XML"),
    (lambda ssd: ssd.replace('name="twin" source="resources/TwoMass.fmu"',
                             'name="twin" source="resources/Gone.fmu"'),
     r"ssd:Component 'twin': the resource 'resources/Gone.fmu' is missing; the package's "
     r"resources: resources/TwoMass.fmu"),
    (lambda ssd: ssd.replace('name="x1" kind="output"><ssc:Real/>',
                             'name="x1" kind="output"><ssc:Integer/>', 1),
     r"ssd:Component 'mass': connector 'x1' is declared ssc:Integer, but the FMU's variable is Real"),
    (lambda ssd: re.sub(r"<ssd:Annotations>.*</ssd:Annotations>", "", ssd, flags=re.S),
     r"it gives no step size: add <osp:FixedStepAlgorithm"),
    (lambda ssd: ssd.replace('source="resources/TwoMass.fmu">', 'source="resources/TwoMass.fmu" '
                             'implementation="ModelExchange">', 1),
     r"implementation 'ModelExchange' is not supported"),
    (lambda ssd: ssd.replace('<ssc:LinearTransformation factor="-40.0" offset="0.5"/>',
                             '<ssc:BooleanMappingTransformation/>'),
     r"ssc:BooleanMappingTransformation is not supported; only ssc:LinearTransformation"),
    (lambda ssd: ssd.replace('startElement="mass"', 'startElement="nobody"'),
     r"no component 'nobody'; components: mass, twin"),
    (lambda ssd: ssd.replace('startElement="mass" ', ''),
     r"a connection to the system's own connectors is not supported"),
    (lambda ssd: ssd.replace('<ssd:Component name="twin"',
                             '<ssd:System name="sub"/><ssd:Component name="twin"'),
     r"a nested ssd:System \(subsystem\), 'sub', is not supported"),
    (lambda ssd: ssd.replace('name="x1" kind="output"><ssc:Real/>',
                             'name="x9" kind="output"><ssc:Real/>', 1),
     r"connector 'x9' is not a variable of its FMU TwoMass"),
    (lambda ssd: ssd.replace('stopTime="0.5"', 'stopTime="soon"'),
     r"DefaultExperiment stopTime = 'soon'; give a number of seconds"),
    (lambda ssd: ssd.replace('stopTime="0.5"', 'stopTime="1e308"'),
     r"stop_time = 1e\+308 s is too many steps of 0.0001 s"),
    (lambda ssd: ssd.replace('baseStepSize="1e-4"', 'baseStepSize="1e-300"'),
     r"stop_time = 0.5 s is too many steps of 1e-300 s"),
])
def test_a_bad_package_is_refused_naming_the_element(tmp_path, two_mass, change, message,
                                                      monkeypatch):
    """... and leaves no extracted FMU behind (once a refused step size did)."""
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    ssd = _HAND_SSD.format(u1_type="Real", annotations=_OSP_STEP)
    package = _package(tmp_path, change(textwrap.dedent(ssd)), [("resources/TwoMass.fmu", two_mass)],
                       ssv=_SSV)
    with pytest.raises(SystemFileError, match=message) as e:
        ssp.load_package(package)
    assert str(package) in str(e.value)
    assert list(temp.iterdir()) == []


@pytest.mark.parametrize("value, message", [
    ('<ssv:Boolean value="yes"/>', r"parameter 'm1' = 'yes' is not a valid Boolean \(true, false, "
                                   r"1 or 0\)"),
    ('<ssv:Boolean value="true"/>', r"'m1' = True; its type is Real, give a number"),
    ('"acc_noise_seed"><ssv:Integer value="4294967312"/>',
     r"'acc_noise_seed' = 4294967312; its type is Integer, give a whole number from "
     r"-2147483648 to 2147483647"),
])
def test_a_parameter_value_of_the_wrong_type_is_refused(tmp_path, two_mass, value, message):
    """An SSV value is read by its own type and must fit the FMU variable's: "yes" is no
    XML boolean (it was read as false), a Boolean is no mass (it ran as 1 kg), and an
    Integer beyond 32 bits is not wrapped (4294967312 ran as 16)."""
    old = '"m1"><ssv:Real value="1.5"/>' if value.startswith('"') else '<ssv:Real value="1.5"/>'
    package = _package(tmp_path, _HAND_SSD.format(u1_type="Real", annotations=_OSP_STEP),
                       [("resources/TwoMass.fmu", two_mass)], ssv=_SSV.replace(old, value))
    with pytest.raises(SystemFileError, match=message) as e:
        ssp.load_package(package).build()
    assert str(package) in str(e.value)


def test_an_ssp_member_with_damaged_bytes_is_refused_by_name(tmp_path, two_mass):
    package = _hand(tmp_path, two_mass)
    with zipfile.ZipFile(package) as z:
        offset = z.getinfo(ssp.SSD_NAME).header_offset + 30 + len(ssp.SSD_NAME)
    data = bytearray(package.read_bytes())
    data[offset + 40:offset + 80] = b"\xff" * 40  # inside the deflated SSD
    package.write_bytes(bytes(data))
    with pytest.raises(SystemFileError, match=r"hand.ssp: (member SystemStructure.ssd is "
                                              r"damaged|SystemStructure.ssd is not)"):
        ssp.load_package(package)


def _renamed(tmp_path, two_mass, name):
    """The hand-written package with its component 'twin' named ``name`` (None: no name)."""
    ssd = textwrap.dedent(_HAND_SSD.format(u1_type="Real", annotations=_OSP_STEP))
    ssd = ssd.replace('name="twin" source=', "source=" if name is None else
                      f'name="{name}" source=').replace('"twin"', f'"{name}"')
    return _package(tmp_path, ssd, [("resources/TwoMass.fmu", two_mass)], ssv=_SSV)


@pytest.mark.parametrize("name", ["../../../evil_{n}", "{tmp}/evil_{n}", "a/b_{n}", "..", "",
                                  "c:evil_{n}", "mass", None])
def test_a_component_name_that_is_no_folder_name_is_refused_before_any_write(
        tmp_path, two_mass, name):
    """Not '..', a separator, an absolute path, a drive, empty, missing or twice ('mass'):
    refused naming the package, and nothing written outside a fresh temporary folder."""
    n = tmp_path.name
    if name is not None:
        name = name.format(tmp=tmp_path, n=n)
    package = _renamed(tmp_path, two_mass, name)
    with pytest.raises(SystemFileError, match=r"ssd:Component") as e:
        ssp.load_package(package)
    assert str(package) in str(e.value)
    for where in (Path("/") / f"evil_{n}", tmp_path / f"evil_{n}", Path("/tmp") / f"evil_{n}"):
        assert not where.exists(), where


def test_archive_members_outside_the_archive_or_too_large_are_refused_by_name(
        tmp_path, two_mass, monkeypatch):
    """The member check runs on opening, before any member is read: a '..' member, and a
    member or an SSD over the limits (lowered here; the real ones are in cosim.fmi.archive)."""
    from cosim.fmi import archive
    ssd = _HAND_SSD.format(u1_type="Real", annotations=_OSP_STEP)
    sneaky = _package(tmp_path, ssd, [("resources/TwoMass.fmu", two_mass),
                                      ("resources/../../up.txt", two_mass)], name="sneaky.ssp")
    with pytest.raises(archive.ArchiveError,
                       match=r"sneaky.ssp: member '[./a-z]*up.txt' is not a path inside"):
        ssp.load_package(sneaky)
    package = _hand(tmp_path, two_mass)
    monkeypatch.setattr(archive, "MEMBER_LIMIT", two_mass.stat().st_size - 1)
    with pytest.raises(archive.ArchiveError, match=r"hand.ssp: member resources/TwoMass.fmu "
                                                   r"declares \d+ bytes, more than"):
        ssp.load_package(package)
    monkeypatch.setattr(archive, "MEMBER_LIMIT", 2**30)
    monkeypatch.setattr(archive, "TEXT_LIMIT", 100)
    with pytest.raises(SystemFileError, match=r"SystemStructure.ssd declares .*; a member read "
                                              r"into memory may have at most"):
        ssp.load_package(package)


def test_an_fmu_with_a_member_outside_it_is_refused_before_fmpy_extracts_it(
        tmp_path, two_mass):
    from cosim.fmi.base import FmuError, read_fmu
    bad = tmp_path / "Bad.fmu"
    with zipfile.ZipFile(two_mass) as source, zipfile.ZipFile(bad, "w") as z:
        for info in source.infolist():
            z.writestr(info, source.read(info))
        z.writestr("/abs_evil.txt", "x")
    with pytest.raises(FmuError, match=r"Bad.fmu: member '/abs_evil.txt' is not a path inside"):
        read_fmu(bad)


def test_a_connector_type_mismatch_between_components_is_refused(tmp_path, two_mass):
    """A connection from a Real output to a connector declared Integer: the declaration is
    checked against the FMU first, so it is named there."""
    with pytest.raises(SystemFileError, match=r"connector 'u1' is declared ssc:Integer"):
        ssp.load_package(_hand(tmp_path, two_mass, u1_type="Integer"))


def test_the_command_line_names_a_bad_package_without_a_traceback(tmp_path, two_mass):
    ssd = _HAND_SSD.format(u1_type="Real", annotations="")
    package = _package(tmp_path, ssd, [("resources/TwoMass.fmu", two_mass)], ssv=_SSV)
    for command in (["run", str(package)], ["export-ssp", str(package), "-o", "x.ssp"]):
        out = subprocess.run([sys.executable, "-m", "cosim.cli", *command], capture_output=True,
                             text=True, cwd=tmp_path)
        assert out.returncode == 2 and "Traceback" not in out.stderr
        assert f"{package}: it gives no step size" in out.stderr
    assert not (tmp_path / "x.ssp").exists()


def test_not_a_package_is_refused(tmp_path):
    text = tmp_path / "plain.ssp"
    text.write_text("not a zip")
    with pytest.raises(SystemFileError, match=r"plain.ssp: it is not a zip file"):
        ssp.load_package(text)
    empty = _package(tmp_path, "", name="empty.ssp")
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("other.txt", "")
    with pytest.raises(SystemFileError, match=r"it has no SystemStructure.ssd at its root; it "
                                              r"holds: other.txt"):
        ssp.load_package(empty)


def test_export_refuses_a_block_type_with_no_fmu_form(tmp_path):
    system = systems.load_system_file(EXAMPLES / "linkage_closed_loop.toml")
    system.blocks["rotation"]["type"] = "custom"
    with pytest.raises(SystemFileError, match=r"blocks.rotation: a 'custom' block has no FMU "
                                              r"form.*blocks that can: fmu, state_space"):
        export(system, tmp_path / "x.ssp")
    assert not (tmp_path / "x.ssp").exists()


def test_export_refuses_to_overwrite_its_input(tmp_path, two_mass):
    package = _hand(tmp_path, two_mass)
    before = package.read_bytes()
    with pytest.raises(ValueError, match=r"-o"):
        export(ssp.load_package(package), package)
    assert package.read_bytes() == before


def test_replay_takes_a_block_from_a_package(linkage_package, tmp_path):
    """The controller recorded in a run of the system file, replayed from the package,
    where it is the exported FMU."""
    system, package = linkage_package
    trace = tmp_path / "run.mcap"
    run = [sys.executable, "-m", "cosim.cli"]
    out = subprocess.run([*run, "run", str(system.path), "--stop-time", "0.2", "--trace",
                          str(trace)], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    out = subprocess.run([*run, "replay", str(trace), "--block", f"controller={package}",
                          "--json"], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["passed"] and {f["name"] for f in report["fields"]} == {
        "controller.u1", "controller.u2"}


# ---- units on connections -----------------------------------------------------------------

_SENSOR_SSD = """
    <?xml version="1.0" encoding="UTF-8"?>
    <ssd:SystemStructureDescription name="units" version="1.0"
        xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
        xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
        xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">
      <ssd:System name="imu">
        <ssd:Elements>
          <ssd:Component name="imu" source="resources/Imu.fmu"/>
          <ssd:Component name="rotation" source="resources/Rotation.fmu"/>
        </ssd:Elements>
        <ssd:Connections>
          <ssd:Connection startElement="imu" startConnector="an" endElement="rotation" endConnector="acc_n"/>
          <ssd:Connection startElement="imu" startConnector="at" endElement="rotation" endConnector="acc_t"/>
          <ssd:Connection startElement="imu" startConnector="q1" endElement="rotation" endConnector="theta1"/>
          <ssd:Connection startElement="imu" startConnector="q2" endElement="rotation" endConnector="theta2"/>
        </ssd:Connections>
      </ssd:System>
      <ssd:Units>
        <ssc:Unit name="gn"><ssc:BaseUnit m="1" s="-2" factor="9.80665"/></ssc:Unit>
      </ssd:Units>
      <ssd:DefaultExperiment startTime="0" stopTime="0.01">
        <ssd:Annotations>
          <ssc:Annotation type="com.opensimulationplatform">
            <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="1e-4"/></osp:Algorithm>
          </ssc:Annotation>
        </ssd:Annotations>
      </ssd:DefaultExperiment>
    </ssd:SystemStructureDescription>
"""


def _sensor_package(tmp_path, angle_unit="deg"):
    """A vendor IMU in g and degrees (a signal FMU) feeding the Rotation FMU (m/s2, rad)."""
    signals = {"an": {"kind": "sines", "amplitudes": [1.5], "frequencies": [20.0], "unit": "gn"},
               "at": {"kind": "constant", "value": -0.25, "unit": "gn"},
               "q1": {"kind": "chirp", "amplitude": 90.0, "f0": 1.0, "f1": 30.0, "duration": 0.01,
                      "unit": angle_unit},
               "q2": {"kind": "constant", "value": -30.0, "unit": angle_unit}}
    signal_fmu(SignalBlock("imu", signals), tmp_path / "Imu.fmu", H, 0.01)
    rotation_fmu(tmp_path / "Rotation.fmu", H, 0.01)
    ssd = textwrap.dedent(_SENSOR_SSD)
    return _package(tmp_path, ssd, [("resources/Imu.fmu", tmp_path / "Imu.fmu"),
                                    ("resources/Rotation.fmu", tmp_path / "Rotation.fmu")])


def test_connectors_of_one_dimension_are_converted_between_their_units(tmp_path):
    package = _sensor_package(tmp_path)
    loaded = ssp.load_package(package)
    result = simulate(loaded.build(), H, 0.01)
    g, deg = 9.80665, np.pi / 180  # gn from the SSD's ssd:Units, deg read by cosim.fmi.units
    u = np.array([result[f"imu.{p}"] for p in ("an", "at", "q1", "q2")])
    expected = np.empty((2, u.shape[1]))
    rotation.rotate(np.array([u[0] * g, u[1] * g, u[2] * deg, u[3] * deg]), expected)
    for i, out in enumerate(rotation.OUTPUTS):
        # Jacobi (the package gives no coupling): the rotation's output at t_k is of the
        # inputs of step k - 1; at k = 0, of the initial values propagated to it
        got = result[f"rotation.{out}"]
        assert np.allclose(got[0], expected[i, 0], rtol=1e-14, atol=1e-13)
        assert np.allclose(got[1:], expected[i, :-1], rtol=1e-14, atol=1e-13)
    assert np.ptp(expected[0]) > 1.0  # the conversions are exercised, not multiplied by 1


def test_connectors_of_other_dimensions_are_refused(tmp_path):
    with pytest.raises(SystemFileError, match=r"imu.q1 -> rotation.theta1: the units 'm' and "
                                              r"'rad' are of other dimensions"):
        ssp.load_package(_sensor_package(tmp_path, angle_unit="m"))


def test_export_keeps_a_system_files_unconverted_copy_and_says_so(tmp_path):
    """A system file copies values as they are, whatever the units: the package keeps that
    with an identity LinearTransformation, so its run equals the system file's."""
    (tmp_path / "labelled.toml").write_text(textwrap.dedent("""
        step_size = 1e-4
        stop_time = 0.05
        connections = ["imu.an -> rotation.acc_n", "imu.at -> rotation.acc_t",
                       "imu.q1 -> rotation.theta1", "imu.q2 -> rotation.theta2"]
        [blocks.rotation]
        type = "rotation"
        [blocks.imu]
        type = "signal"
        an = { kind = "sines", amplitudes = [3.0], frequencies = [20.0], unit = "m/s2" }
        at = { kind = "constant", value = 1.0, unit = "m/s2" }
        q1 = { kind = "sines", amplitudes = [0.5], frequencies = [7.0], unit = "deg" }
        q2 = { kind = "constant", value = 0.2 }
        """))
    system = systems.load_system_file(tmp_path / "labelled.toml")
    package = export(system, tmp_path / "labelled.ssp")
    said = [w for w in package.warnings if "the units differ" in w]
    assert len(said) == 1 and "imu.q1 [deg] -> rotation.theta1 [rad]" in said[0]
    a = simulate(ssp.load_package(package.path).build(), H, system.stop_time)
    b = simulate(system.build(), H, system.stop_time)
    for out in rotation.OUTPUTS:
        assert np.array_equal(a[f"rotation.{out}"], b[f"rotation.{out}"])


@pytest.mark.parametrize("name, exponents, factor", [
    ("m/s2", {"m": 1, "s": -2}, 1.0), ("N.m/(rad.s)", {"kg": 1, "m": 2, "s": -3, "rad": -1}, 1.0),
    ("mm", {"m": 1}, 1e-3), ("deg", {"rad": 1}, np.pi / 180), ("kN.m", {"kg": 1, "m": 2, "s": -2}, 1e3),
    ("gn", {"m": 1, "s": -2}, 9.80665), ("1", {}, 1.0)])
def test_unit_names_read_as_si_exponents_and_factors(name, exponents, factor):
    from cosim.fmi import units
    unit = units.parse(name)
    assert unit.exponents == tuple(exponents.get(b, 0) for b in units.BASE)
    assert unit.factor == pytest.approx(factor, rel=1e-15)
    assert units.parse("furlong/fortnight") is None
