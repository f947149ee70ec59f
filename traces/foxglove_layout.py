"""A Foxglove (and Lichtblick) layout for a run's channels, built with the Foxglove SDK's
own layout types (``foxglove.layouts``), so the message paths are the ROS 2 names the
trace and the live stream carry (``traces.writer.ros_channels``).

``layout_json(channels, plots, scene)``: one Plot panel per entry of ``plots``, (title,
[("block.port", right axis?), ...]), and a 3D panel following ``world`` with ``/scene``
where ``scene``.  ``docs/foxglove/linkage.json`` is this for the bundled linkage loop
(``LINKAGE``); a test regenerates it from a trace's channels.
"""
from traces.writer import ros_channels

#: The bundled linkage loop's panels: each tip coordinate against its command (on the
#: right axis: the command is an offset of millimetres), the torques, the accelerations.
LINKAGE = [("Tip X [m] and its command r1 [m]", [("plant.X", False), ("reference.r1", True)]),
           ("Tip Y [m] and its command r2 [m]", [("plant.Y", False), ("reference.r2", True)]),
           ("Torques u1, u2 [N.m]", [("controller.u1", False), ("controller.u2", False)]),
           ("Accelerations y_acc1, y_acc2 [m/s2]", [("rotation.y_acc1", False),
                                                    ("rotation.y_acc2", False)])]


def layout_json(channels, plots, scene=True):
    """The layout's JSON text for ``channels`` [(topic, fields, units)]."""
    from foxglove import layouts as lay
    paths = _message_paths(channels)
    panels = [lay.PlotPanel(title=title, config=lay.PlotConfig(
        show_legend=True, paths=[lay.PlotSeries(value=paths[port], label=port,
                                                use_right_y_axis=right)
                                 for port, right in series]))
              for title, series in plots]
    if scene:
        panels.append(lay.ThreeDeePanel(title="The mechanism", config=lay.ThreeDeeConfig(
            follow_tf="world", topics={"/scene": lay.BaseRendererSceneUpdateTopicSettings(
                visible=True)})))
    column = lay.SplitContainer(direction="column",
                                items=[lay.SplitItem(content=p) for p in panels[:len(plots)]])
    items = [lay.SplitItem(proportion=1, content=column)]
    if scene:
        items.append(lay.SplitItem(proportion=1, content=panels[-1]))
    return lay.Layout(content=lay.SplitContainer(direction="row", items=items)).to_json()


def _message_paths(channels):
    """{"block.port": "/ros/topic.field"} of every recorded port."""
    out = {}
    for (topic, fields, _), (ros_topic, _, ros_fields) in zip(channels, ros_channels(channels)):
        block = topic.strip("/").split("/")[0]
        out.update({f"{block}.{port}": f"{ros_topic}.{ros_fields[port]}" for port in fields})
    return out
