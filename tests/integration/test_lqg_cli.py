"""``cosim design`` and ``cosim analyse`` end to end, on the bundled two-mass plant."""
import json

import numpy as np
import pytest

from controllers import analysis, h2, lqg, robustness_report
from controllers.controller_file import load_controller
from cosim.workflows.linearize import true_model
from cosim.cli import main


def test_design_then_analyse(tmp_path, capsys):
    out = tmp_path / "controller.json"
    assert main(["design", "TwoMass", "-o", str(out), "--json"]) == 0
    provenance = json.loads(capsys.readouterr().out)
    controller = load_controller(out)
    assert controller.inputs == ["y_acc1", "y_acc2", "r1", "r2"]
    assert controller.outputs == ["u1", "u2"] and not np.any(controller.D)
    assert provenance["riccati"]["regulator_residual"] < h2.RESIDUAL_TOL
    # the default, delayed timing: the controller is stable on its own (docs/lqg.md)
    assert provenance["robustness"]["controller_spectral_radius"] <= 1 + 1e-9
    assert controller.timing == provenance["design"]["timing"] == "delayed"
    same = lqg.design(true_model("TwoMass", 1e-4))
    assert np.allclose(controller.A, same.A, rtol=1e-12, atol=0)

    plot = tmp_path / "fig8.png"
    assert main(["analyse", str(out), "--plant", "TwoMass", "--commands", "1e-3,1,1e-3,2",
                 "--plot", str(plot), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for coupling in ("gauss-seidel", "jacobi"):
        predicted = analysis.tracking_error(true_model("TwoMass", 1e-4), controller,
                                            [1e-3, 1e-3], [1.0, 2.0], coupling)
        assert np.allclose(result["tracking_error"]["rms_error_over_rms_command"][coupling],
                           predicted)
    assert plot.stat().st_size > 10_000


def test_design_prints_the_fragility(tmp_path, capsys):
    assert main(["design", "TwoMass", "-o", str(tmp_path / "c.json"), "--timing", "paper"]) == 0
    text = capsys.readouterr().out
    assert "the controller alone is unstable" in text
    assert "accelerometer gain error" in text and "disk margin at input u1" in text
    jacobi = text[text.index("under Jacobi coupling"):]
    assert "UNSTABLE: a run coupled this way diverges" in jacobi


def test_refusal_is_a_clear_error(tmp_path, capsys):
    assert main(["design", "TwoMass", "-o", str(tmp_path / "c.json"), "--eps", "1e-6"]) == 2
    assert "increase eps" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("R, unstable", [("2e-7", "gauss-seidel"), ("1e-6", None)])
def test_a_design_unstable_under_the_other_coupling_says_so_loudly(tmp_path, capsys, R,
                                                                    unstable):
    """R = 2e-7 with the delayed timing: stable under Jacobi, which it is made for, but its
    own analysis finds the loop unstable under Gauss-Seidel, cosim run's default.  The
    default R is stable under both.  (Unstable under its own timing's coupling, a design
    is refused by lqg.design, as the eps case above.)"""
    out = tmp_path / "c.json"
    assert main(["design", "TwoBarLinkage", "-o", str(out), "--R", R]) == 0
    captured = capsys.readouterr()
    warning = "warning: by its own analysis this design is UNSTABLE under "
    assert (warning in captured.err) == (unstable is not None), captured.err
    if unstable:
        assert warning + robustness_report.COUPLING_LABELS[unstable] in captured.err
    assert ("UNSTABLE" in captured.out) == (unstable is not None)
    report = json.loads(out.read_text())["provenance"]["robustness"]["couplings"]
    assert report["jacobi"]["stable"] and report["gauss-seidel"]["stable"] == (unstable is None)


@pytest.mark.parametrize("command", [["design", "TwoBarLinkage", "-o", "c.json"],
                                     ["identify", "TwoBarLinkage", "-o", "m.json"]])
def test_a_file_named_like_a_plant_does_not_shadow_it_silently(tmp_path, capsys, monkeypatch,
                                                                command):
    """A file 'TwoBarLinkage' in the working folder: the bare name is refused as ambiguous,
    naming both; ./TwoBarLinkage is the file."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "TwoBarLinkage").write_text("not a model")
    assert main(command) == 2
    err = capsys.readouterr().err
    assert f"TwoBarLinkage is both a bundled plant and the file {tmp_path / 'TwoBarLinkage'}" \
           in err, err
    assert main([command[0], "./TwoBarLinkage", *command[2:]]) == 2
    err = capsys.readouterr().err
    assert "both a bundled plant" not in err and "TwoBarLinkage" in err, err
    assert not (tmp_path / command[3]).exists()


def test_design_from_a_model_file_does_not_import_python_control(tmp_path):
    """``cosim design`` on a model file stays light: python-control (with scipy.signal and
    matplotlib, longer to import than the design takes) is not loaded unless a plot or a
    python-control weight asks for it."""
    import subprocess
    import sys
    model = tmp_path / "model.json"
    true_model("TwoMass", 1e-4).save(model)
    code = ("import sys; from cosim.cli import main; "
            f"status = main(['design', {str(model)!r}, '-o', {str(tmp_path / 'c.json')!r}, '--mixed']); "
            "print(status, sorted(m for m in ('control', 'matplotlib', 'scipy.signal') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines()[-1] == "0 []"


@pytest.mark.parametrize("timing", ["paper", "delayed"])
def test_export_controller_warns_where_other_masters_couple_against_the_design(
        tmp_path, capsys, timing):
    """The design's own analysis decides: a 'paper' design is unstable under Jacobi
    coupling (libcosim, ecos, FMPy), so its FMU's export says so; a 'delayed' one is
    stable under both couplings, and its export is quiet."""
    design = tmp_path / f"{timing}.json"
    assert main(["design", "TwoMass", "-o", str(design), "--timing", timing, "--json"]) == 0
    verdicts = json.loads(capsys.readouterr().out)["robustness"]["couplings"]
    assert main(["export-controller", str(design), "-o", str(tmp_path / "C.fmu")]) == 0
    err = capsys.readouterr().err
    if verdicts["jacobi"]["stable"]:
        assert timing == "delayed" and "warning" not in err
    else:
        assert timing == "paper"
        assert (f"warning: {design.name}: its design analysis finds the loop UNSTABLE under "
                f"jacobi coupling (rho(A_cl) = ") in err
        assert "libcosim, ecos and FMPy couple so; `cosim design --timing delayed`" in err


def test_robust_timing_raises_r_until_every_sample_age_holds(tmp_path, capsys):
    """--d2 0.1 alone holds at age 1 only (docs/lqg.md); --robust-timing raises R until the
    loop is stable with -50 % .. +10 % gain tolerance at ages 0, 1 and 2, by the design's
    own analysis and by an eigenvalue check of the three loops here; the default design
    already holds, so the option leaves it as it is."""
    out = tmp_path / "robust.json"
    assert main(["design", "TwoBarLinkage", "-o", str(out), "--d2", "0.1",
                 "--robust-timing"]) == 0
    assert "robust timing: R = 1e-06 fails at" in capsys.readouterr().err
    controller = load_controller(out)
    chosen = controller.provenance["robust_timing"]["R"]
    assert chosen > 1e-6
    plant = true_model("TwoBarLinkage", 1e-4)
    for coupling in ("gauss-seidel", "jacobi", "jacobi-rotation-block"):
        for gain in (0.5, 1.0, 1.1):
            A_cl = analysis.closed_loop(plant, controller, coupling, acc_gain=gain)[0]
            assert max(abs(np.linalg.eigvals(A_cl))) < 1, (coupling, gain)
    plain = tmp_path / "plain.json"
    assert main(["design", "TwoBarLinkage", "-o", str(plain), "--robust-timing"]) == 0
    assert "robust timing" not in capsys.readouterr().err
    assert load_controller(plain).provenance["robust_timing"]["R"] == 1e-6


def test_robust_timing_is_refused_where_r_is_not_the_knob(tmp_path, capsys):
    assert main(["design", "TwoBarLinkage", "-o", str(tmp_path / "c.json"), "--mixed-robust",
                 "--robust-timing"]) == 2
    assert "--robust-timing raises the control weight R of a plain LQG design of the " \
           "delayed timing; it does not apply to --mixed-robust" in capsys.readouterr().err
