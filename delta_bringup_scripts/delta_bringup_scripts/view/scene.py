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

from functools import lru_cache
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
from numpy.typing import NDArray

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

IntArray = NDArray[np.intp]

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


def color(rgba: tuple[float, float, float, float]) -> Color:
    """A Foxglove colour of ``(r, g, b, a)``."""
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _point(p: Any) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _pose(p: Any, q: Any = _IDENTITY) -> Pose:
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def rods(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cylinders from ``a`` to ``b`` (both ``(N, 3)``, m) as Foxglove draws them (standing on their z
    axis, centred): ``(N, 8)`` rows of centre (3), orientation quaternion (x, y, z, w) turning z onto
    ``b - a`` (identity for a zero length) and length (m)."""
    d = b - a
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    return np.concatenate((0.5 * (a + b), quat_z_to(d), length[:, None]), axis=1)


def _rod(row: FloatArray, diameter: float, rgba: tuple[float, float, float, float]) -> CylinderPrimitive:
    return CylinderPrimitive(pose=_pose(row[0:3], row[3:7]),
                             size=Vector3(x=diameter, y=diameter, z=float(row[7])), bottom_scale=1.0, top_scale=1.0,
                             color=color(rgba))


def _ball(p: Any, diameter: float, rgba: tuple[float, float, float, float]) -> SpherePrimitive:
    return SpherePrimitive(pose=_pose(p), size=Vector3(x=diameter, y=diameter, z=diameter), color=color(rgba))


def trail_points(points: Any, name: str) -> FloatArray:
    """A tool path as drawn: ``(N, 3)`` m, non-finite rows left out, the last :data:`MAX_TRAIL_POINTS`.

    Raises:
        InputError: not an ``(N, 3)`` array.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must be an (N, 3) array of positions (m), got shape {p.shape}")
    p = p[np.isfinite(p).all(axis=1)]
    out: FloatArray = p[-MAX_TRAIL_POINTS:]
    return out


def _line(points: FloatArray, rgba: tuple[float, float, float, float],
          kind: LinePrimitiveLineType = LinePrimitiveLineType.LineStrip) -> LinePrimitive:
    return LinePrimitive(type=kind, thickness=TRAIL_WIDTH, scale_invariant=False,
                         points=[_point(p) for p in points], color=color(rgba))


def _has_tool_line(robot: Robot) -> bool:
    return bool(np.any(np.asarray(robot.geometry.tool_offset) != 0.0))


def robot_values(robot: Robot, fig: RobotFigure) -> FloatArray:
    """Every number of the robot's entities that moves with the pose, in the order
    :func:`entities_from_values` reads them: per arm the upper arm's cylinder (:func:`rods` row) and
    the elbow ball (3); per arm the forearm's 4 cylinders (the two rods, then the cross bars at the elbow
    and at the platform) and its 4 joint balls; the platform centre (3), the tool point (3) and, with a
    tool offset, the platform-to-tool line (2 x 3). ``(K,)``, m and unit quaternions."""
    points = np.concatenate((fig.shoulders, fig.elbows, fig.rods.reshape(12, 3), fig.platform[None], fig.tool[None]))
    starts, ends, order = _value_layout(_has_tool_line(robot))
    cylinders = rods(points[starts], points[ends])
    out: FloatArray = np.concatenate((cylinders.ravel(), points.ravel()))[order]
    return out


@lru_cache(maxsize=2)
def _value_layout(tool_line: bool) -> tuple[IntArray, IntArray, IntArray]:
    """Indices for :func:`robot_values`: the cylinders' start and end rows in the table of points
    (shoulders 0-2, elbows 3-5, rod ends 6-17 as ``fig.rods`` (arm, side, end), platform 18, tool 19),
    and where each value comes from in [15 cylinder rows of 8, then the points' coordinates]."""
    rod = [[6 + 4 * i + 2 * side + end for side in (0, 1) for end in (0, 1)] for i in range(3)]  # a0 a1 b0 b1
    pairs = [(i, 3 + i) for i in range(3)]
    for a0, a1, b0, b1 in rod:
        pairs += [(a0, a1), (b0, b1), (a0, b0), (a1, b1)]  # rod a, rod b, bar at the elbow, bar at the platform

    def cyl(k: int) -> list[int]:
        return list(range(8 * k, 8 * k + 8))

    def pts(*rows: int) -> list[int]:
        return [120 + 3 * r + c for r in rows for c in range(3)]

    order: list[int] = []
    for i in range(3):
        order += cyl(i) + pts(3 + i)
    for i in range(3):
        for j in range(4):
            order += cyl(3 + 4 * i + j)
        order += pts(*rod[i])
    order += pts(18, 19) + (pts(18, 19) if tool_line else [])
    return (np.array([p for p, _ in pairs]), np.array([q for _, q in pairs]), np.array(order))


def entities_from_values(robot: Robot, values: FloatArray, stamp: Timestamp,
                         frame_id: str = BASE_FRAME) -> list[SceneEntity]:
    """The robot's entities (``base``, ``arm_1..3``, ``forearm_1..3``, ``platform``) from
    :func:`robot_values`."""
    g = robot.geometry
    v = np.asarray(values, dtype=np.float64)
    at = 0

    def take(n: int) -> FloatArray:
        nonlocal at
        at += n
        out: FloatArray = v[at - n:at]
        return out

    def entity(eid: str, **prims: Any) -> SceneEntity:
        return SceneEntity(timestamp=stamp, frame_id=frame_id, id=eid, **prims)

    c, s = np.cos(np.arange(3) * 2 * np.pi / 3), np.sin(np.arange(3) * 2 * np.pi / 3)
    shoulders = np.stack((g.base_radius * c, g.base_radius * s, np.zeros(3)), axis=1)
    out = [entity("base", cylinders=[CylinderPrimitive(
        pose=_pose(np.zeros(3)), size=Vector3(x=2.3 * g.base_radius, y=2.3 * g.base_radius, z=0.01),
        bottom_scale=1.0, top_scale=1.0, color=color(BASE_RGBA))],
        cubes=[CubePrimitive(pose=_pose(p), size=Vector3(x=0.04, y=0.06, z=0.04), color=color(BASE_RGBA))
               for p in shoulders])]
    arms = []
    for i in range(3):
        cyl, elbow = take(8), take(3)
        arms.append(entity(f"arm_{i + 1}", cylinders=[_rod(cyl, UPPER_ARM_DIAMETER, ARM_RGBA)],
                           spheres=[_ball(elbow, JOINT_BALL, JOINT_RGBA)]))
    forearms = []
    for i in range(3):
        cyl, balls = take(32).reshape(4, 8), take(12).reshape(4, 3)
        forearms.append(entity(f"forearm_{i + 1}", cylinders=[_rod(row, ROD_DIAMETER, ROD_RGBA) for row in cyl],
                               spheres=[_ball(b, ROD_DIAMETER * 1.6, JOINT_RGBA) for b in balls]))
    for i in range(3):
        out += [arms[i], forearms[i]]
    platform, tool = take(3), take(3)
    line = [_line(take(6).reshape(2, 3), TOOL_RGBA, LinePrimitiveLineType.LineList)] if _has_tool_line(robot) else None
    out.append(entity("platform", cylinders=[CylinderPrimitive(
        pose=_pose(platform), size=Vector3(x=2.4 * max(g.platform_radius, 0.01),
                                           y=2.4 * max(g.platform_radius, 0.01), z=0.008),
        bottom_scale=1.0, top_scale=1.0, color=color(PLATFORM_RGBA))],
        spheres=[_ball(tool, TOOL_BALL, TOOL_RGBA)], lines=line))
    if at != v.size:
        raise InputError(f"robot entity values: {v.size} numbers given, the robot's entities take {at}")
    return out


def robot_entities(robot: Robot, fig: RobotFigure, stamp: Timestamp, frame_id: str = BASE_FRAME) -> list[SceneEntity]:
    """The entities of the robot itself (base, arms, forearms, platform) for figure ``fig``."""
    return entities_from_values(robot, robot_values(robot, fig), stamp, frame_id)


def goal_entity(goal: FloatArray, stamp: Timestamp, frame_id: str = BASE_FRAME) -> SceneEntity:
    """The goal marker: a sphere at ``goal`` (m) and its label."""
    label = f"goal ({goal[0]:.3f}, {goal[1]:.3f}, {goal[2]:.3f}) m"
    return SceneEntity(
        timestamp=stamp, frame_id=frame_id, id="goal", spheres=[_ball(goal, GOAL_BALL, GOAL_RGBA)],
        texts=[TextPrimitive(pose=_pose(goal + np.array([0.0, 0.0, 0.04])), billboard=True, font_size=14.0,
                             scale_invariant=True, color=color((1.0, 1.0, 1.0, 1.0)), text=label)])


def workspace_entity(robot: Robot, stamp: Timestamp, frame_id: str = BASE_FRAME) -> SceneEntity | None:
    """The workspace boundary loops (:func:`~.figure.workspace_outline`), or ``None`` if it has none."""
    loops = workspace_outline(robot)
    if not loops:
        return None
    return SceneEntity(timestamp=stamp, frame_id=frame_id, id="workspace",
                       lines=[_line(loop, WORKSPACE_RGBA, LinePrimitiveLineType.LineLoop) for loop in loops])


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
        entities.append(goal_entity(g, stamp, frame_id))
        present.add("goal")
    if workspace:
        ws = workspace_entity(robot, stamp, frame_id)
        if ws is not None:
            entities.append(ws)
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
        pts = trail_points(trail, eid)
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


__all__ = ["BASE_FRAME", "SCENE_TOPIC", "TRAILS_TOPIC", "TRANSFORMS_TOPIC", "color", "entities_from_values",
           "frame_transforms", "goal_entity", "robot_entities", "robot_values", "rods", "scene_update", "timestamp",
           "trail_points", "trails_update", "workspace_entity"]
