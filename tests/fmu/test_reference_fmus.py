"""The Modelica Reference-FMUs (tests/data/reference_fmus, built from their sources), each
run alone by `cosim run` through a one-block system file at its DefaultExperiment's step,
against the reference output the repository ships (which fmpy reproduces exactly).

Stair ends the simulation itself (at t = 9 s its counter reaches 10): FMI 2.0's
fmi2DoStep returns fmi2Discard with fmi2Terminated, which ends the run cleanly, exit 0,
with every row before that step."""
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
        assert ("the FMU ended the simulation at t = 8.8 s (fmi2DoStep returned fmi2Discard "
                "with fmi2Terminated)" if version == "fmi2" else "the FMU ended the simulation "
                "(fmi3DoStep's terminateSimulation) in the step from t = 8.8 s to 9 s") in err
        assert ours.time[-1] == pytest.approx(8.8) and ours["counter"][-1] == 9
    else:
        assert ours.time[-1] == pytest.approx(times[-1])


@pytest.mark.parametrize("version, model", CASES, ids=[f"{v}-{m}" for v, m in CASES])
def test_cosim_run_of_the_fmu_alone_writes_what_fmpy_simulate_gives(tmp_path, capsys, version,
                                                                     model):
    """`cosim run MODEL.fmu --output-file out.csv`, with fmpy's defaults (times from the
    DefaultExperiment), against fmpy.simulate_fmu of the same FMU at every row: another
    master, the peer users come from."""
    from fmpy import simulate_fmu
    fmu = DATA / version / f"{model}.fmu"
    out = tmp_path / "out.csv"
    assert main(["run", str(fmu), "--output-file", str(out)]) == 0, capsys.readouterr().err
    with open(out) as f:
        rows = list(csv.reader(f))
    ours = np.array(rows[1:], dtype=float)
    theirs = simulate_fmu(str(fmu), fmi_type="CoSimulation", output_interval=float(
        read_model_description(str(fmu)).defaultExperiment.stepSize))
    assert rows[0] == ["time", *[n for n in theirs.dtype.names if n != "time"]]
    n = min(len(ours), len(theirs))  # Stair: fmpy also keeps the state after its last step
    assert len(theirs) - n <= 1 and n > 10
    np.testing.assert_allclose(ours[:n, 0], theirs["time"][:n], rtol=0, atol=1e-9)
    for i, name in enumerate(rows[0][1:], start=1):
        np.testing.assert_allclose(ours[:n, i], theirs[name][:n], rtol=1e-12, atol=1e-12,
                                   err_msg=f"{model} {name}")
