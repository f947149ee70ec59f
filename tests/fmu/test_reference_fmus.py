"""The Modelica Reference-FMUs (tests/data/reference_fmus, built from their sources), each
run alone by `cosim run` through a one-block system file at its DefaultExperiment's step,
against the reference output the repository ships (which fmpy reproduces exactly).

Stair ends the simulation itself (at t = 9 s its counter reaches 10): FMI 2.0's
fmi2DoStep returns fmi2Discard with fmi2Terminated (FMI 3.0: terminateSimulation), which
ends the run cleanly, exit 0, with the row at that step's end the last."""
import csv
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.cli import main
from traces.reader import read

DATA = Path(__file__).resolve().parents[1] / "data" / "reference_fmus"
#: (FMI version, model): ours against the reference at each of our rows.  Stair's
#: output is an Integer (FMI 2.0) or Int32 (FMI 3.0), through fmpy's typed calls.
CASES = [(v, m) for v in ("fmi2", "fmi3")
         for m in ("BouncingBall", "Dahlquist", "Stair", "VanDerPol")]


def _reference(model):
    with open(DATA / "ref" / f"{model}_out.csv") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def _run(tmp_path, version, model, capsys):
    fmu = DATA / version / f"{model}.fmu"
    experiment = read_model_description(str(fmu)).defaultExperiment
    system = tmp_path / f"{model}.toml"
    system.write_text(f'step_size = {experiment.stepSize}\nstop_time = {experiment.stopTime}\n'
                      f'[blocks.m]\nfile = "{fmu}"\n')
    status = main(["run", str(system), "--trace", str(tmp_path / "run.mcap")])
    return status, capsys.readouterr().err, read(tmp_path / "run.mcap")["/m/outputs"]


@pytest.mark.parametrize("version, model", CASES, ids=[f"{v}-{m}" for v, m in CASES])
def test_a_reference_fmu_alone_equals_its_reference_output(tmp_path, capsys, version, model):
    status, err, ours = _run(tmp_path, version, model, capsys)
    assert status == 0, err
    names, reference = _reference(model)
    times = reference[:, 0]
    rows = [int(np.argmin(np.abs(times - t))) for t in ours.time]
    assert np.max(np.abs(times[rows] - ours.time)) <= 1e-9  # every row of ours has its row
    for i, name in enumerate(names[1:], start=1):
        np.testing.assert_allclose(ours[name], reference[rows, i], rtol=1e-12, atol=1e-12,
                                   err_msg=f"{model} {name}")
    if model == "Stair":
        how = ("fmi2DoStep returned fmi2Discard with fmi2Terminated" if version == "fmi2"
               else "fmi3DoStep's terminateSimulation")
        assert (f"the FMU ended the simulation ({how}) in the step from t = 8.8 s to 9 s; the "
                f"run ends with the row at that step's end") in err
        assert ours.time[-1] == pytest.approx(9.0) and ours["counter"][-1] == 10  # its row
    else:
        assert ours.time[-1] == pytest.approx(times[-1])


@pytest.mark.parametrize("version, model", CASES, ids=[f"{v}-{m}" for v, m in CASES])
def test_cosim_run_of_the_fmu_alone_writes_what_fmpy_simulate_gives(tmp_path, capsys, version,
                                                                     model):
    """`cosim run MODEL.fmu --output-file out.csv`, with fmpy's defaults (times from the
    DefaultExperiment, the step by fmpy's rule), against fmpy.simulate_fmu of the same FMU
    with its defaults, at every row: another master, the peer users come from."""
    from fmpy import simulate_fmu
    fmu = DATA / version / f"{model}.fmu"
    out = tmp_path / "out.csv"
    assert main(["run", str(fmu), "--output-file", str(out)]) == 0, capsys.readouterr().err
    with open(out) as f:
        rows = list(csv.reader(f))
    ours = np.array(rows[1:], dtype=float)
    theirs = simulate_fmu(str(fmu), fmi_type="CoSimulation")  # fmpy's own default step
    assert rows[0] == ["time", *[n for n in theirs.dtype.names if n != "time"]]
    n = len(theirs)
    assert len(ours) == n and n > 10  # Stair: both keep the row after its last step
    np.testing.assert_allclose(ours[:n, 0], theirs["time"][:n], rtol=0, atol=1e-9)
    for i, name in enumerate(rows[0][1:], start=1):
        np.testing.assert_allclose(ours[:n, i], theirs[name][:n], rtol=1e-12, atol=1e-12,
                                   err_msg=f"{model} {name}")


@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
@pytest.mark.parametrize("model", ["Dahlquist", "VanDerPol", "BouncingBall"])
def test_a_run_from_a_start_time_equals_fmpy_s(tmp_path, capsys, version, model):
    """--start-time 0.5 (fmpy simulate's --start-time): the FMUs are given t = 0.5 + k h,
    and the rows are at those times."""
    from fmpy import simulate_fmu
    fmu = DATA / version / f"{model}.fmu"
    out = tmp_path / "out.csv"
    assert main(["run", str(fmu), "--start-time", "0.5", "--output-file", str(out)]) == 0, \
        capsys.readouterr().err
    with open(out) as f:
        rows = list(csv.reader(f))
    ours = np.array(rows[1:], dtype=float)
    theirs = simulate_fmu(str(fmu), fmi_type="CoSimulation", start_time=0.5)
    assert ours[0, 0] == 0.5 and len(ours) == len(theirs)
    np.testing.assert_allclose(ours[:, 0], theirs["time"], rtol=0, atol=1e-9)
    for i, name in enumerate(rows[0][1:], start=1):
        np.testing.assert_allclose(ours[:, i], theirs[name], rtol=1e-12, atol=1e-12,
                                   err_msg=f"{model} {name}")


@pytest.mark.parametrize("loop", [[], ["--python-loop"]], ids=["C", "Python"])
def test_a_system_file_s_start_time_reaches_the_fmu_and_the_trace(tmp_path, capsys, loop):
    """Our TwoMass FMU refuses a doStep whose time is not its own (the glue checks every
    currentCommunicationPoint against the startTime it was set up with plus its steps),
    so a run that ends cleanly was given t_k = start_time + k h by either executor."""
    system = tmp_path / "s.toml"
    system.write_text('step_size = 1e-3\nstart_time = 0.75\nstop_time = 1.0\n'
                      'connections = ["f.u1 -> m.u1", "f.u2 -> m.u2"]\n'
                      '[blocks.m]\nfile = "TwoMass.fmu"\n'
                      '[blocks.f]\ntype = "signal"\nu1 = { kind = "constant", value = 1.0 }\n'
                      'u2 = { kind = "constant", value = 0.0 }\n')
    trace = tmp_path / "run.mcap"
    assert main(["run", str(system), "--trace", str(trace), *loop]) == 0, \
        capsys.readouterr().err
    run = read(trace)
    np.testing.assert_allclose(run["/m/outputs"].time, 0.75 + 1e-3 * np.arange(251), rtol=0,
                               atol=1e-12)
    assert run.metadata["cosim"]["start_time_s"] == "0.75"
