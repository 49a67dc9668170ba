"""The robot for RViz: ``visualization_msgs/MarkerArray`` of the same figure the Foxglove scene draws.

Namespace ``delta``, frame ``base_link``: the base disc, per arm the upper arm, the two forearm rods
and their cross bars (cylinders), the elbow balls, the platform disc, the tool point and the goal
(deleted when there is none). Colours and sizes are the scene's (:mod:`.scene`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from delta_bringup_scripts.view import scene as sc
from delta_bringup_scripts.view.figure import FloatArray, RobotFigure
from delta_description import Robot

NAMESPACE = "delta"
#: Marker id of the goal (the others are numbered from 0 in a fixed order).
GOAL_ID = 999


def _pose(p: FloatArray, q: FloatArray | None = None) -> Pose:
    q = np.array([0.0, 0.0, 0.0, 1.0]) if q is None else q
    return Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _rgba(c: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=c[0], g=c[1], b=c[2], a=c[3])


def robot_markers(robot: Robot, fig: RobotFigure, stamp_ns: int, goal: FloatArray | None = None,
                  frame_id: str = sc.BASE_FRAME) -> MarkerArray:
    """The markers of ``fig`` (see the module docstring), stamped ``stamp_ns``."""
    header = Header(stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=frame_id)
    out: list[Marker] = []

    def add(kind: int, pose: Pose, scale: tuple[float, float, float], rgba: tuple[float, float, float, float],
            mid: Any = None) -> None:
        out.append(Marker(header=header, ns=NAMESPACE, id=len(out) if mid is None else mid, type=kind,
                          action=Marker.ADD, pose=pose, scale=Vector3(x=scale[0], y=scale[1], z=scale[2]),
                          color=_rgba(rgba), frame_locked=False))

    def rod(row: FloatArray, d: float, rgba: tuple[float, float, float, float]) -> None:
        add(Marker.CYLINDER, _pose(row[0:3], row[3:7]), (d, d, float(row[7])), rgba)

    g = robot.geometry
    add(Marker.CYLINDER, _pose(np.zeros(3)), (2.3 * g.base_radius, 2.3 * g.base_radius, 0.01), sc.BASE_RGBA)
    r = fig.rods  # per arm: the upper arm, then rod a, rod b, the bars at the elbow and at the platform
    starts = np.stack((fig.shoulders, r[:, 0, 0], r[:, 1, 0], r[:, 0, 0], r[:, 0, 1]), axis=1).reshape(-1, 3)
    ends = np.stack((fig.elbows, r[:, 0, 1], r[:, 1, 1], r[:, 1, 0], r[:, 1, 1]), axis=1).reshape(-1, 3)
    rows = sc.rods(starts, ends).reshape(3, 5, 8)  # centre, orientation, length: all 15 at once
    for i in range(3):
        rod(rows[i, 0], sc.UPPER_ARM_DIAMETER, sc.ARM_RGBA)
        add(Marker.SPHERE, _pose(fig.elbows[i]), (sc.JOINT_BALL,) * 3, sc.JOINT_RGBA)
        for j in range(1, 5):
            rod(rows[i, j], sc.ROD_DIAMETER, sc.ROD_RGBA)
    e = 2.4 * max(g.platform_radius, 0.01)
    add(Marker.CYLINDER, _pose(fig.platform), (e, e, 0.008), sc.PLATFORM_RGBA)
    add(Marker.SPHERE, _pose(fig.tool), (sc.TOOL_BALL,) * 3, sc.TOOL_RGBA)
    if goal is None:
        out.append(Marker(header=header, ns=NAMESPACE, id=GOAL_ID, action=Marker.DELETE))
    else:
        add(Marker.SPHERE, _pose(goal), (sc.GOAL_BALL,) * 3, sc.GOAL_RGBA, GOAL_ID)
    return MarkerArray(markers=out)
