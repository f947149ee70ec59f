"""The controller as a clocked FMI 3.0 FMU (``cosim export-controller --fmi-version 3
--clocked``): it samples at the ticks of a periodic input clock, in Event Mode.

The truths: the recursion in plain Python floats (``support.recursions``) against a raw
FMI 3.0 loop written here (fmpy's calls, the Event Mode sequence of the standard), bit
for bit; the design's linear loop of the 'jacobi' sampling (``controllers.analysis``)
against the co-simulation of TwoMass.fmu in our master, to 1e-9 m; the unclocked FMU,
bit for bit, where the two must agree; and fmpy's validation."""
import shutil
import subprocess

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from controllers import analysis, lqg
from cosim.fmi import fmus
from cosim.fmi.base import FmuError
from cosim.fmi.export import export
from cosim.fmi.fmi2 import FmuBlock
from cosim.fmi.fmi3 import Fmu3Block, Instance3
from cosim.master.blocks import SignalBlock
from cosim.master.diagram import Diagram
from cosim.master.simulator import SimulationStopped, simulate
from cosim.workflows.linearize import true_model

from support.recursions import plain_order_run

H = 1e-4
COMMANDS = {"r1": {"kind": "sines", "amplitudes": [1e-3], "frequencies": [1.0]},
            "r2": {"kind": "sines", "amplitudes": [1e-3], "frequencies": [2.0]}}
WIRES = [("plant.acc1", "lqg.y_acc1"), ("plant.acc2", "lqg.y_acc2"), ("ref.r1", "lqg.r1"),
         ("ref.r2", "lqg.r2"), ("lqg.u1", "plant.u1"), ("lqg.u2", "plant.u2")]


@pytest.fixture(scope="module")
def plant():
    return true_model("TwoMass", H)


@pytest.fixture(scope="module")
def design(plant):
    return lqg.design(plant)  # delayed timing, the default


@pytest.fixture(scope="module")
def fmus_of(design, tmp_path_factory):
    folder = tmp_path_factory.mktemp("clocked")
    return {"clocked": export(design, folder / "Clocked.fmu", fmi_version=3, clocked=True),
            "unclocked": export(design, folder / "Plain.fmu", fmi_version=3)}


def test_fmpy_validation_accepts_it(fmus_of):
    assert validate_fmu(str(fmus_of["clocked"].path)) == []
    assert fmus_of["clocked"].warnings == []  # a delayed design fits the clock's sampling


def _ticked_run(path, v, names, steps_per_tick=1, step=H):
    """A raw FMI 3.0 loop: at each tick Event Mode (entered, except after initialization),
    the inputs, fmi3SetClock, fmi3UpdateDiscreteStates, Step Mode, then the outputs read
    and fmi3DoStep over ``step``; between ticks only the steps."""
    with Instance3(path) as inst:
        fmu, clock = inst.fmu, inst.input_clocks[0]["valueReference"]
        inst.initialize()
        vr_in, vr_out = [inst.vr(n) for n in names], [inst.vr("u1"), inst.vr("u2")]
        out, event_mode = np.empty((len(v), 2)), True
        for k, row in enumerate(v):
            if k % steps_per_tick == 0:
                if not event_mode:
                    fmu.enterEventMode()
                fmu.setFloat64(vr_in, list(row))
                fmu.setClock([clock], [True])
                assert fmu.updateDiscreteStates()[0] is False
                fmu.enterStepMode()
                event_mode = False
            out[k] = fmu.getFloat64(vr_out)
            with inst.errors(f"step {k}"):
                fmu.doStep(k * step, step)
    return out


def test_each_tick_is_one_sample_of_the_recursion(fmus_of, design):
    v = np.random.default_rng(3).standard_normal((300, 4)) * [1.0, 1.0, 0.01, 0.01]
    got = _ticked_run(fmus_of["clocked"].path, v, design.inputs)
    np.testing.assert_array_equal(got, plain_order_run(design, v))


def test_between_ticks_the_outputs_hold_and_the_state_waits(fmus_of, design):
    """Ticks every 4th step of H/4: each tick is one sample, whatever the steps between."""
    v = np.random.default_rng(4).standard_normal((200, 4)) * [1.0, 1.0, 0.01, 0.01]
    got = _ticked_run(fmus_of["clocked"].path, np.repeat(v, 4, axis=0), design.inputs,
                      steps_per_tick=4, step=H / 4)
    np.testing.assert_array_equal(got, np.repeat(plain_order_run(design, v), 4, axis=0))


def test_a_tick_off_the_sample_instants_is_refused(fmus_of, design):
    with Instance3(fmus_of["clocked"].path) as inst:
        fmu, clock = inst.fmu, inst.input_clocks[0]["valueReference"]
        inst.initialize()
        fmu.setClock([clock], [True])
        fmu.updateDiscreteStates()
        fmu.enterStepMode()
        fmu.doStep(0.0, H / 2)
        fmu.enterEventMode()
        fmu.setClock([clock], [True])
        with pytest.raises(FmuError, match="the sample clock ticked 0.5 sample times from "
                                           "the nearest sample instant"):
            with inst.errors("the tick"):
                fmu.updateDiscreteStates()


@pytest.mark.parametrize("misuse, words", [
    ("twice", "the sample clock ticked at sample 0, but the next sample is 1"),
    ("skipped", "passes the sample instant 0.0001"),
])
def test_each_sample_instant_ticks_once(fmus_of, misuse, words):
    """A second tick at one instant would sample twice; a step past an instant that did
    not tick would skip a sample: both are refused, not run as another controller."""
    with Instance3(fmus_of["clocked"].path) as inst:
        fmu, clock = inst.fmu, inst.input_clocks[0]["valueReference"]
        inst.initialize()
        fmu.setClock([clock], [True])
        fmu.updateDiscreteStates()
        with pytest.raises(FmuError, match=words):
            with inst.errors(misuse):
                if misuse == "twice":
                    fmu.setClock([clock], [True])
                    fmu.updateDiscreteStates()
                else:
                    fmu.enterStepMode()
                    fmu.doStep(0.0, 3 * H)


def test_a_saved_state_keeps_the_held_outputs_and_the_tick(fmus_of, design):
    """fmi3GetFMUState after four ticks, then a reset and fmi3SetFMUState: the outputs
    held at the save, and the run from there, are those of the run that went on."""
    v = np.random.default_rng(5).standard_normal((8, 4)) * [1.0, 1.0, 0.01, 0.01]
    expected = plain_order_run(design, v)
    with Instance3(fmus_of["clocked"].path) as inst:
        fmu, clock = inst.fmu, inst.input_clocks[0]["valueReference"]
        vr_in, vr_out = [inst.vr(n) for n in design.inputs], [inst.vr("u1"), inst.vr("u2")]
        inst.initialize()

        def tick(k, enter=True):
            if enter:
                fmu.enterEventMode()
            fmu.setFloat64(vr_in, list(v[k]))
            fmu.setClock([clock], [True])
            fmu.updateDiscreteStates()
            fmu.enterStepMode()
            return fmu.getFloat64(vr_out)
        for k in range(4):
            tick(k, enter=k > 0)
            fmu.doStep(k * H, H)
        saved = fmu.getFMUState()
        fmu.reset()
        inst.initialize()
        fmu.setClock([clock], [True])  # a tick pending at the reset is no tick after it
        fmu.reset()
        inst.initialize()
        fmu.enterStepMode()
        fmu.setFMUState(saved)
        np.testing.assert_array_equal(fmu.getFloat64(vr_out), expected[3])
        got = []
        for k in range(4, 8):
            got.append(tick(k))
            fmu.doStep(k * H, H)
        fmu.freeFMUState(saved)
    np.testing.assert_array_equal(np.array(got), expected[4:])


def test_a_master_without_event_mode_is_told_why(fmus_of):
    """fmpy's simulate_fmu instantiates Co-Simulation without Event Mode."""
    from fmpy import simulate_fmu
    messages = []
    with pytest.raises(Exception, match="Failed to instantiate FMU"):
        simulate_fmu(str(fmus_of["clocked"].path), stop_time=0.01, step_size=H,
                     logger=lambda *args: messages.append(args[-1]))
    assert any(b"instantiate with eventModeUsed = true" in m for m in messages), messages


def _loop(path, coupling, stop=1.0):
    blocks = [FmuBlock("plant", fmus.path("TwoMass"), inputs=["u1", "u2"],
                       outputs=["x1", "x2", "acc1", "acc2"]),
              Fmu3Block("lqg", path), SignalBlock("ref", COMMANDS)]
    return simulate(Diagram(blocks, WIRES, coupling), H, stop)


def test_the_clocked_loop_is_the_design_s_linear_loop(fmus_of, plant, design):
    """In our master (Jacobi coupling: the tick samples the plant before its torque acts,
    as any master with clocks does) TwoMass.fmu under the clocked controller follows the
    linear loop of the 'jacobi' sampling, to 1e-9 m (RK4 against the exact ZOH model),
    and not that of Gauss-Seidel."""
    result = _loop(fmus_of["clocked"].path, "jacobi")
    r = np.column_stack([result["ref.r1"], result["ref.r2"]])
    e = np.column_stack([result["plant.x1"], result["plant.x2"]]) - r
    assert np.max(np.abs(e - analysis.error_response(plant, design, r, coupling="jacobi"))) <= 1e-9
    other = analysis.error_response(plant, design, r, coupling="gauss-seidel")
    assert np.max(np.abs(e - other)) > 1e-7
    unclocked = _loop(fmus_of["unclocked"].path, "jacobi")
    for column in result.columns:  # a delayed design: the same arithmetic in the same order
        np.testing.assert_array_equal(result[column], unclocked[column], column)


def test_gauss_seidel_cannot_sample_before_the_torque_acts(fmus_of):
    with pytest.raises(ValueError, match='lqg samples its inputs at its clock\'s tick.*use '
                                         'coupling = "jacobi"'):
        _loop(fmus_of["clocked"].path, "gauss-seidel")


def test_a_clock_that_does_not_fit_the_master_step_is_refused(fmus_of):
    blocks = [Fmu3Block("lqg", fmus_of["clocked"].path),
              SignalBlock("s", {n: {"kind": "constant", "value": 0.0}
                                for n in ("y_acc1", "y_acc2", "r1", "r2")})]
    wires = [(f"s.{n}", f"lqg.{n}") for n in ("y_acc1", "y_acc2", "r1", "r2")]
    with pytest.raises(SimulationStopped, match="input clock 'sample_clock' ticks every 0.0001 "
                                                "s, which is not a whole number of master "
                                                "steps"):
        simulate(Diagram(blocks, wires, "jacobi"), 3e-4, 0.03)


def test_fmi2_has_no_clocks(design, tmp_path):
    with pytest.raises(ValueError, match="--clocked needs --fmi-version 3"):
        export(design, tmp_path / "Two.fmu", fmi_version=2, clocked=True)


def _fmusim():
    return shutil.which("fmusim")


@pytest.mark.skipif(_fmusim() is None, reason="no fmusim on the PATH (docs/export.md, "
                    "'fmusim': how to build one)")
def test_fmusim_validates_both_and_runs_the_unclocked_one(fmus_of, design, tmp_path):
    """fmusim (the Reference-FMUs' importer) validates both FMUs (zip, schema, semantics,
    build description) and steps the unclocked one to the recursion's bits; it has no
    input clocks, so the clocked one is not run there (docs/export.md)."""
    for fmu in fmus_of.values():
        run = subprocess.run([_fmusim(), "validate", str(fmu.path)], capture_output=True,
                             text=True)
        lines = (run.stdout + run.stderr).split("\n")
        assert run.returncode == 0 and all(not x.strip() or x.strip().startswith("Validating")
                                           for x in lines), lines
    out = tmp_path / "out.csv"
    subprocess.run([_fmusim(), "simulate", str(fmus_of["unclocked"].path), "--stop-time",
                    "0.01", "--output-interval", str(H), "--start-value", "r1=0.001",
                    "--output-file", str(out)], check=True, capture_output=True)
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    v = np.tile([0.0, 0.0, 1e-3, 0.0], (len(rows), 1))
    np.testing.assert_array_equal(rows[:, 1:], plain_order_run(design, v))
