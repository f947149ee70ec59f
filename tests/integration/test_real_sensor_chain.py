"""A real accelerometer through the whole chain, as a user runs it (issue 30's acceptance):
the bundled identification file with the sensor's parameters added to its plant block
and no other option; ``cosim design``; ``cosim export-controller``; a 10 s run under
Jacobi coupling with that FMU and the same sensor in the loop.  The sensor senses 1 g
(the linkage) and biases, with MEMS noise of 0.03 m/s^2 per sample.

The tracking is compared with today's default design (the fictitious D_2) on the
plant's exact linearization, co-simulated under the same noise (noise alone: that design
knows no rest reading to subtract): the chain from identified data must do no worse,
plus 1 point."""
import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.files.examples import EXAMPLES
from traces.reader import read

SIGMA = 0.03
PLANTS = {
    "linkage": {"fmu": "TwoBarLinkage.fmu", "order": 6, "positions": ("X", "Y"),
                "sensor": f"acc_gravity = true, acc_n_bias = 0.05, acc_t_bias = -0.03, "
                          f"acc_noise_std = {SIGMA}",
                "commands": ([1e-3, 2e-3], [6.36, 3.18]), "rotation": True},
    "two_mass": {"fmu": "TwoMass.fmu", "order": 4, "positions": ("x1", "x2"),
                 "sensor": f"acc1_bias = 0.05, acc2_bias = -0.03, acc_noise_std = {SIGMA}",
                 "commands": ([1e-3, 1e-3], [1.0, 2.0]), "rotation": False},
}


def with_sensor(text, plant):
    spec = PLANTS[plant]
    return text.replace(f'file = "{spec["fmu"]}"',
                        f'file = "{spec["fmu"]}"\nparameters = {{ {spec["sensor"]} }}', 1)


def loop_file(folder, plant, controller, name, sensor):
    """A 10 s Jacobi loop of the plant (with the ``sensor`` parameters and another noise
    seed) and ``controller`` (an FMU or a controller file; the linkage's FMU computes
    (6.14))."""
    spec = PLANTS[plant]
    amplitudes, frequencies = spec["commands"]
    if spec["rotation"] and str(controller).endswith(".fmu"):
        wires = ["plant.acc_n -> controller.acc_n", "plant.acc_t -> controller.acc_t",
                 "plant.theta1 -> controller.theta1", "plant.theta2 -> controller.theta2"]
        blocks = ""
    elif spec["rotation"]:
        wires = ["plant.acc_n -> rotation.acc_n", "plant.acc_t -> rotation.acc_t",
                 "plant.theta1 -> rotation.theta1", "plant.theta2 -> rotation.theta2",
                 "rotation.y_acc1 -> controller.y_acc1", "rotation.y_acc2 -> controller.y_acc2"]
        blocks = '[blocks.rotation]\ntype = "rotation"\n'
    else:
        wires = ["plant.acc1 -> controller.y_acc1", "plant.acc2 -> controller.y_acc2"]
        blocks = ""
    wires += ["reference.r1 -> controller.r1", "reference.r2 -> controller.r2",
              "controller.u1 -> plant.u1", "controller.u2 -> plant.u2"]
    path = folder / f"{name}.toml"
    path.write_text(
        'step_size = 1e-4\ncoupling = "jacobi"\nstop_time = 10.0\nconnections = [\n'
        + "".join(f'  "{w}",\n' for w in wires) + "]\n"
        f'[blocks.plant]\nfile = "{spec["fmu"]}"\n'
        f'parameters = {{ {sensor}, acc_noise_seed = 7 }}\n'
        f'[blocks.controller]\nfile = "{controller}"\n{blocks}'
        '[blocks.reference]\ntype = "signal"\n'
        + "".join(f'r{i + 1} = {{ kind = "sines", amplitudes = [{a}], frequencies = [{f}], '
                  f'unit = "m" }}\n' for i, (a, f) in enumerate(zip(amplitudes, frequencies))))
    return path


def tracking(folder, plant, name):
    """RMS(e) / RMS(r) over the last second of the run of ``name``.toml, per position."""
    trace = folder / f"{name}.mcap"
    assert main(["run", str(folder / f"{name}.toml"), "--trace", str(trace)]) == 0
    t = read(trace)
    tip = np.column_stack([t.series(f"plant.{p}")[1] for p in PLANTS[plant]["positions"]])
    r = np.column_stack([t.series(f"reference.r{i}")[1] for i in (1, 2)])
    e, last = tip - tip[0] - r, slice(-10000, None)
    return np.sqrt(np.mean(e[last] ** 2, axis=0) / np.mean(r[last] ** 2, axis=0))


@pytest.mark.slow
@pytest.mark.parametrize("plant", list(PLANTS))
def test_the_chain_holds_with_a_real_accelerometer(plant, tmp_path, capsys):
    spec = PLANTS[plant]
    experiment = tmp_path / "identification.toml"
    experiment.write_text(with_sensor((EXAMPLES / f"{plant}_identification.toml").read_text(),
                                      plant))
    model = tmp_path / "model.json"
    assert main(["identify", str(experiment), "-o", str(model), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["order"] == spec["order"], report["order_reason"]
    compliance = report["linearization"]["compliance"]
    assert max(compliance["at"].values()) <= 0.01, compliance
    assert compliance["pointwise_max"] <= 0.05, compliance
    saved = json.loads(model.read_text())
    assert saved["noise"] == pytest.approx([SIGMA, SIGMA], rel=0.1)
    # the experiment, its validation included, lasts at most 120 s
    seconds = saved["provenance"]["experiment"]["duration"] + 2 * saved["provenance"][
        "experiment"]["rest_s"] + saved["provenance"]["experiment"]["period_steps"] * 1e-4
    assert seconds <= 120.0

    controller, fmu = tmp_path / "controller.json", tmp_path / "controller.fmu"
    assert main(["design", str(model), "-o", str(controller)]) == 0
    assert main(["export-controller", str(controller), "-o", str(fmu)]
                + (["--rotation"] if spec["rotation"] else [])) == 0
    loop_file(tmp_path, plant, fmu.name, "identified", spec["sensor"])
    ours = tracking(tmp_path, plant, "identified")

    default = tmp_path / "default_controller.json"
    assert main(["design", spec["fmu"][:-4], "-o", str(default)]) == 0
    loop_file(tmp_path, plant, default.name, "default", f"acc_noise_std = {SIGMA}")
    today = tracking(tmp_path, plant, "default")
    capsys.readouterr()
    assert np.all(ours <= today + 0.01), (ours, today)


@pytest.mark.slow
def test_the_stated_compliance_bound_covers_the_true_error():
    """On the two-mass, over 20 experiments (excitation and noise seeds), the compliance's
    stated 95 % bound at each command covers the error against the FMU's linearization in
    at least 18."""
    from controllers.validation import validation_report
    from cosim.workflows.identification import plant_system, run_and_estimate
    from cosim.workflows.linearize import true_model
    truth = true_model("TwoMass", 1e-4)
    covered = np.zeros(2, int)
    for seed in range(20):
        system = plant_system("TwoMass", parameters={"acc_noise_std": SIGMA,
                                                     "acc_noise_seed": seed})
        model, _, _ = run_and_estimate(system, seed=seed)
        error = validation_report(model, truth, "TwoMass", [1.0, 2.0]).compliance.at
        bound = model.provenance["uncertainty"]["at"]
        covered += [error[f] <= bound[f]["q95"] for f in ("1 Hz", "2 Hz")]
    assert np.all(covered >= 18), covered
