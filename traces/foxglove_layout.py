"""Layouts for a run's channels, in the two formats the viewers read, so the message paths
are the ROS 2 names the trace and the live stream carry (``traces.writer.ros_channels``):

- ``layout_json``: Foxglove's, built with the Foxglove SDK's own layout types
  (``foxglove.layouts``): ``docs/foxglove/linkage.json``;
- ``lichtblick_layout_json``: Lichtblick's (and Foxglove Studio 1.x's) exported-layout
  format, ``configById`` with the panels' settings and ``layout`` their mosaic tree, which
  Lichtblick requires (it refuses the SDK's format: "missing or invalid fields:
  configById, globalVariables, playbackConfig"): ``docs/foxglove/linkage_lichtblick.json``.

Both hold one Plot panel per entry of ``plots``, (title, ["block.port", ...]), in a column,
and beside it a 3D panel following ``world`` with ``/scene``, its camera on the
mechanism (``camera``).  Lichtblick's plots have no right-hand axis, so no panel puts a
millimetre command beside a metre position.  A test regenerates both from a trace's
channels.
"""
import json

from traces.writer import ros_channels

#: The bundled linkage loop's panels: the tip's coordinates, their commands (offsets of
#: millimetres, in a panel of their own), the torques, the accelerations.
LINKAGE = [("Tip X, Y [m]", ["plant.X", "plant.Y"]),
           ("Commands r1, r2 [m] (offsets of the tip)", ["reference.r1", "reference.r2"]),
           ("Torques u1, u2 [N.m]", ["controller.u1", "controller.u2"]),
           ("Accelerations y_acc1, y_acc2 [m/s2]", ["rotation.y_acc1", "rotation.y_acc2"])]
#: Where the 3D panel looks from: 3.2 m away, 25 degrees from above, at the middle of the
#: linkage's reach (a1 = 1 m, a2 = 0.5 m, hanging below and right of joint O1); a viewer's
#: default camera, 20 m away, shows it some 100 pixels wide.
LINKAGE_CAMERA = {"distance": 3.2, "phi": 25.0, "theta_offset": 0.0,
                  "target_offset": [0.55, -0.45, 0.0]}
SCENE_TITLE = "The mechanism"


def layout_json(channels, plots, camera=None):
    """Foxglove's layout JSON text for ``channels`` [(topic, fields, units)]; ``camera``
    (``LINKAGE_CAMERA``'s keys) adds the 3D panel."""
    from foxglove import layouts as lay
    paths = _message_paths(channels)
    panels = [lay.PlotPanel(title=title, config=lay.PlotConfig(
        show_legend=True, paths=[lay.PlotSeries(value=paths[port], label=port)
                                 for port in ports]))
              for title, ports in plots]
    items = [lay.SplitItem(proportion=1, content=lay.SplitContainer(
        direction="column", items=[lay.SplitItem(content=p) for p in panels]))]
    if camera:
        items.append(lay.SplitItem(proportion=1, content=lay.ThreeDeePanel(
            title=SCENE_TITLE, config=lay.ThreeDeeConfig(
                follow_tf="world", camera_state=lay.ThreeDeeCameraState(perspective=True,
                                                                        **camera),
                topics={"/scene": lay.BaseRendererSceneUpdateTopicSettings(visible=True)}))))
    return lay.Layout(content=lay.SplitContainer(direction="row", items=items)).to_json()


def lichtblick_layout_json(channels, plots, camera=None):
    """The same panels in Lichtblick's layout format (module docstring), as JSON text."""
    paths = _message_paths(channels)
    config = {f"Plot!{i + 1}": {
        "paths": [{"value": paths[port], "label": port, "enabled": True,
                   "timestampMethod": "receiveTime"} for port in ports],
        "showLegend": True, "legendDisplay": "floating", "xAxisVal": "timestamp",
        "isSynced": True, "lichtblickPanelTitle": title, "foxglovePanelTitle": title}
        for i, (title, ports) in enumerate(plots)}
    tree = _column(list(config))
    if camera:
        config["3D!1"] = {"topics": {"/scene": {"visible": True}}, "followTf": "world",
                          "lichtblickPanelTitle": SCENE_TITLE, "foxglovePanelTitle": SCENE_TITLE,
                          "cameraState": {"distance": camera["distance"], "perspective": True,
                                          "phi": camera["phi"],
                                          "thetaOffset": camera["theta_offset"],
                                          "targetOffset": camera["target_offset"],
                                          "target": [0.0, 0.0, 0.0],
                                          "targetOrientation": [0.0, 0.0, 0.0, 1.0],
                                          "fovy": 45.0, "near": 0.01, "far": 5000.0}}
        tree = {"direction": "row", "first": tree, "second": "3D!1", "splitPercentage": 50.0}
    return json.dumps({"configById": config, "layout": tree, "globalVariables": {},
                       "userNodes": {}, "playbackConfig": {"speed": 1.0}}, indent=1) + "\n"


def _column(ids):
    """A mosaic column of panels of equal heights: the first above the rest."""
    if len(ids) == 1:
        return ids[0]
    return {"direction": "column", "first": ids[0], "second": _column(ids[1:]),
            "splitPercentage": 100.0 / len(ids)}


def _message_paths(channels):
    """{"block.port": "/ros/topic.field"} of every recorded port."""
    out = {}
    for (topic, fields, _), (ros_topic, _, ros_fields) in zip(channels, ros_channels(channels)):
        block = topic.strip("/").split("/")[0]
        out.update({f"{block}.{port}": f"{ros_topic}.{ros_fields[port]}" for port in fields})
    return out
