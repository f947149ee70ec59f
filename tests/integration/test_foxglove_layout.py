"""docs/foxglove/linkage.json: the layout shipped for the bundled linkage loop, made by
``traces.foxglove_layout`` with the Foxglove SDK's layout types.  Regenerated here from
the loop's own channels it must be the shipped file (so the file stays true), and every
message path in it must name a topic and field of a real trace of that loop."""
import json
from pathlib import Path

from mcap.reader import make_reader

from cosim.cli import main
from cosim.files.examples import load_system, resolve_system
from cosim.master.simulator import output_channels
from traces.foxglove_layout import LINKAGE, layout_json

SHIPPED = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "linkage.json"


def paths(node):
    """Every Plot series' message path in a layout's content tree."""
    if node.get("type") == "panel":
        return [p["value"] for p in node["config"].get("paths", [])]
    return [v for item in node.get("items", []) for v in paths(item["content"])]


def test_the_shipped_layout_is_the_one_the_loop_s_channels_make():
    diagram = load_system(resolve_system("linkage_closed_loop")).build()
    try:
        channels = output_channels([b for b in diagram.order if b.outputs])
    finally:
        for b in diagram.order:
            b.close()
    assert json.loads(SHIPPED.read_text()) == json.loads(layout_json(channels, LINKAGE))


def test_every_message_path_of_the_layout_is_in_a_trace(tmp_path):
    trace = tmp_path / "run.mcap"
    assert main(["run", "linkage_closed_loop", "--stop-time", "0.01", "--trace",
                 str(trace)]) == 0
    with open(trace, "rb") as f:
        summary = make_reader(f).get_summary()
    fields = {c.topic: summary.schemas[c.schema_id].data.decode().split()[1::2]
              for c in summary.channels.values() if c.message_encoding == "cdr"}
    assert {"/tf", "/scene"} <= {c.topic for c in summary.channels.values()}  # the 3D panel's
    layout = json.loads(SHIPPED.read_text())
    found = paths(layout["content"])
    assert len(found) == 8
    for path in found:
        topic, _, field = path.rpartition(".")
        assert field in fields[topic], path
