"""Layouts for a run's channels, in the two formats the viewers read, so the message paths
are the ROS 2 names the trace and the live stream carry (``traces.writer.ros_channels``):

- ``layout_json``: Foxglove's, built with the Foxglove SDK's own layout types
  (``foxglove.layouts``): ``docs/foxglove/linkage.json``;
- ``lichtblick_layout_json``: Lichtblick's (and Foxglove Studio 1.x's) exported-layout
  format, ``configById`` with the panels' settings and ``layout`` their mosaic tree, which
  Lichtblick requires (it refuses the SDK's format: "missing or invalid fields:
  configById, globalVariables, playbackConfig"): ``docs/foxglove/linkage_lichtblick.json``.

Both hold one Plot panel per entry of ``plots``, (title, ["block.port", ...]), in a column,
and beside it a column of 3D panels following ``world`` with ``/scene``, one per entry of
``views``, (title, camera): for the linkage, one on the whole mechanism and one close to
where the tip starts, whose millimetre paths (the commands move the tip by +-1 and +-2
mm) a view of the mechanism shows less than a pixel wide.  Their frames' labels ("world",
"link2") are ``FRAME_LABEL_M`` high.  Lichtblick's plots have no right-hand axis, so no
panel puts a millimetre command beside a metre position.  A test regenerates both from a
trace's channels.
"""
import json
import math

from traces.writer import ros_channels

#: The bundled linkage loop's panels: the tip's coordinates, their commands (offsets of
#: millimetres, in a panel of their own), the torques, the accelerations.
LINKAGE = [("Tip X, Y [m]", ["plant.X", "plant.Y"]),
           ("Commands r1, r2 [m] (offsets of the tip)", ["reference.r1", "reference.r2"]),
           ("Torques u1, u2 [N.m]", ["controller.u1", "controller.u2"]),
           ("Accelerations y_acc1, y_acc2 [m/s2]", ["rotation.y_acc1", "rotation.y_acc2"])]
#: Where the view of the mechanism looks from: 2.0 m away, 25 degrees from above, at the
#: middle of the linkage's reach (a1 = 1 m, a2 = 0.5 m, hanging below and right of joint
#: O1); a viewer's default camera, 20 m away, shows it some 100 pixels wide.
LINKAGE_CAMERA = {"perspective": True, "distance": 2.0, "phi": 25.0, "theta_offset": 0.0,
                  "target_offset": [0.55, -0.45, 0.0]}
#: [m] where the tip starts: a1 (cos th1, sin th1) + a2 (cos th12, sin th12) at the plant's
#: start angles theta1 = theta2 = -30 degrees (a1 = 1 m, a2 = 0.5 m); a test finds it at
#: a trace's first X, Y.
LINKAGE_TIP_START = (math.cos(-math.pi / 6) + 0.5 * math.cos(-math.pi / 3),
                     math.sin(-math.pi / 6) + 0.5 * math.sin(-math.pi / 3))
#: [m] the height the close view of the tip shows: the commanded path is 2 mm wide and 4
#: mm high about the start
TIP_VIEW_M = 0.006
#: The view close to the tip: straight from above, orthographic (a viewer's 2D mode:
#: ``distance`` is the height it shows, TIP_VIEW_M), centred on where the tip starts, so
#: the commands' offsets are about its middle; the camera 1 m above the plane (``far``/2).
LINKAGE_TIP_CAMERA = {"perspective": False, "distance": TIP_VIEW_M, "phi": 0.0,
                      "theta_offset": 0.0, "target_offset": [*LINKAGE_TIP_START, 0.0],
                      "near": 0.01, "far": 2.0}
SCENE_TITLE = "The mechanism"
TIP_TITLE = (f"The tip, {1e3 * TIP_VIEW_M:g} mm high: its trail (red, the last 2 s) and "
             f"the commanded path (green)")
#: The bundled linkage loop's 3D panels, (title, camera), in a column
LINKAGE_VIEWS = [(SCENE_TITLE, LINKAGE_CAMERA), (TIP_TITLE, LINKAGE_TIP_CAMERA)]
#: [m] the height of the 3D panels' transform frame labels (the scene's
#: ``transforms.labelSize``, in the scene's units): at the viewers' default, 0.2 m,
#: "world" and "link2" are each drawn wider than half of link 1 in the view of the
#: mechanism and cover it; at 0.08 m their letters are about a panel title's height, just
#: above their joints' axes.  (The view of the tip, 0.5 m from joint O2, shows no frame.)
FRAME_LABEL_M = 0.08
#: Lichtblick's camera settings where a view leaves them out
_LICHTBLICK_CAMERA = {"fovy": 45.0, "near": 0.01, "far": 5000.0}


def layout_json(channels, plots, views=()):
    """Foxglove's layout JSON text for ``channels`` [(topic, fields, units)]; ``views``,
    (title, camera) with ``LINKAGE_CAMERA``'s keys, add the 3D panels."""
    from foxglove import layouts as lay
    paths = _message_paths(channels)
    panels = [lay.PlotPanel(title=title, config=lay.PlotConfig(
        show_legend=True, paths=[lay.PlotSeries(value=paths[port], label=port)
                                 for port in ports]))
              for title, ports in plots]
    items = [lay.SplitItem(proportion=1, content=lay.SplitContainer(
        direction="column", items=[lay.SplitItem(content=p) for p in panels]))]
    scenes = [lay.SplitItem(content=lay.ThreeDeePanel(title=title, config=lay.ThreeDeeConfig(
        follow_tf="world", camera_state=lay.ThreeDeeCameraState(**camera),
        scene=lay.BaseRendererSceneSettings(
            transforms=lay.BaseRendererTransforms(label_size=FRAME_LABEL_M)),
        topics={"/scene": lay.BaseRendererSceneUpdateTopicSettings(visible=True)})))
        for title, camera in views]
    if scenes:
        items.append(lay.SplitItem(proportion=1, content=lay.SplitContainer(
            direction="column", items=scenes)))
    return lay.Layout(content=lay.SplitContainer(direction="row", items=items)).to_json()


def lichtblick_layout_json(channels, plots, views=()):
    """The same panels in Lichtblick's layout format (module docstring), as JSON text."""
    paths = _message_paths(channels)
    config = {f"Plot!{i + 1}": {
        "paths": [{"value": paths[port], "label": port, "enabled": True,
                   "timestampMethod": "receiveTime"} for port in ports],
        "showLegend": True, "legendDisplay": "floating", "xAxisVal": "timestamp",
        "isSynced": True, "lichtblickPanelTitle": title, "foxglovePanelTitle": title}
        for i, (title, ports) in enumerate(plots)}
    tree = _column(list(config))
    scenes = {f"3D!{i + 1}": {
        "topics": {"/scene": {"visible": True}}, "followTf": "world",
        "scene": {"transforms": {"labelSize": FRAME_LABEL_M}},
        "lichtblickPanelTitle": title, "foxglovePanelTitle": title,
        "cameraState": {"distance": camera["distance"], "perspective": camera["perspective"],
                        "phi": camera["phi"], "thetaOffset": camera["theta_offset"],
                        "targetOffset": camera["target_offset"], "target": [0.0, 0.0, 0.0],
                        "targetOrientation": [0.0, 0.0, 0.0, 1.0],
                        **{k: camera.get(k, v) for k, v in _LICHTBLICK_CAMERA.items()}}}
        for i, (title, camera) in enumerate(views)}
    if scenes:
        config.update(scenes)
        tree = {"direction": "row", "first": tree, "second": _column(list(scenes)),
                "splitPercentage": 50.0}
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
