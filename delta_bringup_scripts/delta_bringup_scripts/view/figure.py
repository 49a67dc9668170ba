"""The robot as drawn: every link's end points for given joint angles (pure numpy, no ROS, no SDK).

:func:`robot_figure` places, in the base frame (m, ``docs/conventions.md``), the three shoulders,
the upper arms to the elbows ``B_i`` (from the joint angles), the platform from forward
kinematics and, per arm, the two rods of the parallelogram forearm: each starts at the elbow
offset by ``+/- forearm_rod_spacing / 2`` along the elbow axis (``R_i y``, rod ``a`` at ``+``, as
in the URDF) and runs ``l_b`` along the forearm direction given by the passive joint angles
(``u_i = R_i Ry(theta_i + q1_i) Rz(q2_i) x``), so its far end is the platform joint ``C_i`` offset
the same way: the loop closes there (tested). :func:`urdf_joint_values` gives the value of every
non-fixed joint of ``delta urdf`` for the same pose and :func:`joint_transforms` every URDF joint's
transform, for viewers that draw the URDF. :func:`workspace_outline` traces the workspace boundary
as horizontal loops.

The Foxglove scene (:mod:`.scene`) and the RViz markers (:mod:`.markers`) draw this figure.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delta_description import JOINT_NAMES, Robot
from delta_description.errors import InputError
from delta_description.urdf import robot_urdf
from delta_kinematics import DeltaKinematics

FloatArray = NDArray[np.float64]

#: Rod sides of a parallelogram and their offset sign along the elbow axis ``R_i y`` (as in the URDF).
SIDES: tuple[tuple[str, float], ...] = (("a", 1.0), ("b", -1.0))


@dataclass(frozen=True)
class RobotFigure:
    """One pose of the robot, every point in the base frame (m).

    Attributes:
        theta: joint angles ``(3,)`` rad.
        passive: universal-joint angles at the elbows ``(3, 2)`` rad (``q1``, ``q2`` per arm).
        shoulders: shoulder points ``(3, 3)`` (axis 0 = arm).
        elbows: elbow points ``B_i`` ``(3, 3)``.
        rods: parallelogram rods ``(3, 2, 2, 3)``: arm, side (a, b), end (elbow, platform), xyz.
        platform_joints: platform joint points ``C_i`` ``(3, 3)`` (midpoints of the rod pairs' far ends).
        platform: platform centre ``(3,)``.
        tool: tool centre point ``(3,)`` (platform + tool offset).
    """

    theta: FloatArray
    passive: FloatArray
    shoulders: FloatArray
    elbows: FloatArray
    rods: FloatArray
    platform_joints: FloatArray
    platform: FloatArray
    tool: FloatArray


@lru_cache(maxsize=16)
def kinematics_of(robot: Robot) -> DeltaKinematics:
    """The kinematics of ``robot`` (cached: a robot is an immutable value)."""
    return DeltaKinematics.from_robot(robot)


def _azimuths() -> tuple[FloatArray, FloatArray]:
    phi = np.arange(3) * 2.0 * math.pi / 3.0
    return np.cos(phi), np.sin(phi)


def _theta(theta: Any) -> FloatArray:
    th = np.asarray(theta, dtype=np.float64)
    if th.shape != (3,):
        raise InputError(f"joint angles must be 3 numbers (rad), got shape {th.shape}")
    if not np.isfinite(th).all():
        raise InputError(f"joint angles {th.tolist()} rad are not finite")
    return th


def robot_figure(robot: Robot, theta: Any) -> RobotFigure:
    """The figure of ``robot`` at joint angles ``theta`` (3 numbers, rad); the last few are cached (the
    scene, the transforms and the markers of one frame draw the same pose).

    Raises:
        InputError: not 3 finite numbers. UnreachableError: no forward solution (the arms cannot
            close the loops at these angles).
    """
    th = _theta(theta)
    return _figure(robot, float(th[0]), float(th[1]), float(th[2]))


@lru_cache(maxsize=8)
def _figure(robot: Robot, t1: float, t2: float, t3: float) -> RobotFigure:
    th = np.array([t1, t2, t3])
    kin = kinematics_of(robot)
    g = robot.geometry
    tool = kin.forward(th)
    platform = tool - np.asarray(g.tool_offset)
    passive = kin.passive_angles(th)
    c, s = _azimuths()
    shoulders = np.stack((g.base_radius * c, g.base_radius * s, np.zeros(3)), axis=1)
    elbows = kin.elbow_positions(th)
    platform_joints = kin.platform_joint_positions(tool)
    # forearm direction from the passive angles: R_i^T u_i = [cos q2 cos(theta + q1), sin q2, -cos q2 sin(theta + q1)]
    a = th + passive[:, 0]
    cq2 = np.cos(passive[:, 1])
    local = np.stack((cq2 * np.cos(a), np.sin(passive[:, 1]), -cq2 * np.sin(a)), axis=1)
    u = np.stack((c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]), axis=1)
    axis_y = np.stack((-s, c, np.zeros(3)), axis=1)  # R_i y: the elbow (and shoulder) axis
    half = g.forearm_rod_spacing / 2.0
    rods = np.empty((3, 2, 2, 3))
    for j, (_, sign) in enumerate(SIDES):
        start = elbows + sign * half * axis_y
        rods[:, j, 0] = start
        rods[:, j, 1] = start + g.forearm_length * u
    return RobotFigure(theta=th, passive=passive, shoulders=shoulders, elbows=elbows, rods=rods,
                       platform_joints=platform_joints, platform=platform, tool=tool)


def urdf_joint_values(figure: RobotFigure) -> dict[str, float]:
    """Value of every non-fixed joint of ``delta urdf`` for ``figure``'s pose (rad or m), as the URDF's
    docstring says to drive them: shoulders = joint angles, elbow flex / swing = passive angles (both
    rods of a parallelogram alike), platform_x/y/z = the platform centre."""
    out: dict[str, float] = {}
    for i, name in enumerate(JOINT_NAMES):
        out[name] = float(figure.theta[i])
        for side, _ in SIDES:
            out[f"elbow_{i + 1}_{side}_flex"] = float(figure.passive[i, 0])
            out[f"elbow_{i + 1}_{side}_swing"] = float(figure.passive[i, 1])
    for k, axis in enumerate("xyz"):
        out[f"platform_{axis}"] = float(figure.platform[k])
    return out


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of the URDF: parent and child link, type, origin (xyz, rpy) and axis."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]


def _triple(text: str | None, default: tuple[float, float, float]) -> tuple[float, float, float]:
    if not text:
        return default
    x, y, z = (float(v) for v in text.split())
    return (x, y, z)


@lru_cache(maxsize=16)
def urdf_joints(robot: Robot) -> tuple[UrdfJoint, ...]:
    """The joints of ``robot_urdf(robot)`` (the text ``delta urdf`` prints), in file order."""
    root = ET.fromstring(robot_urdf(robot))
    out = []
    for j in root.iter("joint"):
        origin = j.find("origin")
        axis = j.find("axis")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise InputError(f"URDF joint {j.get('name')!r} has no parent or child link")
        out.append(UrdfJoint(
            name=str(j.get("name")), kind=str(j.get("type")), parent=str(parent.get("link")),
            child=str(child.get("link")),
            xyz=_triple(None if origin is None else origin.get("xyz"), (0.0, 0.0, 0.0)),
            rpy=_triple(None if origin is None else origin.get("rpy"), (0.0, 0.0, 0.0)),
            axis=_triple(None if axis is None else axis.get("xyz"), (1.0, 0.0, 0.0))))
    return tuple(out)


def quat_from_rpy(r: float, p: float, y: float) -> FloatArray:
    """Quaternion ``(x, y, z, w)`` of the URDF's fixed-axis roll-pitch-yaw ``Rz(y) Ry(p) Rx(r)``."""
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product ``a b`` of quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def quat_z_to(direction: FloatArray) -> FloatArray:
    """Quaternion ``(x, y, z, w)`` turning the z axis onto ``direction`` (any length > 0); ``(N, 3)``
    directions give ``(N, 4)`` quaternions (a zero direction gives the identity)."""
    d = np.asarray(direction, dtype=np.float64)
    dd = np.atleast_2d(d)
    length = np.sqrt(np.einsum("ij,ij->i", dd, dd))
    u = dd / np.where(length > 0, length, 1.0)[:, None]
    q = np.stack((-u[:, 1], u[:, 0], np.zeros(len(dd)), 1.0 + u[:, 2]), axis=1)
    n = np.sqrt(np.einsum("ij,ij->i", q, q))
    down = n < 1e-12  # pointing straight down: half a turn about x
    q = np.where(down[:, None], np.array([1.0, 0.0, 0.0, 0.0]), q / np.where(down, 1.0, n)[:, None])
    q[length == 0] = (0.0, 0.0, 0.0, 1.0)
    out: FloatArray = q if d.ndim == 2 else q[0]
    return out


@lru_cache(maxsize=16)
def _joint_table(robot: Robot) -> tuple[tuple[UrdfJoint, tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...]:
    """Per URDF joint: the joint, its origin translation and rotation (x, y, z, w) and its unit axis."""
    out = []
    for j in urdf_joints(robot):
        n = math.sqrt(sum(c * c for c in j.axis)) or 1.0
        out.append((j, j.xyz, tuple(float(c) for c in quat_from_rpy(*j.rpy)), tuple(c / n for c in j.axis)))
    return tuple(out)


def joint_transforms(robot: Robot, values: dict[str, float]
                     ) -> list[tuple[str, str, tuple[float, ...], tuple[float, ...]]]:
    """Every URDF joint's transform as ``(parent, child, translation (x, y, z), rotation (x, y, z, w))``:
    its origin, then its motion by ``values[name]`` (revolute: about the axis, prismatic: along it;
    a missing value counts as 0). Plain floats: this runs for every frame of the live view."""
    out = []
    for j, t, q, axis in _joint_table(robot):
        v = values.get(j.name, 0.0)
        if v != 0.0 and j.kind in ("revolute", "continuous"):
            h = 0.5 * v
            sh = math.sin(h)
            q = _qmul(q, (sh * axis[0], sh * axis[1], sh * axis[2], math.cos(h)))
        elif v != 0.0 and j.kind == "prismatic":
            d = _qrot(q, (axis[0] * v, axis[1] * v, axis[2] * v))
            t = (t[0] + d[0], t[1] + d[1], t[2] + d[2])
        out.append((j.parent, j.child, t, q))
    return out


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _qrot(q: tuple[float, ...], v: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, z, w = q
    # v + 2 u x (u x v + w v), u = (x, y, z)
    cx, cy, cz = y * v[2] - z * v[1] + w * v[0], z * v[0] - x * v[2] + w * v[1], x * v[1] - y * v[0] + w * v[2]
    return (v[0] + 2.0 * (y * cz - z * cy), v[1] + 2.0 * (z * cx - x * cz), v[2] + 2.0 * (x * cy - y * cx))


@lru_cache(maxsize=8)
def workspace_outline(robot: Robot, levels: int = 7, azimuths: int = 72) -> tuple[FloatArray, ...]:
    """The workspace boundary (``docs/conventions.md``, "Workspace") as closed horizontal loops,
    one ``(azimuths, 3)`` array per height where the z axis is inside the workspace: along each
    azimuth the largest radius still inside, to 0.1 mm (bisection; the sections are taken as
    star-shaped about the z axis, which holds for the shipped robots' joint-limited workspaces)."""
    from delta_kinematics.workspace import bounding_box, workspace_mask

    if levels < 1 or azimuths < 3:
        raise InputError(f"workspace outline needs levels >= 1 and azimuths >= 3, got {levels}, {azimuths}")
    kin = kinematics_of(robot)
    lo, hi = bounding_box(kin)
    zs = np.linspace(lo[2], hi[2], levels + 2)[1:-1]
    zs = zs[workspace_mask(kin, np.stack((np.zeros_like(zs), np.zeros_like(zs), zs), axis=1))]
    if zs.size == 0:
        return ()
    psi = np.arange(azimuths) * 2.0 * math.pi / azimuths
    zz, pp = np.meshgrid(zs, psi, indexing="ij")
    r_in = np.zeros(zz.shape)
    r_out = np.full(zz.shape, float(np.max(np.abs(np.concatenate((lo[:2], hi[:2]))))) * 1.5)
    while float(np.max(r_out - r_in)) > 1e-4:
        r = 0.5 * (r_in + r_out)
        pts = np.stack((r * np.cos(pp), r * np.sin(pp), zz), axis=-1).reshape(-1, 3)
        inside = workspace_mask(kin, pts).reshape(zz.shape)
        r_in = np.where(inside, r, r_in)
        r_out = np.where(inside, r_out, r)
    loops = np.stack((r_in * np.cos(pp), r_in * np.sin(pp), zz), axis=-1)
    return tuple(loops[i] for i in range(zs.size))
