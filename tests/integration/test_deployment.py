"""Deployment is the test: the delayed-timing controller, exported as an FMU, closes the
loop with TwoBarLinkage.fmu in two independent FMI masters (libcosim and ecos) with plain
connections, and tracks as it does in our master.

The controller comes from the CLI (`cosim design`, `cosim export-controller
--rotation`); the reference is a source FMU built here.  Our master runs the
same three FMUs under both couplings: under Jacobi it is the other masters'
loop to rounding, and under Gauss-Seidel it gives the tracking the external
runs must reach within 0.5 points.
"""

import numpy as np
import pytest

from cosim.fmi.export import build_sampled_fmu
from cosim.fmi import fmus
from cosim.files.system import fmu_block
from cosim.cli import main
from cosim.master.diagram import Diagram
from cosim.master.simulator import simulate
from support import DATA
from support.external_masters import omsimulator, run_ecos, run_libcosim, run_omsimulator

H = 1e-4
STOP = 5.0
RAW = ["acc_n", "acc_t", "theta1", "theta2"]
#: the paper's tip commands (Sec. VIII): X 1 mm at 6.36 Hz, Y 2 mm at 3.18 Hz
COMMANDS = {"reference.a1": 1e-3, "reference.f1": 6.36, "reference.a2": 2e-3,
            "reference.f2": 3.18}
WIRES = ([(f"plant.{p}", f"controller.{p}") for p in RAW]
         + [("controller.u1", "plant.u1"), ("controller.u2", "plant.u2"),
            ("reference.r1", "controller.r1"), ("reference.r2", "controller.r2")])
RECORD = ["plant.X", "plant.Y", "reference.r1", "reference.r2"]


def export_design(tmp_path, timing):
    json_file, fmu = tmp_path / f"{timing}.json", tmp_path / f"Lqg_{timing}.fmu"
    assert main(["design", "TwoBarLinkage", "-o", str(json_file), "--timing", timing]) == 0
    assert main(["export-controller", str(json_file), "-o", str(fmu), "--rotation"]) == 0
    return fmu


@pytest.fixture(scope="module")
def fmu_set(tmp_path_factory):
    folder = tmp_path_factory.mktemp("deployment")
    reference = folder / "Reference.fmu"
    source = DATA / "reference_fmu" / "model.c"
    build_sampled_fmu({"model.c": source.read_text()}, reference, H, feedthrough=False)
    return {"plant": fmus.path("TwoBarLinkage"), "reference": reference,
            "controller": export_design(folder, "delayed"),
            "paper_controller": export_design(folder, "paper")}


def loop(fmu_set, controller="controller"):
    return {"plant": fmu_set["plant"], "controller": fmu_set[controller],
            "reference": fmu_set["reference"]}


def ours(fmu_set, coupling, controller="controller"):
    """Our master on the same three FMUs and wires, recording RECORD."""
    blocks = [fmu_block(name, path, start_values={k.split(".")[1]: v for k, v in COMMANDS.items()}
                        if name == "reference" else None)
              for name, path in loop(fmu_set, controller).items()]
    result = simulate(Diagram(blocks, [(s, d) for s, d in WIRES], coupling), H, STOP)
    return np.column_stack([result[q] for q in RECORD])


def tracking(rows):
    """RMS(e)/RMS(r) per tip axis over the last second; e = (X - X_eq) - r."""
    tip, r = rows[:, :2] - rows[0, :2], rows[:, 2:]
    last = slice(-int(round(1.0 / H)), None)
    rms = lambda v: np.sqrt(np.mean(v[last] ** 2, axis=0))
    return rms(tip - r) / rms(r)


@pytest.fixture(scope="module")
def gauss_seidel(fmu_set):
    return ours(fmu_set, "gauss-seidel")


@pytest.fixture(scope="module")
def jacobi(fmu_set):
    return ours(fmu_set, "jacobi")


#: How far each master's run may be from ours under Jacobi coupling [m].  ecos steps
#: from k h by h, as we do: the same bits.  libcosim keeps time in integer ns and steps
#: from (k h_ns) 1e-9 by t_k+1 - t_k, a few ulps off h; a loop stepped with those times
#: gives its bits exactly (checked by hand), and the slow closed-loop modes carry the
#: ulps to 1.3e-12 m in 5 s (measured), 1e-9 of the 1 mm command.
SAME_LOOP = {"ecos": 0.0, "libcosim": 1e-10}


@pytest.mark.parametrize("master", [run_libcosim, run_ecos], ids=["libcosim", "ecos"])
def test_delayed_controller_fmu_tracks_in_an_external_master(fmu_set, gauss_seidel, jacobi,
                                                             master):
    n = int(round(STOP / H))
    theirs = master(loop(fmu_set), WIRES, H, n, RECORD, start_values=COMMANDS)
    assert theirs.shape == (n + 1, 4) and np.all(np.isfinite(theirs))
    name = master.__name__.removeprefix("run_")
    assert np.max(np.abs(theirs - jacobi)) <= SAME_LOOP[name]  # their loop is our Jacobi loop
    ours_error, their_error = tracking(gauss_seidel), tracking(theirs)
    assert np.all(ours_error < 0.10)  # the paper's linkage claim, in our master
    assert np.all(np.abs(their_error - ours_error) <= 0.005), (their_error, ours_error)


def test_paper_timing_controller_fmu_fails_in_libcosim_with_the_fmu_message(fmu_set):
    """What users saw before: the paper-timing design diverges within milliseconds."""
    with pytest.raises(RuntimeError, match="libcosim stopped at t = 0.00[0-9]+ s: .*became"):
        run_libcosim(loop(fmu_set, "paper_controller"), WIRES, H, int(round(0.1 / H)), RECORD,
                     start_values=COMMANDS)


@pytest.mark.skipif(omsimulator() is None, reason="no OMSimulator executable on the PATH "
                    "(docs/ssp.md, 'OMSimulator': how to build one)")
@pytest.mark.parametrize("controller", ["controller", "paper_controller"])
def test_controller_fmu_tracks_in_omsimulator_as_under_gauss_seidel(fmu_set, tmp_path,
                                                                    controller):
    """OMSimulator's fixed-step master propagates the outputs within a step in dependency
    order: our Gauss-Seidel loop, where the paper's timing holds, so both designs track.
    Its time is a running sum with a cut last step, which the sampled FMUs take."""
    n = int(round(STOP / H))
    theirs = run_omsimulator(loop(fmu_set, controller), WIRES, H, n, RECORD,
                             start_values=COMMANDS, folder=tmp_path)
    assert theirs.shape == (n + 1, 4) and np.all(np.isfinite(theirs))
    same = ours(fmu_set, "gauss-seidel", controller)
    assert np.max(np.abs(theirs - same)) <= 1e-9  # m; measured 1e-12 m (closing note)
    assert np.all(np.abs(tracking(theirs) - tracking(same)) <= 0.005)
    assert np.all(tracking(theirs) < 0.10)


def test_the_fmi3_controller_fmu_closes_the_loop_with_the_fmi2_fmu_s_bits(fmu_set, tmp_path,
                                                                         gauss_seidel):
    """`cosim export-controller --fmi-version 3` of the same design: our master steps it
    as an FMI 3.0 block (fmi3DoStep), and the 5 s loop equals the FMI 2.0 FMU's."""
    three = tmp_path / "Lqg3.fmu"
    design = tmp_path / "delayed.json"
    assert main(["design", "TwoBarLinkage", "-o", str(design)]) == 0
    assert main(["export-controller", str(design), "-o", str(three), "--rotation",
                 "--fmi-version", "3"]) == 0
    rows = ours({**fmu_set, "controller3": three}, "gauss-seidel", "controller3")
    assert np.array_equal(rows, gauss_seidel)


def test_the_clocked_controller_fmu_tracks_as_the_json_design(fmu_set, tmp_path, jacobi,
                                                             gauss_seidel):
    """`--fmi-version 3 --clocked`: the tick samples the plant before its torque acts, as
    Jacobi coupling does, so in our master (Jacobi: Gauss-Seidel would have to sample after
    the torque) the 5 s linkage loop is the unclocked FMU's Jacobi loop, bit for bit, and
    tracks within 0.5 points of the design under Gauss-Seidel."""
    clocked = tmp_path / "LqgClocked.fmu"
    design = tmp_path / "delayed.json"
    assert main(["design", "TwoBarLinkage", "-o", str(design)]) == 0
    assert main(["export-controller", str(design), "-o", str(clocked), "--rotation",
                 "--fmi-version", "3", "--clocked"]) == 0
    rows = ours({**fmu_set, "clocked": clocked}, "jacobi", "clocked")
    assert np.array_equal(rows, jacobi)
    assert np.all(tracking(rows) < 0.10)
    assert np.all(np.abs(tracking(rows) - tracking(gauss_seidel)) <= 0.005)
