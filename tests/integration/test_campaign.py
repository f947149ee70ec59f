"""cosim campaign: against a real Dask scheduler and two worker processes started here with
the `dask scheduler` / `dask worker` commands; each row checked against a direct
`cosim run` of its sample's system; resume after a rerun and after a kill; a diverging
sample; bad input."""
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from traces.reader import read as read_trace

from support.html_pages import check_self_contained
from support.campaigns import LAST, STOP, VARY, campaign_file as _campaign

DASK = Path(sys.executable).parent / "dask"


def _stop(process):
    """End a process this test started (by its own handle), politely, then for sure."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """The address of a Dask scheduler on localhost with two single-threaded worker
    processes, each its own `dask worker` command."""
    from distributed import Client
    folder = tmp_path_factory.mktemp("dask")
    file = folder / "scheduler.json"
    started = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                 "--no-dashboard", "--scheduler-file", str(file)],
                                cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(600):  # the scheduler writes its address once it listens
            if file.is_file() and file.stat().st_size:
                break
            time.sleep(0.05)
        address = json.loads(file.read_text())["address"]
        for i in range(2):
            started.append(subprocess.Popen(
                [str(DASK), "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                 "--name", f"w{i}", "--local-directory", str(folder / f"w{i}")],
                cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
            workers = set(client.scheduler_info()["workers"])
        yield address, workers
    finally:
        for process in reversed(started):
            _stop(process)


def _rows(out):
    from cosim.workflows.campaign_results import read
    return read(out).to_pylist()


def _direct(folder, row, stop=STOP, controller=None):
    """The truth for a row: its sample's system file, written here by editing the TOML
    text (its plant parameters, and ``controller``, a controller file, if given), run by
    `cosim run` with a trace of every step; the tracking ratios (None if it stopped)."""
    parameters = {k.removeprefix("blocks.plant.parameters."): v for k, v in row.items()
                  if k.startswith("blocks.plant.parameters.")}
    text = (folder / "loop.toml").read_text().replace(
        'file = "TwoBarLinkage.fmu"\n',
        'file = "TwoBarLinkage.fmu"\nparameters = { '
        + ", ".join(f"{k} = {v!r}" for k, v in parameters.items()) + " }\n")
    if controller:
        text = text.replace('file = "linkage_controller.json"', f'file = "{controller}"')
    system = folder / f"direct_{row['sample']}.toml"
    system.write_text(text)
    trace = folder / f"direct_{row['sample']}.mcap"
    status = main(["run", str(system), "--stop-time", str(stop), "--trace", str(trace)])
    if status != 0:
        return None
    data = read_trace(trace)
    t, _ = data.series("plant.X")
    last = t > stop - LAST + 0.5e-4  # the last LAST / h steps
    ratios = []
    for p, r in (("plant.X", "reference.r1"), ("plant.Y", "reference.r2")):
        pos, ref = data.series(p)[1], data.series(r)[1]
        e = pos - pos[0] - ref
        ratios.append(np.sqrt(np.mean(e[last] ** 2)) / np.sqrt(np.mean(ref[last] ** 2)))
    return ratios




@pytest.mark.slow
def test_a_campaign_on_a_real_cluster_matches_direct_runs_and_resumes(scheduler, tmp_path,
                                                                     capsys):
    address, workers = scheduler
    path, out = _campaign(tmp_path, VARY), tmp_path / "out"
    assert main(["campaign", str(path), "-o", str(out), "--scheduler", address, "--json",
                 "--batch", "4"]) == 0  # tasks of 4 and 2 samples
    summary = json.loads(capsys.readouterr().out)
    assert summary["ran"] == 6 and summary["rows"] == 6
    rows = _rows(out)
    assert [r["sample"] for r in rows] == list(range(6))
    assert {r["worker"] for r in rows} <= workers
    assert len({r["blocks.plant.parameters.m2"] for r in rows}) == 6  # drawn, not repeated
    for row in rows:
        assert row["finished"] and row["stable"] and row["message"] is None
        truth = _direct(tmp_path, row)
        assert abs(row["tracking.plant.X"] - truth[0]) <= 1e-9
        assert abs(row["tracking.plant.Y"] - truth[1]) <= 1e-9
    # a rerun with the same OUTDIR finds every sample: nothing runs, nothing is written
    files = {p: p.stat().st_mtime_ns for p in (out / "samples").iterdir()}
    capsys.readouterr()  # the direct runs' lines
    assert main(["campaign", str(path), "-o", str(out), "--scheduler", address, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ran"] == 0 and summary["rows"] == 6
    assert {p: p.stat().st_mtime_ns for p in (out / "samples").iterdir()} == files
    assert _rows(out) == rows


@pytest.mark.slow
def test_a_killed_campaign_rerun_completes_the_set(scheduler, tmp_path):
    """SIGKILL of the campaign command halfway (no clean-up at all), then the same
    command again: every sample once, the rows written before the kill kept as they were."""
    address, _ = scheduler
    n = 60
    path, out = _campaign(tmp_path, VARY, samples=n, stop=1.0), tmp_path / "out"
    command = [sys.executable, "-m", "cosim.cli", "campaign", str(path), "-o", str(out),
               "--scheduler", address]
    # cwd: not the project folder, whose source tree would shadow the installed package
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               cwd=tmp_path)
    try:
        for _ in range(6000):
            if len(list((out / "samples").glob("part-*.parquet"))) >= 3 or \
                    process.poll() is not None:
                break
            time.sleep(0.01)
        process.send_signal(signal.SIGKILL)
    finally:
        process.wait()
    before = {p.name: p.read_bytes() for p in (out / "samples").glob("part-*.parquet")}
    assert 3 <= len(_rows(out)) < n, "the campaign was not stopped halfway"
    assert main(["campaign", str(path), "-o", str(out), "--scheduler", address]) == 0
    rows = _rows(out)
    assert sorted(r["sample"] for r in rows) == list(range(n))
    for name, content in before.items():
        assert (out / "samples" / name).read_bytes() == content


@pytest.mark.slow
def test_sigterm_ends_a_local_campaign_with_143_and_its_workers(tmp_path):
    """SIGTERM (what `kill` sends) to a campaign on its LocalCluster: exit status 143, every
    process the campaign started is gone, and the rows written so far read back."""
    import psutil
    path, out = _campaign(tmp_path, VARY, samples=200, stop=1.0), tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "cosim.cli", "campaign", str(path), "-o",
                                str(out), "--workers", "2"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               cwd=tmp_path)
    try:
        for _ in range(6000):
            if list((out / "samples").glob("part-*.parquet")) or process.poll() is not None:
                break
            time.sleep(0.01)
        children = psutil.Process(process.pid).children(recursive=True)
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=60) == 143
    finally:
        _stop(process)
    assert children and not psutil.wait_procs(children, timeout=15)[1]  # none alive
    assert "cosim: interrupted" in process.stderr.read()
    rows = _rows(out)
    assert 0 < len(rows) < 200 and all(r["finished"] for r in rows)


@pytest.mark.slow
def test_a_diverging_sample_is_a_failed_row_on_a_local_cluster(tmp_path, capsys):
    """Without --scheduler: a LocalCluster.  +100 % accelerometer scale error makes the loop
    diverge; its row carries the FMU's message, as a direct `cosim run` prints it."""
    vary = ['"blocks.plant.parameters.acc_n_scale_error" = [0.0, 1.0, 0.05]']
    path, out = _campaign(tmp_path, vary, samples=None, extra='kind = "grid"'), tmp_path / "out"
    assert main(["campaign", str(path), "-o", str(out), "--workers", "2"]) == 0
    rows = _rows(out)
    assert [r["blocks.plant.parameters.acc_n_scale_error"] for r in rows] == [0.0, 1.0, 0.05]
    assert rows[0]["finished"] and rows[2]["finished"]
    failed = rows[1]
    assert not failed["finished"] and not failed["stable"] and failed["stopped_at_s"] < STOP
    capsys.readouterr()
    assert _direct(tmp_path, failed) is None  # the direct run stops too, exit 1
    fmu_says = [line for line in capsys.readouterr().err.splitlines() if "[Error]" in line]
    assert fmu_says and fmu_says[0].strip() in failed["message"]
    assert "diverged" in failed["message"]
    report = (out / "report.md").read_text()
    assert "1 x [Error] fmi2DoStep" in report and (out / "stability.png").is_file()
    figures = report.count("![")
    assert figures >= 2 and check_self_contained(out / "report.html") == figures
    html = (out / "report.html").read_text()
    assert f"cosim campaign {path} --sample 1 --trace sample_1.mcap" in html
    # the failed sample again, here, with a trace: the same row, and the run on record
    trace = tmp_path / "sample1.mcap"
    assert main(["campaign", str(path), "--sample", "1", "--trace", str(trace)]) == 1
    again = json.loads(capsys.readouterr().out)
    assert again["message"] == failed["message"]
    assert again["stopped_at_s"] == failed["stopped_at_s"]
    recorded = read_trace(trace)
    assert recorded.series("plant.X")[0][-1] == pytest.approx(failed["stopped_at_s"])
    assert "'acc_n_scale_error': 1.0" in recorded.metadata["cosim"]["fmu.plant.start_values"]


@pytest.mark.slow
def test_designed_samples_match_cosim_design_and_run(scheduler, tmp_path, capsys):
    """Each sample designs its controller ([design], design.R varied): its tracking equals
    `cosim design` + `cosim run` of the same settings, and its predicted gain tolerance is
    the one `cosim design` writes into the controller's provenance."""
    address, _ = scheduler
    vary = ['"design.R" = [1e-6, 3e-6]']
    path, out = _campaign(tmp_path, vary, samples=None, extra='kind = "grid"'), tmp_path / "out"
    path.write_text(path.read_text() + '[design]\nmodel = "TwoBarLinkage"\ntiming = "paper"\n')
    assert main(["campaign", str(path), "-o", str(out), "--scheduler", address]) == 0
    for row in _rows(out):
        assert row["finished"], row["message"]
        controller = tmp_path / f"designed_{row['sample']}.json"
        assert main(["design", "TwoBarLinkage", "-o", str(controller), "--timing", "paper",
                     "--R", repr(row["design.R"])]) == 0
        truth = _direct(tmp_path, row, controller=controller.name)
        assert abs(row["tracking.plant.X"] - truth[0]) <= 1e-9
        assert abs(row["tracking.plant.Y"] - truth[1]) <= 1e-9
        provenance = json.loads(controller.read_text())["provenance"]
        low, high = provenance["robustness"]["couplings"]["gauss-seidel"][
            "acc_gain_error_range"]["strict"]
        assert (row["gain_tolerance_low"], row["gain_tolerance_high"]) == (low, high)
    assert (out / "frontier.png").is_file()


def test_draws_do_not_depend_on_the_sample_count_or_order(tmp_path):
    """Sample i's values come from its own child of SeedSequence(seed): a campaign of 3
    samples draws the first 3 of a campaign of 8, and every draw is in its range."""
    from cosim.workflows import campaign
    small = campaign.load_campaign(_campaign(tmp_path, VARY, samples=3)).samples()
    large = campaign.load_campaign(_campaign(tmp_path, VARY, samples=8)).samples()
    assert small == large[:3]
    assert all(1.8 <= s["blocks.plant.parameters.m2"] <= 2.2 for s in large)
    assert len({s["blocks.plant.parameters.acc_n_scale_error"] for s in large}) == 8


def test_a_grid_is_every_combination(tmp_path):
    from cosim.workflows import campaign
    vary = ['"blocks.plant.parameters.m2" = [1.9, 2.1]', '"design.R" = [1e-6, 1e-5, 1e-4]']
    path = _campaign(tmp_path, vary, samples=None, extra='kind = "grid"')
    path.write_text(path.read_text() + '[design]\nmodel = "TwoBarLinkage"\n')
    samples = campaign.load_campaign(path).samples()
    assert [(s["blocks.plant.parameters.m2"], s["design.R"]) for s in samples] == [
        (m, r) for m in (1.9, 2.1) for r in (1e-6, 1e-5, 1e-4)]


@pytest.mark.parametrize("vary, message", [
    ('"blocks.plant.parameters.m3" = { uniform = [1, 2] }',
     r'\[vary\] "blocks.plant.parameters.m3": .*no variable \'m3\''),
    ('"blocks.plnt.parameters.m2" = { uniform = [1, 2] }',
     r'\[vary\] "blocks.plnt.parameters.m2": blocks.plnt: no such block'),
    ('"plant.m2" = { uniform = [1, 2] }', r'\[vary\] "plant.m2": a path starts with blocks.'),
    ('"blocks.plant.parameters.m2" = { uniform = [2, 1] }',
     r'\[vary\] "blocks.plant.parameters.m2": uniform = \[2, 1\]; give \[low, high\]'),
    ('"blocks.plant.parameters.m2" = { normal = [2, -0.1] }',
     r'normal = \[2, -0.1\]; give \[mean, std\], two finite numbers with std >= 0'),
    ('"blocks.plant.parameters.m2" = { gauss = [2, 0.1] }',
     r'\[vary\] "blocks.plant.parameters.m2" = .*; give one of \{ uniform'),
    ('"blocks.plant.parameters.m2" = 2.0', r'give one of \{ uniform = \[low, high\] \}'),
    ('"design.R" = { choice = [1e-6] }', r'\[vary\] "design.R" but no \[design\] table'),
    ('"blocks.plant" = { uniform = [1, 2] }', r'\[vary\] "blocks.plant": blocks.plant is a block; '
                                              r'give a key of its table'),
    ('"design.Rr" = { choice = [1e-6] }\n[design]\nmodel = "TwoBarLinkage"',
     r"\[design\] key 'Rr' is unknown; valid keys: D2, R, block"),
    ('"design.R" = { choice = [1e-6] }\n[design]\nmodel = "nope.json"',
     r"\[design\] model = 'nope.json': .*nope.json"),
    # static values that would fail every sample on the cluster are refused here
    ('"couplingfoo" = { choice = ["jacobi"] }', r'\[vary\] "couplingfoo": a path starts with'),
    ('"blocks.plant.parameters.acc_gravity" = { uniform = [0, 1] }',
     r"'acc_gravity' = 0.0; its type is Boolean, give true or false"),
    ('"blocks.plant.parameters.m2" = { choice = ["heavy"] }',
     r"'m2' = 'heavy'; its type is Real, give a number"),
    ('"blocks.plant.parameters.m2" = { choice = [-1.0, 2.0] }',  # refused by the FMU itself
     r"(?s)\[vary\] \"blocks.plant.parameters.m2\": .*'m2' = -1 kg is out of range"),
    ('"blocks.plant.parameters.rk4_max_step" = { choice = [1e-300] }',  # at the first step
     r"rk4_max_step = 1e-300 s would take 1e\+296 internal steps"),
    ('"blocks.plant.parameters.acc_noise_seed" = { choice = [4294967312] }',
     r"'acc_noise_seed' = 4294967312; its type is Integer, give a whole number from "
     r"-2147483648 to 2147483647"),
    ('"blocks.plant.parameters.m2.x" = { uniform = [1, 2] }',
     r'\[vary\] "blocks.plant.parameters.m2.x": .*m2'),
    ('"design.R" = { choice = [[1e-6, 1e-6]] }\n[design]\nmodel = "TwoBarLinkage"',
     r'\[vary\] "design.R": value = \[1e-06, 1e-06\]; valid: a positive number'),
    ('"design.R" = { normal = [1e-6, 1e-7] }\n[design]\nmodel = "TwoBarLinkage"',
     r'\[vary\] "design.R": a normal draws any number, but R must be a positive number'),
    ('"design.R" = { choice = [1e-6] }\n[design]\nmodel = "TwoBarLinkage"\ntiming = "bogus"',
     r"\[design\] timing = 'bogus'; valid: 'delayed' or 'paper'"),
    ('"design.R" = { choice = [1e-6] }\n[design]\nmodel = "TwoBarLinkage"\nts = -1',
     r"\[design\] ts = -1; valid: a positive number of seconds"),
    ('"design.R" = { choice = [1e-6] }\n[design]\nmodel = "TwoBarLinkage"\nblock = "plant"',
     r"\[design\] block = 'plant'; valid: a state_space block of .*: controller"),
    ('"design.ts" = { choice = [2e-4] }\n[design]\nmodel = "TwoBarLinkage"',
     r'\[vary\] "design.ts": value = 0.0002; valid: 0.0001 s, the step_size of'),
])
def test_bad_vary_entries_name_the_field(tmp_path, capsys, vary, message):
    import re
    path = _campaign(tmp_path, [vary])
    assert main(["campaign", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "campaign.toml" in err and re.search(message, err), err
    assert not (tmp_path / "out").exists()  # refused before anything was made


@pytest.mark.parametrize("samples", ["0", "-3", "2.5", "true", "1e8", "1000001"])
def test_samples_must_be_a_count_within_the_limit(tmp_path, capsys, samples):
    path = _campaign(tmp_path, VARY, samples=samples)
    assert main(["campaign", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"samples = {samples.replace('true', 'True').replace('1e8', '100000000.0')}" in err
    assert "a whole number from 1 to 1000000" in err or "at most 1000000 samples" in err, err
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_times_out_with_a_clear_error(tmp_path, capsys):
    with socket.socket() as s:  # a free port, closed again: no scheduler listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = _campaign(tmp_path, VARY)
    address = f"tcp://127.0.0.1:{port}"
    assert main(["campaign", str(path), "-o", str(tmp_path / "out"), "--scheduler", address,
                 "--timeout", "1"]) == 2
    err = capsys.readouterr().err
    assert f"--scheduler {address}: no Dask scheduler answered within 1 s" in err, err
    assert "Traceback" not in err


def test_an_outdir_of_another_campaign_is_refused(tmp_path, capsys):
    from cosim.workflows import campaign
    from cosim.workflows.campaign_results import ResultsFolder
    path, out = _campaign(tmp_path, VARY, samples=2), tmp_path / "out"
    claimed = ResultsFolder(out, campaign.load_campaign(path))  # the folder, claimed, before any sample
    claimed.open()
    claimed.close()
    path.write_text(path.read_text().replace("seed = 7", "seed = 8"))
    assert main(["campaign", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"-o {out}: this folder holds the results of another campaign" in err, err
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    assert main(["campaign", str(path), "-o", str(tmp_path / "other")]) == 2
    assert "is not a campaign's results folder" in capsys.readouterr().err


def test_the_bundled_campaigns_load():
    from cosim.workflows import campaign
    fragility = campaign.load_campaign("campaign_fragility")
    assert fragility.design["model"] == "TwoBarLinkage" and fragility.n_samples >= 100
    sweep = campaign.load_campaign("campaign_design_sweep")
    assert sweep.kind == "grid" and sweep.n_samples == 27


@pytest.mark.parametrize("argv", [["--help"], ["campaign", "--help"],
                                  ["run", "two_mass_closed_loop", "--stop-time", "0.01"]])
def test_only_the_campaign_loads_dask_and_pyarrow(tmp_path, argv):
    """`cosim --help`, `cosim campaign --help` and `cosim run` import neither Dask nor
    pyarrow (a second of start-up); checked on a fresh interpreter's sys.modules."""
    heavy = ("dask", "distributed", "pyarrow", "matplotlib")
    code = ("import sys\nfrom cosim.cli import main\ntry:\n    main(" + repr(argv) + ")\n"
            "except SystemExit:\n    pass\nprint([m for m in " + repr(heavy) +
            " if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", (argv, out.stdout)


def test_sample_and_outdir_options_are_checked(tmp_path, capsys):
    path = _campaign(tmp_path, VARY, samples=2)
    assert main(["campaign", str(path)]) == 2
    assert "give -o OUTDIR" in capsys.readouterr().err
    assert main(["campaign", str(path), "--sample", "2"]) == 2
    assert f"--sample 2: {path} has samples 0 to 1" in capsys.readouterr().err
    assert main(["campaign", str(path), "--sample", "0", "-o", str(tmp_path / "o")]) == 2
    assert "without -o" in capsys.readouterr().err
    assert main(["campaign", str(path), "--sample", "0", "--trace", str(path)]) == 2
    assert "destroy the input" in capsys.readouterr().err
