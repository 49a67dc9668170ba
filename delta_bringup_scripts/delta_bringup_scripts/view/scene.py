"""The 3-D scene of the robot as Foxglove messages (``foxglove.SceneUpdate``, ``foxglove.FrameTransforms``).

Pure functions of the robot and its pose (no ROS, no server): the live view
(:mod:`delta_bringup_scripts.view.node`) and bags call the same ones, so a recording shows the
robot exactly as the live view does. Foxglove's 3-D panel draws both schemas without plugins.

* :func:`scene_update`: entities in the base frame ``base_link`` (z up, m): ``base`` (disc through
  the shoulders), ``arm_1..3`` (upper arms, shoulder to elbow, with joint balls), ``forearm_1..3``
  (the two parallelogram rods and their cross bars at elbow and platform, from the passive joint
  angles, :func:`~delta_bringup_scripts.view.figure.robot_figure`), ``platform`` (disc and tool
  point), and optionally ``desired_trail`` / ``measured_trail`` (tool paths as line strips),
  ``goal`` (sphere and label) and ``workspace`` (boundary loops). An entity left out of an update
  is deleted (``trail``, ``goal``), so a client that joins late sees exactly the latest scene.
* :func:`trails_update`: the trails alone, for a channel of their own (:data:`TRAILS_TOPIC`): the
  live view sends the robot at >= 30 Hz and the trails (up to thousands of points) less often.
  Foxglove keeps the entities of each topic apart, so the deletions of one do not touch the other.
* :func:`frame_transforms`: every joint of the URDF (``delta urdf``) at the same pose: shoulders
  from the joint angles, elbow flex / swing from the passive angles, the platform sliders from
  forward kinematics. With these, Foxglove's URDF layer (URDF from ``/robot_description``) draws
  the moving robot too.

Encode with ``msg.encode()``; the schema is ``SceneUpdate.get_schema()`` (protobuf, the name
``foxglove.SceneUpdate``), so an MCAP channel with that schema and message encoding ``protobuf``
opens in Foxglove as the live channel does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from delta_bringup_scripts.view.figure import (
    FloatArray,
    RobotFigure,
    joint_transforms,
    quat_z_to,
    robot_figure,
    urdf_joint_values,
    workspace_outline,
)
from delta_description import Robot
from delta_description.errors import InputError

#: Topic names of the scene channels (live and in bags).
SCENE_TOPIC = "/delta/scene"
TRAILS_TOPIC = "/delta/scene_trails"
TRANSFORMS_TOPIC = "/delta/tf"
#: The frame every entity is drawn in (the base frame of docs/conventions.md).
BASE_FRAME = "base_link"
#: Longest trail drawn, points (older points are left out; the caller keeps what it wants).
MAX_TRAIL_POINTS = 2000

#: Colours (r, g, b, a).
BASE_RGBA = (0.3, 0.3, 0.35, 1.0)
ARM_RGBA = (0.85, 0.45, 0.1, 1.0)
ROD_RGBA = (0.75, 0.75, 0.8, 1.0)
JOINT_RGBA = (0.2, 0.2, 0.2, 1.0)
PLATFORM_RGBA = (0.1, 0.4, 0.8, 1.0)
TOOL_RGBA = (1.0, 0.85, 0.0, 1.0)
DESIRED_RGBA = (0.1, 0.8, 0.2, 1.0)
MEASURED_RGBA = (0.9, 0.1, 0.1, 1.0)
GOAL_RGBA = (0.8, 0.1, 0.8, 0.6)
WORKSPACE_RGBA = (0.4, 0.6, 1.0, 0.5)

#: Drawn sizes, m.
UPPER_ARM_DIAMETER = 0.03
ROD_DIAMETER = 0.012
JOINT_BALL = 0.03
TOOL_BALL = 0.02
GOAL_BALL = 0.03
TRAIL_WIDTH = 0.004

#: Entity ids that come and go with the optional inputs (deleted when absent).
OPTIONAL_IDS = ("desired_trail", "measured_trail", "goal", "workspace")


def timestamp(stamp_ns: int) -> Timestamp:
    """A Foxglove timestamp of ``stamp_ns`` (ns, >= 0)."""
    if stamp_ns < 0:
        raise InputError(f"a scene stamp must be >= 0 ns, got {stamp_ns}")
    return Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _point(p: FloatArray) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(p: FloatArray, q: FloatArray | None = None) -> Pose:
    if q is None:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _rod(a: FloatArray, b: FloatArray, diameter: float, rgba: tuple[float, float, float, float]) -> CylinderPrimitive:
    """A cylinder from ``a`` to ``b`` (Foxglove cylinders stand along their z axis, centred)."""
    d = b - a
    length = float(np.linalg.norm(d))
    return CylinderPrimitive(pose=_pose(0.5 * (a + b), quat_z_to(d) if length > 0 else None),
                             size=Vector3(x=diameter, y=diameter, z=length), bottom_scale=1.0, top_scale=1.0,
                             color=_color(rgba))


def _ball(p: FloatArray, diameter: float, rgba: tuple[float, float, float, float]) -> SpherePrimitive:
    return SpherePrimitive(pose=_pose(p), size=Vector3(x=diameter, y=diameter, z=diameter), color=_color(rgba))


def _path(points: Any, name: str) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must be an (N, 3) array of positions (m), got shape {p.shape}")
    p = p[np.isfinite(p).all(axis=1)]
    out: FloatArray = p[-MAX_TRAIL_POINTS:]
    return out


def _line(points: FloatArray, rgba: tuple[float, float, float, float],
          kind: LinePrimitiveLineType = LinePrimitiveLineType.LineStrip) -> LinePrimitive:
    return LinePrimitive(type=kind, thickness=TRAIL_WIDTH, scale_invariant=False,
                         points=[_point(p) for p in points], color=_color(rgba))


def robot_entities(robot: Robot, fig: RobotFigure, stamp: Timestamp, frame_id: str = BASE_FRAME) -> list[SceneEntity]:
    """The entities of the robot itself (base, arms, forearms, platform) for figure ``fig``."""
    g = robot.geometry

    def entity(eid: str, **prims: Any) -> SceneEntity:
        return SceneEntity(timestamp=stamp, frame_id=frame_id, id=eid, **prims)

    out = [entity("base", cylinders=[CylinderPrimitive(
        pose=_pose(np.zeros(3)), size=Vector3(x=2.3 * g.base_radius, y=2.3 * g.base_radius, z=0.01),
        bottom_scale=1.0, top_scale=1.0, color=_color(BASE_RGBA))],
        cubes=[CubePrimitive(pose=_pose(s), size=Vector3(x=0.04, y=0.06, z=0.04), color=_color(BASE_RGBA))
               for s in fig.shoulders])]
    for i in range(3):
        out.append(entity(f"arm_{i + 1}",
                          cylinders=[_rod(fig.shoulders[i], fig.elbows[i], UPPER_ARM_DIAMETER, ARM_RGBA)],
                          spheres=[_ball(fig.elbows[i], JOINT_BALL, JOINT_RGBA)]))
        rods = fig.rods[i]
        out.append(entity(f"forearm_{i + 1}",
                          cylinders=[_rod(rods[j, 0], rods[j, 1], ROD_DIAMETER, ROD_RGBA) for j in range(2)]
                          + [_rod(rods[0, 0], rods[1, 0], ROD_DIAMETER, ROD_RGBA),
                             _rod(rods[0, 1], rods[1, 1], ROD_DIAMETER, ROD_RGBA)],
                          spheres=[_ball(rods[j, k], ROD_DIAMETER * 1.6, JOINT_RGBA)
                                   for j in range(2) for k in range(2)]))
    out.append(entity("platform", cylinders=[CylinderPrimitive(
        pose=_pose(fig.platform), size=Vector3(x=2.4 * max(g.platform_radius, 0.01),
                                                y=2.4 * max(g.platform_radius, 0.01), z=0.008),
        bottom_scale=1.0, top_scale=1.0, color=_color(PLATFORM_RGBA))],
        spheres=[_ball(fig.tool, TOOL_BALL, TOOL_RGBA)],
        lines=[_line(np.stack((fig.platform, fig.tool)), TOOL_RGBA, LinePrimitiveLineType.LineList)]
        if np.any(np.asarray(g.tool_offset) != 0.0) else None))
    return out


def scene_update(robot: Robot, theta: Any, *, stamp_ns: int = 0, desired_trail: Any = None,
                 measured_trail: Any = None, goal: Any = None, workspace: bool = False,
                 frame_id: str = BASE_FRAME) -> SceneUpdate:
    """The scene of ``robot`` at joint angles ``theta`` (3 numbers, rad), stamped ``stamp_ns`` (ns).

    Args:
        desired_trail, measured_trail: tool paths, ``(N, 3)`` m (non-finite rows skipped, the last
            :data:`MAX_TRAIL_POINTS` drawn); ``None`` deletes the trail.
        goal: the current goal of the tool, 3 numbers (m); ``None`` deletes it.
        workspace: draw the workspace boundary (:func:`~.figure.workspace_outline`, computed once
            per robot); ``False`` deletes it.
        frame_id: the frame everything is in.

    Raises:
        InputError: bad shapes, non-finite joint angles or goal, a negative stamp.
        UnreachableError: no forward solution at ``theta``.
    """
    stamp = timestamp(int(stamp_ns))
    fig = robot_figure(robot, theta)
    entities = robot_entities(robot, fig, stamp, frame_id)
    trails = _trail_entities(stamp, frame_id, desired_trail, measured_trail)
    entities += trails.values()
    present = set(trails)
    if goal is not None:
        g = np.asarray(goal, dtype=np.float64)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise InputError(f"goal must be 3 finite numbers (m), got {g.tolist()}")
        label = f"goal ({g[0]:.3f}, {g[1]:.3f}, {g[2]:.3f}) m"
        entities.append(SceneEntity(
            timestamp=stamp, frame_id=frame_id, id="goal", spheres=[_ball(g, GOAL_BALL, GOAL_RGBA)],
            texts=[TextPrimitive(pose=_pose(g + np.array([0.0, 0.0, 0.04])), billboard=True, font_size=14.0,
                                 scale_invariant=True, color=_color((1.0, 1.0, 1.0, 1.0)), text=label)]))
        present.add("goal")
    if workspace:
        loops = workspace_outline(robot)
        if loops:
            entities.append(SceneEntity(timestamp=stamp, frame_id=frame_id, id="workspace",
                                        lines=[_line(loop, WORKSPACE_RGBA, LinePrimitiveLineType.LineLoop)
                                               for loop in loops]))
            present.add("workspace")
    deletions = [SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.MatchingId, id=eid)
                 for eid in OPTIONAL_IDS if eid not in present]
    return SceneUpdate(deletions=deletions, entities=entities)


def _trail_entities(stamp: Timestamp, frame_id: str, desired: Any, measured: Any) -> dict[str, SceneEntity]:
    """Entity id -> the trail's line strip, for each trail given with at least 2 finite points."""
    out = {}
    for eid, trail, rgba in (("desired_trail", desired, DESIRED_RGBA), ("measured_trail", measured, MEASURED_RGBA)):
        if trail is None:
            continue
        pts = _path(trail, eid)
        if pts.shape[0] >= 2:
            out[eid] = SceneEntity(timestamp=stamp, frame_id=frame_id, id=eid, lines=[_line(pts, rgba)])
    return out


def trails_update(*, stamp_ns: int = 0, desired_trail: Any = None, measured_trail: Any = None,
                  frame_id: str = BASE_FRAME) -> SceneUpdate:
    """The trails alone (as :func:`scene_update` draws them; a trail that is ``None`` or shorter than
    2 points is deleted), for :data:`TRAILS_TOPIC`."""
    stamp = timestamp(int(stamp_ns))
    trails = _trail_entities(stamp, frame_id, desired_trail, measured_trail)
    return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.MatchingId,
                                                      id=eid)
                                  for eid in ("desired_trail", "measured_trail") if eid not in trails],
                       entities=list(trails.values()))


def frame_transforms(robot: Robot, theta: Any, *, stamp_ns: int = 0) -> FrameTransforms:
    """Every URDF joint's transform (parent link -> child link) at joint angles ``theta`` (rad),
    stamped ``stamp_ns``: what robot_state_publisher would send for ``delta urdf``.

    Raises:
        InputError: not 3 finite numbers. UnreachableError: no forward solution at ``theta``.
    """
    stamp = timestamp(int(stamp_ns))
    fig = robot_figure(robot, theta)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                       translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                       rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
        for parent, child, t, q in joint_transforms(robot, urdf_joint_values(fig))])


__all__ = ["BASE_FRAME", "SCENE_TOPIC", "TRAILS_TOPIC", "TRANSFORMS_TOPIC", "frame_transforms", "robot_entities",
           "scene_update", "timestamp", "trails_update"]
