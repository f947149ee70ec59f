"""Model Exchange FMUs integrated by the master (``cosim.fmi.model_exchange``): the
Reference-FMUs' Model Exchange interfaces, FMI 2.0 and 3.0, with both solvers.

The truths: the analytic solutions of Dahlquist (x = exp(-k t)) and of BouncingBall
(parabolas between bounces, each bounce at e times the impact speed, at rest below
v_min), a fine fixed-step run for VanDerPol, and fmpy's own Model Exchange master.  The
repository's shipped references are no truth here: they come from the FMUs' fixed-step
Euler in Co-Simulation (BouncingBall 0.024 m, VanDerPol 0.35 from the exact solution).
"""
import csv
import shutil
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu

from cosim.cli import main
from cosim.fmi.errors import FmuTerminated
from cosim.fmi.model_exchange import FmuMeBlock, Solver
from cosim.master.diagram import Diagram
from cosim.master.simulator import SimulationStopped, simulate
from support import DATA
from traces.reader import read

FMUS = DATA / "reference_fmus"
VERSIONS = ["fmi2", "fmi3"]
CVODE, RK4 = Solver("cvode", rtol=1e-8), Solver("rk4", max_step=1e-3)
#: the bounds the tests hold each solver to, on problems with an exact solution: CVODE's
#: global error stays within 100 rtol here (measured 8.9e-8 at rtol 1e-8); RK4 with
#: bisected events is exact to rounding on these (measured 8.2e-12)
BOUND = {"cvode": 100 * CVODE.rtol, "rk4": 1e-9}


def run(version, model, solver, h, stop):
    block = FmuMeBlock("m", FMUS / version / f"{model}.fmu", solver=solver)
    return simulate(Diagram([block], []), h, stop)


def bouncing_ball(t, h0=1.0, g=9.81, e=0.7, v_min=0.1):
    """The height [m] of the Reference-FMU BouncingBall at times t [s], exactly."""
    out = np.zeros_like(t)
    first, speed = np.sqrt(2 * h0 / g), np.sqrt(2 * g * h0)
    for i, x in enumerate(t):
        if x < first:
            out[i] = h0 - 0.5 * g * x * x
            continue
        start, v = first, e * speed
        while v >= v_min:
            flight = 2 * v / g
            if x < start + flight:
                tau = x - start
                out[i] = v * tau - 0.5 * g * tau * tau
                break
            start, v = start + flight, e * v
    return out


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("solver", [CVODE, RK4], ids=["cvode", "rk4"])
def test_dahlquist_is_the_exponential(version, solver):
    result = run(version, "Dahlquist", solver, 0.1, 10.0)
    error = np.max(np.abs(result["m.x"] - np.exp(-result.time)))
    assert error <= BOUND[solver.kind], error


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("solver", [CVODE, RK4], ids=["cvode", "rk4"])
def test_bouncing_ball_bounces_where_the_analytic_ball_does(version, solver):
    """Its state events (h crossing 0) located by the solver, eight bounces in 3 s, then
    at rest: every row within the solver's bound of the exact height."""
    result = run(version, "BouncingBall", solver, 0.01, 3.0)
    exact = bouncing_ball(result.time)
    assert np.max(np.abs(result["m.h"] - exact)) <= BOUND[solver.kind]
    assert np.sum(np.diff(np.sign(np.diff(result["m.h"]))) > 0) >= 5  # it bounced


@pytest.mark.parametrize("version", VERSIONS)
def test_van_der_pol_with_cvode_equals_a_fine_rk4_run(version):
    fine = run(version, "VanDerPol", Solver("rk4", max_step=1e-3), 0.01, 20.0)
    coarse = run(version, "VanDerPol", CVODE, 0.01, 20.0)
    assert np.max(np.abs(fine["m.x0"] - coarse["m.x0"])) <= 1e-6  # measured 3.4e-7


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", ["Dahlquist", "VanDerPol", "BouncingBall"])
def test_cosim_run_as_model_exchange_equals_fmpy_s_model_exchange(tmp_path, capsys, version,
                                                                  model):
    """`cosim run X.fmu --fmi-type ModelExchange`: fmpy's defaults (its step rule, rtol
    1e-5, CVODE) in both masters.  fmpy limits CVODE's step to the run's length / 50,
    ours to the communication step, so the two differ within CVODE's error."""
    out = tmp_path / "out.csv"
    assert main(["run", str(FMUS / version / f"{model}.fmu"), "--fmi-type", "ModelExchange",
                 "--output-file", str(out)]) == 0, capsys.readouterr().err
    with open(out) as f:
        rows = list(csv.reader(f))
    ours = np.array(rows[1:], dtype=float)
    theirs = simulate_fmu(str(FMUS / version / f"{model}.fmu"), fmi_type="ModelExchange",
                          record_events=False)
    assert len(ours) == len(theirs)
    np.testing.assert_allclose(ours[:, 0], theirs["time"], rtol=0, atol=1e-9)
    for i, name in enumerate(rows[0][1:], start=1):
        scale = max(1.0, np.max(np.abs(theirs[name])))
        assert np.max(np.abs(ours[:, i] - theirs[name])) <= 1e-3 * scale, name


def test_rk4_repeats_its_bits(tmp_path):
    a, b = (run("fmi2", "BouncingBall", RK4, 0.01, 3.0)["m.h"] for _ in range(2))
    assert np.array_equal(a, b)


def test_a_time_event_that_ends_the_simulation_ends_the_run_cleanly():
    """Stair counts by time events, one a second, and terminates at counter 10 (t = 9 s),
    as its Co-Simulation interface does."""
    with pytest.raises(SimulationStopped) as stopped:
        run("fmi3", "Stair", CVODE, 0.2, 10.0)
    assert isinstance(stopped.value.__cause__, FmuTerminated)
    result = stopped.value.result
    assert result.time[-1] == pytest.approx(9.0)  # the row at the ending event, kept
    np.testing.assert_array_equal(result["m.counter"], 1 + np.floor(result.time + 1e-9))


def model_exchange_only(source, target):
    """A copy of ``source`` whose model description offers Model Exchange only, as a
    vendor's plant may be shipped."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                start = text.index("<CoSimulation")
                end = text.index(">", text.index("</CoSimulation>") if "</CoSimulation>" in
                                 text else start) + 1
                data = (text[:start] + text[end:]).encode()
            zout.writestr(item, data)
    return target


@pytest.mark.parametrize("version", VERSIONS)
def test_a_system_file_runs_a_model_exchange_only_fmu_and_says_how(tmp_path, capsys, version):
    model_exchange_only(FMUS / version / "BouncingBall.fmu", tmp_path / "Ball.fmu")
    system = tmp_path / "s.toml"
    system.write_text('step_size = 0.01\nstop_time = 3.0\n[blocks.ball]\nfile = "Ball.fmu"\n'
                      'solver = "rk4"\nmax_step = 1e-3\n')
    trace = tmp_path / "run.mcap"
    assert main(["run", str(system), "--trace", str(trace)]) == 0, capsys.readouterr().err
    run_ = read(trace)
    ball = run_["/ball/outputs"]
    assert np.max(np.abs(ball["h"] - bouncing_ball(ball.time))) <= BOUND["rk4"]
    assert run_.metadata["cosim"]["fmu.ball.interface"] == "ModelExchange"
    assert run_.metadata["cosim"]["fmu.ball.solver"].startswith("rk4 (fixed step), max_step "
                                                                "= 0.001 s")


@pytest.mark.parametrize("keys, words", [
    ('interface = "ModelExchange"\nsolver = "euler"', "solver = 'euler'; valid: 'cvode', 'rk4'"),
    ('interface = "ModelExchange"\nrtol = -1', "rtol = -1; give a positive number"),
    ('interface = "ME"', "interface = 'ME'; valid: CoSimulation, ModelExchange"),
    ('solver = "rk4"', "solver: keys of a Model Exchange solver, but the block runs as "
                       "Co-Simulation"),
])
def test_a_bad_solver_choice_is_refused_naming_the_key(tmp_path, capsys, keys, words):
    shutil.copy(FMUS / "fmi2" / "BouncingBall.fmu", tmp_path / "Ball.fmu")
    system = tmp_path / "s.toml"
    system.write_text(f'step_size = 0.01\nstop_time = 1.0\n[blocks.ball]\nfile = "Ball.fmu"\n'
                      f'{keys}\n')
    assert main(["run", str(system)]) == 2
    err = capsys.readouterr().err
    assert f"{system}: blocks.ball" in err and words in err, err


def test_a_solver_for_a_co_simulation_run_is_refused(capsys):
    assert main(["run", str(FMUS / "fmi2" / "BouncingBall.fmu"), "--solver", "rk4"]) == 2
    assert ("--solver and --relative-tolerance choose how Model Exchange is integrated, but "
            "the FMU runs as Co-Simulation; add --fmi-type ModelExchange"
            in capsys.readouterr().err)


@pytest.mark.parametrize("version", VERSIONS)
def test_discrete_inputs_are_set_in_event_mode(tmp_path, capsys, version):
    """Feedthrough as Model Exchange with the repository's input file: its discrete and
    integer inputs may be set in Event Mode only (the FMU refuses them otherwise), so a
    change is an input event; the outputs follow the held inputs as in Co-Simulation."""
    source = tmp_path / "in.csv"
    with open(FMUS / "in" / "Feedthrough_tests_in.csv") as f:
        rows = [row[:4] for row in csv.reader(f)]  # without the String column
    with open(source, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    fmu = FMUS / version / "Feedthrough.fmu"
    outputs = {}
    for interface in ("ModelExchange", "CoSimulation"):
        out = tmp_path / f"{interface}.csv"
        assert main(["run", str(fmu), "--fmi-type", interface, "--input-file", str(source),
                     "--stop-time", "4", "--step-size", "0.01", "--output-file", str(out)]) == 0, \
            capsys.readouterr().err
        with open(out) as f:
            table = list(csv.reader(f))
        outputs[interface] = {name: np.array([r[i] if name == "String_output" else float(r[i])
                                              for r in table[1:]])
                              for i, name in enumerate(table[0])}
    me, cs = outputs["ModelExchange"], outputs["CoSimulation"]
    for name in ("Float64_discrete_output", "Int32_output", "Float64_continuous_output",
                 "String_output"):
        assert np.array_equal(me[name], cs[name]), name
    assert set(me["String_output"]) == {"Set me!"}  # the String input's start value, echoed
    assert np.ptp(me["Int32_output"]) > 0  # the Int32 input changed during the run


def test_a_next_event_time_before_the_start_is_no_event(tmp_path, capsys):
    """Stair reports its first event at t = 1 s whatever the start time; from 2.5 s that
    would send the integration back in time (setTime 2.5, then 1.0).  It is no time event:
    the counter keeps its start value instead of jumping."""
    out = tmp_path / "out.csv"
    assert main(["run", str(FMUS / "fmi2" / "Stair.fmu"), "--fmi-type", "ModelExchange",
                 "--start-time", "2.5", "--stop-time", "5", "--output-file", str(out)]) == 0, \
        capsys.readouterr().err
    with open(out) as f:
        counter = [float(row[1]) for row in list(csv.reader(f))[1:]]
    assert set(counter) == {1.0}
