"""A vendor's plant as it comes (issue 12): identify -> design -> export-controller ->
closed loop with the command line and system files alone.

The plant is tests/data/vendor_fmu (another FMI implementation than ours, Co-Simulation
only, a fixed internal step, joint friction, other masses and lengths, degrees, an
IMU in gn with the 1 g pickup and a bias, the tip in mm, its own variable names).
The truth is its exact linearization, derived in Python from its equations
(tests/support/vendor_arm.py): the same design computed on it must track as the design
on the identified model does.
"""
import json
import re
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from support import DATA, vendor_arm
from controllers.analysis import frequency_response
from controllers.model import load_model
from cosim.master import native
from traces.reader import read

SOURCES = DATA / "vendor_fmu"
COMMANDS_HZ = (6.36, 3.18)  # X and Y, as in vendor_closed_loop.toml


def cosim(*args, cwd):
    out = subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=cwd,
                         capture_output=True, text=True)
    assert out.returncode == 0, f"cosim {' '.join(map(str, args))}:\n{out.stderr}"
    return out.stdout


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """The whole chain from the CLI, and the same design on the exact model."""
    folder = tmp_path_factory.mktemp("vendor")
    vendor_arm.build(folder)
    for name in ("vendor_identification.toml", "vendor_closed_loop.toml"):
        shutil.copy(SOURCES / name, folder / name)
    report = json.loads(cosim("identify", "vendor_identification.toml", "-o", "model.json",
                              "--json", cwd=folder))
    cosim("design", "model.json", "-o", "identified.json", cwd=folder)
    cosim("export-controller", "identified.json", "-o", "VendorLqg.fmu", cwd=folder)
    vendor_arm.exact_model(1e-4).save(folder / "exact_model.json")
    cosim("design", "exact_model.json", "-o", "exact.json", cwd=folder)
    loop = (folder / "vendor_closed_loop.toml").read_text()
    runs = {}
    for controller in ("identified.json", "VendorLqg.fmu", "exact.json"):
        system = folder / f"loop_{controller}.toml"
        system.write_text(loop.replace('file = "controller.json"', f'file = "{controller}"'))
        cosim("run", system.name, "--trace", f"{controller}.mcap", cwd=folder)
        runs[controller] = read(folder / f"{controller}.mcap")
    return folder, report, runs


def tracking(trace):
    """RMS(e)/RMS(r) per tip axis over the last second; e = (X - X(0)) - r [m]."""
    errors = []
    for position, reference in (("plant.X", "reference.r1"), ("plant.Y", "reference.r2")):
        tip, r = trace.series(position)[1], trace.series(reference)[1]
        last = slice(-10000, None)
        errors.append(np.sqrt(np.mean((tip - tip[0] - r)[last] ** 2) / np.mean(r[last] ** 2)))
    return np.array(errors)


@pytest.mark.slow  # the vendor chain: identify, design, export, run (~25 s)
def test_the_identified_design_tracks_within_two_points_of_the_exact_design(chain):
    _, _, runs = chain
    identified, exact = tracking(runs["identified.json"]), tracking(runs["exact.json"])
    assert np.all(exact < 0.15)  # the design itself works on this plant
    assert np.all(np.abs(identified - exact) <= 0.02), (identified, exact)


@pytest.mark.slow  # the vendor chain: identify, design, export, run (~25 s)
def test_the_exported_controller_fmu_runs_as_its_controller_file(chain):
    _, _, runs = chain
    for port in ("plant.X", "plant.Y", "controller.u1", "controller.u2"):
        a, b = runs["VendorLqg.fmu"].series(port)[1], runs["identified.json"].series(port)[1]
        assert np.max(np.abs(a - b)) <= 1e-9 * max(1.0, np.max(np.abs(b))), port


@pytest.mark.slow  # the vendor chain: identify, design, export, run (~25 s)
def test_the_identified_compliance_is_within_two_percent_at_the_commands(chain):
    folder, _, _ = chain
    model, exact = load_model(folder / "model.json"), vendor_arm.exact_model(1e-4)
    zero = np.zeros((2, 2))
    for f in COMMANDS_HZ:
        ours = frequency_response((model.A, model.B, model.C_pos, zero), [f], model.ts)[0]
        truth = frequency_response((exact.A, exact.B, exact.C_pos, zero), [f], exact.ts)[0]
        assert np.linalg.norm(ours - truth, 2) <= 0.02 * np.linalg.norm(truth, 2), f


@pytest.mark.slow  # the vendor chain: identify, design, export, run (~25 s)
def test_the_rest_reading_is_the_1_g_pickup_and_the_rotated_bias(chain):
    folder, report, _ = chain
    measured = load_model(folder / "model.json").acc_offset
    assert np.allclose(measured, vendor_arm.exact_model(1e-4).acc_offset, rtol=1e-9, atol=1e-9)
    holdout = report["holdout"]  # the model's simulation fit on an experiment with seed 2
    assert holdout["channels"] == ["rotation.y_acc1", "rotation.y_acc2"]
    assert min(holdout["fit_percent"]) > 99.0, holdout
    # the compliance, derived from accelerations alone, against the recorded tip (97.8 %
    # and 99.2 % measured on a 20 s experiment: the arm's nonlinearity, not noise)
    assert holdout["positions"] == ["plant.X", "plant.Y"]
    assert min(holdout["position_fit_percent"]) > 95.0, holdout


def test_a_model_exchange_description_over_a_co_simulation_binary_is_refused(tmp_path):
    """The vendor arm's description rewritten to offer Model Exchange only: the master
    would integrate it (test_model_exchange.py), but its binary has no Model Exchange
    functions, which the load names."""
    fmu = vendor_arm.build(tmp_path)
    text = re.sub(r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="VendorArm"/>',
                  (SOURCES / "modelDescription.xml").read_text())
    me_only = tmp_path / "VendorArmME.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(me_only, "w") as dst:
        for item in src.namelist():
            dst.writestr(item, text if item == "modelDescription.xml" else src.read(item))
    system = tmp_path / "me.toml"
    system.write_text((SOURCES / "vendor_identification.toml").read_text().replace(
        'file = "VendorArm.fmu"', 'file = "VendorArmME.fmu"'))
    out = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(system)],
                         capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "blocks.plant" in out.stderr and "cannot load its linux64 binary" in out.stderr
    assert "undefined symbol: fmi2" in out.stderr


@pytest.mark.slow  # the vendor chain: identify, design, export, run (~25 s)
def test_the_vendor_loop_as_an_ssp_package_runs_in_libcosim_as_in_our_master(chain):
    """The vendor's plant, the exported controller and the mapping (as linear
    transformations) in one package, run by libcosim's own SSP reader."""
    import dataclasses

    from cosim.files import system as systems
    from cosim.master.simulator import simulate
    from cosim.files.ssp_export import export
    from support.external_masters import run_libcosim_ssp
    folder, _, _ = chain
    system = dataclasses.replace(systems.load_system_file(folder / "loop_VendorLqg.fmu.toml"),
                                 coupling="jacobi")
    package = export(system, folder / "vendor_loop.ssp").path
    n = 10000
    theirs = run_libcosim_ssp(package, n, ["plant.tip.x", "plant.tip.y"])
    ours = simulate(system.build(), system.step_size, n * system.step_size)
    for i, port in enumerate(("plant.X", "plant.Y")):
        assert np.max(np.abs(theirs[:, i] * 1e-3 - ours[port])) <= 1e-9, port  # mm -> m


def test_dotted_and_bracketed_vendor_names_round_trip_through_the_trace(tmp_path):
    """Unmapped vendor ports ("joint[1].torque", "imu.ax") through the diagram, a traced
    run, our reader and the official ROS 2 decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    vendor_arm.build(tmp_path)
    (tmp_path / "raw.toml").write_text(
        'step_size = 1e-4\nstop_time = 0.05\n'
        'connections = ["torque.t1 -> plant.joint[1].torque", "torque.t2 -> plant.joint[2].torque"]\n'
        '[blocks.plant]\nfile = "VendorArm.fmu"\n[blocks.torque]\ntype = "signal"\n'
        't1 = { kind = "step", time = 0.01, amplitude = 1.0 }\n'
        't2 = { kind = "constant", value = 0.0 }\n')
    cosim("run", "raw.toml", "--trace", "raw.mcap", cwd=tmp_path)
    trace = read(tmp_path / "raw.mcap")
    names = ["joint[1].angle", "joint[2].angle", "imu.ax", "imu.ay", "tip.x", "tip.y",
             "status.steps", "status.ok"]
    assert [f for f in trace.field_names() if f.startswith("plant.")] == [f"plant.{n}" for n in names]
    angle = trace.series("plant.joint[1].angle")[1]
    assert angle[0] == pytest.approx(-35.0) and angle[-1] != angle[0]  # the step moved it
    with open(tmp_path / "raw.mcap", "rb") as f:
        decoded = [m for _, c, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages() if c.topic == "/plant/outputs"]
    assert len(decoded) == len(angle)
    fields = decoded[0].__slots__ if hasattr(decoded[0], "__slots__") else vars(decoded[0])
    assert len(fields) == len(names)  # one ROS field per vendor name, none lost to a clash
    ros = [getattr(m, list(fields)[0]) for m in decoded]
    np.testing.assert_array_equal(ros, angle)


def test_integer_boolean_and_string_variables_load_set_and_record(tmp_path):
    """The arm's Integer output (internal steps), Boolean output (no divergence), Integer
    parameter (the IMU's range) and String parameter (its serial) load with no port
    list, take start values from the system file, and are recorded as float64."""
    vendor_arm.build(tmp_path)
    text = ('step_size = 1e-4\nstop_time = 0.02\n'
            'connections = ["torque.t1 -> plant.joint[1].torque", '
            '"torque.t2 -> plant.joint[2].torque"]\n'
            '[blocks.plant]\nfile = "VendorArm.fmu"\n'
            'parameters = { "imu.range" = RANGE, serial = "ARM-4711" }\n'
            '[blocks.torque]\ntype = "signal"\n'
            't1 = { kind = "constant", value = 0.0 }\nt2 = { kind = "constant", value = 0.0 }\n')
    (tmp_path / "typed.toml").write_text(text.replace("RANGE", "4"))
    summary = json.loads(cosim("run", "typed.toml", "--trace", "typed.mcap", "--json", cwd=tmp_path))
    # the C loop, calling back into Python for the typed ports' getters and setters
    assert summary["loop"] == ("C" if native.library() else "Python")
    trace = read(tmp_path / "typed.mcap")
    steps, ok = trace.series("plant.status.steps")[1], trace.series("plant.status.ok")[1]
    np.testing.assert_array_equal(steps, 4 * np.arange(len(steps)))  # 4 RK4 steps of 25 us each
    assert np.all(ok == 1.0)
    # a Boolean output feeds another FMU's Real input, as 1.0
    wired = text.replace("RANGE", "4").replace(
        'connections = [', 'connections = ["plant.status.ok -> mass.u1", "torque.t2 -> mass.u2", ')
    (tmp_path / "wired.toml").write_text(wired + '[blocks.mass]\nfile = "TwoMass.fmu"\n')
    summary = json.loads(cosim("run", "wired.toml", "--json", cwd=tmp_path))
    assert summary["complete"] and summary["final"]["mass.x1"] < 0.0  # pushed by u1 = 1 N
    (tmp_path / "bad.toml").write_text(text.replace("RANGE", "0"))
    out = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "bad.toml"], cwd=tmp_path,
                         capture_output=True, text=True)
    assert out.returncode == 2 and "Integer 1 cannot be set to 0" in out.stderr, out.stderr
