"""`cosim paper --quick`: every artifact exists, the table's key numbers are within
their bounds, and the tracking errors come from the traces and agree with the
linear closed-loop prediction."""
import json

import numpy as np
import pytest

from cosim.cli import main
from traces.reader import read
from support.html_pages import check_self_contained

#: The bounds the issue sets for the paper's claims (RMS error / RMS command),
#: written here rather than imported, so that loosening the code's does not loosen these.
TWO_MASS_BOUND, LINKAGE_PLAIN_BOUND = 0.05, 0.10


#: cosim paper --quick end to end: about a minute on a quiet 2-core machine
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    status = main(["paper", "--quick", "-o", str(out)])
    return status, out, json.loads((out / "results.json").read_text())


def test_every_artifact_exists(paper):
    _, out, results = paper
    for name in ("report.md", "results.json", "fig4_two_mass_tracking.png",
                 "fig8_sensitivity.png", "fig9_xy_paths.png", "two_mass_model.json",
                 "linkage_model.json", "two_mass_experiment.mcap", "linkage_experiment.mcap"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    for figure in ("fig4_two_mass_tracking.png", "fig8_sensitivity.png", "fig9_xy_paths.png"):
        assert f"]({figure})" in report
    for key in ("two_mass", "linkage"):
        for d in results[key]["designs"].values():
            if "files" in d:
                read(out / d["files"]["trace"])  # every closed loop left a finished trace


def test_the_html_report_holds_every_figure_inline(paper):
    _, out, _ = paper
    figures = (out / "report.md").read_text().count("![")
    assert figures >= 5 and check_self_contained(out / "report.html") == figures
    assert (out / "fig9_xy_paths.svg").is_file()  # vector where the report draws it


def test_the_paper_claims_hold(paper):
    status, _, results = paper
    two_mass = results["two_mass"]["designs"]["lqg"]["tracking"]["from_trace"]
    plain = results["linkage"]["designs"]["lqg"]["tracking"]["from_trace"]
    mixed = results["linkage"]["designs"]["mixed_working_weights"]["tracking"]["from_trace"]
    assert max(two_mass) <= TWO_MASS_BOUND
    assert max(plain) <= LINKAGE_PLAIN_BOUND
    assert all(m < p for m, p in zip(mixed, plain))
    assert status == 0 and all(c["passed"] for c in results["checks"])


def test_tracking_errors_are_computed_from_the_traces(paper):
    _, out, results = paper
    d = results["two_mass"]["designs"]["lqg"]
    trace = read(out / d["files"]["trace"])
    t, x1 = trace.series("plant.x1")
    _, r1 = trace.series("reference.r1")
    last = t >= t[-1] - 1.0 + 1e-9
    ratio = np.sqrt(np.mean((x1 - x1[0] - r1)[last] ** 2)) / np.sqrt(np.mean(r1[last] ** 2))
    assert ratio == pytest.approx(d["tracking"]["from_trace"][0], rel=1e-12)
    for key in ("two_mass", "linkage"):
        for d in results[key]["designs"].values():
            if "tracking" not in d:
                continue
            gap, tol = d["tracking"]["cosim_vs_linear"], d["tracking"]["tolerance"]
            small = d["tracking"].get("small_commands")
            if small is None:
                assert gap <= tol
            else:  # the gap is the linkage's nonlinearity: it shrinks with the commands
                assert small["cosim_vs_linear"] <= tol
                assert small["deviation_over_command"] <= d["tracking"]["deviation_over_command"] / 5


def test_the_delayed_designs_survive_deployment(paper):
    """Both timings side by side: the delayed designs run under Jacobi coupling and tolerate
    wide gain errors under both couplings; the paper's are unstable under Jacobi."""
    _, _, results = paper
    for key in ("two_mass", "linkage"):
        designs = results[key]["designs"]
        assert designs["lqg_delayed"]["coupling"] == "jacobi"
        assert not designs["lqg"]["runs_under_jacobi"]
        for coupling in ("gauss-seidel", "jacobi"):
            low, high = (designs["lqg_delayed"]["robustness_on_true_plant"]["couplings"][coupling]
                         ["acc_gain_error_range"]["strict"])
            assert low <= -0.5 and high >= 0.10
    linkage = results["linkage"]["designs"]
    robust, plain = linkage["mixed_robust_delayed"], linkage["lqg_delayed"]
    assert all(m < p for m, p in zip(robust["tracking"]["from_trace"],
                                     plain["tracking"]["from_trace"]))
    for coupling in ("gauss-seidel", "jacobi"):
        low, high = (robust["robustness_on_true_plant"]["couplings"][coupling]
                     ["acc_gain_error_range"]["strict"])
        assert low <= -0.20 and high >= 0.05
