"""The block-diagram master against plain numpy, and its build-time checks."""
import numpy as np
import pytest

from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import FunctionBlock, SignalBlock, StateSpaceBlock, accelerometer_rotation
from cosim.master.diagram import Diagram
from cosim.master.program import BlockSteps
from cosim.fmi.base import FmuError
from cosim.master.simulator import simulate
from support.loops import AC, BC, CC, H, closed_loop_numpy

def test_two_mass_closed_loop_matches_numpy(two_mass):
    reference = {"kind": "sines", "amplitudes": [1.0], "frequencies": [1.0]}
    blocks = [FmuBlock("plant", two_mass),
              StateSpaceBlock("controller", AC, BC, CC, np.zeros((2, 5)), H,
                              inputs=["x1", "x2", "acc1", "acc2", "r"], outputs=["u1", "u2"]),
              SignalBlock("reference", {"r": reference})]
    wires = [(f"plant.{p}", f"controller.{p}") for p in ("x1", "x2", "acc1", "acc2")]
    wires += [("reference.r", "controller.r"), ("controller.u1", "plant.u1"),
              ("controller.u2", "plant.u2")]
    result = simulate(Diagram(blocks, wires), H, 1.0)
    expected, spectral_radius = closed_loop_numpy(two_mass, result["reference.r"])
    assert spectral_radius < 1.0
    got = np.column_stack([result[f"plant.{p}"] for p in ("x1", "x2", "acc1", "acc2")])
    for cols in (slice(0, 2), slice(2, 4)):
        scale = np.max(np.abs(expected[:, cols]))
        assert scale > 0
        assert np.max(np.abs(got[:, cols] - expected[:, cols])) <= 1e-9 * scale
    np.testing.assert_array_equal(result.time, np.arange(10001) * H)


def test_algebraic_loop_names_the_cycle():
    a = StateSpaceBlock("a", [[0.5]], [[1.0]], [[1.0]], [[1.0]], H)
    b = FunctionBlock("b", lambda u, y: None, ["in"], ["out"])
    with pytest.raises(ValueError, match="Algebraic loop.*(a -> b -> a|b -> a -> b)"):
        Diagram([a, b], [("a.y1", "b.in"), ("b.out", "a.u1")])


def test_strictly_proper_block_breaks_the_loop():
    a = StateSpaceBlock("a", [[0.5]], [[1.0]], [[1.0]], [[0.0]], H)
    b = FunctionBlock("b", lambda u, y: y.__setitem__(0, 1.0 + 0.5 * u[0]), ["in"], ["out"])
    result = simulate(Diagram([a, b], [("a.y1", "b.in"), ("b.out", "a.u1")]), H, 3 * H)
    # x(k+1) = 0.5 x + (1 + 0.5 x) = x + 1 from x = 0
    np.testing.assert_array_equal(result["a.y1"], [0.0, 1.0, 2.0, 3.0])


def test_bad_names_list_the_valid_ones(linkage):
    plant = FmuBlock("plant", linkage)
    src = SignalBlock("src", {"u": {"kind": "constant", "value": 0.0}})
    with pytest.raises(ValueError, match="no input port 'u3'.*u1, u2"):
        Diagram([plant, src], [("src.u", "plant.u3")])
    with pytest.raises(ValueError, match="Unknown block 'plnt'.*plant, src"):
        Diagram([plant, src], [("src.u", "plnt.u1")])
    with pytest.raises(ValueError, match="Unconnected inputs: plant.u2"):
        Diagram([plant, src], [("src.u", "plant.u1")])
    plant.close()


def test_fmu_ports_must_have_the_right_causality(linkage):
    with pytest.raises(FmuError, match="'m1' has causality 'parameter'.*Inputs of TwoBarLinkage: u1, u2"):
        FmuBlock("plant", linkage, inputs=["m1"])
    with pytest.raises(FmuError, match="no variable 'accn'.*acc_n"):
        FmuBlock("plant", linkage, outputs=["accn"])


def test_rotation_block_is_6_14():
    rot = accelerometer_rotation()
    rot.u[:] = [2.0, 0.5, 0.3, -0.1]
    BlockSteps(rot, H).output(0)
    a = 0.2
    np.testing.assert_allclose(rot.y, [2 * np.cos(a) - 0.5 * np.sin(a), 2 * np.sin(a) + 0.5 * np.cos(a)])


def test_a_block_described_as_ops_says_how_to_step_it_alone():
    """Its work is ops, not Python methods: a direct call must not silently do nothing."""
    rot = accelerometer_rotation()
    with pytest.raises(TypeError, match=r"rotation: RotationBlock describes its output as ops"
                                        r".*BlockSteps\(block, h\)\.output\(k\)"):
        rot.output(0)
    rot.advance(0)  # no advance work: nothing to do, nothing to refuse


def test_signals_are_tabulated_from_the_step_index():
    sig = SignalBlock("s", {"w": {"kind": "white", "std": 2.0, "seed": 3, "hold": 50},
                            "p": {"kind": "prbs", "amplitude": 0.1, "seed": 1, "hold": 10},
                            "st": {"kind": "step", "time": 0.5, "amplitude": 1.0}})
    sig.initialize(1e-2, 99)
    w, p, st = sig.values(0, 100).T
    assert np.all(w[:50] == w[0]) and w[50] != w[49]
    assert set(np.round(p, 12)) == {-0.1, 0.1}
    assert st[49] == 0.0 and st[50] == 1.0
    with pytest.raises(ValueError, match="unknown signal kind 'sine'.*sines"):
        SignalBlock("s", {"r": {"kind": "sine"}})


def test_a_sine_late_in_a_long_run_is_exact_and_noise_repeats_with_its_seed():
    """t_k = k h from the integer counter: at k = 10^6 the sine equals sin(2 pi f k h)
    evaluated directly, not an accumulated time; the same seed gives the same noise."""
    spec = {"kind": "sines", "amplitudes": [1.0], "frequencies": [6.36]}
    sig = SignalBlock("s", {"r": spec, "w": {"kind": "white", "std": 1.0, "seed": 7}})
    n = 10**6
    sig.initialize(H, n)
    whole = sig.values(0, n + 1)
    k = np.array([0, 12345, n])
    np.testing.assert_array_equal(whole[k, 0], np.sin(2 * np.pi * 6.36 * (k * H)))
    again = SignalBlock("s", {"r": spec, "w": {"kind": "white", "std": 1.0, "seed": 7}})
    again.initialize(H, n)
    np.testing.assert_array_equal(again.values(0, n + 1)[:, 1], whole[:, 1])
    other = SignalBlock("s", {"w": {"kind": "white", "std": 1.0, "seed": 8}})
    other.initialize(H, 10)
    assert not np.array_equal(other.values(0, 11)[:, 0], whole[:11, 1])


@pytest.mark.parametrize("chunk", [1, 7, 50, 1000])
def test_signals_computed_chunk_by_chunk_equal_the_whole_run(chunk):
    """The simulator computes signals a chunk at a time; the values must not depend on
    the chunks (noise is drawn in order from its generator)."""
    specs = {"w": {"kind": "white", "std": 2.0, "seed": 3, "hold": 13},
             "p": {"kind": "prbs", "amplitude": 0.1, "seed": 1, "hold": 4},
             "c": {"kind": "chirp", "amplitude": 1.0, "f0": 0.5, "f1": 40.0, "duration": 0.5},
             "s": {"kind": "samples", "values": list(np.linspace(0, 1, 3001))}}
    whole, pieces = SignalBlock("a", specs), SignalBlock("b", specs)
    whole.initialize(H, 3000)
    pieces.initialize(H, 3000)
    expected = whole.values(0, 3001)
    got = np.vstack([pieces.values(k, min(k + chunk, 3001)) for k in range(0, 3001, chunk)])
    np.testing.assert_array_equal(got, expected)
