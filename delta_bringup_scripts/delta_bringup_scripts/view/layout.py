"""The Foxglove layout shipped with the view (``delta_layout.json`` next to this file), built with the
SDK's layout types (``foxglove.layouts``) so it stays valid for the app version the SDK targets.

3-D panel (the live view's scene, trails and URDF transforms, and a recorded bag's robot and trails,
``visualization_msgs/MarkerArray`` on ``/delta/robot_markers`` and ``/delta/robot_trails``
(:mod:`delta_bringup_scripts.bag.scene`): the live view never advertises those two, and ``delta view
BAG`` draws no scene of its own for a bag that has them, so the robot is drawn once either way; a URDF
layer from ``/robot_description``, hidden: the scene draws the robot), plots of the measured and
desired joint angles, of the tracking error of the tool (measured ``/delta/ee_position`` and
desired ``/delta/cartesian_setpoint``) and of the applied joint torques, the diagnostics summary,
the motion status, a Publish panel for ``/delta/target`` and service buttons for home, circle,
pick-place and stop.

``python -m delta_bringup_scripts.view.layout`` rewrites the file (a test checks it is current).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from delta_bringup_scripts.bag.scene import ROBOT_MARKERS, ROBOT_TRAILS
from delta_bringup_scripts.view import scene as sc

LAYOUT_FILE = Path(__file__).with_name("delta_layout.json")


def _plot(title: str, series: list[tuple[str, str]], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label) for path, label in series], show_legend=True,
        y_axis_label=y_label))


def build_layout() -> fl.Layout:
    """The layout (see the module docstring)."""
    three_d = fl.ThreeDeePanel(title="Delta robot", config=fl.ThreeDeeConfig(
        fixed_frame=sc.BASE_FRAME, follow_tf=sc.BASE_FRAME,
        topics={sc.SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                sc.TRAILS_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                ROBOT_MARKERS: fl.BaseRendererRosMarkerTopicSettings(visible=True),
                ROBOT_TRAILS: fl.BaseRendererRosMarkerTopicSettings(visible=True)},
        layers={"urdf": fl.BaseRendererUrdfLayerSettings(layer_id="foxglove.Urdf", instance_id="urdf",
                                                          label="URDF (delta urdf)", source_type="topic",
                                                          topic="/robot_description", visible=False)}))
    joints = _plot("Joint angles: measured and desired (rad)",
                   [(f"/delta/joint_states.position[{i}]", f"shoulder_{i + 1}") for i in range(3)]
                   + [(f"/delta/joint_setpoint.points[0].positions[{i}]", f"shoulder_{i + 1} desired")
                      for i in range(3)], "rad")
    tool = _plot("Tool position: measured and desired (m)",
                 [(f"/delta/ee_position.point.{a}", a) for a in "xyz"]
                 + [(f"/delta/cartesian_setpoint.points[0].transforms[0].translation.{a}", f"{a} desired")
                    for a in "xyz"], "m")
    torque = _plot("Joint torques (N m)", [(f"/delta/joint_states.effort[{i}]", f"shoulder_{i + 1}")
                                          for i in range(3)], "N m")
    publish = fl.PublishPanel(title="Send a target", config=fl.PublishConfig(
        topic_name="/delta/target", datatype="geometry_msgs/msg/Point", button_text="Move there",
        value=json.dumps({"x": 0.05, "y": 0.05, "z": -0.7})))
    services = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=fl.ServiceCallPanel(title=m, config=fl.ServiceCallConfig(
            service_name=f"/delta/view/{m.replace('-', '_')}", request_payload="{}", button_text=m)))
        for m in ("home", "circle", "pick-place", "stop")])
    control = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=publish),
        fl.SplitItem(proportion=1, content=services),
        fl.SplitItem(proportion=2, content=fl.RawMessagesPanel(title="Motion status", config=fl.RawMessagesConfig(
            topic_path="/delta/motion_status.data")))])
    tabs = fl.TabContainer(selected_tab_index=0, tabs=[
        fl.TabItem(title="Joints", content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=joints), fl.SplitItem(proportion=1, content=torque)])),
        fl.TabItem(title="Tool", content=tool),
        fl.TabItem(title="Diagnostics", content=fl.DiagnosticsSummaryPanel(
            config=fl.DiagnosticsSummaryConfig(topic_to_render="/diagnostics")))])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=tabs), fl.SplitItem(proportion=2, content=control)]))]))


def watched_topics() -> list[str]:
    """The topics Foxglove subscribes with this layout, every tab open: those its panels name (a plot's
    message path without the field part), the frame transforms (the 3-D panel takes every transform
    topic), not the Publish panel's (it publishes) nor the services."""
    found: set[str] = {sc.TRANSFORMS_TOPIC}

    def walk(node: object, key: str = "") -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if k.startswith("/"):
                    found.add(k)
                walk(v, k)
        elif isinstance(node, list):
            for v in node:
                walk(v, key)
        elif isinstance(node, str) and node.startswith("/") and key not in ("topicName", "serviceName"):
            found.add(node.split(".")[0].split("[")[0])

    walk(json.loads(build_layout().to_json()))
    return sorted(found)


def layout_json() -> str:
    """The layout as the file holds it (indented JSON)."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


def main() -> int:
    LAYOUT_FILE.write_text(layout_json(), encoding="utf-8")
    print(LAYOUT_FILE)
    return 0


if __name__ == "__main__":
    sys.exit(main())
