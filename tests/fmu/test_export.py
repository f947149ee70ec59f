"""`cosim export-controller`: the controller as an FMI 2.0 Co-Simulation FMU from C.

The test controller is a discrete LQR with an observer on the linkage's true
model, built here with python-control (the design module is not needed for it).
Independent truths: numpy's recursion and our master's StateSpaceBlock; the
external masters are in test_deployment.py.
"""
import json
import re
import shutil
import subprocess
import sys
import zipfile
from xml.etree import ElementTree
from pathlib import Path

import control
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim.fmi import fmus
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock, accelerometer_rotation, controller_block
from cosim.cli import main
from cosim.master.diagram import Diagram
from cosim.fmi.base import FmuError, read_fmu
from cosim.fmi.fmi2 import Instance
from cosim.master.simulator import simulate
from controllers.controller_file import Controller
from cosim.fmi.export import export
from cosim.workflows.linearize import true_model

from support.recursions import plain_order_run

H = 1e-4
RAW = ["acc_n", "acc_t", "theta1", "theta2"]
REFERENCE = {"r1": {"kind": "sines", "amplitudes": [0.05], "frequencies": [1.0]},
             "r2": {"kind": "sines", "amplitudes": [0.03], "frequencies": [0.5]}}


def lqr_observer(model):
    """u = -K (x_hat - x_ref) with a Kalman-like observer on y_acc, made strictly
    proper by holding r one sample: states (x_hat, r_held), inputs (y_acc, r)."""
    A, B, Ca, Da, Cp = model.A, model.B, model.C_acc, model.D_acc, model.C_pos
    n = A.shape[0]
    K, _, _ = control.dlqr(A, B, 1e4 * Cp.T @ Cp + 1e-2 * np.eye(n), np.eye(2))
    L = control.dlqr(A.T, Ca.T, np.eye(n), 1e-2 * np.eye(2))[0].T
    N = K[:, :2] @ np.linalg.inv(Cp[:, :2])  # joint angles of a tip offset r
    Bo = B - L @ Da
    Ac = np.block([[A - L @ Ca - Bo @ K, Bo @ N], [np.zeros((2, n + 2))]])
    Bc = np.block([[L, np.zeros((n, 2))], [np.zeros((2, 2)), np.eye(2)]])
    Cc = np.hstack([-K, N])
    closed = np.block([[A, B @ Cc], [Bc[:, :2] @ Ca, Ac + Bc[:, :2] @ Da @ Cc]])
    return Controller(model.ts, Ac, Bc, Cc, np.zeros((2, 4))), max(abs(np.linalg.eigvals(closed)))


@pytest.fixture(scope="module")
def controller():
    c, spectral_radius = lqr_observer(true_model("TwoBarLinkage", H))
    assert spectral_radius < 1.0  # the loop is stable, so agreement is not luck
    return c


@pytest.fixture(scope="module")
def exported(controller, tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    return {"plain": export(controller, folder / "LqgController.fmu").path,
            "rotation": export(controller, folder / "LqgRotation.fmu", rotation=True).path}


@pytest.mark.parametrize("kind", ["plain", "rotation"])
def test_fmpy_validation_is_clean(exported, kind):
    assert validate_fmu(str(exported[kind])) == []


@pytest.mark.parametrize("kind", ["plain", "rotation"])
def test_fmutool_check_passes(exported, kind):
    fmutool = Path(sys.executable).with_name("fmutool")
    exe = str(fmutool) if fmutool.exists() else shutil.which("fmutool")
    assert exe, "fmutool (pip install fmu-manipulation-toolbox) is required"
    result = subprocess.run([exe, "-input", str(exported[kind]), "-check"],
                            capture_output=True, text=True, timeout=300)
    report = result.stdout + result.stderr
    assert result.returncode == 0, report
    assert "No semantic error" in report, report


def test_model_description_is_a_strictly_proper_sampled_controller(exported, controller):
    md = read_fmu(exported["rotation"])
    assert md.modelExchange is None and md.coSimulation is not None
    assert float(md.defaultExperiment.stepSize) == controller.ts
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == RAW + ["r1", "r2"]
    assert [u.variable.name for u in md.outputs] == ["u1", "u2"]
    assert all(u.dependencies == [] for u in md.outputs)  # no direct feedthrough
    with zipfile.ZipFile(exported["rotation"]) as z:
        names = set(z.namelist())
        xml = ElementTree.fromstring(z.read("modelDescription.xml"))
    listed = [f.get("name") for f in xml.findall("CoSimulation/SourceFiles/File")]
    assert listed == ["fmi2_glue.c", "instance.c", "model.c"]
    assert {"sources/fmi2_glue.c", "sources/instance.c", "sources/instance.h",
            "sources/model.c", "sources/model.h", "sources/controller.h",
            "sources/config.h"} <= names


def numpy_run(c, v):
    """x(k+1) = A x + B v(k), u(k) = C x(k) + D v(k) from x = 0."""
    x, u = np.zeros(c.n_states), np.empty((len(v), c.C.shape[0]))
    for k, vk in enumerate(v):
        u[k] = c.C @ x + c.D @ vk
        x = c.A @ x + c.B @ vk
    return u


def fmu_run(path, inputs, names):
    """Set the inputs of step k, read the outputs, step H; rows of outputs u1, u2.  FMI 2.0
    or 3.0 (fmi3SetFloat64, fmi3GetFloat64, fmi3DoStep), by the FMU's version."""
    from cosim.fmi.fmi3 import Instance3
    fmi2 = read_fmu(path, versions=("2.0", "3.0")).fmiVersion == "2.0"
    with (Instance(path) if fmi2 else Instance3(path)) as inst:
        inst.initialize()
        put, get = ((inst.fmu.setReal, inst.fmu.getReal) if fmi2 else
                    (inst.fmu.setFloat64, inst.fmu.getFloat64))
        vr_in, vr_out = [inst.vr(n) for n in names], [inst.vr("u1"), inst.vr("u2")]
        out = np.empty((len(inputs), 2))
        for k, row in enumerate(inputs):
            put(vr_in, list(row))
            out[k] = get(vr_out)
            with inst.errors(f"step {k}"):
                inst.fmu.doStep(k * H, H)
    return out


def test_fmu_is_the_numpy_recursion(exported, controller):
    v = np.random.default_rng(1).standard_normal((300, 4)) * [1.0, 1.0, 0.01, 0.01]
    expected = numpy_run(controller, v)
    got = fmu_run(exported["plain"], v, controller.inputs)
    assert np.max(np.abs(expected)) > 1e-3
    assert np.max(np.abs(got - expected)) <= 1e-12 * np.max(np.abs(expected))
    np.testing.assert_array_equal(got, plain_order_run(controller, v))


def test_built_in_rotation_is_6_14(exported, controller):
    rng = np.random.default_rng(2)
    raw = np.column_stack([rng.standard_normal((300, 2)), rng.uniform(-2, 2, (300, 2)),
                           0.01 * rng.standard_normal((300, 2))])
    angle = raw[:, 2] + raw[:, 3]
    y_acc1 = raw[:, 0] * np.cos(angle) - raw[:, 1] * np.sin(angle)
    y_acc2 = raw[:, 0] * np.sin(angle) + raw[:, 1] * np.cos(angle)
    expected = fmu_run(exported["plain"], np.column_stack([y_acc1, y_acc2, raw[:, 4:]]),
                       controller.inputs)
    got = fmu_run(exported["rotation"], raw, RAW + ["r1", "r2"])
    np.testing.assert_array_equal(got, expected)


def test_input_offset_is_subtracted_after_the_rotation(controller, tmp_path):
    """An offset on (y_acc1, y_acc2) in the FMU with built-in rotation: the plain FMU fed
    the rotated accelerations minus the offset; the timing is in the description."""
    offset = [0.25, -9.81, 0.0, 0.0]
    c = Controller(H, controller.A, controller.B, controller.C, controller.D,
                   timing="delayed", input_offset=offset)
    path = export(c, tmp_path / "Offset.fmu", rotation=True).path
    assert "'delayed' timing (for Jacobi masters)" in read_fmu(path).description
    rng = np.random.default_rng(6)
    raw = np.column_stack([rng.standard_normal((200, 2)), rng.uniform(-2, 2, (200, 2)),
                           0.01 * rng.standard_normal((200, 2))])
    angle = raw[:, 2] + raw[:, 3]
    v = np.column_stack([raw[:, 0] * np.cos(angle) - raw[:, 1] * np.sin(angle),
                         raw[:, 0] * np.sin(angle) + raw[:, 1] * np.cos(angle), raw[:, 4:]])
    expected = numpy_run(controller, v - offset)
    got = fmu_run(path, raw, RAW + ["r1", "r2"])
    assert np.max(np.abs(got - expected)) <= 1e-12 * np.max(np.abs(expected))
    assert np.max(np.abs(numpy_run(controller, v) - expected)) > 1e-3  # the offset matters


def test_feedthrough_controller_declares_it(controller, tmp_path):
    """D != 0: the outputs depend on the inputs, and the FMU says so."""
    D = np.array([[0.1, 0.0, 0.0, -0.2], [0.0, 0.3, 0.0, 0.0]])
    c = Controller(H, controller.A, controller.B, controller.C, D)
    path = export(c, tmp_path / "Feedthrough.fmu").path
    assert all(u.dependencies is None for u in read_fmu(path).outputs)  # all inputs
    v = np.random.default_rng(3).standard_normal((50, 4))
    expected = numpy_run(c, v)
    assert np.max(np.abs(fmu_run(path, v, c.inputs) - expected)) <= 1e-12 * np.max(np.abs(expected))


@pytest.mark.parametrize("rotation", [False, True], ids=["plain", "rotation"])
def test_the_fmi3_fmu_gives_the_fmi2_fmu_s_bits(controller, tmp_path, rotation):
    """`--fmi-version 3`: the same C on the FMI 3.0 glue, in an FMI 3.0 importer, gives the
    FMI 2.0 FMU's bits in an FMI 2.0 importer; both pass fmpy's validation."""
    two = export(controller, tmp_path / "Two.fmu", rotation=rotation).path
    three = export(controller, tmp_path / "Three.fmu", rotation=rotation, fmi_version=3).path
    assert read_fmu(three, versions=("3.0",)).fmiVersion == "3.0"
    assert validate_fmu(str(three)) == []
    names = RAW if rotation else controller.inputs
    v = np.random.default_rng(8).standard_normal((300, len(names)))
    expected = fmu_run(two, v, names)
    assert np.abs(expected).max() > 0 and np.array_equal(fmu_run(three, v, names), expected)


def test_a_step_runs_whole_samples_and_refuses_fractions(exported, controller):
    v = [0.3, -0.2, 0.01, 0.0]
    with Instance(exported["plain"]) as a, Instance(exported["plain"]) as b:
        for inst in (a, b):
            inst.initialize()
            inst.set(dict(zip(controller.inputs, v)))
        a.fmu.doStep(0.0, 3 * H)
        for k in range(3):
            b.fmu.doStep(k * H, H)
        assert a.get(["u1", "u2"]) == b.get(["u1", "u2"])
        assert a.get(["u1", "u2"]) != [0.0, 0.0]
        with pytest.raises(FmuError, match="from the nearest sample instant"):
            with a.errors("half a sample"):
                a.fmu.doStep(3 * H, 1.5 * H)


def test_reset_and_state_get_set_repeat_a_run(exported, controller):
    rng = np.random.default_rng(4)
    v = rng.standard_normal((40, 4))
    names, outputs = controller.inputs, ["u1", "u2"]
    with Instance(exported["plain"]) as inst:
        inst.initialize()

        def run(k0, rows):
            out = []
            for k, row in enumerate(rows, start=k0):
                inst.set(dict(zip(names, row)))
                inst.fmu.doStep(k * H, H)
                out.append(inst.get(outputs))
            return out

        first = run(0, v[:20])
        saved = inst.fmu.getFMUstate()
        later = run(20, v[20:])
        inst.fmu.setFMUstate(saved)
        assert run(20, v[20:]) == later
        inst.fmu.freeFMUstate(saved)
        inst.fmu.reset()
        inst.initialize()
        assert inst.get(outputs) == [0.0, 0.0]
        assert run(0, v[:20]) == first


def linkage_loop(controller_block, rotation_built_in):
    """The closed loop: TwoBarLinkage, the controller, sine references; 2 s at 1e-4."""
    blocks = [FmuBlock("plant", fmus.path("TwoBarLinkage")), controller_block,
              SignalBlock("reference", REFERENCE)]
    wires = [("reference.r1", "controller.r1"), ("reference.r2", "controller.r2"),
             ("controller.u1", "plant.u1"), ("controller.u2", "plant.u2")]
    if rotation_built_in:
        wires += [(f"plant.{p}", f"controller.{p}") for p in RAW]
    else:
        blocks.append(accelerometer_rotation("rotation"))
        wires += [(f"plant.{p}", f"rotation.{p}") for p in RAW]
        wires += [(f"rotation.{p}", f"controller.{p}") for p in ("y_acc1", "y_acc2")]
    return simulate(Diagram(blocks, wires), H, 2.0)


@pytest.fixture(scope="module")
def state_space_run(controller):
    return linkage_loop(controller_block(controller, "controller"), rotation_built_in=False)


@pytest.mark.parametrize("kind", ["plain", "rotation"])
def test_fmu_controller_replaces_the_state_space_block(exported, state_space_run, kind):
    block = FmuBlock("controller", exported[kind])
    if block.feedthrough:
        block.close()
        pytest.fail("FmuBlock treats the controller FMU as direct feedthrough although its "
                    "model description declares dependencies=\"\" for u1 and u2; it must read "
                    "them, or the loop through the plant is an algebraic loop.")
    fmu_result = linkage_loop(block, kind == "rotation")
    columns = [c for c in state_space_run.columns if c.startswith(("plant.", "controller."))]
    assert "controller.u1" in columns and "plant.X" in columns
    diff = max(np.max(np.abs(fmu_result[c] - state_space_run[c])) for c in columns)
    assert np.ptp(state_space_run["plant.X"]) > 1e-3  # the loop tracks the references
    assert diff <= 1e-12


def write_controller(path, controller, **changes):
    d = {**controller.to_dict(), **changes}
    for key in [k for k, v in changes.items() if v is None]:
        del d[key]
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("change, message", [
    ("B", r"B has shape \(7, 4\), expected \(8, 4\)"),
    ("A", "A holds NaN or Inf"),
    ("ts", "lacks ts"),
])
def test_bad_controller_file_is_a_clear_error(controller, tmp_path, capsys, change, message):
    A = controller.A.copy()
    A[2, 3] = np.nan
    change = {"B": {"B": controller.B[:-1].tolist()}, "A": {"A": A.tolist()},
              "ts": {"ts": None}}[change]
    path = write_controller(tmp_path / "bad.json", controller, **change)
    assert main(["export-controller", str(path), "-o", str(tmp_path / "Bad.fmu")]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err
    assert re.search(message, err), err
    assert not (tmp_path / "Bad.fmu").exists()


def test_rotation_needs_the_acceleration_inputs(controller, tmp_path):
    c = Controller(H, controller.A, controller.B, controller.C, controller.D,
                   inputs=["a", "b", "r1", "r2"])
    with pytest.raises(ValueError, match="--rotation replaces the inputs y_acc1, y_acc2"):
        export(c, tmp_path / "Rot.fmu", rotation=True)


def test_missing_compiler_says_what_to_do(controller, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler")
    with pytest.raises(FileNotFoundError, match="No C compiler.*set CC"):
        export(controller, tmp_path / "LqgController.fmu")


def test_cli_exports_and_reports(controller, tmp_path, capsys):
    path = write_controller(tmp_path / "controller.json", controller)
    out = tmp_path / "Lqg.fmu"
    assert main(["export-controller", str(path), "-o", str(out), "--rotation"]) == 0
    report = capsys.readouterr().out
    assert "8 states" in report and "acc_n, acc_t, theta1, theta2, r1, r2" in report
    assert validate_fmu(str(out)) == []


@pytest.mark.slow
def test_fmu_rebuilds_from_its_own_sources(exported, controller, tmp_path):
    """sources/ rebuild a binary that computes the same outputs."""
    import fmpy
    unzipped = tmp_path / "fmu"
    with zipfile.ZipFile(exported["rotation"]) as z:
        z.extractall(unzipped)
    library = next((unzipped / "binaries").glob("*/*"))
    library.unlink()
    headers = Path(fmpy.__file__).parent / "c-code"
    sources = [str(p) for p in (unzipped / "sources").glob("*.c")]
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", "-I", str(headers), "-I",
                    str(unzipped / "sources"), *sources, "-o", str(library), "-lm"], check=True)
    rebuilt = tmp_path / "LqgRotation.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", unzipped)
    rebuilt.with_suffix(".zip").rename(rebuilt)
    raw = np.random.default_rng(5).standard_normal((100, 6))
    names = RAW + ["r1", "r2"]
    np.testing.assert_allclose(fmu_run(rebuilt, raw, names),
                               fmu_run(exported["rotation"], raw, names), rtol=1e-13, atol=1e-15)


def test_a_one_line_change_in_the_system_file_swaps_in_the_fmu(exported, controller, tmp_path,
                                                                capsys):
    """The bundled linkage closed loop, run with a controller file and then with its
    exported FMU (the `file =` line changed), traced; `cosim trace compare` agrees."""
    from cosim.files.examples import EXAMPLES
    controller.save(tmp_path / "controller.json")
    shutil.copy(exported["plain"], tmp_path / "LqgController.fmu")
    text = (EXAMPLES / "linkage_closed_loop.toml").read_text()
    line = 'file = "linkage_controller.json"'
    assert text.count(line) == 1
    (tmp_path / "ss.toml").write_text(text.replace(line, 'file = "controller.json"'))
    (tmp_path / "fmu.toml").write_text(text.replace(line, 'file = "LqgController.fmu"'))
    for name in ("ss", "fmu"):
        assert main(["run", str(tmp_path / f"{name}.toml"), "--stop-time", "2",
                     "--trace", str(tmp_path / f"{name}.mcap")]) == 0
    # 1e-12 absolute, as the acceptance reads; the rounding differences are
    # 4e-14 (the StateSpaceBlock's BLAS product and [CA CB] form against the FMU's loop)
    # two systems, on purpose: compare lists the differences and fails unless allowed
    runs = [str(tmp_path / "ss.mcap"), str(tmp_path / "fmu.mcap"), "--tol", "0", "--atol", "1e-12"]
    capsys.readouterr()
    assert main(["trace", "compare", *runs]) == 1
    assert "STRUCTURE: metadata system_file differs: line" in capsys.readouterr().out
    assert main(["trace", "compare", *runs, "--allow-other-system"]) == 0
    out = capsys.readouterr().out
    assert "controller.u1" in out and "plant.X" in out and "all" in out
    assert "allowed: metadata blocks differs" in out


def test_one_process_compiles_each_distinct_fmu_once(controller, tmp_path, monkeypatch):
    """The same sources give the same FMU without a second compile; a changed matrix is
    compiled anew (cosim.fmi.export._BUILT, keyed by the digest of the staged sources)."""
    from cosim.fmi import export as export_module
    monkeypatch.setattr(export_module, "_BUILT", {})
    compiles = []
    original = export_module._compile_stage
    monkeypatch.setattr(export_module, "_compile_stage",
                        lambda *a: compiles.append(a) or original(*a))
    for folder in ("a", "b", "c"):
        (tmp_path / folder).mkdir()
    for folder in ("a", "b"):
        export(controller, tmp_path / folder / "LqgController.fmu")
    assert len(compiles) == 1
    assert ((tmp_path / "a" / "LqgController.fmu").read_bytes()
            == (tmp_path / "b" / "LqgController.fmu").read_bytes())
    changed = Controller(controller.ts, controller.A, controller.B, 1.5 * controller.C,
                         controller.D)
    export(changed, tmp_path / "c" / "LqgController.fmu")
    assert len(compiles) == 2
    with zipfile.ZipFile(tmp_path / "a" / "LqgController.fmu") as a, \
            zipfile.ZipFile(tmp_path / "c" / "LqgController.fmu") as c:
        assert a.read("sources/controller.h") != c.read("sources/controller.h")


def test_an_output_folder_that_does_not_exist_is_refused_before_compiling(controller, tmp_path,
                                                                         monkeypatch):
    from cosim.fmi import export as export_module
    monkeypatch.setattr(export_module, "_compile_stage", lambda *a: pytest.fail("compiled"))
    with pytest.raises(ValueError, match=r"-o .*nodir/L.fmu: the folder .*nodir does not exist"):
        export(controller, tmp_path / "nodir" / "L.fmu")
    assert not (tmp_path / "nodir").exists()
