"""Every bad input gets one clear message and exit code 2: no traceback, no leftover
temporary folder, the file and the field named (issue 15).  The inputs are the ones the
adversarial pass found, and more of the same kinds."""
import copy
import json
import re
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.fmi import fmus
from cosim.cli import main
from cosim.files.examples import EXAMPLES
from cosim.workflows.linearize import true_model


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A folder of good and bad input files the cases below name."""
    d = tmp_path_factory.mktemp("inputs")
    system = (EXAMPLES / "two_mass_closed_loop.toml").read_text()
    shutil.copy(EXAMPLES / "two_mass_controller.json", d)
    (d / "s.toml").write_text(system)
    files = {
        "blocks5.toml": system.split("[blocks.plant]")[0] + "blocks = 5\n",
        "connections5.toml": re.sub(r"connections = \[.*?\]\n", "connections = 5\n", system,
                                    flags=re.S),
        "trace5.toml": "trace = 5\n" + system,
        "tracepath5.toml": system + "\n[trace]\npath = 5\n",
        "amplitudes.toml": system.replace("amplitudes = [1e-3], frequencies = [1.0]",
                                          "amplitudes = [1, 2], frequencies = [1.0]"),
        "negative_std.toml": system.replace(
            'r2 = { kind = "sines", amplitudes = [1e-3], frequencies = [2.0], unit = "m" }',
            'r2 = { kind = "white", std = -1.0 }'),
        "hold0.toml": system.replace(
            'r2 = { kind = "sines", amplitudes = [1e-3], frequencies = [2.0], unit = "m" }',
            'r2 = { kind = "prbs", amplitude = 1.0, hold = 0 }'),
        "nan_amplitude.toml": system.replace("amplitudes = [1e-3], frequencies = [1.0]",
                                             "amplitudes = [nan], frequencies = [1.0]"),
        "huge.toml": system.replace("stop_time = 5.0", "stop_time = 1e6"),
        "endless.toml": system.replace("stop_time = 5.0", "stop_time = 1e308"),
        "twice.toml": system.replace('"controller.u2 -> plant.u2",',
                                     '"controller.u2 -> plant.u2", "controller.u1 -> plant.u2",'),
        "params_list.toml": system.replace('[blocks.plant]\n', '[blocks.plant]\nparameters = [1, 2]\n'),
        "mapping_str.toml": system.replace('[blocks.plant]\n', '[blocks.plant]\nmapping = "x1"\n'),
        "inputs_nums.toml": system.replace('[blocks.plant]\n', '[blocks.plant]\ninputs = [1, 2]\n'),
        "scale_big.toml": system.replace('[blocks.plant]\n', '[blocks.plant]\nmapping = { x1 = '
                                         '{ variable = "x1", scale = "big" } }\n'),
        "null.json": "null",
        "ident_seed.toml": (EXAMPLES / "two_mass_identification.toml").read_text().replace(
            "[identification]\n", "[identification]\nseed = 1.5\n"),
        "provenance_str.json": json.dumps({**json.loads(
            (EXAMPLES / "two_mass_controller.json").read_text()), "provenance": "mine"}),
        "not_a_zip.fmu": "not a zip",
        "stop_true.toml": system.replace("stop_time = 5.0", "stop_time = true"),
        "start_late.toml": "start_time = 9.0\n" + system,
        "start_late2.toml": "start_time = 1.0\n" + system,
        "start_text.toml": 'start_time = "soon"\n' + system,
        "camp_start.toml": 'system = "start_late2.toml"\nstop_time = 2.0\nsamples = 1\n'
                           '[vary]\n"blocks.plant.parameters.m2" = { uniform = [1.8, 2.2] }\n',
        "hold_huge.toml": system.replace(
            'r2 = { kind = "sines", amplitudes = [1e-3], frequencies = [2.0], unit = "m" }',
            'r2 = { kind = "white", std = 1.0, hold = 1000000000000000000 }'),
        "ts_big.json": json.dumps({**true_model("TwoMass", 1e-4).to_dict(), "ts": "big"}),
        "nolinux.toml": system.replace('file = "TwoMass.fmu"', 'file = "NoLinux.fmu"'),
        "model5.json": "5",
        "not_json.json": "{",
    }
    for name, text in files.items():
        (d / name).write_text(text)
    (d / "binary.json").write_bytes(bytes(range(128, 256)))
    shutil.copy(Path(__file__).resolve().parents[1] / "data" / "reference_fmus" / "fmi2"
                / "Dahlquist.fmu", d)
    with zipfile.ZipFile(fmus.path("TwoMass")) as z, zipfile.ZipFile(d / "NoLinux.fmu", "w") as o:
        for info in z.infolist():
            if "binaries/" not in info.filename:
                o.writestr(info, z.read(info))
    model = true_model("TwoMass", 1e-4)
    for name, change in {"no_acc": {"C_acc": 0, "D_acc": 0}, "no_b": {"B": 0},
                         "no_pos": {"C_pos": 0}, "flipped": {"B": -1}}.items():
        m = copy.deepcopy(model)
        for key, factor in change.items():
            setattr(m, key, factor * getattr(m, key))
        m.save(d / f"{name}.json")
    assert main(["run", str(d / "s.toml"), "--stop-time", "0.05", "--trace",
                 str(d / "ok.mcap")]) == 0
    return d


#: (command line, words the message must hold); {d} is the folder of input files.
CASES = [
    ("run {d}/blocks5.toml", "blocks = 5"),
    ("run {d}/connections5.toml", "connections = 5"),
    ("run {d}/trace5.toml", "trace = 5"),
    ("run {d}/tracepath5.toml", "[trace] path = 5"),
    ("run {d}/amplitudes.toml --stop-time 0.01", "2 amplitudes, 1 frequencies"),
    ("run {d}/negative_std.toml --stop-time 0.01", "std = -1.0"),
    ("run {d}/hold0.toml --stop-time 0.01", "hold = 0"),
    ("run {d}/nan_amplitude.toml --stop-time 0.01", "amplitudes[0] = nan"),
    ("run {d}/huge.toml --trace {d}/huge.mcap", "GB free"),
    ("run {d}/endless.toml", "stop_time = 1e+308 s is too many steps of 0.0001 s"),
    ("run {d}/twice.toml", "Input 'plant.u2' is connected twice"),
    ("identify {d}/ident_seed.toml -o {d}/m.json", "[identification] seed = 1.5; give a whole "
                                                   "number >= 0"),
    ("analyse {d}/provenance_str.json --plant TwoMass", "provenance holds a string; it is a JSON "
                                                        "object"),
    ("fmu validate {d}/not_a_zip.fmu", "not_a_zip.fmu is not a readable FMU: it is not a zip"),
    ("run {d}/Dahlquist.fmu --start-values k", "--start-values k: give NAME VALUE pairs"),
    ("run {d}/Dahlquist.fmu --start-values k big", "k 'big': k is a Real variable; give a number"),
    ("run {d}/Dahlquist.fmu --start-values kk 1", "Dahlquist has no variable 'kk'"),
    ("run {d}/s.toml --step-size 1", "--step-size: only for an FMU run alone"),
    ("run {d}/params_list.toml", "blocks.plant.parameters = [1, 2]; give a table of start values"),
    ("run {d}/mapping_str.toml", "blocks.plant.mapping = 'x1'; give a table of port = variable"),
    ("run {d}/inputs_nums.toml", "blocks.plant.inputs = [1, 2]; give a list of port names"),
    ("run {d}/scale_big.toml", "blocks.plant.mapping.x1: scale = 'big'; give a finite number"),
    ("design {d}/null.json -o {d}/C.json", "null.json: a model file is a JSON object with ts, A, B,"
                                           " C_acc, D_acc, C_pos; this one holds null."),
    ("analyse {d}/binary.json --plant TwoMass", "binary.json: not a controller file: it is not "
                                                "UTF-8 text"),
    ("run {d}/s.toml --stop-time 1e7", "--stop-time = 1e+07 s is too many steps of 0.0001 s"),
    ("run {d}/nolinux.toml --stop-time 0.01", "binaries/linux64/TwoMass"),
    ("run {d}/s.toml --stop-time inf", "--stop-time: inf"),
    ("run {d}/s.toml --stop-time nan", "--stop-time: nan"),
    ("run {d}/s.toml --stop-time 0", "--stop-time: 0"),
    ("run {d}/s.toml --stop-time 0.00005", "whole multiple of the step"),
    ("run {d}/s.toml --start-time 5", "--start-time = 5.0 s: give a time >= 0 s (a trace's "
                                      "timestamps are unsigned) and before stop_time = 5.0 s"),
    ("run {d}/s.toml --start-time -1", "--start-time: -1"),
    ("run {d}/start_late.toml", "start_late.toml: start_time = 9.0 s: give a time >= 0 s"),
    ("run {d}/start_text.toml", "start_text.toml: start_time = 'soon'; it must be a number of "
                                "seconds, >= 0"),
    ("campaign {d}/camp_start.toml --sample 0", "camp_start.toml: its system start_late2.toml "
                                                "has start_time = 1 s; a campaign's samples run "
                                                "from t = 0"),
    ("run {d}/s.toml --trace-every 0", "--trace-every: 0"),
    ("run {d}/s.toml --trace-channels nope --trace {d}/x.mcap", "no block 'nope'"),
    ("run {d}/s.toml --trace {d}/s.toml", "is the input file"),
    ("run {d}/nothere.toml", "System file not found"),
    ("design {d}/model5.json -o {d}/c.json", "model5.json: a model file is a JSON object"),
    ("design {d}/not_json.json -o {d}/c.json", "not valid JSON"),
    ("design {d}/no_acc.json -o {d}/c.json", "accelerations do not depend on its inputs"),
    ("design {d}/no_b.json -o {d}/c.json", "do not depend on its inputs"),
    ("design {d}/no_pos.json -o {d}/c.json", "positions do not depend on its inputs"),
    ("design TwoMass -o {d}/c.json --ts 0", "--ts: 0"),
    ("design TwoMass -o {d}/c.json --R -1", "--R: -1"),
    ("design TwoMass -o {d}/c.json --eps nan", "--eps: nan"),
    ("design TwoMass -o {d}/nofolder/c.json", "does not exist"),
    ("identify TwoMass -o {d}/m.json --set m9=1 --excitation white --duration 6",
     "no variable 'm9'"),
    ("identify TwoMass -o {d}/m.json --noise -1", "--noise: -1"),
    ("identify TwoMass -o {d}/m.json --hold 0", "--hold: 0"),
    ("identify TwoMass -o {d}/m.json --duration -5", "--duration: -5"),
    ("identify TwoMass -o {d}/m.json --amplitude inf", "--amplitude: inf"),
    ("identify {d}/s.toml -o {d}/s.toml", "is the input file"),
    ("export-controller {d}/model5.json -o {d}/C.fmu", "a controller file is a JSON object"),
    ("export-controller {d}/two_mass_controller.json -o {d}/bad-name.fmu", "C identifier"),
    ("trace info {d}/s.toml", "not an MCAP file"),
    ("trace info {d}/nothere.mcap", "Trace file not found"),
    ("trace info {d}", "is a folder; give a trace file (.mcap)"),
    ("run {d}/stop_true.toml", "stop_time = True; it must be a positive number of seconds"),
    ("run {d}/hold_huge.toml --stop-time 0.01", "hold = 1000000000000000000; give a whole "
                                                 "number from 1 to 10000000000"),
    ("run {d}/s.toml --stop-time 0.01 --trace-every 2", "--trace-every: there is no trace"),
    ("analyse {d}/two_mass_controller.json --plant TwoMass --before {d}/two_mass_controller.json",
     "--before draws a second controller in --plot's figure"),
    ("paper --quick -o {d}/s.toml", "s.toml: is a file; give a folder"),
    ("paper --quick -o {d}/no/such/folder", "the folder"),
    ("identify --from-trace {d}/nothere.mcap --excite /a:b --accelerations /a:c -o {d}/m.json",
     "Trace file not found"),
    ("design {d}/ts_big.json -o {d}/C.json", 'ts_big.json: ts = "big"; give the sample time'),
    ("trace compare {d}/ok.mcap {d}/ok.mcap --tol -1", "--tol: -1"),
    ("trace compare {d}/ok.mcap {d}/ok.mcap --atol nan", "--atol: nan"),
    ("trace export {d}/ok.mcap --csv {d}/ok.mcap", "is the input file"),
    ("trace recover {d}/ok.mcap {d}/ok.mcap", "is the input file"),
    ("trace recover {d}/s.toml {d}/r.mcap", "nothing to recover"),
    ("replay {d}/ok.mcap --block controller={d}/two_mass_controller.json --tol -1", "--tol: -1"),
    ("analyse {d}/two_mass_controller.json --plant TwoMass --commands 1,2", "A1,F1,A2,F2"),
    ("analyse {d}/two_mass_controller.json --plant TwoMass --commands 1,nan,1,1",
     "--commands: '1,nan,1,1': give A1,F1,A2,F2, four finite numbers"),
    ("design TwoMass -o {d}/C.json --commands 1e-3,1,big,2", "--commands: '1e-3,1,big,2'"),
    ("design TwoMass -o {d}/C.json --commands 1e-3,0,1e-3,2", "frequencies [Hz] > 0"),
    ("fmu info nothere", "No FMU named 'nothere'"),
]


@pytest.mark.parametrize("argv, words", CASES, ids=[c[0].replace("{d}/", "") for c in CASES])
def test_a_bad_input_is_one_clear_message_and_exit_2(folder, argv, words, tmp_path, capsys,
                                                     monkeypatch):
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    inputs = {p: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    try:
        status = main(argv.format(d=folder).split())
    except SystemExit as e:  # argparse's own errors
        status = e.code
    err = capsys.readouterr().err
    assert status == 2, err
    last = err.strip().splitlines()[-1]
    assert words in last and "Traceback" not in err, err
    assert last.startswith("cosim") and "error: " in last, err
    assert list(temp.iterdir()) == []
    assert {p: p.read_bytes() for p in inputs} == inputs  # no input touched


def test_analyse_exits_1_on_an_unstable_loop_and_says_why(folder, capsys):
    argv = ["analyse", str(folder / "two_mass_controller.json"), "--plant",
            str(folder / "flipped.json")]
    assert main(argv + ["--json"]) == 1
    verdict = json.loads(capsys.readouterr().out)["verdict"]
    assert not verdict["stable"] and "UNSTABLE" in verdict["reason"]
    assert main(argv) == 1
    assert "UNSTABLE" in capsys.readouterr().err
    assert main(["analyse", str(folder / "two_mass_controller.json"), "--plant", "TwoMass"]) == 0


def test_the_degenerate_models_are_real_models(folder):
    """The refusals above are about meaning, not format: the same files load."""
    from controllers.model import load_model
    for name in ("no_acc", "no_b", "no_pos"):
        m = load_model(folder / f"{name}.json")
        assert np.all(np.isfinite(m.A))
