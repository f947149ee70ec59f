"""Long runs: memory independent of the run's length, trace options for long runs, and the
rows a caller keeps.

The truths: the peak resident memory of a fresh process (ru_maxrss), the trace read back,
and the same run kept whole.
"""
import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from cosim.fmi import fmus
from cosim.cli import main
from cosim.master.simulator import simulate
from traces.reader import read
from traces.recover import recover
from traces.writer import partial_path
from support.loops import H, loop

#: The peak RSS of this process's own memory: VmHWM, not ru_maxrss, which on Linux keeps
#: the RSS of the parent at fork (here, the whole test session) across exec.
RUN_AND_MEASURE = """
import json, re, sys
from pathlib import Path
from cosim.cli import main
status = main(sys.argv[1:])
peak_kb = int(re.search(r"VmHWM:\\s+(\\d+) kB", Path("/proc/self/status").read_text()).group(1))
print(json.dumps({"status": status, "max_rss_mb": peak_kb / 1024}))
"""


def peak_rss_mb(tmp_path, stop_time):
    """Peak RSS [MB] of `cosim run linkage_closed_loop` for stop_time [s], traced every 10th step."""
    trace = tmp_path / f"run_{stop_time:g}.mcap"
    out = subprocess.run([sys.executable, "-c", RUN_AND_MEASURE, "run", "linkage_closed_loop",
                          "--stop-time", str(stop_time), "--trace", str(trace),
                          "--trace-every", "10"], capture_output=True, text=True, cwd=tmp_path,
                         timeout=900)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["status"] == 0
    return report["max_rss_mb"], trace


@pytest.mark.slow
def test_memory_does_not_grow_with_the_run(tmp_path):
    short, _ = peak_rss_mb(tmp_path, 36.0)
    long, trace = peak_rss_mb(tmp_path, 600.0)
    assert long < 300, long
    assert long - short < 50, (short, long)
    t, x = read(trace).series("plant.X")
    assert len(t) == 600.0 / H / 10 + 1 and t[-1] == pytest.approx(600.0, abs=1e-9)
    assert np.all(np.isfinite(x))


def test_kept_rows_are_the_tail_of_the_whole_run():
    whole = simulate(loop(), H, 0.35)
    tail = simulate(loop(), H, 0.35, keep=0.05)
    last = simulate(loop(), H, 0.35, keep=None)
    assert tail.values.shape == (500, whole.values.shape[1])
    np.testing.assert_array_equal(tail.values, whole.values[-500:])
    np.testing.assert_array_equal(tail.time, whole.time[-500:])
    np.testing.assert_array_equal(last.values, whole.values[-1:])
    with pytest.raises(ValueError, match="keep = 'some'"):
        simulate(loop(), H, 0.01, keep="some")


def test_every_and_channels_shape_the_trace(tmp_path):
    path = tmp_path / "decimated.mcap"
    whole = simulate(loop(), H, 0.3, trace=path, trace_every=7, trace_channels=["plant"])
    trace = read(path)
    assert trace.metadata["cosim"]["trace_every"] == "7"
    assert trace.metadata["cosim"]["trace_channels"] == "plant"
    assert all(not name.startswith("u.") for name in trace.field_names())
    t, x1 = trace.series("plant.x1")
    # log times are k h in integer ns: the steps 0, 7, 14, ...
    np.testing.assert_array_equal(np.round(t / H).astype(int), np.arange(0, 3001, 7))
    np.testing.assert_array_equal(x1, whole["plant.x1"][::7])
    with pytest.raises(ValueError, match="trace channels.*no block 'ctrl'; blocks with outputs: u, plant"):
        simulate(loop(), H, 0.01, trace=tmp_path / "x.mcap", trace_channels=["ctrl"])
    with pytest.raises(ValueError, match="trace every = 0"):
        simulate(loop(), H, 0.01, trace=tmp_path / "y.mcap", trace_every=0)


def test_replay_refuses_a_decimated_trace(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    assert main(["run", "two_mass_closed_loop", "--stop-time", "0.05", "--trace", str(path),
                 "--trace-every", "5"]) == 0
    capsys.readouterr()
    controller = fmus.path("TwoMass").parent.parent / "examples" / "two_mass_controller.json"
    assert main(["replay", str(path), "--block", f"controller={controller}"]) == 2
    assert "records every 5th step only" in capsys.readouterr().err


def test_compare_refuses_traces_decimated_differently(tmp_path, capsys):
    paths = [tmp_path / f"every_{n}.mcap" for n in (1, 5)]
    for path, n in zip(paths, (1, 5)):
        assert main(["run", "two_mass_closed_loop", "--stop-time", "0.05", "--trace", str(path),
                     "--trace-every", str(n)]) == 0
    capsys.readouterr()
    assert main(["trace", "compare", *map(str, paths)]) == 2
    assert "with [trace] every = 1 and" in capsys.readouterr().err


@pytest.mark.parametrize("compression", ["lz4", "zstd"])
def test_the_chosen_compression_reads_back_the_same_values(tmp_path, compression):
    """Chunks in each compression, checked by the mcap library's reader (CRCs on) against
    the other compression's trace of the same run."""
    paths = {c: tmp_path / f"{c}.mcap" for c in ("lz4", "zstd")}
    for c, path in paths.items():
        assert main(["run", "two_mass_closed_loop", "--stop-time", "0.3", "--trace", str(path),
                     "--trace-compression", c]) == 0
    with open(paths[compression], "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {compression}
    a, b = (read(p) for p in paths.values())
    for name in a.field_names():
        np.testing.assert_array_equal(a.series(name)[1], b.series(name)[1])


def test_commands_import_only_what_they_use(tmp_path):
    """`cosim --help` and `cosim run` import no matplotlib, control or scipy (seconds of
    start-up); checked on a fresh interpreter's sys.modules."""
    heavy = ("matplotlib", "control", "scipy")  # scipy.linalg alone takes 0.35 s
    for argv in (["--help"], ["run", "two_mass_closed_loop", "--stop-time", "0.01"]):
        code = ("import sys\nfrom cosim.cli import main\ntry:\n    main(" + repr(argv) + ")\n"
                "except SystemExit:\n    pass\nprint([m for m in " + repr(heavy) +
                " if m in sys.modules])")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             cwd=tmp_path, check=True)
        assert out.stdout.strip().splitlines()[-1] == "[]", (argv, out.stdout)


@pytest.mark.parametrize("table, message", [
    ("every = 0", r"\[trace\] every = 0; give a whole number"),
    ("every = 2.5", r"\[trace\] every = 2.5"),
    ('channels = ["nope"]', r"\[trace\] channels = \['nope'\]; give a list of block names"),
    ('compression = "gzip"', r"\[trace\] compression = 'gzip'; valid: 'lz4', 'zstd'"),
])
def test_bad_trace_options_in_a_system_file(tmp_path, capsys, table, message):
    from cosim.files.examples import EXAMPLES
    text = (EXAMPLES / "two_mass_closed_loop.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text + f"\n[trace]\n{table}\n")
    shutil.copy(EXAMPLES / "two_mass_controller.json", tmp_path)
    assert main(["run", str(path), "--stop-time", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "s.toml" in err and re.search(message, err), err


def test_the_first_chunk_is_on_disk_within_0_2_s_of_simulated_time(tmp_path):
    """At the progress call after 0.2 s of a long run, a recovery of the file so far already
    holds messages."""
    path, seen = tmp_path / "long.mcap", {}

    def progress(k, n_steps):
        if "messages" not in seen and k * H >= 0.2:
            shutil.copy(partial_path(path), tmp_path / "so_far.mcap")
            seen["messages"] = recover(tmp_path / "so_far.mcap", tmp_path / "fixed.mcap")["messages"]
    simulate(loop(), H, 2.0, trace=path, progress=progress, keep=None)
    assert seen["messages"] > 0


KILLED_AFTER_PROGRESS = """
import os, signal, sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from support.loops import H, loop
from cosim.master.simulator import simulate

def progress(k, n_steps):
    with open({log!r}, "a") as f:  # what a user saw, before the kill
        f.write(f"{{k * H!r}}\\n")
    if k * H >= 2.0:
        os.kill(os.getpid(), signal.SIGKILL)

simulate(loop(), H, 100.0, trace={trace!r}, progress=progress, keep=None)
"""


def test_sigkill_keeps_what_the_last_progress_report_said(tmp_path):
    """SIGKILL 2 s into a long run, with the background writer: the recovered trace reaches
    the last progress report to within 0.1 s (here: at least the report)."""
    from pathlib import Path
    trace, log = tmp_path / "killed.mcap", tmp_path / "progress.txt"
    code = KILLED_AFTER_PROGRESS.format(tests=str(Path(__file__).parents[1]), log=str(log),
                                        trace=str(trace))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)
    assert run.returncode == -9, run.stderr
    reported = float(log.read_text().split()[-1])
    assert reported >= 2.0
    assert not trace.exists()  # a killed run leaves its partial file only
    summary = recover(partial_path(trace), tmp_path / "fixed.mcap")
    assert summary["end_time_s"] >= reported, (summary, reported)
