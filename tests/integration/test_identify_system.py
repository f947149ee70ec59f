"""Identification driven by a system file's [identification] table (issue 12): the
experiment runs on whatever the file describes, and the model is validated on a
held-back experiment, with no Model Exchange linearization."""
import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.workflows.identification import identify
from cosim.files.system import SystemFileError, load_system_file

SYSTEM = """
step_size = 1e-4
stop_time = 1.0
connections = [
    "plant.acc_n -> rotation.acc_n", "plant.acc_t -> rotation.acc_t",
    "plant.theta1 -> rotation.theta1", "plant.theta2 -> rotation.theta2",
]

[blocks.plant]
file = "TwoBarLinkage.fmu"

[blocks.rotation]
type = "rotation"

[identification]
excite = ["plant.u1", "plant.u2"]
accelerations = ["rotation.y_acc1", "rotation.y_acc2"]
positions = ["plant.X", "plant.Y"]
amplitude = 0.1
duration = 10.0
"""


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    path = tmp_path_factory.mktemp("identify") / "linkage_identification.toml"
    path.write_text(SYSTEM)
    return path


@pytest.mark.slow  # two whole identifications (~20 s)
def test_the_system_route_equals_the_bundled_route(system):
    """Two independent paths to the same experiment: the file's diagram with the rotation
    block stepped in the loop, and the bundled experiment with (6.14) applied afterwards
    to whole columns. Same seeds, so the same inputs bit for bit and the same
    accelerations to the last bits of cos/sin (numpy's vectorized ones may differ from
    the per-step ones by an ulp), hence the same model to rounding."""
    from controllers.experiment import cartesian_accelerations
    from cosim.workflows.experiment import run_excitation, run_system_excitation
    ours = run_system_excitation(load_system_file(system), duration=1.0)
    theirs = run_excitation("TwoBarLinkage", 1.0, 0.1, seed=1, hold=100)
    np.testing.assert_array_equal(ours.u, theirs.u)
    np.testing.assert_allclose(cartesian_accelerations(ours), cartesian_accelerations(theirs),
                               rtol=0, atol=4 * np.finfo(float).eps * 10.0)  # |y_acc| < 10
    model, _, fit, _ = identify(load_system_file(system))
    reference, *_ = identify("TwoBarLinkage", excitation="white", duration=10.0, hold=100,
                            amplitude=0.1, seed=1)
    for key in ("A", "B", "C_acc", "D_acc", "C_pos"):
        np.testing.assert_allclose(getattr(model, key), getattr(reference, key), rtol=1e-9,
                                   atol=1e-12 * np.abs(getattr(reference, key)).max())
    assert model.outputs == ["rotation.y_acc1", "rotation.y_acc2"]
    assert model.positions == ["plant.X", "plant.Y"]
    assert min(fit.fit_percent) > 95.0  # on another seed's experiment


def test_the_cli_reports_the_holdout_fit(system, tmp_path, capsys):
    out = tmp_path / "model.json"
    assert main(["identify", str(system), "-o", str(out), "--duration", "5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["holdout"]["channels"] == ["rotation.y_acc1", "rotation.y_acc2"]
    saved = json.loads(out.read_text())
    assert saved["provenance"]["validation"]["holdout"] == report["holdout"]
    assert saved["provenance"]["experiment"]["duration"] == 5.0


def test_the_cli_draws_the_bode_plot_against_the_linearization(system, tmp_path, capsys):
    """--bode on a system file whose FMU offers Model Exchange draws the model against
    that linearization (it used to print the plot's name and write nothing)."""
    bode = tmp_path / "bode.png"
    assert main(["identify", str(system), "-o", str(tmp_path / "model.json"), "--duration", "5",
                 "--bode", str(bode)]) == 0
    assert f"plot: {bode}" in capsys.readouterr().out
    assert bode.stat().st_size > 1000


@pytest.mark.slow  # two whole identifications (~20 s)
def test_the_cli_compares_with_the_linearization_where_the_fmu_offers_it(system, tmp_path,
                                                                          capsys):
    """TwoBarLinkage offers Model Exchange: the system route reports the model's errors
    against the exact linear model, as the bundled route does."""
    out = tmp_path / "model.json"
    assert main(["identify", str(system), "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["linearization"]["plant"] == "linearization of TwoBarLinkage.fmu"
    # the bundled route: the same experiment (test above), its truth from the study file
    from cosim.workflows.identification import validate_on_plant
    reference, *_ = identify("TwoBarLinkage", excitation="white", duration=10.0, hold=100,
                            amplitude=0.1, seed=1)
    bundled = validate_on_plant(reference, "TwoBarLinkage")
    for kind in ("inertance", "compliance"):
        for error in ("hinf_relative", "band_relative"):
            assert report["linearization"][kind][error] == pytest.approx(
                getattr(getattr(bundled, kind), error), rel=1e-6), (kind, error)
    assert report["linearization"]["max_mode_error"] == pytest.approx(
        bundled.max_mode_error, rel=1e-6)
    saved = json.loads(out.read_text())["provenance"]["validation"]
    assert saved["linearization"] == report["linearization"]


def test_the_exact_model_is_in_the_mapped_ports_units(system, tmp_path):
    """A mapping port = scale * variable + offset: the positions in mm (scale 1e3) and
    the torque u1 in units of 0.5 N.m (variable = port / 2) scale C_pos's rows and B's
    first column, and an input offset moves the rest point to port 0, which must stay
    the FMU's equilibrium at u = 0 (an offset there would not be at rest)."""
    from cosim.workflows.linearize import true_model
    mapped = tmp_path / "mapped.toml"
    mapped.write_text(system.read_text().replace('file = "TwoBarLinkage.fmu"\n', (
        'file = "TwoBarLinkage.fmu"\n[blocks.plant.mapping]\n'
        'u1 = { variable = "u1", scale = 2.0 }\n'
        'X = { variable = "X", scale = 1e3 }\nY = { variable = "Y", scale = 1e3 }\n')))
    plain, scaled = true_model(load_system_file(system), 1e-3), true_model(load_system_file(mapped), 1e-3)
    np.testing.assert_allclose(scaled.A, plain.A, rtol=0, atol=0)
    np.testing.assert_allclose(scaled.B, plain.B * [0.5, 1.0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(scaled.C_pos, 1e3 * plain.C_pos, rtol=1e-12, atol=0)
    np.testing.assert_allclose(scaled.C_acc, 1e3 * plain.C_acc, rtol=1e-12, atol=0)
    # u1 is scaled without a unit in the mapping: its unit is unknown, no longer the FMU's
    assert scaled.provenance["input_units"] == ["", "N.m"] != plain.provenance["input_units"]


def test_without_model_exchange_the_report_says_why(tmp_path):
    """The vendor-like FMU is Co-Simulation only: nothing to linearize, and the report
    says so rather than leaving the comparison out silently."""
    from cosim.workflows.identification import linearization_check
    from cosim.workflows.linearize import true_model

    def load_model_at(ts):  # any model: the FMU is refused before it is used
        return true_model("TwoBarLinkage", ts)
    from support.vendor_arm import SOURCES, build
    build(tmp_path)
    (tmp_path / "system.toml").write_text((SOURCES / "vendor_identification.toml").read_text())
    system = load_system_file(tmp_path / "system.toml")
    check = linearization_check(load_model_at(1e-3), system)
    assert "offers no Model Exchange" in check["linearization_skipped"], check


@pytest.mark.parametrize("change, message", [
    (('excite = ["plant.u1", "plant.u2"]', 'excite = ["plant.u9"]'), "plant.u9 is not an input"),
    (('accelerations = ["rotation.y_acc1", "rotation.y_acc2"]',
      'accelerations = ["plant.u1"]'), "plant.u1 is not an output"),
    (('excite = ["plant.u1", "plant.u2"]', 'excite = ["plant.u1", "plant.u1"]'),
     "a port is listed twice"),
    (('amplitude = 0.1', ''), "no amplitude"),
    (('connections = [', 'connections = [\n    "rotation.y_acc1 -> plant.u1",'),
     'plant.u1 is connected from rotation.y_acc1 (a RotationBlock)'),
])
def test_bad_identification_tables_name_the_port(tmp_path, capsys, change, message):
    path = tmp_path / "bad.toml"
    path.write_text(SYSTEM.replace(*change))
    assert main(["identify", str(path), "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert message in err and "bad.toml" in err and "Traceback" not in err, err


@pytest.mark.parametrize("table, message", [
    ('[identification]\nexcite = ["plant.u1"]\n', "needs excite"),
    ('[identification]\nexcite = "plant.u1"\naccelerations = ["x.y"]\n', "excite = 'plant.u1'"),
    ('[identification]\nexcite = ["nope.u1"]\naccelerations = ["plant.X"]\n',
     "'nope.u1' is not \"block.port\" of a block"),
    ('[identification]\nexcite = ["plant.u1"]\naccelerations = ["plant.X"]\nspeed = 1\n',
     "unknown key(s) speed"),
])
def test_the_table_itself_is_checked_when_the_file_loads(tmp_path, table, message):
    path = tmp_path / "bad.toml"
    path.write_text(SYSTEM.split("[identification]")[0] + table)
    with pytest.raises(SystemFileError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_system_file(path)


def test_a_runnable_file_is_identified_with_its_sources_replaced(tmp_path):
    """The bundled open-loop example, with an [identification] table appended: the
    experiment drives plant.u1, plant.u2 instead of the file's excitation block, and
    says so; the data equal the file-less bundled experiment's."""
    from cosim.workflows.experiment import run_excitation, run_system_excitation
    from cosim.files.examples import EXAMPLES
    path = tmp_path / "open_loop.toml"
    path.write_text((EXAMPLES / "linkage_open_loop.toml").read_text() + "\n[identification]"
                    + SYSTEM.split("[identification]")[1])
    record = run_system_excitation(load_system_file(path), duration=1.0)
    assert record.settings["replaced"] == {"plant.u1": "excitation.u1",
                                           "plant.u2": "excitation.u2"}
    np.testing.assert_array_equal(record.u, run_excitation("TwoBarLinkage", 1.0, 0.1, seed=1,
                                                           hold=100).u)


def test_the_empirical_transfer_function_error_tells_a_right_model_from_a_wrong_one():
    """etf_error against the data of a known system: one with a 20 % larger gain scores
    about 0.2, and the system's own model scores only the ETF's estimation error (Welch
    leakage of its slow mode, 0.024 measured), a small fraction of that."""
    from controllers.holdout import etf_error
    rng = np.random.default_rng(3)
    Q = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    A = Q @ np.diag([0.9, 0.5, -0.3]) @ Q.T  # stable, with a slow mode
    B, C, D = rng.standard_normal((3, 2)), rng.standard_normal((2, 3)), rng.standard_normal((2, 2))
    u = rng.standard_normal((20000, 2))
    x, y = np.zeros(3), np.empty((len(u), 2))
    for k in range(len(u)):
        y[k] = C @ x + D @ u[k]
        x = A @ x + B @ u[k]
    right = etf_error((A, B, C, D), u, y, 0.01)
    wrong = etf_error((A, 1.2 * B, C, 1.2 * D), u, y, 0.01)
    assert right["etf_band_hz"][1] == pytest.approx(50.0)  # up to Nyquist
    assert wrong["etf_hinf_relative"] == pytest.approx(0.2, abs=0.03)
    assert right["etf_hinf_relative"] < 0.25 * wrong["etf_hinf_relative"]
