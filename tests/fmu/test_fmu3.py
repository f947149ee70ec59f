"""FMI 3.0 Co-Simulation in the master (cosim.fmi.fmi3), on the bundled plants' FMI 3.0 builds.

TwoMass3.fmu and TwoBarLinkage3.fmu are built by `pip install .` from the same
model.c as TwoMass.fmu and TwoBarLinkage.fmu, on the FMI 3.0 glue
(fmu/glue/fmi3_glue.c) instead of the FMI 2.0 one; both glues step through the
same instance.c and rk4.c, so the two builds give the same bits.  Faults3
(tests/data/fmi3/) is a one-integrator test FMU on the same glue whose step can fail,
ask to terminate or return early, which the bundled plants never do; it is built
here with the system C compiler.
"""
import re
import shutil
import sys
import zipfile
from pathlib import Path

import fmpy
import fmpy.validation
import numpy as np
import pytest

from cosim.fmi import fmus
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock, StateSpaceBlock
from cosim.master.diagram import Diagram
from cosim.fmi.base import FmuError, read_fmu
from cosim.fmi.errors import FmuTerminated
from cosim.fmi.fmi3 import Fmu3Block, Instance3
from cosim.files.examples import EXAMPLES
from cosim.master.simulator import SimulationStopped, simulate
from cosim.files.system import load_system_file
from support.faults3 import build
from support.loops import AC, BC, CC, closed_loop_numpy

OUTPUTS = ("x1", "x2", "acc1", "acc2")
H = 1e-4
#: Relative to each signal's peak, for fmpy's master against ours: fmpy steps by
#: differences of communication points, (k+1) h - k h, which differ from h in the
#: last bits (measured <= 8.4e-15 on TwoMass3).
AGREEMENT = 1e-13
# fault_kind values of Faults3.c
FAULT_ERROR, FAULT_TERMINATE, FAULT_EARLY_RETURN = 1, 2, 3
#: Each plant's FMI 2.0 file, a parameter off its start value, and its outputs.
PLANTS = {"TwoMass": ({"m2": 3.0}, OUTPUTS),
          "TwoBarLinkage": ({"Kd2": 5.0, "acc_noise_std": 0.01, "acc_noise_seed": 7},
                            ("theta1", "theta2", "acc_n", "acc_t", "X", "Y"))}


@pytest.fixture(scope="module")
def two_mass3():
    return fmus.path("TwoMass3")


@pytest.fixture(scope="module")
def faults3(tmp_path_factory):
    """Faults3.fmu, built with the system C compiler (tests/support/faults3.py)."""
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None or not sys.platform.startswith("linux"):
        pytest.skip("building the FMI 3.0 test FMU needs a C compiler (cc or gcc) on Linux")
    try:
        return build(tmp_path_factory.mktemp("fmi3"), compiler)
    except RuntimeError as e:
        pytest.fail(str(e))


def excitation():
    return SignalBlock("src", {"u1": {"kind": "white", "std": 1.0, "seed": 1, "hold": 50},
                               "u2": {"kind": "sines", "amplitudes": [2.0], "frequencies": [3.0]}})


def open_loop(plant, stop_time=1.0, h=H):
    wires = [("src.u1", "plant.u1"), ("src.u2", "plant.u2")]
    return simulate(Diagram([plant, excitation()], wires), h, stop_time)


def relative_error(got, expected):
    scale = np.max(np.abs(expected))
    assert scale > 0
    return np.max(np.abs(got - expected)) / scale


def plant_run(block_type, model, h):
    """The open loop of ``model``'s FMI 2.0 or 3.0 build, a parameter off its start value."""
    parameters, _ = PLANTS[model]
    name = model + ("3" if block_type is Fmu3Block else "")
    return open_loop(block_type("plant", fmus.path(name), start_values=parameters), h=h)


@pytest.mark.parametrize("model", PLANTS)
@pytest.mark.parametrize("h", [1e-4, 1e-3])  # one internal RK4 step per step, and ten
def test_the_fmi3_build_equals_the_fmi2_build_bit_for_bit(model, h):
    fmi3 = plant_run(Fmu3Block, model, h)
    fmi2 = plant_run(FmuBlock, model, h)
    assert fmi3.columns == fmi2.columns
    np.testing.assert_array_equal(fmi3.time, fmi2.time)
    for port in PLANTS[model][1]:
        column = fmi3[f"plant.{port}"]
        assert np.ptp(column) > 0, port  # the excitation moved it
        np.testing.assert_array_equal(column, fmi2[f"plant.{port}"], err_msg=port)


@pytest.mark.parametrize("model", PLANTS)
def test_fmpy_runs_both_builds_to_the_same_bits(model):
    t = np.arange(0.0, 0.5, 0.01)
    u = np.zeros(len(t), dtype=[("time", float), ("u1", float), ("u2", float)])
    u["time"], u["u1"], u["u2"] = t, np.sin(7.0 * t), 0.3 * np.cos(3.0 * t)
    parameters, outputs = PLANTS[model]
    runs = [fmpy.simulate_fmu(str(fmus.path(name)), stop_time=0.5, step_size=H,
                              output_interval=H, input=u, start_values=parameters,
                              output=list(outputs), fmi_type="CoSimulation")
            for name in (model, model + "3")]
    np.testing.assert_array_equal(runs[1]["time"], runs[0]["time"])
    for port in outputs:
        assert np.ptp(runs[1][port]) > 0, port
        np.testing.assert_array_equal(runs[1][port], runs[0][port], err_msg=port)


@pytest.mark.parametrize("model", PLANTS)
def test_the_fmi3_model_description_is_valid_and_says_what_the_fmi2_one_says(model):
    fmi2, fmi3 = (str(fmus.path(name)) for name in (model, model + "3"))
    assert fmpy.validation.validate_fmu(fmi3) == []
    md2, md3 = fmpy.read_model_description(fmi2), fmpy.read_model_description(fmi3)
    assert md3.fmiVersion == "3.0" and md3.modelExchange is None
    assert md3.coSimulation.modelIdentifier == model + "3"
    facts = lambda v: (v.name, v.valueReference, v.causality, v.unit, v.start, v.min, v.max,
                       v.description)
    # the same variable table, plus FMI 3.0's independent variable after it
    assert [facts(v) for v in md3.modelVariables[:-1]] == [facts(v) for v in md2.modelVariables]
    time = md3.modelVariables[-1]
    assert (time.name, time.causality, time.valueReference) == ("time", "independent",
                                                                len(md2.modelVariables))
    assert [u.variable.name for u in md3.outputs] == [u.variable.name for u in md2.outputs]


def test_fmi3_two_mass_in_closed_loop_matches_numpy(two_mass3, two_mass):
    """test_master's closed loop (ZOH plant model, strictly proper controller) on TwoMass3."""
    blocks = [Fmu3Block("plant", two_mass3),
              StateSpaceBlock("controller", AC, BC, CC, np.zeros((2, 5)), H,
                              inputs=["x1", "x2", "acc1", "acc2", "r"], outputs=["u1", "u2"]),
              SignalBlock("reference", {"r": {"kind": "sines", "amplitudes": [1.0],
                                              "frequencies": [1.0]}})]
    wires = [(f"plant.{p}", f"controller.{p}") for p in OUTPUTS]
    wires += [("reference.r", "controller.r"), ("controller.u1", "plant.u1"),
              ("controller.u2", "plant.u2")]
    result = simulate(Diagram(blocks, wires), H, 1.0)
    expected, spectral_radius = closed_loop_numpy(two_mass, result["reference.r"])
    assert spectral_radius < 1.0
    for i, port in enumerate(OUTPUTS):
        # RK4 against the exact ZOH discretization: test_master's bound for TwoMass
        assert relative_error(result[f"plant.{port}"], expected[:, i]) <= 1e-9, port


def test_fmpy_validates_it_and_its_own_master_agrees_with_ours(two_mass3):
    assert fmpy.validation.validate_fmu(str(two_mass3)) == []
    u = np.array([(0.0, 1.0, 0.5)], dtype=[("time", float), ("u1", float), ("u2", float)])
    theirs = fmpy.simulate_fmu(str(two_mass3), stop_time=0.5, output_interval=H, input=u,
                               output=list(OUTPUTS))
    constant = SignalBlock("src", {"u1": {"kind": "constant", "value": 1.0},
                                   "u2": {"kind": "constant", "value": 0.5}})
    ours = simulate(Diagram([Fmu3Block("plant", two_mass3), constant],
                            [("src.u1", "plant.u1"), ("src.u2", "plant.u2")]), H, 0.5)
    np.testing.assert_allclose(theirs["time"], ours.time, rtol=0, atol=1e-12)
    # fmpy steps by differences of communication points, (k+1) h - k h, which
    # differ from h in the last bits; hence agreement to rounding, not equality.
    for port in OUTPUTS:
        assert relative_error(ours[f"plant.{port}"], theirs[port]) <= AGREEMENT, port


def test_ports_units_and_the_mapping_in_both_directions(two_mass3):
    baseline = open_loop(Fmu3Block("plant", two_mass3))
    # port = scale * variable + offset: port u1 at scale 0.5 hands the FMU twice the
    # port's value, so halving the excitation gives the baseline (exactly: powers of two).
    plant = Fmu3Block("plant", two_mass3, outputs=["pos", "x2"],
                      mapping={"u1": ("u1", 0.5, 0.0), "pos": ("x1", 1000.0, -5.0, "mm")})
    # a scaled port without a unit in the mapping has none ('' is left out)
    assert plant.inputs == ["u1", "u2"] and plant.units == {"u2": "N", "pos": "mm", "x2": "m"}
    halved = SignalBlock("src", {"u1": {"kind": "white", "std": 0.5, "seed": 1, "hold": 50},
                                 "u2": {"kind": "sines", "amplitudes": [2.0], "frequencies": [3.0]}})
    result = simulate(Diagram([plant, halved], [("src.u1", "plant.u1"), ("src.u2", "plant.u2")]),
                      H, 1.0)
    np.testing.assert_array_equal(result["plant.x2"], baseline["plant.x2"])
    np.testing.assert_allclose(result["plant.pos"], 1000.0 * baseline["plant.x1"] - 5.0,
                               rtol=1e-15, atol=1e-12)


@pytest.fixture
def extracted(monkeypatch):
    """The folders fmpy unzips FMUs into during a test, to check none is left behind."""
    folders, extract = [], fmpy.extract

    def recording(*args, **kwargs):
        folders.append(Path(extract(*args, **kwargs)))
        return folders[-1]
    monkeypatch.setattr(fmpy, "extract", recording)
    return folders


@pytest.mark.parametrize("kwargs, message", [
    ({"outputs": ["x3"]}, r"plant: TwoMass3 has no variable 'x3'. Did you mean x2, x1\?"),
    ({"inputs": ["m1"]}, r"'m1' has causality 'parameter', so it cannot be an input port. "
                         r"Inputs of TwoMass3: u1, u2\."),
    ({"outputs": ["x1", "u1"]}, r"'u1' has causality 'input', so it cannot be an output port"),
    ({"mapping": {"zz": ("x1", 1.0, 0.0)}}, r"the mapping names zz, which are not ports"),
    ({"mapping": {"x1": ("x1", 0.0, 0.0)}}, r"a mapping scale is zero"),
])
def test_bad_ports_are_refused_with_the_valid_names(two_mass3, extracted, kwargs, message):
    with pytest.raises(FmuError, match=message):
        Fmu3Block("plant", two_mass3, **kwargs)
    assert len(extracted) == 1 and not extracted[0].exists()  # the refused block cleaned up


def test_fmi_versions_are_checked_both_ways(two_mass3, two_mass):
    with pytest.raises(FmuError, match=r"is an FMI 3.0 FMU; this function takes FMI 2.0\."):
        read_fmu(two_mass3)  # the FMI 2.0 callers keep their contract
    with pytest.raises(FmuError, match=r"is an FMI 2.0 FMU; this function takes FMI 3.0\."):
        Instance3(two_mass)
    assert read_fmu(two_mass3, versions=("2.0", "3.0")).fmiVersion == "3.0"


def repacked(source, target, rename=lambda name: name, edit=lambda xml: xml):
    """A copy of an FMU with its members renamed and its modelDescription.xml edited."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(rename(item.filename), data)
    return target


def test_a_binary_in_the_fmi2_folder_or_a_wrong_token_is_refused(tmp_path, two_mass3, extracted):
    fmi2_layout = repacked(two_mass3, tmp_path / "Linux64.fmu",
                           rename=lambda n: n.replace(fmpy.platform_tuple, "linux64"))
    with pytest.raises(FmuError, match=rf"cannot load its {fmpy.platform_tuple} binary.*must "
                                       rf"contain binaries/{fmpy.platform_tuple}/TwoMass3"):
        Fmu3Block("plant", fmi2_layout)
    token = repacked(two_mass3, tmp_path / "Token.fmu", edit=lambda xml: re.sub(
        r'instantiationToken="\{.', 'instantiationToken="{x', xml))
    with pytest.raises(FmuError, match=r"(?s)fmi3InstantiateCoSimulation of .*Token.fmu failed.*"
                                       r"\[Error\] fmi3InstantiateCoSimulation: the GUID \(FMI 3.0: "
                                       r"instantiationToken\) '\{x"):
        Fmu3Block("plant", token)
    assert len(extracted) == 2 and not any(folder.exists() for folder in extracted)


def test_a_bad_parameter_is_refused_with_the_fmus_reason(two_mass3, faults3):
    # out of its range in the variable table: refused when it is set
    plant = Fmu3Block("plant", two_mass3, start_values={"m2": 0.0})
    with pytest.raises(SimulationStopped, match=r"(?s)plant: setting 'm2' = 0.0: fmi3SetFloat64 "
                                                r"failed.*\[Error\] fmi3SetFloat64: parameter 'm2' "
                                                r"= 0 kg is out of range; the model description "
                                                r"says m2 > 0 kg\."):
        open_loop(plant)
    # in range, but refused with another parameter by the model: fails initialization
    plant = Fmu3Block("plant", faults3, start_values={"fault_kind": FAULT_ERROR})
    with pytest.raises(SimulationStopped, match=r"(?s)plant: initialization.*fmi3ExitInitialization"
                                                r"Mode.*\[Error\] fault_kind 1 needs a fault_time "
                                                r"> 0 s, got 0 s"):
        open_loop(plant)
    with pytest.raises(FmuError, match=r"plant: TwoMass3 has no variable 'mass2'"):
        Fmu3Block("plant", two_mass3, start_values={"mass2": 1.0})  # refused when made


@pytest.mark.parametrize("kind, message, last", [
    (FAULT_ERROR, r"(?s)plant: fmi3DoStep returned fmi3Error at t = 0.05 s. The run stopped there.*"
                  r"\[Error\] Injected fault: fmi3DoStep fails in the step past fault_time", 0.0499),
    # the FMU's own end after a full step: clean, and the row at that step's end is kept
    (FAULT_TERMINATE, r"plant: the FMU ended the simulation \(fmi3DoStep's terminateSimulation\) "
                      r"in the step from t = 0.05 s to 0.0501 s; the run ends with the row at "
                      r"that step's end", 0.0501),
    (FAULT_EARLY_RETURN, r"plant: fmi3DoStep returned early \(earlyReturn\) at lastSuccessfulTime "
                         r"= 0.05005 s, short of the step from t = 0.05 s to 0.0501 s", 0.0499),
])
def test_a_step_that_fails_or_stops_short_ends_the_run(faults3, kind, message, last):
    # fault_time mid-step, so the step it falls in (k = 500) does not depend on rounding
    plant = Fmu3Block("plant", faults3, start_values={"fault_kind": kind, "fault_time": 0.05005})
    with pytest.raises(SimulationStopped, match=message) as stopped:
        open_loop(plant)
    assert isinstance(stopped.value.__cause__, FmuError)
    assert isinstance(stopped.value.__cause__, FmuTerminated) == (kind == FAULT_TERMINATE)
    assert stopped.value.result.time[-1] == pytest.approx(last)  # the complete steps are kept


def run_system(path, plant_table):
    """The bundled two-mass open-loop example, 0.5 s, with its [blocks.plant] table replaced."""
    text = (EXAMPLES / "two_mass_open_loop.toml").read_text()
    path.write_text(re.sub(r"\[blocks\.plant\].*?(?=\n\[)", plant_table.strip(), text, flags=re.S)
                    .replace("stop_time = 5.0", "stop_time = 0.5"))
    system = load_system_file(path)
    diagram = system.build()
    return type(diagram.blocks["plant"]), simulate(diagram, system.step_size, system.stop_time)


def test_a_system_file_takes_an_fmi3_plant_by_its_file_name(tmp_path):
    # a parameter off its start value, so both FMUs must have received it to agree
    table = '[blocks.plant]\nfile = "{}"\nparameters = {{ m2 = 3.0 }}\n'
    kind2, fmi2 = run_system(tmp_path / "fmi2.toml", table.format("TwoMass.fmu"))
    kind3, fmi3 = run_system(tmp_path / "fmi3.toml", table.format("TwoMass3.fmu"))
    assert (kind2, kind3) == (FmuBlock, Fmu3Block)
    assert fmi3.columns == fmi2.columns
    for port in OUTPUTS:
        column = f"plant.{port}"
        np.testing.assert_array_equal(fmi3[column], fmi2[column], err_msg=port)


def test_a_system_file_maps_and_parametrizes_an_fmi3_plant(tmp_path, faults3):
    shutil.copy(faults3, tmp_path / "Faults3.fmu")
    _, plain = run_system(tmp_path / "plain.toml", '[blocks.plant]\nfile = "TwoMass3.fmu"\n')
    _, mapped = run_system(tmp_path / "mapped.toml", '''[blocks.plant]
file = "TwoMass3.fmu"
outputs = ["pos1", "x2"]
[blocks.plant.mapping]
pos1 = { variable = "x1", scale = 1000.0, unit = "mm" }
''')
    assert sorted(mapped.columns) == ["excitation.u1", "excitation.u2", "plant.pos1", "plant.x2"]
    np.testing.assert_allclose(mapped["plant.pos1"], 1000.0 * plain["plant.x1"], rtol=1e-15)
    with pytest.raises(SimulationStopped, match=r"plant: fmi3DoStep returned fmi3Error at t = 0.1 s"):
        run_system(tmp_path / "fault.toml", '[blocks.plant]\nfile = "Faults3.fmu"\n'
                                            'parameters = { fault_kind = 1, fault_time = 0.10005 }\n')
