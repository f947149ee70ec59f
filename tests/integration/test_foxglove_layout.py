"""docs/foxglove/linkage.json (Foxglove's format, made with the Foxglove SDK's layout
types) and docs/foxglove/linkage_lichtblick.json (Lichtblick's and Foxglove Studio 1.x's),
the layouts shipped for the bundled linkage loop by ``traces.foxglove_layout``.
Regenerated here from the loop's own channels each must be the shipped file (so the files
stay true), and every message path in them must name a topic and field of a real trace
of that loop."""
import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cosim.cli import main
from cosim.files.examples import load_system, resolve_system
from cosim.master.simulator import output_channels
from traces.foxglove_layout import (LINKAGE, LINKAGE_VIEWS, layout_json,
                                    lichtblick_layout_json)

FOLDER = Path(__file__).resolve().parents[2] / "docs" / "foxglove"
MAKERS = {"linkage.json": layout_json, "linkage_lichtblick.json": lichtblick_layout_json}


def paths(node):
    """Every Plot series' message path in a layout (either format)."""
    if isinstance(node, dict) and "configById" in node:
        return [p["value"] for c in node["configById"].values() for p in c.get("paths", [])]
    if node.get("type") == "panel":
        return [p["value"] for p in node["config"].get("paths", [])]
    return [v for item in node.get("items", []) for v in paths(item["content"])]


@pytest.mark.parametrize("name", MAKERS)
def test_the_shipped_layout_is_the_one_the_loop_s_channels_make(name):
    diagram = load_system(resolve_system("linkage_closed_loop")).build()
    try:
        channels = output_channels([b for b in diagram.order if b.outputs])
    finally:
        for b in diagram.order:
            b.close()
    made = MAKERS[name](channels, LINKAGE, LINKAGE_VIEWS)
    assert json.loads((FOLDER / name).read_text()) == json.loads(made)


def test_the_lichtblick_layout_has_the_fields_lichtblick_requires():
    """What Lichtblick checks on import (its message when one is missing), and that every
    panel of the mosaic tree has its settings."""
    layout = json.loads((FOLDER / "linkage_lichtblick.json").read_text())
    assert {"configById", "layout", "globalVariables", "playbackConfig"} <= set(layout)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    assert all(k.split("!")[0] in ("Plot", "3D") for k in layout["configById"])


@pytest.mark.parametrize("name", MAKERS)
def test_every_message_path_of_the_layout_is_in_a_trace(tmp_path, name):
    trace = tmp_path / "run.mcap"
    assert main(["run", "linkage_closed_loop", "--stop-time", "0.01", "--trace",
                 str(trace)]) == 0
    with open(trace, "rb") as f:
        summary = make_reader(f).get_summary()
    fields = {c.topic: summary.schemas[c.schema_id].data.decode().split()[1::2]
              for c in summary.channels.values() if c.message_encoding == "cdr"}
    assert {"/tf", "/scene"} <= {c.topic for c in summary.channels.values()}  # the 3D panel's
    layout = json.loads((FOLDER / name).read_text())
    found = paths(layout if "configById" in layout else layout["content"])
    assert len(found) == 8
    for path in found:
        topic, _, field = path.rpartition(".")
        assert field in fields[topic], path


def test_the_close_view_of_the_tip_is_centred_on_where_it_starts(tmp_path):
    """LINKAGE_TIP_START, the target of the 3D panel close to the tip, is the tip's
    position at t = 0 in a trace (the plant's X, Y), to 1e-12 m."""
    import traces
    from traces.foxglove_layout import LINKAGE_TIP_CAMERA, LINKAGE_TIP_START
    trace = tmp_path / "run.mcap"
    assert main(["run", "linkage_closed_loop", "--stop-time", "0.01", "--trace",
                 str(trace)]) == 0
    plant = traces.read(trace)["/plant/outputs"]
    assert abs(plant["X"][0] - LINKAGE_TIP_START[0]) < 1e-12
    assert abs(plant["Y"][0] - LINKAGE_TIP_START[1]) < 1e-12
    assert LINKAGE_TIP_CAMERA["target_offset"][:2] == list(LINKAGE_TIP_START)
