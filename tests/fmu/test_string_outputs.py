"""String outputs: recorded in the trace as a ROS 2 ``string`` field (``/<block>/strings``),
in ``--output-file`` as text, read back by ``traces.read``, never a port.

The truth is the Reference-FMU Feedthrough, which copies its String input to its String
output, and the official decoders reading the trace message by message."""
import csv
import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from cosim.cli import main
from cosim.fmi.base import FmuError
from cosim.fmi.fmi2 import FmuBlock
from cosim.master.blocks import SignalBlock
from cosim.master.diagram import Diagram
from cosim.master.simulator import simulate
from traces.reader import read

from support import DATA
from support.texts import CountingText

FMUS = DATA / "reference_fmus"

#: commas, quotes, a newline and letters beyond ASCII: what CSV and CDR must keep
TEXT = 'Grüße, "FMI"\nzwei Zeilen'


def _official(path, topic):
    """(log times [ns], decoded messages) of ``topic``, by mcap_ros2, message by message."""
    with open(path, "rb") as f:
        got = [(m.log_time, d) for _, _, m, d in make_reader(
            f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=[topic])]
    return [t for t, _ in got], [d for _, d in got]


@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_a_string_output_is_recorded_as_the_fmu_gives_it(tmp_path, capsys, version):
    trace, out = tmp_path / "run.mcap", tmp_path / "out.csv"
    assert main(["run", str(FMUS / version / "Feedthrough.fmu"), "--trace", str(trace),
                 "--output-file", str(out), "--start-values", "String_input", TEXT]) == 0, \
        capsys.readouterr().err
    times, messages = _official(trace, "/Feedthrough/strings")
    ours = read(trace)
    numbers = ours["/Feedthrough/outputs"]
    assert np.array_equal(np.array(times), numbers.time_ns)  # a message per recorded step
    assert {m.string_output for m in messages} == {TEXT}
    t, texts = ours.series("Feedthrough.String_output")
    assert np.array_equal(t, numbers.time) and set(texts) == {TEXT}
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(times) and {r["String_output"] for r in rows} == {TEXT}


def test_text_that_changes_is_recorded_step_by_step(tmp_path):
    """A String output that changes during the run: each message holds the text of its
    step, checked against the text the run itself read (``Result.texts``)."""
    block = CountingText("ft")
    trace = tmp_path / "run.mcap"
    result = simulate(Diagram([block], []), 0.01, 0.5, trace=trace)
    times, messages = _official(trace, "/ft/strings")
    assert [m.string_output for m in messages] == list(result["ft.String_output"])
    assert len(set(result["ft.String_output"])) == len(times) == 51


def test_a_string_output_cannot_be_connected(tmp_path):
    block = FmuBlock("ft", FMUS / "fmi2" / "Feedthrough.fmu", inputs=["Int32_input"],
                     outputs=["Int32_output", "String_output"])
    sink = SignalBlock("s", {"x": {"kind": "constant", "value": 0.0}})
    try:
        with pytest.raises(ValueError, match="'ft.String_output' is a String output: it is "
                                             "recorded in the trace"):
            Diagram([block, sink], [("ft.String_output", "ft.Int32_input")])
    finally:
        block.close()


def test_a_mapping_may_rename_a_string_but_not_scale_it():
    renamed = FmuBlock("ft", FMUS / "fmi2" / "Feedthrough.fmu", inputs=[], outputs=["serial"],
                       mapping={"serial": ("String_output", 1.0, 0.0)})
    try:
        assert renamed.string_outputs == ["serial"] and renamed.outputs == []
    finally:
        renamed.close()
    with pytest.raises(FmuError, match="the mapping scales the String output 'serial'"):
        FmuBlock("ft", FMUS / "fmi2" / "Feedthrough.fmu", inputs=[], outputs=["serial"],
                 mapping={"serial": ("String_output", 2.0, 0.0)})


def test_trace_info_export_and_compare_take_text(tmp_path, capsys):
    trace = tmp_path / "run.mcap"
    assert main(["run", str(FMUS / "fmi2" / "Feedthrough.fmu"), "--trace", str(trace),
                 "--start-values", "String_input", TEXT]) == 0
    capsys.readouterr()
    assert main(["trace", "info", str(trace)]) == 0
    assert "      String_output (text)" in capsys.readouterr().out
    out = tmp_path / "out.csv"
    assert main(["trace", "export", str(trace), "Feedthrough.String_output",
                 "Feedthrough.Int32_output", "--csv", str(out)]) == 0
    with open(out, newline="") as f:
        assert {r["Feedthrough.String_output"] for r in csv.DictReader(f)} == {TEXT}
    other = tmp_path / "other.mcap"
    assert main(["run", str(FMUS / "fmi2" / "Feedthrough.fmu"), "--trace", str(other),
                 "--start-values", "String_input", "another"]) == 0
    capsys.readouterr()
    assert main(["trace", "compare", str(trace), str(other), "--json"]) == 1
    fields = {f["name"]: f for f in json.loads(capsys.readouterr().out)["fields"]}
    text = fields["Feedthrough.String_output"]
    assert text["text"] and not text["passed"] and text["max_abs"] == text["samples"]
    assert main(["trace", "compare", str(trace), str(other)]) == 1
    line = next(x for x in capsys.readouterr().out.splitlines() if "String_output" in x)
    assert f"text: {text['samples']:>11d}     differ  DIFFERS" in line


@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_text_that_is_not_utf8_is_replaced_not_an_fmu_error(tmp_path, version):
    """An FMU's bytes that are not UTF-8 (FMI says UTF-8) are recorded with U+FFFD where
    they fail, and the run goes on: the FMU itself returned OK."""
    import ctypes

    from cosim.fmi.fmi3 import Fmu3Block
    base = FmuBlock if version == "fmi2" else Fmu3Block

    class Latin1(base):
        """Sets its String input to Latin-1 bytes, through the FMI call, before reading."""

        def _read_texts(self, k):
            fmu = self.instance.fmu
            vr = (ctypes.c_uint * 1)(self.instance.vr("String_input"))
            text = (ctypes.c_char_p * 1)(b"caf\xe9")
            getattr(fmu, f"{self.FMI_PREFIX}SetString")(
                fmu.component, vr, 1, text, *((1,) if version == "fmi3" else ()))
            super()._read_texts(k)

    block = Latin1("ft", FMUS / version / "Feedthrough.fmu", inputs=[],
                   outputs=["Int32_output", "String_output"])
    result = simulate(Diagram([block], []), 0.01, 0.05, trace=tmp_path / "run.mcap")
    assert set(result["ft.String_output"]) == {"caf\ufffd"}
    _, messages = _official(tmp_path / "run.mcap", "/ft/strings")
    assert {m.string_output for m in messages} == {"caf\ufffd"}


def test_a_block_with_string_outputs_only_has_no_empty_channel(tmp_path):
    """Its trace holds /ft/strings and no /ft/outputs (an empty ROS 2 message, which the
    official decoder cannot read); every channel decodes."""
    block = FmuBlock("ft", FMUS / "fmi2" / "Feedthrough.fmu", inputs=[],
                     outputs=["String_output"])
    trace = tmp_path / "run.mcap"
    simulate(Diagram([block], []), 0.01, 0.05, trace=trace)
    with open(trace, "rb") as f:
        topics = {t for t, _ in ((c.topic, d) for _, c, _, d in make_reader(
            f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())}
    assert topics == {"/ft/strings"}


def test_text_that_is_not_utf8_in_another_tool_s_file_is_named(tmp_path):
    """A recording whose string field holds bytes that are not UTF-8: one error naming the
    file and the topic, not the decoder's bare one."""
    import struct

    from mcap.writer import Writer

    from traces.reader import TraceError
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start("ros2", "test")
        schema = writer.register_schema("pkg/msg/Text", "ros2msg", b"string s\nfloat64 x\n")
        channel = writer.register_channel("/text", "cdr", schema)
        payload = b"\x00\x01\x00\x00" + struct.pack("<I", 4) + b"ab\xff\x00" + struct.pack("<d", 1.0)
        for k in range(3):
            writer.add_message(channel, log_time=k, data=payload, publish_time=k)
        writer.finish()
    with pytest.raises(TraceError, match=f"{path}: a message of /text does not decode: a "
                                         f"string field is not UTF-8"):
        read(path)


def test_what_a_killed_run_keeps_includes_the_strings_of_its_rows(tmp_path):
    """stored_time_s (the progress a run reports as durable) moves on only once a write's
    strings are on disk too, not with its rows alone."""
    from traces.writer import TraceWriter
    writer = TraceWriter(tmp_path / "t.mcap", [("/b/outputs", ["x"])], {}, background=False,
                         string_channels=[("/b/strings", ["s"])])
    stored = []
    store_messages = writer._store_messages

    def watched(messages):  # the rows' chunk is stored, the strings' not yet
        stored.append(writer.stored_time_s)
        store_messages(messages)
    writer._store_messages = watched
    t = np.arange(10) * 0.1
    writer.write(t, [t[:, None]], strings=[[("a",)] * 10])
    writer.write(t + 1.0, [t[:, None]], strings=[[("b",)] * 10])
    writer.close()
    assert stored == [None, 0.9] and writer.stored_time_s == 1.9
