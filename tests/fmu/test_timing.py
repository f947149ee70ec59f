"""Sample timing and coupling: the delayed design, Jacobi coupling in the master, and the
accelerometer's rest offset carried from the model to the controller.

The truths: the linear closed loop built here from the plant and controller
matrices (not through controllers.analysis), the co-simulation of TwoMass.fmu in
our master under each coupling, and the Python loop against the C loop.
"""
import json

import numpy as np
import pytest

from controllers import analysis, lqg, robustness_report
from controllers.controller_file import Controller, load_controller
from controllers.model import Model
from cosim.workflows.linearize import true_model
from controllers.timing import with_input_delay
from cosim.fmi import fmus
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock, accelerometer_rotation, controller_block
from cosim.cli import main
from cosim.master.diagram import Diagram
from cosim.master.simulator import SimulationStopped, simulate
from cosim.files.examples import EXAMPLES

TS = 1e-4
TWO_MASS_COMMANDS = ([1e-3, 1e-3], [1.0, 2.0])
COUPLINGS = ("gauss-seidel", "jacobi")
SAMPLINGS = ("gauss-seidel", "jacobi", "jacobi-rotation-block")


@pytest.fixture(scope="module")
def two_mass():
    return true_model("TwoMass", TS)


@pytest.fixture(scope="module")
def delayed(two_mass):
    return lqg.design(two_mass)


def two_mass_loop(controller, coupling, stop=1.0, use_native=True, parameters=None):
    blocks = [FmuBlock("plant", fmus.path("TwoMass"), inputs=["u1", "u2"],
                       outputs=["x1", "x2", "acc1", "acc2"], start_values=parameters),
              controller_block(controller, "lqg"),
              SignalBlock("ref", {f"r{i + 1}": {"kind": "sines", "amplitudes": [a],
                                                "frequencies": [f]}
                                  for i, (a, f) in enumerate(zip(*TWO_MASS_COMMANDS))})]
    wires = [("plant.acc1", "lqg.y_acc1"), ("plant.acc2", "lqg.y_acc2"), ("ref.r1", "lqg.r1"),
             ("ref.r2", "lqg.r2"), ("lqg.u1", "plant.u1"), ("lqg.u2", "plant.u2")]
    return simulate(Diagram(blocks, wires, coupling), TS, stop, use_native=use_native)


def explicit_closed_loop(plant, controller, coupling, gain=1.0):
    """A_cl written out here: x(k+1) = A x + B u(k), u(k) = C_c x_c(k), and the sample
    y(k) = g C_acc x(k) + g D_acc u(k) (Gauss-Seidel) or + g D_acc u(k-1) (Jacobi), or
    under Jacobi through a block between plant and controller, the held z(k) = y(k-1)."""
    A, B, C, D = plant.A, plant.B, gain * plant.C_acc, gain * plant.D_acc
    Ac, By, Cc = controller.A, controller.B[:, :C.shape[0]], controller.C
    n, m, p, nc = A.shape[0], B.shape[1], C.shape[0], Ac.shape[0]
    if coupling == "gauss-seidel":
        return np.block([[A, B @ Cc], [By @ C, Ac + By @ D @ Cc]])
    if coupling == "jacobi":
        return np.block([[A, np.zeros((n, m)), B @ Cc],          # x
                         [np.zeros((m, n + m)), Cc],              # u(k-1) remembered by the plant
                         [By @ C, By @ D, Ac]])                   # x_c
    return np.block([[A, np.zeros((n, m + p)), B @ Cc],                          # x
                     [np.zeros((m, n + m + p)), Cc],                             # u(k-1)
                     [C, D, np.zeros((p, p + nc))],                              # z = y(k-1)
                     [np.zeros((nc, n + m)), By, Ac]])                           # x_c


def rho(M):
    return np.max(np.abs(np.linalg.eigvals(M)))


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_delayed_design_cosimulates_as_its_linear_loop(two_mass, delayed, coupling):
    """TwoMass.fmu with the delayed controller follows the linear loop of that coupling."""
    result = two_mass_loop(delayed, coupling)
    r = np.column_stack([result["ref.r1"], result["ref.r2"]])
    e = np.column_stack([result["plant.x1"], result["plant.x2"]]) - r
    e_linear = analysis.error_response(two_mass, delayed, r, coupling=coupling)
    assert np.max(np.abs(e - e_linear)) <= 1e-9  # [m], RK4 against the exact ZOH model
    other = "jacobi" if coupling == "gauss-seidel" else "gauss-seidel"
    e_other = analysis.error_response(two_mass, delayed, r, coupling=other)
    assert np.max(np.abs(e - e_other)) > 1e-7  # the couplings are told apart


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_c_loop_equals_python_loop(delayed, coupling):
    c_loop = two_mass_loop(delayed, coupling, stop=0.3)
    python = two_mass_loop(delayed, coupling, stop=0.3, use_native=False)
    assert (c_loop.loop, python.loop) == ("C", "Python")
    assert np.array_equal(c_loop.values, python.values)


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_c_loop_equals_python_loop_with_offset_rotation_and_mapping(coupling):
    """The linkage with a rotation block, a mapped (scaled) plant port and an input offset."""
    model = true_model("TwoBarLinkage", TS)
    c = lqg.design(Model(model.ts, model.A, model.B, model.C_acc, model.D_acc, model.C_pos,
                         acc_offset=[3e-4, -1e-4]))
    assert c.input_offset.tolist() == [3e-4, -1e-4, 0.0, 0.0]

    def run(use_native):
        blocks = [FmuBlock("plant", fmus.path("TwoBarLinkage"),
                           mapping={"acc_t": ("acc_t", 1.01, 0.0)}),
                  controller_block(c, "controller"),
                  accelerometer_rotation("rotation"),
                  SignalBlock("ref", {"r1": {"kind": "sines", "amplitudes": [1e-3],
                                             "frequencies": [6.36]},
                                      "r2": {"kind": "constant", "value": 0.0}})]
        wires = ([(f"plant.{p}", f"rotation.{p}") for p in ("acc_n", "acc_t", "theta1", "theta2")]
                 + [("rotation.y_acc1", "controller.y_acc1"),
                    ("rotation.y_acc2", "controller.y_acc2"),
                    ("ref.r1", "controller.r1"), ("ref.r2", "controller.r2"),
                    ("controller.u1", "plant.u1"), ("controller.u2", "plant.u2")])
        return simulate(Diagram(blocks, wires, coupling), TS, 0.2, use_native=use_native)
    c_loop, python = run(True), run(False)
    assert (c_loop.loop, python.loop) == ("C", "Python")
    assert np.array_equal(c_loop.values, python.values)


def test_paper_timing_diverges_under_jacobi_as_the_analysis_predicts(two_mass):
    paper = lqg.design(two_mass, timing="paper")
    jacobi = robustness_report.of(paper).couplings["jacobi"]
    assert not jacobi.stable
    assert jacobi.closed_loop_spectral_radius == pytest.approx(
        rho(explicit_closed_loop(two_mass, paper, "jacobi")), rel=1e-9)
    with pytest.raises(SimulationStopped, match="not finite|nan|inf") as stop:
        two_mass_loop(paper, "jacobi")
    assert len(stop.value.result.time) < 0.1 / TS  # it diverges within 0.1 s
    assert robustness_report.of(paper).couplings["gauss-seidel"].stable


@pytest.mark.parametrize("plant, options, bounds", [
    ("TwoMass", [], (-0.5, 0.10)), ("TwoBarLinkage", [], (-0.5, 0.10)),
    ("TwoBarLinkage", ["--mixed-robust"], (-0.20, 0.05))])
def test_default_design_tolerates_wide_gain_errors_in_both_couplings(plant, options, bounds,
                                                                     tmp_path, capsys):
    """-50 % .. +10 % accelerometer gain error (the robust mixed design: -20 % .. +5 %), from
    `cosim design` and `cosim analyse --json`, against an eigenvalue scan of the explicit
    closed loop, at each sample age: 0 (Gauss-Seidel), 1 (Jacobi) and 2 (Jacobi through a
    rotation block)."""
    path = tmp_path / "c.json"
    assert main(["design", plant, "-o", str(path), *options]) == 0
    capsys.readouterr()
    assert main(["analyse", str(path), "--plant", plant, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)["robustness"]
    assert report["timing"] == "delayed" and report["controller_spectral_radius"] <= 1 + 1e-9
    model, controller = true_model(plant, TS), load_controller(path)
    for coupling in SAMPLINGS:
        low, high = report["couplings"][coupling]["acc_gain_error_range"]["strict"]
        assert low <= bounds[0] and high >= bounds[1], (coupling, low, high)
        for d in np.linspace(*bounds, 25):
            assert rho(explicit_closed_loop(model, controller, coupling, 1 + d)) < 1
        if high < 10.0:  # a reported end below the search limit is an instability
            assert rho(explicit_closed_loop(model, controller, coupling, 1 + high * 1.001)) > 1


def test_jacobi_loop_of_the_analysis_is_the_explicit_one(two_mass, delayed):
    A_cl = analysis.closed_loop(two_mass, delayed, "jacobi", acc_gain=1.07)[0]
    assert np.allclose(A_cl, explicit_closed_loop(two_mass, delayed, "jacobi", 1.07),
                       rtol=0, atol=1e-15)
    augmented = with_input_delay(two_mass)
    assert np.array_equal(analysis.closed_loop(augmented, delayed)[0],
                          analysis.closed_loop(two_mass, delayed, "jacobi")[0])


def test_the_offset_cancels_a_constant_sensor_reading(two_mass, delayed):
    """A bias of the accelerometers with the matching input_offset gives the unbiased run."""
    bias = np.array([0.5, -9.81])
    biased = Controller(delayed.ts, delayed.A, delayed.B, delayed.C, delayed.D,
                        timing=delayed.timing, input_offset=np.concatenate([bias, [0, 0]]))

    def run(controller, offset):
        blocks = [FmuBlock("plant", fmus.path("TwoMass"), inputs=["u1", "u2"],
                           outputs=["x1", "x2", "acc1", "acc2"],
                           mapping={f"acc{i + 1}": (f"acc{i + 1}", 1.0, offset[i])
                                    for i in range(2)}),
                  controller_block(controller, "lqg"),
                  SignalBlock("ref", {"r1": {"kind": "sines", "amplitudes": [1e-3],
                                             "frequencies": [1.0]},
                                      "r2": {"kind": "constant", "value": 0.0}})]
        wires = [("plant.acc1", "lqg.y_acc1"), ("plant.acc2", "lqg.y_acc2"),
                 ("ref.r1", "lqg.r1"), ("ref.r2", "lqg.r2"), ("lqg.u1", "plant.u1"),
                 ("lqg.u2", "plant.u2")]
        return simulate(Diagram(blocks, wires, "jacobi"), TS, 0.5)
    clean, compensated = run(delayed, [0.0, 0.0]), run(biased, bias)
    drift = run(delayed, bias)
    x = lambda res: np.column_stack([res["plant.x1"], res["plant.x2"]])
    assert np.max(np.abs(x(compensated) - x(clean))) <= 1e-12
    assert np.max(np.abs(x(drift) - x(clean))) > 1e-3  # without it, 1 g drives the loop away


@pytest.mark.parametrize("offset, message", [
    ([0.1], r"input_offset has 1 value\(s\) for 4 inputs"),
    ([0.1, float("nan"), 0, 0], "is not finite"),
    ("abc", "give a list of 4 numbers"),
])
def test_bad_offset_in_a_controller_file_names_it(delayed, tmp_path, offset, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({**delayed.to_dict(), "input_offset": offset}))
    with pytest.raises(ValueError, match=message) as err:
        load_controller(path)
    assert "bad.json" in str(err.value)


def test_bad_offset_in_a_model_file_names_it(two_mass, tmp_path):
    path = tmp_path / "model.json"
    path.write_text(json.dumps({**two_mass.to_dict(), "acc_offset": [1.0, 2.0, 3.0]}))
    with pytest.raises(ValueError, match=r"model.json: model: acc_offset has 3 value\(s\) for 2"):
        from controllers.model import load_model
        load_model(path)


def test_unknown_timing_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["design", "TwoMass", "-o", str(tmp_path / "c.json"), "--timing", "late"])
    assert "invalid choice: 'late'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="timing 'late' is unknown; choose one of delayed, paper"):
        lqg.design(true_model("TwoMass", TS), timing="late")


def test_design_says_when_the_model_has_no_offset(tmp_path, capsys):
    assert main(["design", "TwoMass", "-o", str(tmp_path / "c.json")]) == 0
    assert "the model has no acc_offset: assumed 0" in capsys.readouterr().out


def test_run_warns_when_the_timing_does_not_fit_the_coupling(two_mass, tmp_path, capsys):
    """A paper-timing controller in a Jacobi system: a warning with the numbers, and the run
    goes ahead (and fails as predicted)."""
    lqg.design(two_mass, timing="paper").save(tmp_path / "paper.json")
    (tmp_path / "loop.toml").write_text("""
step_size = 1e-4
stop_time = 0.05
coupling = "jacobi"
connections = ["plant.acc1 -> controller.y_acc1", "plant.acc2 -> controller.y_acc2",
               "ref.r1 -> controller.r1", "ref.r2 -> controller.r2",
               "controller.u1 -> plant.u1", "controller.u2 -> plant.u2"]
[blocks.plant]
file = "TwoMass.fmu"
inputs = ["u1", "u2"]
outputs = ["x1", "x2", "acc1", "acc2"]
[blocks.controller]
file = "paper.json"
[blocks.ref]
type = "signal"
r1 = { kind = "constant", value = 0.0 }
r2 = { kind = "constant", value = 0.0 }
""")
    main(["run", str(tmp_path / "loop.toml")])
    err = capsys.readouterr().err
    assert "warning" in err and "'paper' timing" in err
    assert f"UNSTABLE under {robustness_report.COUPLING_LABELS['jacobi']}" in err
    assert "rho(A_cl) = " in err
    capsys.readouterr()
    assert main(["run", str(tmp_path / "loop.toml"), "--coupling", "gauss-seidel"]) == 0
    assert "warning" not in capsys.readouterr().err


def pass_through(name):
    """A block that copies its two inputs to its outputs within the step (D = I): under
    Jacobi coupling, as the rotation block, it makes the sample one step older."""
    copy = Controller(TS, np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)), np.eye(2),
                      inputs=["a1", "a2"], outputs=["b1", "b2"])
    return controller_block(copy, name)


def test_a_block_between_plant_and_controller_under_jacobi_is_the_two_step_loop(two_mass,
                                                                                delayed):
    """TwoMass.fmu -> a pass-through block -> the delayed controller, Jacobi: the error
    follows the analysis's 2-step-old loop, not the 1-step one."""
    blocks = [FmuBlock("plant", fmus.path("TwoMass"), inputs=["u1", "u2"],
                       outputs=["x1", "x2", "acc1", "acc2"]),
              pass_through("relay"), controller_block(delayed, "lqg"),
              SignalBlock("ref", {f"r{i + 1}": {"kind": "sines", "amplitudes": [a],
                                                "frequencies": [f]}
                                  for i, (a, f) in enumerate(zip(*TWO_MASS_COMMANDS))})]
    wires = [("plant.acc1", "relay.a1"), ("plant.acc2", "relay.a2"), ("relay.b1", "lqg.y_acc1"),
             ("relay.b2", "lqg.y_acc2"), ("ref.r1", "lqg.r1"), ("ref.r2", "lqg.r2"),
             ("lqg.u1", "plant.u1"), ("lqg.u2", "plant.u2")]
    result = simulate(Diagram(blocks, wires, "jacobi"), TS, 1.0)
    r = np.column_stack([result["ref.r1"], result["ref.r2"]])
    e = np.column_stack([result["plant.x1"], result["plant.x2"]]) - r
    two = analysis.error_response(two_mass, delayed, r, coupling="jacobi-rotation-block")
    one = analysis.error_response(two_mass, delayed, r, coupling="jacobi")
    assert np.max(np.abs(e - two)) <= 1e-9
    assert np.max(np.abs(e - one)) > 1e-7
    A_cl = analysis.closed_loop(two_mass, delayed, "jacobi-rotation-block", acc_gain=1.07)[0]
    assert np.allclose(A_cl, explicit_closed_loop(two_mass, delayed, "jacobi-rotation-block",
                                                  1.07), rtol=0, atol=1e-15)


def test_a_design_unstable_two_steps_old_is_flagged_and_diverges_so(tmp_path, capsys):
    """The issue's case: more sensor noise assumed (--d2 0.1) gives a design stable for a
    1-step-old sample only; under Jacobi through the rotation block it diverges within
    milliseconds, and `cosim run` says so before it starts."""
    design = tmp_path / "noisy.json"
    assert main(["design", "TwoBarLinkage", "-o", str(design), "--d2", "0.1"]) == 0
    err = capsys.readouterr().err
    assert "UNSTABLE under Jacobi coupling with the rotation as a block of its own" in err
    assert not robustness_report.of(load_controller(design)).couplings[
        "jacobi-rotation-block"].stable
    text = (EXAMPLES / "linkage_closed_loop.toml").read_text()
    system = tmp_path / "loop.toml"
    system.write_text(text.replace('coupling = "gauss-seidel"', 'coupling = "jacobi"').replace(
        'file = "linkage_controller.json"', f'file = "{design}"').replace(
        'file = "TwoBarLinkage.fmu"', f'file = "{fmus.path("TwoBarLinkage")}"'))
    assert main(["run", str(system), "--stop-time", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "finds the loop UNSTABLE under Jacobi coupling with the rotation as a block" in err
    assert "became" in err  # the FMU's own message: a state turned non-finite
