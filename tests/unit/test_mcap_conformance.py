"""The MCAP conformance suite (tests/data/mcap_conformance, see SOURCE.md there): each of
its 416 files, in every layout the specification allows, read by ``traces.read`` as its
JSON lists the records: the channels and each message's log time, the metadata and the
attachments.  The suite's payloads are encoded as "a" or "text", which no decoder reads;
the specification lets a writer name any encoding, so such channels come back with
their message times and a note instead of fields: the one thing left open."""
import json
from pathlib import Path

import pytest

from traces.reader import read

SUITE = Path(__file__).resolve().parents[1] / "data" / "mcap_conformance"
FILES = sorted(SUITE.glob("*/*.mcap"))


def _expected(path):
    """{topic: [log times]}, {name: metadata}, [(name, media type, data)] from the JSON."""
    records = json.loads(path.with_suffix(".json").read_text())["records"]
    fields = [(r["type"], dict(r["fields"])) for r in records]
    topics = {int(f["id"]): f["topic"] for kind, f in fields if kind == "Channel"}
    messages = {topic: [] for topic in topics.values()}
    data_end = next(i for i, (kind, _) in enumerate(fields) if kind == "DataEnd")
    for kind, f in fields[:data_end]:  # the summary repeats records; the data section counts
        if kind == "Message":
            messages[topics[int(f["channel_id"])]].append(int(f["log_time"]))
    metadata = {f["name"]: f["metadata"] for kind, f in fields[:data_end] if kind == "Metadata"}
    attachments = [(f["name"], f["media_type"], bytes(int(b) for b in f["data"]))
                   for kind, f in fields[:data_end] if kind == "Attachment"]
    return messages, metadata, attachments


def test_the_suite_is_complete():
    assert len(FILES) == 416 and all(f.with_suffix(".json").is_file() for f in FILES)


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_every_conformance_file_reads_as_its_records(path):
    messages, metadata, attachments = _expected(path)
    trace = read(path)
    assert sorted(trace.channels) == sorted(messages)
    for topic, times in messages.items():
        channel = trace[topic]
        assert channel.time_ns.tolist() == sorted(times)  # in log-time order
        assert channel.fields == {} and "no decoder reads it" in channel.note
    assert trace.metadata == metadata
    assert [(a.name, a.media_type, a.size) for a in trace.attachments] == [
        (name, media_type, len(data)) for name, media_type, data in attachments]
    for name, _, data in attachments:
        assert trace.attachment_data(name) == data
