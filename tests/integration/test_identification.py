"""Acceleration-based identification through the FMUs, against their true linearization.

The truth is ``cosim.workflows.linearize.true_model``: the exact ZOH of the FMU's
Model Exchange Jacobians, independent of the experiment and of N4SID.
"""
import json
import warnings

import numpy as np
import pytest
import scipy.signal

from controllers import experiment as exp
from controllers.analysis import frequency_response
from controllers.compliance import compliance_exact, compliance_printed, zero_dc_inertance
from controllers.identify import estimate_n4sid
from controllers.model import load_model
from controllers.rates import interval_average, output_map_from_average, to_fast_rate
from controllers.zoh import c2d
from cosim.master.blocks import accelerometer_rotation
from cosim.master.program import BlockSteps
from cosim.workflows.experiment import run_excitation
from cosim.workflows.identification import identify, validate_on_plant
from cosim.workflows.linearize import true_model

TS = 1e-4


def _quiet(function, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return function(*args, **kwargs)


@pytest.fixture(scope="module")
def two_mass_raw():
    """10 s of plain white force (std 1 N) at 1e-4 s, noise-free."""
    return run_excitation("TwoMass", 10.0, 1.0, seed=1, hold=1)


@pytest.fixture(scope="module")
def linkage_held():
    """100 s of white torque (std 0.1 N.m) held 100 steps, noise-free (noise is added later)."""
    return run_excitation("TwoBarLinkage", 100.0, 0.1, seed=1, hold=100)


def test_two_mass_raw_noise_free_matches_true_model(two_mass_raw):
    model, result = estimate_n4sid(two_mass_raw, horizon=10)
    report = validate_on_plant(model, "TwoMass")
    assert result.order == 4, result.order_reason
    assert report.inertance.hinf_relative <= 1e-6
    assert report.D_error <= 1e-8
    freqs = sorted({round(m["f_identified_hz"], 4) for m in report.modes})
    assert freqs == [1.4904, 4.8072]


def test_two_mass_one_percent_noise_breaks_the_raw_path(two_mass_raw):
    model, result = _quiet(estimate_n4sid, two_mass_raw, horizon=20, noise=0.01, order=4,
                           compliance="printed", enforce_stability=False)
    report = validate_on_plant(model, "TwoMass")
    # The order-revealing singular values (1e-3 of the first) drown in the noise.
    assert result.singular_values[3] / result.singular_values[4] < 10
    assert report.inertance.hinf_relative > 0.3
    assert report.max_mode_error > 0.1


def test_two_mass_one_percent_noise_held_path_gets_the_compliance():
    model, result, *_ = identify("TwoMass", excitation="white", duration=50.0, hold=100, horizon=40,
                             noise=0.01, decimation="sample")
    report = validate_on_plant(model, "TwoMass")
    assert result.order == 4, result.order_reason
    assert report.compliance.hinf_relative <= 0.05
    assert report.compliance.at["1 Hz"] <= 0.02
    assert report.compliance.at["2 Hz"] <= 0.02


def test_linkage_held_path_gets_modes_and_compliance(linkage_held, tmp_path):
    model, result = estimate_n4sid(linkage_held, horizon=40, decimation="sample")
    report = validate_on_plant(model, "TwoBarLinkage")
    assert result.order == 6, result.order_reason
    assert len(report.modes) == 6
    assert report.max_mode_error <= 0.01
    assert report.compliance.at["3.18 Hz"] <= 0.01
    assert report.compliance.at["6.36 Hz"] <= 0.01
    path = tmp_path / "model.json"
    model.save(path)
    again = load_model(path)
    assert np.array_equal(again.A, model.A) and np.array_equal(again.C_pos, model.C_pos)
    prov = json.loads(path.read_text())["provenance"]
    assert prov["experiment"]["hold"] == 100 and len(prov["singular_values"]) == 80
    assert prov["order"] == 6 and "after s_6:" in prov["order_reason"]


def test_linkage_one_percent_noise_needs_the_interval_means(linkage_held):
    averaged, result = estimate_n4sid(linkage_held, noise=0.01, decimation="average")
    report = validate_on_plant(averaged, "TwoBarLinkage")
    assert result.order == 6, result.order_reason
    assert report.max_mode_error <= 0.01
    assert report.compliance.at["3.18 Hz"] <= 0.01
    assert report.compliance.at["6.36 Hz"] <= 0.01
    sampled, _ = _quiet(estimate_n4sid, linkage_held, noise=0.01, decimation="sample",
                        order=6)
    # Every hold-th sample alone keeps the full noise: several times the error.
    assert validate_on_plant(sampled, "TwoBarLinkage").compliance.at["3.18 Hz"] > 0.01


def test_printed_compliance_has_the_half_sample_error_and_exact_has_none():
    truth = true_model("TwoMass", TS)
    zero = np.zeros((2, 2))
    f = np.array([1.0])
    G = frequency_response((truth.A, truth.B, truth.C_pos, zero), f, TS)[0]
    C_printed, _ = compliance_printed(truth.A, truth.B, truth.C_acc, truth.D_acc, TS)
    C_exact = compliance_exact(truth.A, truth.B, truth.C_acc, TS)
    for C, low, high in ((C_printed, 0.8 * 3.2e-4, 1.2 * 3.2e-4), (C_exact, 0.0, 1e-8)):
        G_id = frequency_response((truth.A, truth.B, C, zero), f, TS)[0]
        error = np.linalg.norm(G_id - G, 2) / np.linalg.norm(G, 2)
        assert low <= error <= high, error
    # In the physical basis (x1, x2, v1, v2): C_pos,id is about [I, -(ts/2) I].
    expected = np.hstack([np.eye(2), -TS / 2 * np.eye(2)])
    assert np.allclose(C_printed[:, :2], expected[:, :2], atol=5e-4)
    assert np.allclose(C_printed[:, 2:], expected[:, 2:], rtol=0, atol=1e-7)


def test_multi_rate_map_is_exact_on_the_true_model():
    hold = 100
    slow, fast = true_model("TwoBarLinkage", TS * hold), true_model("TwoBarLinkage", TS)
    A, B = to_fast_rate(slow.A, slow.B, TS * hold, TS)
    assert np.max(np.abs(A - fast.A)) < 1e-12 and np.max(np.abs(B - fast.B)) < 1e-12


def test_decimated_held_data_obey_the_zoh_model_at_the_hold_rate():
    hold = 50
    record = run_excitation("TwoMass", 2.0, 1.0, seed=4, hold=hold)
    u, y, ts_h = exp.preprocess(record)
    assert ts_h == pytest.approx(TS * hold)
    # The hold is exact: u is constant over each interval.
    held = record.u[record.rest_steps:-1].reshape(-1, hold, 2)   # the last row starts a new hold
    assert np.all(held == held[:, :1])
    slow = true_model("TwoMass", ts_h)
    _, y_model, _ = scipy.signal.dlsim((slow.A, slow.B, slow.C_acc, slow.D_acc, ts_h), u)
    assert np.max(np.abs(y - y_model)) / np.max(np.abs(y)) < 1e-8


def test_interval_means_obey_the_averaged_model_at_the_hold_rate():
    hold = 50
    record = run_excitation("TwoMass", 2.0, 1.0, seed=4, hold=hold)
    u, y, ts_h = exp.preprocess(record, decimation="average")
    slow, fast = true_model("TwoMass", ts_h), true_model("TwoMass", TS)
    M, P = interval_average(fast.A, fast.B, hold)
    _, y_model, _ = scipy.signal.dlsim(
        (slow.A, slow.B, fast.C_acc @ M, fast.D_acc + fast.C_acc @ P, ts_h), u)
    assert np.max(np.abs(y - y_model)) / np.max(np.abs(y)) < 1e-8
    C, D = output_map_from_average(fast.A, fast.B, fast.C_acc @ M,
                                   fast.D_acc + fast.C_acc @ P, hold)
    assert np.allclose(C, fast.C_acc, rtol=1e-10) and np.allclose(D, fast.D_acc, atol=1e-12)


def test_rotation_and_rest_bias_removal():
    plain = run_excitation("TwoBarLinkage", 0.5, 0.1, seed=2, hold=10)
    biased = run_excitation("TwoBarLinkage", 0.5, 0.1, seed=2, hold=10,
                            start_values={"acc_gravity": True})
    y_plain = exp.cartesian_accelerations(plain)
    # Vectorized (6.14) equals the master's block, sample by sample.
    block = accelerometer_rotation()
    steps = BlockSteps(block, plain.ts)
    for k in (0, 1234, 5999):
        block.u[:] = [plain.outputs[n][k] for n in block.inputs]
        steps.output(k)
        assert np.allclose(block.y, y_plain[k], rtol=0, atol=1e-12)
    # A real accelerometer's 1 g pickup, measured at rest, is removed exactly.
    y_raw = exp.cartesian_accelerations(biased)
    assert np.allclose(y_raw[:biased.rest_steps].mean(axis=0), [0.0, 9.81], atol=1e-9)
    assert np.max(np.abs(exp.preprocess(biased)[1] - exp.preprocess(plain)[1])) < 1e-9


@pytest.mark.parametrize("kwargs, message", [
    ({"duration": 0.0123}, "not a whole multiple of the hold"),
    ({"amplitude": 0.0}, "amplitude must be positive"),
    ({"hold": 0}, "hold must be at least 1"),
])
def test_experiment_refuses_bad_settings(kwargs, message):
    settings = {"plant": "TwoMass", "duration": 1.0, "amplitude": 1.0, "hold": 10, **kwargs}
    with pytest.raises(ValueError, match=message):
        run_excitation(**settings)


def test_exact_compliance_refuses_an_integrator():
    A_c = np.array([[0.0, 1.0], [0.0, -1.0]])     # a rigid-body mode: no finite compliance
    A, B = c2d(A_c, np.array([[0.0], [1.0]]), TS)
    with pytest.raises(ValueError, match="singular"):
        compliance_exact(A, B, np.array([[0.0, -1.0]]), TS)


def test_cli_writes_model_plots_and_json(tmp_path, capsys):
    from cosim.cli import main
    out, sv, bode = tmp_path / "m.json", tmp_path / "sv.png", tmp_path / "bode.png"
    code = main(["identify", "TwoMass", "--excitation", "white", "--hold", "100", "--duration",
                 "20", "--horizon", "20",
                 "-o", str(out), "--plot", str(sv), "--bode", str(bode), "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["order"] == 4 and report["inertance"]["hinf_relative"] < 1e-3
    model = load_model(out)
    assert model.provenance["path"].startswith("multi-rate")
    assert model.provenance["validation"]["compliance"]["hinf_relative"] < 1e-3
    assert sv.stat().st_size > 1000 and bode.stat().st_size > 1000


def test_cli_names_a_bad_plant(capsys):
    from cosim.cli import main
    assert main(["identify", "ThreeBar", "-o", "/dev/null"]) == 2
    assert "unknown plant 'ThreeBar'" in capsys.readouterr().err


def test_cli_takes_plant_and_parameters_from_a_system_file(tmp_path, capsys):
    from cosim.cli import main
    system = tmp_path / "heavy.toml"
    system.write_text('step_size = 1e-4\nconnections = []\n\n[blocks.plant]\n'
                      'file = "TwoMass.fmu"\nparameters = { m2 = 3.0 }\n')
    out = tmp_path / "m.json"
    assert main(["identify", str(system), "--excitation", "white", "--hold", "100", "--duration",
                 "20", "--horizon", "20", "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    # Validated against the linearization with m2 = 3 kg: its modes moved, and match.
    assert report["inertance"]["hinf_relative"] < 1e-3
    assert report["modes"][0]["f_true_hz"] < 1.4904 - 0.05
    assert load_model(out).provenance["experiment"]["start_values"] == {"m2": 3.0}


@pytest.mark.parametrize("plant", ["TwoMass", "TwoBarLinkage"])
def test_zero_dc_inertance_is_the_true_feedthrough(plant):
    """The identity the identification enforces, D_acc = -C_acc (I - A)^-1 B, holds for the
    FMUs' exact models (their accelerations are the positions' second derivatives)."""
    m = true_model(plant, 1e-4)
    D = zero_dc_inertance(m.A, m.B, m.C_acc)
    assert np.max(np.abs(D - m.D_acc)) <= 1e-6 * np.max(np.abs(m.D_acc))
