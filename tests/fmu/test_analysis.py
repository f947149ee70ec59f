"""Closed-loop analysis (5.2)-(5.5) and the robustness report, against independent routes.

The truths: a co-simulation of TwoMass.fmu with the controller block, a
time-domain run of the linear loop, python-control's feedback interconnection,
and a model rebuilt with scaled accelerometers.
"""
import json

import control
import numpy as np
import pytest

from controllers import analysis, h2, lqg, robustness, robustness_report
from controllers import weights
from controllers.controller_file import Controller, load_controller
from controllers.model import Model
from cosim.workflows.linearize import true_model
from cosim.fmi import fmus
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock, accelerometer_rotation, controller_block
from cosim.master.diagram import Diagram
from cosim.master.simulator import simulate

TS = weights.TS_PAPER
COMMANDS = ([1e-3, 1e-3], [1.0, 2.0])  # two-mass: 1 mm at 1 Hz and at 2 Hz


@pytest.fixture(scope="module")
def plant():
    return true_model("TwoMass", TS)


@pytest.fixture(scope="module")
def controller(plant):
    return lqg.design(plant, timing="paper")  # (2.8) as printed, under our Gauss-Seidel master


def test_linear_prediction_matches_co_simulation(plant, controller):
    """TwoMass.fmu with the controller block follows the linear closed loop (5.2) from rest."""
    stop = 1.0
    blocks = [FmuBlock("plant", fmus.path("TwoMass"), inputs=["u1", "u2"],
                       outputs=["x1", "x2", "acc1", "acc2"]),
              controller_block(controller, "lqg"),
              SignalBlock("ref", {f"r{i + 1}": {"kind": "sines", "amplitudes": [a],
                                                "frequencies": [f]}
                                  for i, (a, f) in enumerate(zip(*COMMANDS))})]
    wires = [("plant.acc1", "lqg.y_acc1"), ("plant.acc2", "lqg.y_acc2"), ("ref.r1", "lqg.r1"),
             ("ref.r2", "lqg.r2"), ("lqg.u1", "plant.u1"), ("lqg.u2", "plant.u2")]
    result = simulate(Diagram(blocks, wires), TS, stop)
    r = np.column_stack([result["ref.r1"], result["ref.r2"]])
    e_cosim = np.column_stack([result["plant.x1"], result["plant.x2"]]) - r
    e_linear = analysis.error_response(plant, controller, r)
    # RK4 at the 1e-4 s step against the exact ZOH model: agreement to 1e-6 of the 1 mm command
    assert np.max(np.abs(e_cosim - e_linear)) <= 1e-6 * 1e-3
    tail = slice(int(0.5 / TS), None)
    measured = np.sqrt(np.mean(e_cosim[tail] ** 2, axis=0) / np.mean(r[tail] ** 2, axis=0))
    predicted = analysis.window_tracking_error(plant, controller, *COMMANDS, stop, stop - 0.5 + TS)
    assert measured == pytest.approx(predicted, rel=1e-4)
    assert np.all(measured <= 0.05)  # the paper job's two-mass target


def test_tracking_error_is_the_steady_state_of_the_linear_loop(plant, controller):
    """The phasor prediction against a time-domain run started on the periodic solution."""
    n = int(1.0 / TS)  # whole periods of both sines
    r = analysis.sine_commands(*COMMANDS, n, TS)
    e = analysis.error_response(plant, controller, r, x0=analysis.steady_state(plant, controller, *COMMANDS))
    measured = np.sqrt(np.mean(e[:n] ** 2, axis=0) / np.mean(r[:n] ** 2, axis=0))
    assert measured == pytest.approx(analysis.tracking_error(plant, controller, *COMMANDS),
                                     rel=1e-6)


def test_input_sensitivity_matches_python_control_feedback(plant, controller):
    p = plant.C_acc.shape[0]
    K = control.ss(controller.A, controller.B[:, :p], controller.C, 0, TS)  # y_acc -> u
    S_in = control.feedback(control.ss([], [], [], np.eye(2), TS), K * plant.to_control(),
                            sign=1)
    f = np.array([0.5, 20.0, 105.0, 1000.0])
    theirs = np.transpose(np.asarray(control.frequency_response(S_in, 2 * np.pi * f).complex),
                          (2, 0, 1))
    ours = analysis.frequency_response(robustness.input_sensitivity(plant, controller), f, TS)
    assert np.all(np.abs(ours - theirs) <= 1e-8 * np.max(np.abs(theirs), axis=(1, 2), keepdims=True))


def test_disk_margin_is_the_worst_frequency(plant, controller):
    S_in = robustness.input_sensitivity(plant, controller)
    grid = np.logspace(-2, np.log10(0.5 / TS), 3000)[:-1]
    G = analysis.frequency_response(S_in, grid, TS)
    for i, dm in enumerate(robustness.disk_margins(plant, controller)):
        worst_on_grid = np.max(np.abs(G[:, i, i] - 0.5))
        assert 1 / dm.alpha >= worst_on_grid * (1 - 1e-3)
        at = analysis.frequency_response(S_in, [dm.at_hz], TS)[0, i, i]
        assert 1 / abs(at - 0.5) == pytest.approx(dm.alpha, rel=1e-12)
        assert dm.phase_margin_deg == pytest.approx(np.degrees(2 * np.arctan(dm.alpha / 2)))


def test_gain_error_range_brackets_the_instability(plant, controller):
    """The report's ends, checked on models rebuilt with scaled accelerometers."""
    def rho(d, feedthrough_only):
        scaled = Model(TS, plant.A, plant.B, plant.C_acc * (1 if feedthrough_only else 1 + d),
                       plant.D_acc * (1 + d), plant.C_pos)
        return h2.spectral_radius(analysis.closed_loop(scaled, controller)[0])

    for which, only in (("acc_gain", False), ("feedthrough_gain", True)):
        low, high = robustness.gain_error_range(plant, controller, which)
        assert low < 0 < high
        for end in (low, high):
            assert rho(end * (1 - 1e-3), only) < 1 < rho(end * (1 + 1e-3), only)


def test_poles_and_stability_agree(plant, controller):
    poles = analysis.poles(plant, controller)
    assert np.all(np.diff(np.abs(poles)) <= 0)
    stability = robustness.stability(plant, controller)
    assert stability.closed_loop_spectral_radius == abs(poles[0]) < 1
    assert stability.slowest_time_constant_s == pytest.approx(-TS / np.log(abs(poles[0])))


def test_the_report_reads_back_from_its_summary_and_a_controller_file(plant, controller,
                                                                      tmp_path):
    """summary() -> JSON -> from_summary is the report again, for a loop with margins
    (Gauss-Seidel) and an unstable one with a note (Jacobi); the design stores that
    summary in the controller file, and ``of`` reads it back."""
    report = robustness.report(plant, controller)
    assert report.couplings["gauss-seidel"].disk_margins_at_input
    assert report.couplings["jacobi"].note is not None
    again = json.loads(json.dumps(report.summary()))
    assert robustness_report.RobustnessReport.from_summary(again, "test") == report
    controller.save(tmp_path / "c.json")
    assert robustness_report.of(load_controller(tmp_path / "c.json"), "c.json") == report
    assert robustness_report.of(Controller(TS, controller.A, controller.B, controller.C,
                                    controller.D)) is None


@pytest.fixture
def summary(plant, controller):
    """A fresh JSON copy of the stored report's summary, to break."""
    return json.loads(json.dumps(controller.provenance["robustness"]))


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.pop("timing"), r"^where lacks timing, one of delayed, paper\.$"),
    (lambda s: s.update(timing="late"), r"^where\.timing = 'late'; give one of delayed, paper"),
    (lambda s: s["couplings"].update(seidel={}),
     r"^where\.couplings = .*; give an object with an entry per sampling of gauss-seidel, "
     r"jacobi, jacobi-rotation-block\.$"),
    (lambda s: s["couplings"]["gauss-seidel"].update(closed_loop_spectral_radius="0.5"),
     r"^where\.couplings\.gauss-seidel\.closed_loop_spectral_radius = '0\.5'; give a number"),
    (lambda s: s["couplings"]["gauss-seidel"]["acc_gain_error_range"].update(strict=[-0.5]),
     r"^where\.couplings\.gauss-seidel\.acc_gain_error_range\.strict = \[-0\.5\]; give "
     r"\[low, high\], two numbers"),
    (lambda s: s["couplings"]["gauss-seidel"]["disk_margins_at_input"][1].pop("alpha"),
     r"^where\.couplings\.gauss-seidel\.disk_margins_at_input\[1\] lacks alpha, a number"),
    (lambda s: s["couplings"]["gauss-seidel"]["sensitivity_peaks"].update(S11=3.0),
     r"^where\.couplings\.gauss-seidel\.sensitivity_peaks\.S11 = 3\.0; it must be a JSON "
     r"object"),
])
def test_a_malformed_stored_report_is_refused_naming_the_field(summary, edit, message):
    edit(summary)
    with pytest.raises(ValueError, match=message):
        robustness_report.RobustnessReport.from_summary(summary, "where")


def test_of_names_the_controller_file(controller):
    broken = Controller(TS, controller.A, controller.B, controller.C, controller.D,
                        provenance={"robustness": {"timing": "paper"}})
    with pytest.raises(ValueError, match=r"^c\.json: provenance robustness lacks couplings"):
        robustness_report.of(broken, "c.json")


def test_bad_controllers_are_refused(plant, controller):
    with_d = Controller(TS, controller.A, controller.B, controller.C, np.ones((2, 4)))
    with pytest.raises(ValueError, match="D is nonzero"):
        analysis.closed_loop(plant, with_d)
    slower = Controller(2 * TS, controller.A, controller.B, controller.C, controller.D)
    with pytest.raises(ValueError, match="ts"):
        analysis.closed_loop(plant, slower)
    narrow = Controller(TS, controller.A, controller.B[:, :3], controller.C, np.zeros((2, 3)),
                        inputs=["y_acc1", "y_acc2", "r1"])
    with pytest.raises(ValueError, match="3 inputs"):
        analysis.closed_loop(plant, narrow)


def test_fig8_plot_is_written(plant, controller, tmp_path):
    path = analysis.plot_sensitivity({"LQG": (plant, controller)}, tmp_path / "fig8.png", TS)
    assert path.stat().st_size > 10_000


def linkage_departure(controller, model, scale, stop=0.5):
    """max |e_cosim - e_linear| [m] for the linkage's commands times ``scale``, TwoBarLinkage.fmu."""
    amplitudes, frequencies = [1e-3 * scale, 2e-3 * scale], [6.36, 3.18]
    blocks = [FmuBlock("plant", fmus.path("TwoBarLinkage"), inputs=["u1", "u2"],
                       outputs=["theta1", "theta2", "acc_n", "acc_t", "X", "Y"]),
              accelerometer_rotation(), controller_block(controller, "lqg"),
              SignalBlock("ref", {f"r{i + 1}": {"kind": "sines", "amplitudes": [a],
                                                "frequencies": [f]}
                                  for i, (a, f) in enumerate(zip(amplitudes, frequencies))})]
    wires = [(f"plant.{p}", f"rotation.{p}") for p in ("acc_n", "acc_t", "theta1", "theta2")] + [
        ("rotation.y_acc1", "lqg.y_acc1"), ("rotation.y_acc2", "lqg.y_acc2"),
        ("ref.r1", "lqg.r1"), ("ref.r2", "lqg.r2"), ("lqg.u1", "plant.u1"), ("lqg.u2", "plant.u2")]
    result = simulate(Diagram(blocks, wires), TS, stop)
    r = np.column_stack([result["ref.r1"], result["ref.r2"]])
    tip = np.column_stack([result["plant.X"], result["plant.Y"]])
    e_cosim = tip - tip[0] - r  # the commands are deviations from the equilibrium tip position
    return np.max(np.abs(e_cosim - analysis.error_response(model, controller, r)))


def test_linkage_co_simulation_departs_from_the_linear_loop_quadratically():
    """The nonlinear linkage leaves the linear prediction by a term in amplitude squared.

    At the paper's amplitudes (1, 2 mm) that term is ~2 % of the command, as
    large as a third of the error itself; at 1/100 of them it is 2e-4.
    """
    model = true_model("TwoBarLinkage", TS)
    controller = lqg.design(model)
    small, larger = (linkage_departure(controller, model, s) for s in (0.01, 0.1))
    assert small <= 1e-3 * 2e-5  # 1e-3 of the 0.02 mm command
    assert larger / small == pytest.approx(100, rel=0.2)


def test_disk_margin_matches_python_control(plant, controller):
    """Loop 1 broken at the plant input, loop 2 closed, through control.disk_margins."""
    p = plant.C_acc.shape[0]
    K = control.ss(controller.A, controller.B[:, :p], controller.C, 0, TS)
    M = K * plant.to_control()  # u -> u' with positive feedback u = u'
    A, B, C = M.A, M.B, M.C
    assert not np.any(M.D)
    L1 = control.ss(A + B[:, 1:] @ C[1:], B[:, :1], -C[:1], 0, TS)  # negative-feedback loop 1
    ours = robustness.disk_margins(plant, controller)[0]
    omega = 2 * np.pi * ours.at_hz * np.linspace(0.999, 1.001, 21)
    dm, _, _ = control.disk_margins(L1, omega, skew=0.0)
    assert dm == pytest.approx(ours.alpha, rel=1e-6)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("which", ["acc_gain", "feedthrough_gain"])
def test_the_gain_error_search_loop_is_the_loop_built_at_that_gain(plant, controller, which,
                                                                   coupling):
    """The search's A_0 + d A_1 is the closed loop analysis.closed_loop builds with gain 1 + d."""
    A_0, A_1 = robustness.affine_loop(plant, controller, which, coupling)
    for d in (-0.99, -0.3, 0.07, 4.0):
        direct = analysis.closed_loop(plant, controller, coupling, **{which: 1.0 + d})[0]
        assert np.allclose(A_0 + d * A_1, direct, rtol=0, atol=1e-12 * np.abs(direct).max())
