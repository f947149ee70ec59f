"""cosim campaign refuses, before any sample runs and before OUTDIR exists, what would
run a wrong campaign or never end: counts beyond the limit, metric windows under one
step, a scheduler that never answers, answers garbage or has no worker; and a resume
refuses a folder whose inputs changed or that holds rows this campaign did not write."""
import socket
import threading

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from support.campaigns import VARY, campaign_file as _campaign


def _refused(argv, capsys):
    """The last stderr line of a command that must end with exit 2, without a traceback."""
    try:
        status = main(argv)
    except SystemExit as e:  # argparse's own errors
        status = e.code
    err = capsys.readouterr().err
    assert status == 2 and "Traceback" not in err, err
    return err.strip().splitlines()[-1]


def test_a_grid_beyond_the_limit_is_refused_with_its_size(tmp_path, capsys):
    """7 paths of 10 values: 1e7 combinations, more than MAX_SAMPLES (and more than a
    64-bit product of 20 paths would wrap to); refused before any system is built."""
    vary = [f'"blocks.plant.parameters.p{i}" = {list(range(10))}' for i in range(7)]
    path = _campaign(tmp_path, vary, samples=None, extra='kind = "grid"')
    last = _refused(["campaign", str(path), "-o", str(tmp_path / "out")], capsys)
    assert "the grid has 10 x 10 x 10 x 10 x 10 x 10 x 10 = 10000000 combinations" in last
    assert "at most 1000000 samples" in last
    assert not (tmp_path / "out").exists()


def test_a_tracking_window_under_one_step_is_refused(tmp_path, capsys):
    path = _campaign(tmp_path, VARY)
    path.write_text(path.read_text().replace("last = 0.1", "last = 1e-5"))
    last = _refused(["campaign", str(path), "-o", str(tmp_path / "out")], capsys)
    assert "last, the seconds at the end the RMS is taken over (from one step, 0.0001 s" in last


@pytest.mark.parametrize("stop, words", [("inf", "stop_time = inf s with step 0.0001 s: both "
                                                 "must be finite"),
                                         ("1e308", "stop_time = 1e+308 s is too many steps")])
def test_an_endless_stop_time_is_refused(tmp_path, capsys, stop, words):
    path = _campaign(tmp_path, VARY, stop=stop)
    assert words in _refused(["campaign", str(path), "-o", str(tmp_path / "out")], capsys)


def _server(reply):
    """A TCP server on localhost that accepts connections and sends ``reply`` (bytes) or
    nothing, and never speaks Dask: its address."""
    server = socket.create_server(("127.0.0.1", 0))
    accepted = []

    def serve():
        while True:
            try:
                connection, _ = server.accept()
            except OSError:  # the server was closed: the test is over
                return
            accepted.append(connection)
            if reply:
                connection.sendall(reply)
    threading.Thread(target=serve, daemon=True).start()
    return server, f"tcp://127.0.0.1:{server.getsockname()[1]}"


@pytest.mark.parametrize("reply", [b"", b"\xff" * 64], ids=["silent", "garbage"])
def test_a_scheduler_address_that_is_no_scheduler_is_reported_within_the_timeout(
        tmp_path, capsys, reply):
    """A server that accepts and never answers, or answers garbage (once an allocation of
    3 EiB): a clear error after --timeout, and no OUTDIR."""
    server, address = _server(reply)
    with server:
        path = _campaign(tmp_path, VARY)
        last = _refused(["campaign", str(path), "-o", str(tmp_path / "out"), "--scheduler",
                         address, "--timeout", "1"], capsys)
    assert f"--scheduler {address}: no Dask scheduler answered within 1 s" in last
    assert not (tmp_path / "out").exists()


def test_a_scheduler_without_workers_is_reported(tmp_path, capsys):
    from distributed import LocalCluster
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        path = _campaign(tmp_path, VARY)
        last = _refused(["campaign", str(path), "-o", str(tmp_path / "out"), "--scheduler",
                         cluster.scheduler_address, "--timeout", "1"], capsys)
    assert "the scheduler answered but has no worker after 1 s" in last
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("timeout", ["1e308", "nan", "0", "-1"])
def test_the_scheduler_timeout_is_bounded(tmp_path, capsys, timeout):
    path = _campaign(tmp_path, VARY)
    last = _refused(["campaign", str(path), "-o", str(tmp_path / "out"), "--scheduler",
                     "tcp://127.0.0.1:1", "--timeout", timeout], capsys)
    assert f"--timeout: {timeout}: give a finite number > 0 and <= 3600" in last


def _claimed(tmp_path):
    """A campaign and its results folder, claimed, with the row of sample 0 written."""
    from cosim.workflows import campaign
    from cosim.workflows.campaign_results import ResultsFolder
    path, out = _campaign(tmp_path, VARY, samples=2), tmp_path / "out"
    folder = ResultsFolder(out, campaign.load_campaign(path))
    folder.open()
    folder.write([{"sample": 0, "finished": True, "stable": True, "stopped_at_s": 0.3}])
    folder.close()
    return path, out


@pytest.mark.parametrize("changed", ["linkage_controller.json", "loop.toml"])
def test_a_resume_is_refused_when_a_file_the_campaign_reads_changed(tmp_path, capsys,
                                                                    changed):
    """The digest covers the controller file the system names, by content, not only the
    campaign and system files: a resume would mix two controllers' rows."""
    path, out = _claimed(tmp_path)
    file = tmp_path / changed
    file.write_text(file.read_text() + "\n")
    last = _refused(["campaign", str(path), "-o", str(out)], capsys)
    assert f"-o {out}: this folder holds the results of another campaign" in last
    assert "the campaign or a file it reads differs" in last


def _foreign_table():
    return pa.table({"sample": [1], "x": [2.0]})


@pytest.mark.parametrize("name, make, words", [
    ("stray.parquet", lambda p, out: pq.write_table(_foreign_table(), p),
     "not a file of rows this campaign wrote; move it out"),
    ("part-00000001.parquet", lambda p, out: pq.write_table(_foreign_table(), p),
     "its campaign digest is missing"),
    ("part-00000002.parquet", lambda p, out: p.write_text("not parquet"),
     "not a file of rows this campaign wrote (Arrow"),
    ("part-00000003.parquet", lambda p, out: p.write_bytes(
        (out / "samples" / "part-00000000.parquet").read_bytes()), "sample 0 is in both"),
])
def test_files_in_samples_this_campaign_did_not_write_are_refused_by_name(
        tmp_path, capsys, name, make, words):
    path, out = _claimed(tmp_path)
    make(out / "samples" / name, out)
    last = _refused(["campaign", str(path), "-o", str(out)], capsys)
    assert words in last and name in last, last


@pytest.mark.parametrize("manifest", [b"[1, 2]", b"{", b"\x00\xff"])
def test_a_manifest_that_is_no_manifest_is_refused(tmp_path, capsys, manifest):
    path, out = _claimed(tmp_path)
    (out / "campaign.json").write_bytes(manifest)
    last = _refused(["campaign", str(path), "-o", str(out)], capsys)
    assert f"{out / 'campaign.json'} is not a campaign manifest" in last


def test_a_design_unstable_under_the_systems_coupling_is_refused_not_run(tmp_path):
    """The delayed design at R = 2e-7 is unstable under the Gauss-Seidel loop of the
    system by its own analysis: its sample is a refused row, and never runs."""
    from cosim.workflows import campaign
    vary = ['"design.R" = { choice = [2e-7, 1e-6] }',
            '[design]', 'model = "TwoBarLinkage"', 'timing = "delayed"']
    loaded = campaign.load_campaign(_campaign(tmp_path, vary, samples=1))
    rows = [campaign.run_sample(loaded, 0, {"design.R": R}) for R in (2e-7, 1e-6)]
    assert rows[0]["message"].startswith("refused: the design's own analysis finds the loop "
                                         "unstable under gauss-seidel coupling, the system's")
    assert rows[0]["stopped_at_s"] == 0.0 and not rows[0]["finished"]
    assert rows[1]["finished"] and rows[1]["message"] is None

