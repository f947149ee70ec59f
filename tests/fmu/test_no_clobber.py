"""No command destroys data (issue 15): an output that is one of the command's inputs
(the same path, a hard link or a symlink) is refused and the input stays byte-identical;
a run refused before its first step leaves an existing trace as it was; a second writer
of a trace being written fails at once."""
import os
import shutil
import subprocess
import sys
import time

import pytest

from cosim.cli import main
from cosim.files.examples import EXAMPLES
from traces.reader import read
from traces.writer import partial_path


@pytest.fixture
def system(tmp_path):
    """The bundled two-mass closed loop, copied with its controller into tmp_path."""
    path = tmp_path / "s.toml"
    shutil.copy(EXAMPLES / "two_mass_closed_loop.toml", path)
    shutil.copy(EXAMPLES / "two_mass_controller.json", tmp_path)
    return path


@pytest.fixture
def trace(system, tmp_path):
    path = tmp_path / "run.mcap"
    assert main(["run", str(system), "--stop-time", "0.05", "--trace", str(path)]) == 0
    return path


def _alias(path, how):
    """``path`` itself, a hard link to it or a symlink to it."""
    if how == "same path":
        return path
    alias = path.with_name(f"{how.replace(' ', '_')}_{path.name}")
    (os.link if how == "hard link" else os.symlink)(path, alias)
    return alias


ALIASES = ["same path", "hard link", "symlink"]


def _refused(argv, kept, capsys, words="is the input file"):
    before = kept.read_bytes()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
    assert kept.read_bytes() == before


@pytest.mark.parametrize("how", ALIASES)
def test_run_refuses_a_trace_path_that_is_its_system_file(system, capsys, how):
    _refused(["run", str(system), "--stop-time", "0.01", "--trace", str(_alias(system, how))],
             system, capsys)


@pytest.mark.parametrize("how", ALIASES)
def test_export_refuses_to_write_the_csv_over_its_trace(trace, capsys, how):
    _refused(["trace", "export", str(trace), "--csv", str(_alias(trace, how))], trace, capsys)


@pytest.mark.parametrize("how", ALIASES)
def test_recover_refuses_a_target_that_is_its_source(trace, capsys, how):
    _refused(["trace", "recover", str(trace), str(_alias(trace, how))], trace, capsys)


@pytest.mark.parametrize("how", ALIASES)
def test_design_refuses_to_write_over_its_model(two_mass_model_file, tmp_path, capsys, how):
    model = tmp_path / "model.json"
    shutil.copy(two_mass_model_file, model)
    capsys.readouterr()
    _refused(["design", str(model), "-o", str(_alias(model, how))], model, capsys)


def test_compare_and_plot_refuse_to_write_over_a_trace(trace, capsys):
    _refused(["trace", "compare", str(trace), str(trace), "-o", str(trace)], trace, capsys)
    _refused(["trace", "plot", str(trace), "-o", str(trace)], trace, capsys)


def test_an_output_folder_that_does_not_exist_is_refused_before_the_work(system, capsys):
    assert main(["run", str(system), "--trace", str(system.parent / "nope" / "r.mcap")]) == 2
    err = capsys.readouterr().err
    assert "nope does not exist" in err and "Traceback" not in err, err


def test_a_run_refused_at_initialization_leaves_the_existing_trace(system, trace, capsys):
    before = trace.read_bytes()
    bad = system.with_name("bad.toml")
    text = system.read_text()
    bad.write_text(text.replace("[blocks.plant]", "[blocks.plant]\nparameters = { m1 = -1.0 }"))
    assert main(["run", str(bad), "--trace", str(trace)]) == 2
    assert "could not start" in capsys.readouterr().err
    assert trace.read_bytes() == before
    assert not partial_path(trace).exists()


def test_a_second_writer_of_the_same_trace_fails_at_once(system, tmp_path):
    """The first run is still writing when the second starts, whatever the machine's speed:
    it is given a stop time no machine reaches in the test's life (a row traced every
    1000 steps keeps its trace small), and this test ends it (Ctrl-C) once the second has
    been refused.  The wait is for a state: chunks in the first's partial file (its writer
    locked the file when it opened it, before any chunk)."""
    path = tmp_path / "shared.mcap"
    first = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(system),
                              "--stop-time", "1e6", "--trace-every", "1000",
                              "--trace", str(path)],
                             stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        while not (partial_path(path).exists() and partial_path(path).stat().st_size > 50_000):
            assert first.poll() is None, first.stderr.read()  # it must not have stopped
            time.sleep(0.05)
        second = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(system),
                                 "--stop-time", "1", "--trace", str(path)],
                                capture_output=True, text=True, cwd=tmp_path, timeout=60)
        assert second.returncode == 2, second.stderr
        assert "being written by another process" in second.stderr
        assert "Traceback" not in second.stderr
        assert first.poll() is None  # the first run goes on
    finally:
        first.send_signal(2)  # Ctrl-C: it finishes its trace
        first.communicate(timeout=60)
    assert first.returncode == 130
    assert read(path)["/plant/outputs"].time[-1] > 0.1


def test_a_killed_runs_partial_file_is_not_overwritten_by_the_next_run(system, tmp_path, capsys):
    path = tmp_path / "run.mcap"
    partial_path(path).write_bytes(b"\x89MCAP0\r\n unfinished chunks of a killed run")
    before = partial_path(path).read_bytes()
    assert main(["run", str(system), "--stop-time", "0.01", "--trace", str(path)]) == 2
    err = capsys.readouterr().err
    assert "killed" in err and "cosim trace recover" in err
    assert partial_path(path).read_bytes() == before and not path.exists()


def test_outputs_get_the_permissions_of_a_plain_open(trace, tmp_path):
    """Written beside the target and renamed, an output keeps the umask's permissions
    (0600 from mkstemp would make a shared result unreadable to others)."""
    mask = os.umask(0o022)
    try:
        assert main(["trace", "export", str(trace), "--csv", str(tmp_path / "out.csv")]) == 0
    finally:
        os.umask(mask)
    assert (tmp_path / "out.csv").stat().st_mode & 0o777 == 0o644


@pytest.fixture
def campaign(system, tmp_path):
    """A two-sample campaign over the copied two-mass loop, its controller from the file."""
    path = tmp_path / "camp.toml"
    path.write_text('system = "s.toml"\nstop_time = 0.01\nsamples = 2\nseed = 1\n\n[vary]\n'
                    '"blocks.plant.parameters.m1" = { uniform = [0.9, 1.1] }\n\n[metrics]\n'
                    'tracking = { positions = ["plant.x1"], references = ["reference.r1"], '
                    'last = 0.005 }\n')
    return path


@pytest.mark.parametrize("how", ALIASES)
def test_a_campaign_sample_never_traces_over_a_file_its_system_names(campaign, capsys, how):
    controller = campaign.parent / "two_mass_controller.json"
    _refused(["campaign", str(campaign), "--sample", "0", "--trace", str(_alias(controller, how))],
             controller, capsys)


def test_a_run_never_traces_over_a_local_plant_fmu(system, tmp_path, capsys):
    from cosim.fmi import fmus
    plant = tmp_path / "TwoMass.fmu"
    shutil.copy(fmus.path("TwoMass"), plant)
    system.write_text(system.read_text().replace('file = "TwoMass.fmu"',
                                                 f'file = "{plant.name}"'))
    _refused(["run", str(system), "--stop-time", "0.01", "--trace", str(plant)], plant, capsys)


def test_no_output_goes_into_the_installed_package(system, capsys):
    """Not the bundled FMUs, nor a new file beside them: the package's folders are not
    outputs, whichever command writes."""
    from cosim.fmi import fmus
    installed = fmus.path("TwoMass")
    before = installed.read_bytes()
    try:
        for target, words in ((installed, "is the input file"),
                              (installed.with_name("new.mcap"), "of the installed package")):
            assert main(["run", str(system), "--stop-time", "0.01", "--trace", str(target)]) == 2
            err = capsys.readouterr().err
            assert words in err and "Traceback" not in err, err
            assert not installed.with_name("new.mcap").exists()
        assert main(["export-controller", str(system.parent / "two_mass_controller.json"),
                     "-o", str(installed.with_name("Lqg.fmu"))]) == 2
        assert "installed package" in capsys.readouterr().err
        assert not installed.with_name("Lqg.fmu").exists()
    finally:
        if installed.read_bytes() != before:  # restore what a failing test destroyed
            installed.write_bytes(before)
    assert installed.read_bytes() == before


def test_a_python_session_may_read_a_trace_and_write_it_again(system, tmp_path):
    """Outside a command nothing is an input: a notebook reruns a cell that rewrites the
    trace it read."""
    from cosim.files.system import load_system_file
    from cosim.master.simulator import simulate
    path = tmp_path / "again.mcap"
    for _ in range(2):
        simulate(load_system_file(system).build(), 1e-4, 0.01, trace=path)
        assert read(path).field_names()
