"""System files: a vendor's plant swapped in by editing only the TOML, the scale
and offset mapping, and a clear error for each bad input."""
import re
import shutil
import zipfile

import numpy as np
import pytest

from cosim.files.examples import EXAMPLES
from cosim.master.simulator import simulate
from cosim.files.system import SystemFileError, load_system_file

#: The "vendor's" names for the linkage's variables (a renamed copy of our FMU).
VENDOR_NAMES = {"u1": "tau[1]", "u2": "tau[2]", "theta1": "q[1]", "theta2": "q[2]",
                "acc_n": "tipAccel.n", "acc_t": "tipAccel.t", "X": "tip.x", "Y": "tip.y"}


def rewrite_fmu(source, target, edit):
    """Copy an FMU with its modelDescription.xml passed through ``edit(text) -> text``."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return target


def rename(text):
    for ours, theirs in VENDOR_NAMES.items():
        text = text.replace(f'name="{ours}"', f'name="{theirs}"')
    return text


def open_loop(tmp_path, plant_table):
    """The bundled linkage open-loop example with its [blocks.plant] table replaced."""
    text = (EXAMPLES / "linkage_open_loop.toml").read_text()
    text = re.sub(r"\[blocks\.plant\].*?(?=\n\[)", plant_table.strip(), text, flags=re.S)
    path = tmp_path / "system.toml"
    path.write_text(text.replace("stop_time = 5.0", "stop_time = 0.5"))
    return path


def run(path):
    system = load_system_file(path)
    return simulate(system.build(), system.step_size, system.stop_time)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, linkage):
    folder = tmp_path_factory.mktemp("baseline")
    shutil.copy(linkage, folder / "TwoBarLinkage.fmu")
    return run(open_loop(folder, '[blocks.plant]\nfile = "TwoBarLinkage.fmu"\n'))


def test_a_vendor_fmu_with_other_names_runs_by_editing_only_the_toml(tmp_path, linkage,
                                                                      baseline):
    rewrite_fmu(linkage, tmp_path / "Vendor.fmu", rename)
    mapping = "\n".join(f'{ours} = "{theirs}"' for ours, theirs in VENDOR_NAMES.items())
    result = run(open_loop(tmp_path, f'[blocks.plant]\nfile = "Vendor.fmu"\n'
                                     f'[blocks.plant.mapping]\n{mapping}\n'))
    assert result.columns == baseline.columns
    np.testing.assert_array_equal(result.values, baseline.values)


def test_scale_and_offset_convert_in_both_directions(tmp_path, linkage, baseline):
    shutil.copy(linkage, tmp_path / "TwoBarLinkage.fmu")
    # port = scale * variable + offset.  Input u1 at scale 0.5: the FMU gets twice
    # the port's value, so the excitation is halved (exactly: powers of two).
    text = open_loop(tmp_path, '''[blocks.plant]
file = "TwoBarLinkage.fmu"
[blocks.plant.mapping]
u1 = { variable = "u1", scale = 0.5 }
X = { variable = "X", scale = 1000.0, offset = -5.0, unit = "mm" }
''').read_text()
    text = text.replace('std = 1.0, seed = 1', 'std = 0.5, seed = 1')
    (tmp_path / "scaled.toml").write_text(text)
    result = run(tmp_path / "scaled.toml")
    np.testing.assert_array_equal(result["plant.Y"], baseline["plant.Y"])
    np.testing.assert_allclose(result["plant.X"], 1000.0 * baseline["plant.X"] - 5.0,
                               rtol=1e-15, atol=1e-12)
    assert load_system_file(tmp_path / "scaled.toml").build(only=["plant"])["plant"].units["X"] == "mm"


def test_an_input_offset_is_taken_off_before_the_fmu(tmp_path, linkage, baseline):
    """u2 = 1 * variable + 0.25: the FMU gets u2 - 0.25, so a port held at 0.25 N.m
    gives the unexcited plant the same torque as the baseline's zero."""
    shutil.copy(linkage, tmp_path / "TwoBarLinkage.fmu")
    text = open_loop(tmp_path, '''[blocks.plant]
file = "TwoBarLinkage.fmu"
[blocks.plant.mapping]
u2 = { variable = "u2", offset = 0.25 }
''').read_text()
    line = next(l for l in text.splitlines() if l.startswith('u2 = { kind = "white"'))
    (tmp_path / "offset.toml").write_text(text.replace(line, 'u2 = { kind = "constant", value = 0.25 }'))
    (tmp_path / "plain.toml").write_text(
        text.replace(line, 'u2 = { kind = "constant", value = 0.0 }').replace(
            'u2 = { variable = "u2", offset = 0.25 }', ""))
    np.testing.assert_array_equal(run(tmp_path / "offset.toml")["plant.X"],
                                  run(tmp_path / "plain.toml")["plant.X"])


@pytest.mark.parametrize("table, message", [
    ('file = "TwoBarLinkage.fmu"\n[blocks.plant.mapping]\nacc_n = "acc_nn"',
     r"no variable 'acc_nn'.*acc_n"),
    ('file = "TwoBarLinkage.fmu"\n[blocks.plant.mapping]\nX = "a1"',
     r"'a1' has causality 'parameter'.*Outputs of TwoBarLinkage: theta1, theta2"),
    ('file = "TwoBarLinkage.fmu"\noutputs = ["theta1", "u1"]',
     r"'u1' has causality 'input', so it cannot be an output port"),
    ('file = "TwoBarLinkage.fmu"\nparamters = {}', r"unknown key\(s\) paramters.*parameters"),
    ('file = "Missing.fmu"', r"file 'Missing.fmu' not found.*TwoBarLinkage"),
    ('type = "plant"', r"unknown type 'plant'; valid types: fmu, state_space"),
    ('file = "TwoBarLinkage.fmu"\nparameters = { Kp9 = 1.0 }',
     r"blocks.plant.parameters: .*no variable 'Kp9'.*Kp1"),
    ('file = "TwoBarLinkage.fmu"\nparameters = { X = 1.0 }',
     r"'X' has causality 'output'; only parameters and inputs take start values"),
    ('file = "TwoBarLinkage.fmu"\n[blocks.plant.mapping]\nacc_n = "acc_t"',
     r"output port\(s\) acc_n named twice"),
])
def test_bad_blocks_get_errors_that_list_the_valid_names(tmp_path, table, message):
    path = open_loop(tmp_path, f"[blocks.plant]\n{table}\n")
    with pytest.raises(SystemFileError, match=message) as error:
        load_system_file(path).build()
    assert str(error.value).count(str(path)) == 1  # the file named once, first
    assert str(error.value).startswith(str(path))


@pytest.mark.parametrize("signal, message", [
    ('{ kind = "white", std = 1.0, sed = 1, hold = 50 }', r"a 'white' signal has unknown key\(s\) sed.*seed"),
    ('{ kind = "white", seed = 1 }', r"a 'white' signal needs std"),
    ('1.0', r"a signal is a table"),
    ('{ kind = "sine", amplitudes = [1.0], frequencies = [1.0] }', r"unknown signal kind 'sine'"),
])
def test_bad_signals_are_refused_when_the_file_is_built(tmp_path, signal, message):
    path = open_loop(tmp_path, '[blocks.plant]\nfile = "TwoBarLinkage.fmu"\n')
    text = path.read_text()
    line = next(l for l in text.splitlines() if l.startswith('u1 = { kind = "white"'))
    path.write_text(text.replace(line, f"u1 = {signal}"))
    with pytest.raises(SystemFileError, match=r"blocks.excitation: excitation.u1: " + message):
        load_system_file(path).build()


def test_a_controller_at_another_sample_time_is_refused(tmp_path):
    text = (EXAMPLES / "two_mass_closed_loop.toml").read_text()
    shutil.copy(EXAMPLES / "two_mass_controller.json", tmp_path)
    path = tmp_path / "system.toml"
    path.write_text(text.replace("step_size = 1e-4", "step_size = 2e-4"))
    with pytest.raises(SystemFileError, match=r"blocks.controller: two_mass_controller.json has "
                                              r"the sample time 0.0001 s, but step_size is "
                                              r"0.0002 s"):
        load_system_file(path).build()


def test_the_trace_table_takes_a_path_relative_to_the_file(tmp_path):
    path = open_loop(tmp_path, '[blocks.plant]\nfile = "TwoBarLinkage.fmu"\n')
    path.write_text(path.read_text() + '\n[trace]\npath = "run.mcap"\n')
    assert load_system_file(path).trace["path"] == str(tmp_path / "run.mcap")
    path.write_text(path.read_text().replace('path = "run.mcap"', 'pth = "run.mcap"'))
    with pytest.raises(SystemFileError, match=r"unknown key\(s\) pth in \[trace\]"):
        load_system_file(path)


def test_a_connection_into_an_output_or_a_missing_input_is_refused(tmp_path):
    path = open_loop(tmp_path, '[blocks.plant]\nfile = "TwoBarLinkage.fmu"\n')
    text = path.read_text()
    path.write_text(text.replace('"excitation.u1 -> plant.u1"', '"excitation.u1 -> plant.X"'))
    with pytest.raises(SystemFileError, match=r"no input port 'X'. Its inputs: u1, u2"):
        load_system_file(path).build()
    path.write_text(text.replace('"excitation.u2 -> plant.u2",', ""))
    with pytest.raises(SystemFileError, match=r"Unconnected inputs: plant.u2"):
        load_system_file(path).build()
    path.write_text(text.replace('"excitation.u1 -> plant.u1"', '"excitation.u1 => plant.u1"'))
    with pytest.raises(SystemFileError, match=r"not of the form \"block.output -> block.input\""):
        load_system_file(path)


def test_an_fmu_without_co_simulation_is_integrated_as_its_own_co_simulation_steps(
        tmp_path, linkage, baseline):
    """The linkage offered as Model Exchange only: the master's RK4 at the FMU's own
    internal step (1e-4 s, one step per communication step) is a second implementation
    of its Co-Simulation interface's RK4, so the two runs agree to rounding (sensor noise
    off: Model Exchange outputs are noise-free)."""
    rewrite_fmu(linkage, tmp_path / "MeOnly.fmu",
                lambda t: re.sub(r"<CoSimulation.*?</CoSimulation>", "", t, flags=re.S))
    result = run(open_loop(tmp_path, '[blocks.plant]\nfile = "MeOnly.fmu"\nsolver = "rk4"\n'
                                     'max_step = 1e-4\n'))
    for port in ("plant.theta1", "plant.theta2"):
        assert np.max(np.abs(baseline[port])) > 1e-4  # the excitation moves the arm
        assert np.max(np.abs(result[port] - baseline[port])) <= 1e-12, port


def test_a_step_the_fmu_cannot_take_is_refused_before_the_run(tmp_path, linkage):
    def fixed_step(text):
        text = text.replace('canHandleVariableCommunicationStepSize="true"',
                            'canHandleVariableCommunicationStepSize="false"')
        return re.sub(r'stepSize="[^"]*"', 'stepSize="0.001"', text)
    rewrite_fmu(linkage, tmp_path / "Fixed.fmu", fixed_step)
    with pytest.raises(SystemFileError, match=r"cannot vary its step.*0.001 s.*step_size is "
                                              r"0.0001 s. Set step_size = 0.001"):
        load_system_file(open_loop(tmp_path, '[blocks.plant]\nfile = "Fixed.fmu"\n')).build()


def test_top_level_errors(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('stop_time = 1.0\n[blocks.a]\ntype = "rotation"\n')
    with pytest.raises(SystemFileError, match="no step_size"):
        load_system_file(path)
    path.write_text('step_size = -1\n[blocks.a]\ntype = "rotation"\n')
    with pytest.raises(SystemFileError, match="step_size = -1; it must be a positive"):
        load_system_file(path)
    path.write_text('step_size = 1e-4\nstep = 1\n[blocks.a]\ntype = "rotation"\n')
    with pytest.raises(SystemFileError, match=r"unknown key\(s\) step in the top level"):
        load_system_file(path)
    path.write_text('step_size = 1e-4\n[blocks.a\n')
    with pytest.raises(SystemFileError, match="not valid TOML"):
        load_system_file(path)


@pytest.mark.parametrize("example", sorted(p.stem for p in EXAMPLES.glob("*.toml")))
def test_every_bundled_example_runs(example):
    system = load_system_file(EXAMPLES / f"{example}.toml")
    result = simulate(system.build(), system.step_size, 0.05)
    assert result.complete and np.all(np.isfinite(result.values))


def test_cli_bad_settings_exit_2_with_the_file_named(tmp_path, capsys):
    from cosim.cli import main
    path = open_loop(tmp_path, '[blocks.plant]\nfile = "TwoBarLinkage.fmu"\n'
                               'parameters = { m1 = -1.0 }\n')
    assert main(["run", str(path)]) == 2  # refused by the FMU at initialization
    err = capsys.readouterr().err
    assert str(path) in err and "m1" in err and "could not start" in err
    assert main(["run", str(path), "--stop-time", "0.00005"]) == 2
    assert "positive whole multiple" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="2"):  # argparse refuses it: not > 0
        main(["run", str(path), "--stop-time", "0"])
    assert "--stop-time: 0: give a finite number > 0" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["paper", "-o", str(tmp_path / "file")]) == 2
    assert "file" in capsys.readouterr().err


def test_replay_refuses_a_controller_at_another_sample_time(tmp_path, capsys):
    from controllers.controller_file import load_controller
    from cosim.cli import main
    shutil.copy(EXAMPLES / "two_mass_controller.json", tmp_path)
    system = tmp_path / "closed.toml"
    system.write_text((EXAMPLES / "two_mass_closed_loop.toml").read_text())
    assert main(["run", str(system), "--stop-time", "0.01", "--trace", str(tmp_path / "r.mcap")]) == 0
    slow = load_controller(tmp_path / "two_mass_controller.json")
    slow.ts = 2e-4
    slow.save(tmp_path / "slow.json")
    assert main(["replay", str(tmp_path / "r.mcap"), "--block",
                 f"controller={tmp_path / 'slow.json'}"]) == 2
    assert "sample time is 0.0002 s" in capsys.readouterr().err
