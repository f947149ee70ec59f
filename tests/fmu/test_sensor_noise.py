"""LQG from the measured accelerometer noise (controllers.sensor_noise): its figures
against simulations of the same linear systems driven by white noise, and the design's
choices through the CLI."""
import dataclasses
import json

import numpy as np
import pytest
import scipy.signal

from controllers import analysis, lqg, sensor_noise
from controllers.model import load_model
from cosim.cli import main
from cosim.workflows.linearize import true_model

TS = 1e-4


@pytest.fixture(scope="module")
def two_mass():
    return true_model("TwoMass", TS)


def impulse_energy(A, B, C, doublings=22):
    """(outputs,): sum_k |C A^k B|^2 over k < 2^doublings steps (2^22 of 1e-4 s: 7 min),
    each output's stationary variance for unit white inputs, in the time domain: the sum
    P_N of A^k B B^T A^k^T doubled as P_2N = P_N + A^N P_N A^N^T."""
    P, power = B @ B.T, A.copy()
    for _ in range(doublings):
        P, power = P + power @ P @ power.T, power @ power
    return np.diag(C @ P @ C.T)


def test_the_inertance_h2_norm_is_the_acceleration_variance_of_white_torques(two_mass):
    """||G_acc||_2^2 per sample: |D|^2 plus the energy of the impulse response, summed in
    the time domain (the slowest mode, 4.6 s, decays long before the sum ends)."""
    energy = impulse_energy(two_mass.A, two_mass.B, two_mass.C_acc).sum()
    expected = np.sqrt(np.sum(two_mass.D_acc ** 2) + energy)
    assert sensor_noise.inertance_h2(two_mass) == pytest.approx(expected, rel=1e-4)


def test_the_jitter_is_the_position_error_of_the_noise_in_the_loop(two_mass):
    """The noise's RMS position error from the spectrum's integral, against the impulse
    response of the closed loop from the accelerometers' noise, summed in the time domain;
    and a simulation with white noise agrees within the scatter of a 30 s run (its lightly
    damped modes leave few independent samples)."""
    controller = lqg.design(two_mass, D2=0.01)        # a fast estimator: a broadband jitter
    sigma = np.array([0.03, 0.05])
    A, _, C, _ = analysis.closed_loop(two_mass, controller, "jacobi")
    B_v = np.vstack([np.zeros((A.shape[0] - controller.n_states, 2)), controller.B[:, :2]])
    exact = np.sqrt(impulse_energy(A, B_v * sigma, C))
    jitter = sensor_noise.jitter(two_mass, controller, sigma, "jacobi")
    np.testing.assert_allclose(jitter, exact, rtol=1e-3)
    w = np.random.default_rng(3).standard_normal((int(30 / TS), 2)) * sigma
    _, y, _ = scipy.signal.dlsim((A, B_v, C, np.zeros((2, 2)), TS), w)
    np.testing.assert_allclose(np.sqrt(np.mean(y[int(5 / TS):] ** 2, axis=0)), jitter,
                               rtol=0.3)


def test_the_noise_design_uses_the_measured_noise_and_keeps_the_guarantees(two_mass):
    sigma = [0.03, 0.04]
    noisy = dataclasses.replace(two_mass, noise=sigma)
    controller, noise = sensor_noise.noise_design(
        noisy, lambda d1, d2: lqg.design(noisy, D1=d1, D2=d2), sigma)
    assert controller.provenance["design"]["D2"] == np.diag(sigma).tolist()
    d1 = noise["d1"]
    # the torque noise whose accelerations add DETECTABLE of the noise variance
    assert d1 ** 2 * sensor_noise.inertance_h2(two_mass) ** 2 == pytest.approx(
        sensor_noise.DETECTABLE * np.mean(np.square(sigma)), rel=1e-9)
    assert sensor_noise.guarantees(two_mass, controller) is None
    # the fictitious default design is noisier on the same sensor
    default = lqg.design(two_mass)
    assert np.all(sensor_noise.jitter(two_mass, controller, sigma)
                  < 0.2 * sensor_noise.jitter(two_mass, default, sigma))


def test_the_design_cli_says_where_its_noise_comes_from(tmp_path, capsys, two_mass):
    measured = tmp_path / "measured.json"
    dataclasses.replace(two_mass, noise=[0.03, 0.03]).save(measured)
    assert main(["design", str(measured), "-o", str(tmp_path / "c.json"),
                 "--commands", "1e-3,1,1e-3,2"]) == 0
    out = capsys.readouterr().out
    assert "sensor noise: D_2 = diag(0.03, 0.03) m/s^2 per sample (the model's measured" in out
    assert "position jitter from the measured noise, jacobi" in out
    assert "predicted tracking error, jacobi" in out
    saved = json.loads((tmp_path / "c.json").read_text())["provenance"]["sensor_noise"]
    assert saved["sigma_m_s2"] == [0.03, 0.03] and saved["effect"]["tracking"]["jacobi"]
    assert main(["design", str(measured), "-o", str(tmp_path / "d.json"), "--d2", "0.01"]) == 0
    assert "sensor noise: D_2 = 0.01 (--d2 (fictitious))" in capsys.readouterr().out
    plain = tmp_path / "plain.json"
    two_mass.save(plain)
    assert main(["design", str(plain), "-o", str(tmp_path / "e.json")]) == 0
    assert "fictitious: the model carries no measured noise" in capsys.readouterr().out
    quiet = tmp_path / "quiet.json"
    dataclasses.replace(two_mass, noise=[1e-16, 1e-16]).save(quiet)
    assert main(["design", str(quiet), "-o", str(tmp_path / "q.json")]) == 0
    assert "below 0.0001 (noise-free data): taken as the fictitious 0.01" in \
        capsys.readouterr().out
    assert load_model(measured).noise == [0.03, 0.03]


def test_analyse_reports_the_jitter_of_the_designs_noise_or_the_one_given(tmp_path, capsys,
                                                                        two_mass):
    measured = tmp_path / "measured.json"
    dataclasses.replace(two_mass, noise=[0.03, 0.03]).save(measured)
    controller = tmp_path / "c.json"
    assert main(["design", str(measured), "-o", str(controller)]) == 0
    capsys.readouterr()
    assert main(["analyse", str(controller), "--plant", "TwoMass", "--commands",
                 "1e-3,1,1e-3,2", "--json"]) == 0
    designed = json.loads(capsys.readouterr().out)["sensor_noise"]
    assert designed["sigma_m_s2"] == [0.03, 0.03]
    assert main(["analyse", str(controller), "--plant", "TwoMass", "--noise", "0.3",
                 "--json"]) == 0
    louder = json.loads(capsys.readouterr().out)["sensor_noise"]
    np.testing.assert_allclose(louder["jitter_m"]["jacobi"],
                               10 * np.array(designed["jitter_m"]["jacobi"]), rtol=1e-9)
