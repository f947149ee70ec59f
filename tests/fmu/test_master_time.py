"""The sampled-data FMUs (controller, Rotation, Signal) in a master that keeps time as
a running float sum, as OMSimulator does: steps of h (1 ± 1e-7), residual steps of
1e-13 s, a last step cut to reach the stop time.

Independent truth: the same FMU stepped on the exact grid t = k h.  The samples come
from the master's time, so both runs must give the same bits at every sample, and a
residual step must change nothing.
"""
import numpy as np
import pytest

from controllers.controller_file import Controller
from cosim.fmi.base import FmuError
from cosim.fmi.export import export
from cosim.fmi.fmi2 import Instance
from cosim.files.ssp_fmus import rotation_fmu, signal_fmu
from cosim.master.blocks import SignalBlock

H = 1e-4
SIGNALS = {"r": {"kind": "sines", "amplitudes": [0.05, 0.01], "frequencies": [1.0, 7.0]},
           "s": {"kind": "step", "time": 0.5, "amplitude": 0.02}}


def fmus(folder, stop):
    """{kind: (FMU path, input names, output names)} of the three sampled-data FMUs."""
    rng = np.random.default_rng(1)
    A = np.diag([0.999, 0.99, -0.5]) + 1e-3 * rng.standard_normal((3, 3))
    controller = Controller(H, A, rng.standard_normal((3, 4)), rng.standard_normal((2, 3)),
                            rng.standard_normal((2, 4)))
    rotation_fmu(folder / "Rotation.fmu", H, stop)
    signal_fmu(SignalBlock("reference", SIGNALS), folder / "Signals.fmu", H, stop)
    return {"controller": (export(controller, folder / "Controller.fmu").path,
                           controller.inputs, controller.outputs),
            "rotation": (folder / "Rotation.fmu", ["acc_n", "acc_t", "theta1", "theta2"],
                         ["y_acc1", "y_acc2"]),
            "signal": (folder / "Signals.fmu", [], list(SIGNALS))}


def run(fmu, n_samples, master_steps, seed=2):
    """Outputs after each of ``n_samples`` samples; ``master_steps(k)`` gives the steps
    [s] the master takes for sample k, the first one whole.  Time is the running sum
    of the steps.  Returns (outputs, largest change a residual step made)."""
    path, inputs, outputs = fmu
    v = np.random.default_rng(seed).standard_normal((n_samples, len(inputs)))
    out, moved, t = np.empty((n_samples, len(outputs))), 0.0, 0.0
    with Instance(path) as inst:
        inst.initialize()
        vr_in, vr_out = [inst.vr(n) for n in inputs], [inst.vr(n) for n in outputs]
        for k in range(n_samples):
            inst.fmu.setReal(vr_in, list(v[k]))
            first, *residuals = master_steps(k)
            with inst.errors(f"sample {k} at t = {t!r} s"):
                inst.fmu.doStep(t, first)
            t += first
            out[k] = inst.fmu.getReal(vr_out)
            for h in residuals:
                with inst.errors(f"residual step {h!r} s at t = {t!r} s"):
                    inst.fmu.doStep(t, h)
                t += h
                moved = max(moved, float(np.max(np.abs(inst.fmu.getReal(vr_out) - out[k]))))
    return out, moved


def jittered(n_samples, seed=3):
    """Steps of h (1 ± 1e-7), random signs, and a 1e-13 s residual step after one
    sample in 50: the steps of a master whose time is a float sum."""
    rng = np.random.default_rng(seed)
    signs = rng.choice([-1.0, 1.0], n_samples)
    residual = rng.random(n_samples) < 0.02
    return lambda k: [H * (1.0 + 1e-7 * signs[k])] + ([1e-13] if residual[k] else [])


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    return fmus(tmp_path_factory.mktemp("sampled"), 60.0)


def check_same_bits(fmu, n_samples):
    exact, _ = run(fmu, n_samples, lambda k: [H])
    floating, moved = run(fmu, n_samples, jittered(n_samples))
    assert np.abs(exact).max() > 0.0  # the outputs move, so agreement is not luck
    assert np.array_equal(exact, floating)
    assert moved == 0.0


@pytest.mark.parametrize("kind", ["controller", "rotation", "signal"])
def test_float_time_steps_give_the_grid_s_bits(sampled, kind):
    check_same_bits(sampled[kind], 10_000)  # 1 s


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["controller", "rotation", "signal"])
def test_float_time_steps_give_the_grid_s_bits_over_60_s(sampled, kind):
    check_same_bits(sampled[kind], 600_000)


@pytest.mark.parametrize("kind", ["controller", "signal"])
def test_omsimulator_s_cut_last_step_is_one_sample(sampled, kind):
    """OMSimulator's time after 5 s of 1e-4 s steps is a sum with its rounding error;
    its last step is cut to reach the stop time exactly (9.99999983e-05 s at 5 s)."""
    n, t = 50_000, 0.0
    for _ in range(n - 1):
        t += H
    last = 5.0 - t
    assert last != H  # the cut step this test is about
    steps = lambda k: [H if k < n - 1 else last]  # noqa: E731
    exact, _ = run(sampled[kind], n, lambda k: [H])
    floating, _ = run(sampled[kind], n, steps)
    assert np.array_equal(exact, floating)


def test_a_step_off_the_sample_grid_is_refused_by_its_end_time(sampled):
    path, inputs, _ = sampled["controller"]
    with Instance(path) as inst:
        inst.initialize()
        inst.fmu.doStep(0.0, 2 * H)
        with pytest.raises(FmuError, match=r"ends at 0\.00035000000000000005 s, 0\.5 sample "
                                            r"times from the nearest sample instant"):
            with inst.errors("half a sample"):
                inst.fmu.doStep(2 * H, 1.5 * H)


def test_samples_count_from_the_experiment_s_start_time(sampled):
    """A run from t0 = 0.73 s: the grid is t0 + k h, the same bits as from 0."""
    path, inputs, outputs = sampled["controller"]
    v = np.random.default_rng(4).standard_normal((200, len(inputs)))
    rows = []
    for t0 in (0.0, 0.73):
        with Instance(path) as inst:
            inst.initialize(start_time=t0)
            vr_in, vr_out = [inst.vr(n) for n in inputs], [inst.vr(n) for n in outputs]
            t, out = t0, []
            for row in v:
                inst.fmu.setReal(vr_in, list(row))
                with inst.errors(f"at t = {t} s"):
                    inst.fmu.doStep(t, H)
                t += H
                out.append(inst.fmu.getReal(vr_out))
            rows.append(np.array(out))
    assert np.array_equal(rows[0], rows[1])
