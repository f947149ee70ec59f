"""The C stepping loop (cosim.master.native) against the Python loop it replaces.

Both loops call the same FMU functions and numpy's own cblas_dgemv, so every
comparison here is bit for bit: one wrong op order, a fused multiply-add or
a BLAS of our own would show as a difference in the last bits, which the
closed loops then carry into every later row.
"""
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.master import native
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import FunctionBlock, SignalBlock, StateSpaceBlock, accelerometer_rotation
from cosim.master.diagram import Diagram
from cosim.master.program import step_program
from cosim.master.simulator import SimulationStopped, simulate

H = 1e-4


@pytest.fixture(scope="module", autouse=True)
def library():
    """Skip from a source tree without the library; an installed package must have it."""
    if native.library() is None:
        if (Path(cosim.__file__).resolve().parent.parent / "pyproject.toml").is_file():
            pytest.skip(f"cosim is imported from the source tree, which has no compiled loop "
                        f"(`pip install .` builds it; or set {native.LIBRARY_ENV})")
        pytest.fail("the installed cosim package has no cosim_native library")


@pytest.fixture
def built(monkeypatch):
    """The steppers native.build returned during a test, in order (None: the Python loop)."""
    steppers, real_build = [], native.build

    def spy(*args):
        steppers.append(real_build(*args))
        return steppers[-1]
    monkeypatch.setattr(native, "build", spy)
    return steppers


def dense(A, B, C, seed):
    """The same system in a random orthogonal basis: every matrix entry nonzero."""
    Q = np.linalg.qr(np.random.default_rng(seed).standard_normal((len(A), len(A))))[0]
    return Q @ A @ Q.T, Q @ B, C @ Q.T


def two_mass_loop(two_mass, controller_A=(0.999, 0.998)):
    """TwoMass under a strictly proper controller fed by a prefilter with feedthrough,
    its ports mapped with scales and offsets (as a vendor plant would be)."""
    mapping = {"force1": ("u1", 0.5, 0.02), "pos1": ("x1", 1e3, -0.5),
               "acc2_neg": ("acc2", -1.0, 0.0)}
    plant = FmuBlock("plant", two_mass, inputs=["force1", "u2"],
                     outputs=["pos1", "x2", "acc1", "acc2_neg"], mapping=mapping)
    A, B, C = dense(np.diag(controller_A),
                    np.array([[-2e-5, 0.0, 0.0, 0.0, 0.04], [0.0, -0.01, 1e-5, 0.0, 0.01]]),
                    np.array([[1.0, 0.0], [0.0, 0.8]]), seed=1)
    controller = StateSpaceBlock("controller", A, B, C, np.zeros((2, 5)), H,
                                 inputs=["pos1", "x2", "acc1", "acc2_neg", "r"],
                                 outputs=["force1", "u2"])
    prefilter = StateSpaceBlock("prefilter", [[0.99, 0.01], [-0.01, 0.98]], [[0.01], [0.02]],
                                [[0.3, 0.4]], [[0.5]], H, inputs=["r"], outputs=["r_f"])
    reference = SignalBlock("reference", {
        "r": {"kind": "sines", "amplitudes": [1.0, 0.2], "frequencies": [1.0, 13.0]}})
    wires = [(f"plant.{p}", f"controller.{p}") for p in ("pos1", "x2", "acc1", "acc2_neg")]
    wires += [("reference.r", "prefilter.r"), ("prefilter.r_f", "controller.r"),
              ("controller.force1", "plant.force1"), ("controller.u2", "plant.u2")]
    return Diagram([plant, controller, prefilter, reference], wires)


def linkage_loop(linkage):
    """TwoBarLinkage, the (6.14) rotation and a dense 16-state controller, as benchmarked."""
    rng = np.random.default_rng(5)
    A, B, C = dense(np.diag(rng.uniform(0.9, 0.999, 16)), 1e-3 * rng.standard_normal((16, 4)),
                    1e-2 * rng.standard_normal((2, 16)), seed=2)
    plant = FmuBlock("plant", linkage, outputs=["theta1", "theta2", "acc_n", "acc_t", "X"],
                     mapping={"X": ("X", 100.0, 1.5), "u2": ("u2", 2.0, -0.01)})
    controller = StateSpaceBlock("controller", A, B, C, np.zeros((2, 4)), H,
                                 inputs=["y_acc1", "y_acc2", "r1", "r2"], outputs=["u1", "u2"])
    reference = SignalBlock("reference", {
        "r1": {"kind": "prbs", "amplitude": 1e-2, "seed": 3, "hold": 200},
        "r2": {"kind": "chirp", "amplitude": 2e-2, "f0": 0.5, "f1": 20.0, "duration": 1.0}})
    wires = [(f"plant.{p}", f"rotation.{p}") for p in ("acc_n", "acc_t", "theta1", "theta2")]
    wires += [("rotation.y_acc1", "controller.y_acc1"), ("rotation.y_acc2", "controller.y_acc2"),
              ("reference.r1", "controller.r1"), ("reference.r2", "controller.r2"),
              ("controller.u1", "plant.u1"), ("controller.u2", "plant.u2")]
    return Diagram([plant, accelerometer_rotation(), controller, reference], wires)


def both_loops(make_diagram, stop_time, built):
    """(native, python) results of the same diagram, built afresh for each run."""
    ours = simulate(make_diagram(), H, stop_time)
    assert isinstance(built[-1], native.NativeSteps)
    return ours, simulate(make_diagram(), H, stop_time, use_native=False)


def assert_busy(values):
    """The comparison means something only if the signals move and stay finite."""
    assert np.all(np.isfinite(values))
    assert np.all(np.ptp(values, axis=0) > 0)


def test_two_mass_mapped_closed_loop_is_bit_exact(two_mass, built):
    ours, theirs = both_loops(lambda: two_mass_loop(two_mass), 1.0, built)
    assert ours.columns == theirs.columns
    assert_busy(theirs.values)
    np.testing.assert_array_equal(ours.values, theirs.values)


def test_linkage_closed_loop_with_rotation_is_bit_exact(linkage, built):
    ours, theirs = both_loops(lambda: linkage_loop(linkage), 1.0, built)
    assert_busy(theirs.values)
    np.testing.assert_array_equal(ours.values, theirs.values)


def test_fmu_error_mid_run_stops_both_loops_alike(two_mass, built):
    # An unstable controller drives the plant's input past the double range in
    # about 1800 steps; fmi2DoStep then reports the non-finite state.
    make = lambda: two_mass_loop(two_mass, controller_A=(1.5, 1.2))  # noqa: E731
    stops = []
    for use_native in (True, False):
        with pytest.raises(SimulationStopped) as stop:
            simulate(make(), H, 1.0, use_native=use_native)
        stops.append(stop.value)
    assert isinstance(built[-1], native.NativeSteps)
    ours, theirs = stops
    assert "fmi2DoStep returned status" in str(theirs)
    assert 1000 < len(theirs.result.time) < 9000  # mid-run, past the first chunk
    assert str(ours) == str(theirs)
    assert str(ours.__cause__) == str(theirs.__cause__)
    np.testing.assert_array_equal(ours.result.time, theirs.result.time)
    np.testing.assert_array_equal(ours.result.values, theirs.result.values)


def split_loop(two_mass, split, cls=FunctionBlock):
    """TwoMass driven through a block written in Python, ``split(u, y)``."""
    plant = FmuBlock("plant", two_mass)
    force = SignalBlock("force", {"f": {"kind": "white", "std": 1.0, "seed": 4}})
    return Diagram([plant, force, cls("split", split, ["f"], ["u1", "u2"])],
                   [("force.f", "split.f"), ("split.u1", "plant.u1"), ("split.u2", "plant.u2")])


def test_a_python_block_is_called_back_from_c(two_mass, built):
    """A block written in Python is a CALL op: the C loop calls it at its place in the
    step, with the Python executor's bits."""
    split = lambda u, y: np.multiply(u[0], [1.0, -0.5], out=y)  # noqa: E731
    ours, theirs = both_loops(lambda: split_loop(two_mass, split), 0.2, built)
    assert_busy(theirs.values)
    np.testing.assert_array_equal(ours.values, theirs.values)
    np.testing.assert_array_equal(ours["split.u2"], -0.5 * ours["force.f"])


def test_an_error_in_python_work_stops_both_loops_alike(two_mass, built):
    """An exception cannot cross C: it is kept, the loop stops at its op, and it is raised
    again, at the same step, with the same rows kept."""
    def split(u, y):
        if abs(u[0]) > 3.0:
            raise ValueError(f"force {u[0]:.3f} out of range")
        np.multiply(u[0], [1.0, -0.5], out=y)
    stops = []
    for use_native in (True, False):
        with pytest.raises(SimulationStopped) as stop:
            simulate(split_loop(two_mass, split), H, 1.0, use_native=use_native)
        stops.append(stop.value)
    assert isinstance(built[-1], native.NativeSteps)
    ours, theirs = stops
    assert "out of range" in str(theirs) and 0 < len(theirs.result.time) < 10000
    assert str(ours) == str(theirs)
    assert type(ours.__cause__) is ValueError and str(ours.__cause__) == str(theirs.__cause__)
    np.testing.assert_array_equal(ours.result.values, theirs.result.values)


def forced(two_mass, signal_class):
    """TwoMass pushed by a constant 1 N on u1, from a block of ``signal_class``."""
    force = signal_class("force", {"u1": {"kind": "constant", "value": 1.0},
                                   "u2": {"kind": "constant", "value": 0.0}})
    return Diagram([FmuBlock("plant", two_mass), force],
                   [("force.u1", "plant.u1"), ("force.u2", "plant.u2")])


def test_ctrl_c_in_python_work_stops_both_loops_alike(two_mass, built):
    """A KeyboardInterrupt raised within a callback (where Python runs its signal
    handlers) stops the C loop at that step, as the Python loop stops."""
    def split(u, y):
        if u[0] > 2.5:  # the white force's first such sample stands for Ctrl-C
            raise KeyboardInterrupt
        np.multiply(u[0], [1.0, -0.5], out=y)
    stops = []
    for use_native in (True, False):
        with pytest.raises(SimulationStopped, match="interrupted") as stop:
            simulate(split_loop(two_mass, split), H, 1.0, use_native=use_native)
        stops.append(stop.value.result)
    assert isinstance(built[-1], native.NativeSteps)
    assert 0 < len(stops[1].time) < 10000
    np.testing.assert_array_equal(stops[0].time, stops[1].time)
    np.testing.assert_array_equal(stops[0].values, stops[1].values)


def test_python_work_in_a_block_runs_in_its_place(two_mass, built):
    """A block whose ops include a CALL (work written in Python) runs its base's ops and
    its own work in their order, in both loops."""
    class Doubled(SignalBlock):
        def output_ops(self, program):
            super().output_ops(program)
            program.call(self.double)

        def double(self, k):
            self.y *= 2.0

    ours, theirs = both_loops(lambda: forced(two_mass, Doubled), 0.01, built)
    np.testing.assert_array_equal(ours["force.u1"], 2.0)
    np.testing.assert_array_equal(ours.values, theirs.values)


def test_a_python_override_of_a_blocks_ops_is_what_steps(two_mass, built):
    """A subclass that writes its output in Python replaces the ops it inherits: the most
    derived definition is the block's work, in whichever executor."""
    class Ramp(SignalBlock):
        def output(self, k):
            self.y[:] = [k * 1e-3, 0.0]

    ours, theirs = both_loops(lambda: forced(two_mass, Ramp), 0.01, built)
    np.testing.assert_array_equal(ours["force.u1"], np.arange(101) * 1e-3)
    np.testing.assert_array_equal(ours.values, theirs.values)


def test_a_vector_product_steps_in_python(two_mass, built):
    """numpy.dot sends a vector product to another BLAS routine than gemv, so the C loop
    would not give its bits: such a diagram steps in Python."""
    gain = StateSpaceBlock("gain", np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((2, 0)),
                           [[1.0], [-0.5]], H, inputs=["f"], outputs=["u1", "u2"])
    force = SignalBlock("force", {"f": {"kind": "white", "std": 1.0, "seed": 4}})
    diagram = Diagram([FmuBlock("plant", two_mass), force, gain],
                      [("force.f", "gain.f"), ("gain.u1", "plant.u1"), ("gain.u2", "plant.u2")])
    result = simulate(diagram, H, 0.01)
    assert built == [None] and result.loop == "Python"
    np.testing.assert_array_equal(result["gain.u2"], -0.5 * result["force.f"])


def test_stepper_keeps_to_the_run(two_mass):
    torque = {"kind": "white", "std": 1.0, "seed": 4}
    diagram = Diagram([FmuBlock("plant", two_mass), SignalBlock("u", {"u1": torque, "u2": torque})],
                      [("u.u1", "plant.u1"), ("u.u2", "plant.u2")])
    for b in diagram.order:
        b.initialize(H, 10)
    try:
        with pytest.raises(ValueError, match="values has shape"):
            step_program(diagram, np.empty((11, 5)))
        values = np.full((4, 6), np.nan)  # a chunk buffer of 4 steps
        stepper = native.build(step_program(diagram, values), 10, H)
        with pytest.raises(ValueError, match="outside the run"):
            stepper(5, 12)
        with pytest.raises(ValueError, match="a chunk of 5 steps; the buffers hold 4"):
            stepper(0, 5)
        diagram.blocks["u"].prepare(0, 3)
        stepper(0, 3)  # steps 0..2 go to rows 0..2 of the chunk buffer
        assert stepper.k == 3
        assert np.all(np.isfinite(values[:3])) and np.all(np.isnan(values[3:]))
    finally:
        for b in diagram.order:
            b.close()


def test_a_library_is_found_by_its_variable_else_beside_its_module(tmp_path, monkeypatch):
    from traces import libraries
    module = tmp_path / "scan.py"
    monkeypatch.delenv("SOME_LIB", raising=False)
    assert libraries.find("SOME_LIB", module, "thing_native") is None
    (tmp_path / "thing_native.dylib").write_bytes(b"")
    assert libraries.find("SOME_LIB", module, "thing_native") == tmp_path / "thing_native.dylib"
    monkeypatch.setenv("SOME_LIB", "/elsewhere/built_by_hand.so")
    assert libraries.find("SOME_LIB", module, "thing_native") == "/elsewhere/built_by_hand.so"
