"""A real accelerometer, end to end through the CLI: it senses 1 g and has biases and
noise.  The identification measures the rest reading (model.json's acc_offset), the
design carries it into the controller (input_offset), the controller subtracts it; the
test computes no offset.  Tracking must be within 1 point of the ideal sensor's.

Scale errors are not in this test: no acceleration-only identification can tell a
sensor scale error from the plant's gain, so the compliance, and with it the
tracking, carries it (docs/lqg.md, "Real accelerometers", gives the figures).
"""
import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.files.examples import EXAMPLES
from traces.reader import read

REAL = ("acc_gravity = true, acc_n_bias = 0.05, acc_t_bias = -0.03, acc_noise_std = 1e-4, "
        "acc_noise_seed = 3")


def system_file(folder, name, parameters):
    """The bundled linkage closed loop, Jacobi-coupled, with these plant parameters."""
    text = (EXAMPLES / "linkage_closed_loop.toml").read_text()
    text = text.replace('file = "TwoBarLinkage.fmu"',
                        f'file = "TwoBarLinkage.fmu"\nparameters = {{ {parameters} }}' if parameters
                        else 'file = "TwoBarLinkage.fmu"')
    text = text.replace('file = "linkage_controller.json"', f'file = "{name}_controller.json"')
    assert text.count('coupling = "gauss-seidel"') == 1
    text = text.replace('coupling = "gauss-seidel"', 'coupling = "jacobi"')
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def identify_design_run(folder, name, parameters, capsys):
    system = system_file(folder, name, parameters)
    model, controller = folder / f"{name}_model.json", folder / f"{name}_controller.json"
    trace = folder / f"{name}.mcap"
    assert main(["identify", str(system), "-o", str(model), "--json"]) == 0
    assert main(["design", str(model), "-o", str(controller)]) == 0
    assert main(["run", str(system), "--trace", str(trace)]) == 0
    capsys.readouterr()
    t = read(trace)
    tip = np.column_stack([t.series(f"plant.{p}")[1] for p in ("X", "Y")])
    r = np.column_stack([t.series(f"reference.r{i}")[1] for i in (1, 2)])
    e, last = tip - tip[0] - r, slice(-10000, None)
    error = np.sqrt(np.mean(e[last] ** 2, axis=0) / np.mean(r[last] ** 2, axis=0))
    return error, json.loads(model.read_text()), json.loads(controller.read_text())


@pytest.mark.slow
def test_gravity_bias_and_noise_track_like_an_ideal_sensor(tmp_path, capsys):
    ideal, _, _ = identify_design_run(tmp_path, "ideal", "", capsys)
    real, model, controller = identify_design_run(tmp_path, "real", REAL, capsys)
    # the rest reading holds 1 g, rotated into the Cartesian y_acc2, plus the biases
    assert model["acc_offset"][1] == pytest.approx(9.81, abs=0.1)
    assert controller["input_offset"][:2] == model["acc_offset"]
    assert np.all(ideal < 0.10)
    assert np.all(np.abs(real - ideal) <= 0.01), (real, ideal)
