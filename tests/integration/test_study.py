"""Study files (cosim.files.study): a plant is an FMU and a study file, no Python.

A third plant, defined only by files written here (the TwoMass FMU with other masses
and springs, its ports renamed, its blocks named otherwise), runs through `cosim paper`
end to end: identification, designs, analysis, co-simulation, checks and report."""
import ast
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cosim.files import study as studies
from cosim.cli import main
from cosim.workflows.linearize import true_model
from cosim.files.system import SystemFileError, load_system_file

ROOT = Path(__file__).resolve().parents[2]

#: The third plant's rig: TwoMass.fmu with m1 = 1.5 kg and k2 = 600 N/m, its ports renamed.
RIG = """
[blocks.rig]
file = "TwoMass.fmu"
parameters = { m1 = 1.5, k2 = 600.0 }
[blocks.rig.mapping]
push_a = "u1"
push_b = "u2"
accel_a = "acc1"
accel_b = "acc2"
pos_a = "x1"
pos_b = "x2"
"""
OPEN_LOOP = 'step_size = 1e-4\nstop_time = 1.0\nconnections = []\n' + RIG
CLOSED_LOOP = """
step_size = 1e-4
stop_time = 1.0
connections = [
    "rig.accel_a -> lqg.y_acc1", "rig.accel_b -> lqg.y_acc2",
    "commands.r1 -> lqg.r1", "commands.r2 -> lqg.r2",
    "lqg.u1 -> rig.push_a", "lqg.u2 -> rig.push_b",
]

[blocks.lqg]
file = "placeholder.json"    # cosim paper puts its designs here

[blocks.commands]
type = "signal"
r1 = { kind = "constant", value = 0.0, unit = "m" }
r2 = { kind = "constant", value = 0.0, unit = "m" }
""" + RIG
STUDY = """
key = "third"
designs = ["lqg", "lqg_delayed"]
figures = ["fig4"]

[experiment]
system = "rig_open_loop.toml"
excite = ["rig.push_a", "rig.push_b"]
accelerations = ["rig.accel_a", "rig.accel_b"]
positions = ["rig.pos_a", "rig.pos_b"]
amplitude = 1.0
hold = 100

[closed_loop]
system = "rig_closed_loop.toml"
amplitudes = [1e-3, 1e-3]
frequencies = [1.5, 2.5]
tracking_bound = 0.05
linear_agreement = 1e-5
"""


def write_study(folder, study=STUDY, closed_loop=CLOSED_LOOP):
    (folder / "rig_open_loop.toml").write_text(OPEN_LOOP)
    (folder / "rig_closed_loop.toml").write_text(closed_loop)
    path = folder / "third.study.toml"
    path.write_text(study)
    return path


@pytest.fixture(scope="module")
def third(tmp_path_factory):
    folder = tmp_path_factory.mktemp("third")
    path = write_study(folder)
    out = folder / "out"
    status = main(["paper", "--quick", "--study", str(path), "-o", str(out)])
    return status, path, out, json.loads((out / "results.json").read_text())


def test_a_third_plant_runs_through_cosim_paper_from_files_alone(third):
    status, path, out, results = third
    assert status == 0 and results["studies"] == ["third"]
    assert results["checks"] and all(c["passed"] for c in results["checks"])
    ident = results["third"]["identification"]
    # Validated against the linearization with the file's parameters, not the bundled ones.
    bundled, rig = true_model("TwoMass", 1e-4), true_model(studies.load_study(path), 1e-4)
    assert not np.allclose(bundled.A, rig.A)
    assert ident["order_identified"] == ident["order_true"] == 4
    assert ident["inertance"]["hinf_relative"] < 1e-3
    for name in ("lqg", "lqg_delayed"):
        files = results["third"]["designs"][name]["files"]
        system = load_system_file(out / files["system"])
        assert system.blocks["rig"]["parameters"] == {"m1": 1.5, "k2": 600.0}
        assert system.blocks["commands"]["r2"]["frequencies"] == [2.5]
        assert (out / files["trace"]).stat().st_size > 0
    assert (out / "fig4_third_tracking.png").stat().st_size > 1000
    assert "third" in (out / "report.md").read_text()


def test_the_rig_model_carries_the_study_port_names(third):
    _, path, _, _ = third
    truth = true_model(studies.load_study(path), 1e-4)
    assert truth.outputs == ["accel_a", "accel_b"] and truth.positions == ["pos_a", "pos_b"]


def test_an_edited_closed_loop_saves_and_loads_as_it_was(tmp_path):
    study = studies.for_plant("TwoBarLinkage")
    controller = tmp_path / "c.fmu"
    controller.write_bytes(b"")  # only its path matters here
    edited = studies.closed_loop_system(study, controller, 2.0, "jacobi",
                                        rotation_built_in=True)
    loaded = load_system_file(studies.save(edited, tmp_path / "loop.toml", "test"))
    assert loaded.connections == edited.connections and "rotation" not in loaded.blocks
    assert ("plant.acc_n", "controller.acc_n") in loaded.connections
    assert loaded.blocks["controller"]["file"] == "c.fmu" and loaded.coupling == "jacobi"
    assert loaded.blocks["reference"]["r2"] == {"kind": "sines", "amplitudes": [2e-3],
                                                "frequencies": [3.18], "unit": "m"}
    assert study.closed_loop.blocks["controller"]["file"] == "linkage_controller.json"
    # the 3D mechanism and the start time go with it (the paper's traces draw the scene)
    assert loaded.scene == study.closed_loop.scene and loaded.scene["angles"]
    later = studies.save(dataclasses.replace(edited, start_time=0.25), tmp_path / "l.toml", "t")
    assert load_system_file(later).start_time == 0.25


def test_the_bundled_plants_resolve_through_their_study_files():
    assert sorted(studies.plants()) == ["TwoBarLinkage", "TwoMass"]
    assert [s.key for s in studies.bundled()] == ["two_mass", "linkage"]
    with pytest.raises(ValueError, match="unknown plant 'ThreeBar'; known plants: TwoMass"):
        studies.for_plant("ThreeBar")


def test_no_library_code_names_a_bundled_plant():
    """Plant facts live in the study files: no string in cosim/, controllers/ or traces/
    is a bundled plant's name or its FMU's (docstrings and descriptions may mention them)."""
    names = {n for p in studies.plants() for n in (p, f"{p}.fmu")}
    found = []
    for package in ("cosim", "controllers", "traces"):
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Constant) and node.value in names:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    assert not found, found


@pytest.mark.parametrize("change, message", [
    (("key = \"third\"", "key = \"third\"\nplant = 3"), "unknown key(s) plant in the top level"),
    (("key = \"third\"", "key = \"Third Plant\""), "key = 'Third Plant'; give a lower-case"),
    (("amplitudes = [1e-3, 1e-3]", "amplitudes = [1e-3]"),
     "[closed_loop] amplitudes = [0.001]; give 2 positive numbers"),
    (("tracking_bound = 0.05", "tracking_bound = -1"), "tracking_bound = -1; give a positive"),
    (("amplitude = 1.0", "amplitude = 1.0\nspeed = 2"), "unknown key(s) speed in [experiment]"),
    (("positions = [\"rig.pos_a\", \"rig.pos_b\"]", "positions = [\"rig.pos_a\"]"),
     "give one position per acceleration (2)"),
    (("system = \"rig_open_loop.toml\"", "system = \"nope.toml\""), "System file not found"),
    (("[closed_loop]\nsystem = \"rig_closed_loop.toml\"", "[closed_loop]"),
     "[closed_loop] needs system"),
    (("linear_agreement = 1e-5", "linear_agreement = 1e-5\n[jacobian]\nstates = [\"x1\"]\n"
                                 "paper = [[1.0]]"), "the printed matrix: 2 rows"),
    (("linear_agreement = 1e-5", "linear_agreement = 1e-5\n[real_sensor]\nnoise = \"s\"\n"
                                 "sigmas = [0.0]\nsensor = 0.02\n"),
     "[real_sensor] needs parameters"),
    (("linear_agreement = 1e-5", "linear_agreement = 1e-5\n[real_sensor]\nparameters = {}\n"
                                 "noise = \"s\"\nsigmas = [-1]\nsensor = 0.02\n"),
     "[real_sensor] sigmas = [-1]; give a list of noise levels >= 0"),
    (("amplitude = 1.0", "excitation = { kind = \"multisine\" }"),
     "give the excitation in excitation = { ... } or by amplitude, hold and duration, not both"),
    (("amplitude = 1.0\nhold = 100", "excitation = { kind = \"sweep\", rms = 1.0 }"),
     "kind = one of white, multisine, prbs"),
    (("amplitude = 1.0\nhold = 100", "excitation = { kind = \"multisine\", rms = 1.0, "
                                    "span = 2 }"),
     "excitation of kind 'multisine' has unknown key(s) span"),
])
def test_bad_study_files_name_the_file_and_the_field(tmp_path, change, message):
    path = write_study(tmp_path, STUDY.replace(*change))
    with pytest.raises(SystemFileError) as e:
        studies.load_study(path)
    assert message in str(e.value) and str(tmp_path) in str(e.value)


def test_a_closed_loop_without_commands_wired_is_refused(tmp_path):
    path = write_study(tmp_path, closed_loop=CLOSED_LOOP.replace('"commands.r2 -> lqg.r2",', ""))
    with pytest.raises(SystemFileError, match=r"lqg\.r2 must be connected to a signal block's"):
        studies.load_study(path)


def test_cosim_paper_refuses_an_unknown_design_before_running(tmp_path, capsys):
    path = write_study(tmp_path, STUDY.replace('"lqg_delayed"]', '"lqg_late"]'))
    assert main(["paper", "--quick", "--study", str(path), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "third.study.toml: designs: unknown 'lqg_late'; valid: lqg," in err
    assert not (tmp_path / "o").exists()
