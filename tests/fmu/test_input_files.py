"""Input files (FMPy's convention: ``time`` then one column per input) and the ``table``
signal that applies them, against fmpy: its ``Input`` rules on random tables, and
``fmpy.simulate_fmu`` of the Reference-FMU Feedthrough with the same input file.

Feedthrough copies each input to its output within a step, so every value the master
sets shows in the output CSV.
"""
import csv

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.simulation import Input
from fmpy.util import read_csv

from cosim.cli import main
from cosim.master.blocks import table_values
from support import DATA

FMUS = DATA / "reference_fmus"


def random_table(rng, rows=12):
    """Times with repeated ones (events), and values."""
    times = np.sort(rng.choice(np.round(rng.uniform(0.0, 2.0, rows), 3), rows))
    return times, rng.standard_normal(rows)


@pytest.mark.parametrize("hold", [False, True], ids=["linear", "hold"])
def test_table_values_follow_fmpy_s_input_rules(hold):
    """fmpy's Input.interpolate after events, as its Co-Simulation loop applies inputs, at
    every time: on the rows, between them, before the first and after the last."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        times, values = random_table(rng)
        t = np.concatenate([times, rng.uniform(-0.5, 2.5, 40)])
        ours = table_values(times, values, t, hold)
        theirs = [Input.interpolate(x, times, values[np.newaxis, :], discrete=hold,
                                    after_event=True)[0][0] for x in t]
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12)


def _rows(path, text=("String_output",)):
    """(header, values) of an output CSV without its ``text`` columns (String outputs,
    which fmpy does not write)."""
    with open(path) as f:
        rows = list(csv.reader(f))
    keep = [i for i, name in enumerate(rows[0]) if name not in text]
    return [rows[0][i] for i in keep], np.array([[r[i] for i in keep] for r in rows[1:]],
                                                dtype=float)


def _texts(path, name):
    with open(path) as f:
        return [row[name] for row in csv.DictReader(f)]


def _without(source, target, columns=("String_input",)):
    """The input file without ``columns``: by default its String one, as fmpy's reader
    takes numbers only."""
    with open(source) as f:
        rows = list(csv.reader(f))
    keep = [i for i, name in enumerate(rows[0]) if name not in columns]
    with open(target, "w", newline="") as f:
        csv.writer(f).writerows([[row[i] for i in keep] for row in rows])
    return target


#: 64-bit integers at their limits do not fit a float64 port (test below)
WIDE = ("Int64_input", "UInt64_input")


@pytest.mark.parametrize("version, inputs", [("fmi2", "Feedthrough_tests_in.csv"),
                                             ("fmi3", "Feedthrough_tests_in.csv"),
                                             ("fmi3", "Feedthrough_in.csv")])
def test_feedthrough_with_an_input_file_equals_fmpy_simulate(tmp_path, capsys, version,
                                                             inputs):
    """The Reference-FMU repository's own input files: Float64 continuous (interpolated)
    and discrete (held) inputs and Int32 with an event at t = 1 s; FMI 3.0's integer types
    up to 32 bits at their limits (the file's integer columns are FMI 3.0 types, so it
    is for FMI 3.0 only).  Both masters at fmpy's default step and times."""
    fmu = FMUS / version / "Feedthrough.fmu"
    source = _without(FMUS / "in" / inputs, tmp_path / "in.csv", ("String_input", *WIDE))
    out = tmp_path / "out.csv"
    assert main(["run", str(fmu), "--input-file", str(source), "--stop-time", "4",
                 "--output-file", str(out)]) == 0, capsys.readouterr().err
    header, ours = _rows(out)
    theirs = simulate_fmu(str(fmu), input=read_csv(str(source)), stop_time=4.0,
                          fmi_type="CoSimulation")
    assert header[1:] and set(header[1:]) <= set(theirs.dtype.names)
    assert len(ours) == len(theirs) and np.array_equal(ours[:, 0], theirs["time"])
    for i, name in enumerate(header[1:], start=1):
        expected = np.asarray(theirs[name], dtype=float)
        assert np.array_equal(ours[:, i], expected), name
    moved = [name for i, name in enumerate(header[1:], 1) if np.ptp(ours[:, i]) > 0]
    assert len(moved) >= 3  # the inputs changed the outputs: agreement is not luck


def test_a_64_bit_limit_a_float64_port_cannot_hold_is_refused_not_wrapped(tmp_path, capsys):
    """Int64's 2^63 - 1 is 2^63 as a float64 port value; fmpy casts it to -2^63, and the
    FMU echoes that.  Our master stops there, naming the input."""
    source = _without(FMUS / "in" / "Feedthrough_in.csv", tmp_path / "in.csv", ["UInt64_input"])
    assert main(["run", str(FMUS / "fmi3" / "Feedthrough.fmu"), "--input-file",
                 str(source)]) == 1
    assert ("Feedthrough: input 'Int64_input' = 9.223372036854776e+18 at t = 1 s is outside "
            "Int64's range [-9223372036854775808, 9223372036854775807]"
            in capsys.readouterr().err)


def test_a_string_column_that_changes_is_refused(tmp_path, capsys):
    fmu = FMUS / "fmi2" / "Feedthrough.fmu"
    status = main(["run", str(fmu), "--input-file", str(FMUS / "in" / "Feedthrough_tests_in.csv")])
    assert status == 2
    assert ("Feedthrough_tests_in.csv: column 'String_input' changes its text (foo, bar); a "
            "String input is not a port of this master") in capsys.readouterr().err


def test_a_string_column_of_one_value_sets_the_string_input(tmp_path, capsys):
    source = tmp_path / "in.csv"
    source.write_text('time,Int32_input,String_input\n0,1,"FMI is awesome"\n1,2,'
                      '"FMI is awesome"\n')
    out = tmp_path / "out.csv"
    assert main(["run", str(FMUS / "fmi2" / "Feedthrough.fmu"), "--input-file", str(source),
                 "--output-file", str(out)]) == 0, capsys.readouterr().err
    header, ours = _rows(out)
    assert ours[-1, header.index("Int32_output")] == 2
    assert set(_texts(out, "String_output")) == {"FMI is awesome"}  # the FMU's own echo


@pytest.mark.parametrize("text, words", [
    ("t,u\n0,1\n", "line 1: the header must start with 'time'"),
    ("time,Int32_input\n0,1\n1\n", "line 3 has 1 values for the 2 columns"),
    ("time,Int32_input\n0,1\n2,1\n1,3\n", "line 4: time 1.0 s comes before 2.0 s"),
    ("time,Nope\n0,1\n", "column(s) Nope are not inputs of the FMU; its inputs: "
                         "Float64_continuous_input"),
    ("time,Int32_input\n0,one\n", "column(s) Int32_input hold text that is not a number"),
    ("time\n", "needs a header (time, then the input names) and at least one row"),
    ("time,Int32_input\n\n\n0,1\n1,2\n0.5,3\n", "line 6: time 0.5 s comes before 1.0 s"),
    ("time,Int32_input\n\n0,1\n\n1\n", "line 5 has 1 values for the 2 columns"),
])
def test_a_bad_input_file_is_refused_naming_the_place(tmp_path, capsys, text, words):
    source = tmp_path / "in.csv"
    source.write_text(text)
    assert main(["run", str(FMUS / "fmi2" / "Feedthrough.fmu"), "--input-file",
                 str(source)]) == 2
    err = capsys.readouterr().err
    assert f"{source}: " in err and words in err, err


def test_a_system_file_s_table_signal_drives_an_fmu_as_the_input_file_does(tmp_path, capsys):
    """The same column through a system file's ``table`` signal (``file``, ``column``,
    ``interpolation``) and through ``--input-file``: the same values."""
    source = _without(FMUS / "in" / "Feedthrough_tests_in.csv", tmp_path / "in.csv")
    fmu = FMUS / "fmi2" / "Feedthrough.fmu"
    system = tmp_path / "s.toml"
    system.write_text(
        f'step_size = 0.005\nstop_time = 4.0\ncoupling = "jacobi"\n'
        f'connections = ["r.c -> f.Float64_continuous_input", "r.d -> f.Int32_input"]\n'
        f'[blocks.f]\nfile = "{fmu}"\ninputs = ["Float64_continuous_input", "Int32_input"]\n'
        f'outputs = ["Float64_continuous_output", "Int32_output"]\n'
        f'[blocks.r]\ntype = "signal"\n'
        f'c = {{ kind = "table", file = "in.csv", column = "Float64_continuous_input" }}\n'
        f'd = {{ kind = "table", file = "in.csv", column = "Int32_input", '
        f'interpolation = "hold" }}\n')
    table_run, alone_run = tmp_path / "table.csv", tmp_path / "alone.csv"
    assert main(["run", str(system), "--output-file", str(table_run)]) == 0, \
        capsys.readouterr().err
    assert main(["run", str(fmu), "--input-file", str(source), "--stop-time", "4",
                 "--output-file", str(alone_run)]) == 0, capsys.readouterr().err
    header, by_table = _rows(table_run)
    names, alone = _rows(alone_run)
    for port in ("Float64_continuous_output", "Int32_output"):
        assert np.array_equal(by_table[:, header.index(f"f.{port}")],
                              alone[:, names.index(port)]), port


def test_a_spreadsheet_s_byte_order_mark_and_a_numeric_looking_string(tmp_path, capsys):
    """A CSV saved by a spreadsheet starts with a byte order mark; a String column of
    "007" is the text 007, not the number 7."""
    source = tmp_path / "in.csv"
    source.write_bytes("\ufefftime,Int32_input,String_input\n0,1,007\n1,2,007\n".encode())
    out = tmp_path / "out.csv"
    assert main(["run", str(FMUS / "fmi2" / "Feedthrough.fmu"), "--input-file", str(source),
                 "--output-file", str(out)]) == 0, capsys.readouterr().err
    from cosim.files.fmu_alone import system_of
    alone = system_of(FMUS / "fmi2" / "Feedthrough.fmu", input_file=source)
    assert alone.blocks["Feedthrough"]["parameters"]["String_input"] == "007"


@pytest.mark.parametrize("options, words", [
    (["--start-time", "5", "--fmi-type", "ModelExchange"],
     "the start time 5 s must be before the stop time 3 s"),
    (["--start-time", "0.001"], "the step 0.01 s that fmpy's rule gives does not fit the run "
                                "from 0.001 s to 3 s"),
])
def test_times_that_do_not_fit_are_refused_naming_them(capsys, options, words):
    assert main(["run", str(FMUS / "fmi2" / "BouncingBall.fmu"), *options]) == 2
    assert words in capsys.readouterr().err
