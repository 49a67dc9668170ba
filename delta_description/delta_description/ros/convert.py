"""Messages <-> numpy arrays, at the edge of every node. Times are integer nanoseconds."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, Transform, Twist, Vector3
from numpy.typing import ArrayLike, NDArray
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import (
    JointTrajectory,
    JointTrajectoryPoint,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
)

from delta_description.errors import InputError
from delta_description.robot import JOINT_NAMES
from delta_description.ros.interfaces import BASE_FRAME, EE_JOINT_NAME

FloatArray = NDArray[np.float64]
NS = 1_000_000_000


def time_msg(t_ns: int) -> Time:
    """builtin_interfaces/Time of a non-negative integer time in nanoseconds."""
    if t_ns < 0:
        raise InputError(f"time must be >= 0 ns, got {t_ns}")
    return Time(sec=t_ns // NS, nanosec=t_ns % NS)


def time_ns(msg: Time) -> int:
    return int(msg.sec) * NS + int(msg.nanosec)


def duration_msg(dt_ns: int) -> Duration:
    return Duration(sec=dt_ns // NS, nanosec=dt_ns % NS)


def duration_ns(msg: Duration) -> int:
    return int(msg.sec) * NS + int(msg.nanosec)


def _finite3(values: ArrayLike, what: str) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (3,):
        raise InputError(f"{what} must have 3 entries (shoulder_1..3), got {arr.shape[0] if arr.ndim else 0}")
    if not np.isfinite(arr).all():
        raise InputError(f"{what} must be finite, got {arr.tolist()!r}")
    return arr


def joint_state_msg(t_ns: int, position: ArrayLike | None = None, velocity: ArrayLike | None = None,
                    effort: ArrayLike | None = None) -> JointState:
    """sensor_msgs/JointState for the three shoulders; omitted fields stay empty."""
    msg = JointState()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = ""
    msg.name = list(JOINT_NAMES)
    if position is not None:
        msg.position = np.asarray(position, dtype=np.float64).tolist()
    if velocity is not None:
        msg.velocity = np.asarray(velocity, dtype=np.float64).tolist()
    if effort is not None:
        msg.effort = np.asarray(effort, dtype=np.float64).tolist()
    return msg


def joint_state_arrays(msg: JointState, *, need: str = "pve") -> tuple[int, FloatArray, FloatArray, FloatArray]:
    """``(t_ns, position, velocity, effort)`` of a JointState, in shoulder_1..3 order.

    Joints are matched by name (any order); ``need`` lists the fields that must be present
    ("p", "v", "e"); absent optional fields come back as NaN.

    Raises:
        InputError: missing or duplicate joint names, wrong field lengths, NaN/inf values.
    """
    names = list(msg.name)
    try:
        idx = [names.index(n) for n in JOINT_NAMES]
    except ValueError:
        raise InputError(f"JointState must name {list(JOINT_NAMES)}, got {names!r}") from None
    if len(set(names)) != len(names):
        raise InputError(f"JointState has duplicate joint names: {names!r}")
    out = []
    for key, field, unit in (("p", msg.position, "position"), ("v", msg.velocity, "velocity"),
                             ("e", msg.effort, "effort")):
        values = list(field)
        if not values:
            if key in need:
                raise InputError(f"JointState {unit} is empty but required")
            out.append(np.full(3, math.nan))
            continue
        if len(values) != len(names):
            raise InputError(f"JointState {unit} has {len(values)} entries for {len(names)} names")
        out.append(_finite3([values[i] for i in idx], f"JointState {unit}"))
    return time_ns(msg.header.stamp), out[0], out[1], out[2]


def point_msg(p: ArrayLike) -> Point:
    x, y, z = np.asarray(p, dtype=np.float64).tolist()
    return Point(x=x, y=y, z=z)


def point_array(msg: Point) -> FloatArray:
    """The point as a (3,) array; NaN/inf are *not* rejected here (callers decide and report)."""
    return np.array([msg.x, msg.y, msg.z], dtype=np.float64)


def point_stamped_msg(t_ns: int, p: ArrayLike, frame_id: str) -> PointStamped:
    msg = PointStamped()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = frame_id
    msg.point = point_msg(p)
    return msg


def cartesian_setpoint_msg(t_ns: int, dt_ns: int, position: ArrayLike, velocity: ArrayLike,
                           acceleration: ArrayLike) -> MultiDOFJointTrajectory:
    """Desired tool path at ``t_ns`` (row 0) and a preview every ``dt_ns`` (rows 1..), m, m/s, m/s^2.

    One ``MultiDOFJointTrajectory`` with a single "joint" (``end_effector``): ``points[j]`` is
    the sample at ``header.stamp + j dt``; translation, linear velocity and linear acceleration
    carry the data (rotation stays identity: the Delta's platform does not rotate).
    """
    p = np.atleast_2d(np.asarray(position, dtype=np.float64))
    v = np.atleast_2d(np.asarray(velocity, dtype=np.float64))
    a = np.atleast_2d(np.asarray(acceleration, dtype=np.float64))
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = BASE_FRAME
    msg.joint_names = [EE_JOINT_NAME]
    points = []
    for j in range(p.shape[0]):
        pt = MultiDOFJointTrajectoryPoint()
        tf = Transform()
        tf.translation = Vector3(x=float(p[j, 0]), y=float(p[j, 1]), z=float(p[j, 2]))
        tf.rotation.w = 1.0
        pt.transforms = [tf]
        tw_v, tw_a = Twist(), Twist()
        tw_v.linear = Vector3(x=float(v[j, 0]), y=float(v[j, 1]), z=float(v[j, 2]))
        tw_a.linear = Vector3(x=float(a[j, 0]), y=float(a[j, 1]), z=float(a[j, 2]))
        pt.velocities = [tw_v]
        pt.accelerations = [tw_a]
        pt.time_from_start = duration_msg(j * dt_ns)
        points.append(pt)
    msg.points = points
    return msg


def cartesian_setpoint_arrays(msg: MultiDOFJointTrajectory
                              ) -> tuple[int, NDArray[np.int64], FloatArray, FloatArray, FloatArray]:
    """``(t_ns, offsets_ns (N,), position, velocity, acceleration (N, 3))`` of a Cartesian set-point.

    Raises:
        InputError: no points, a point without exactly one transform/velocity/acceleration, or
            NaN/inf values (the message names the point).
    """
    if not msg.points:
        raise InputError("Cartesian set-point has no points")
    n = len(msg.points)
    p, v, a = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    offsets = np.empty(n, dtype=np.int64)
    for j, pt in enumerate(msg.points):
        if len(pt.transforms) != 1 or len(pt.velocities) != 1 or len(pt.accelerations) != 1:
            raise InputError(f"Cartesian set-point point {j} must have one transform, velocity and acceleration")
        tr, lv, la = pt.transforms[0].translation, pt.velocities[0].linear, pt.accelerations[0].linear
        p[j] = (tr.x, tr.y, tr.z)
        v[j] = (lv.x, lv.y, lv.z)
        a[j] = (la.x, la.y, la.z)
        offsets[j] = duration_ns(pt.time_from_start)
    for name, arr in (("position", p), ("velocity", v), ("acceleration", a)):
        if not np.isfinite(arr).all():
            j = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise InputError(f"Cartesian set-point {name} of point {j} is not finite: {arr[j].tolist()}")
    return time_ns(msg.header.stamp), offsets, p, v, a


def joint_setpoint_msg(t_ns: int, offsets_ns: ArrayLike, position: ArrayLike, velocity: ArrayLike,
                       acceleration: ArrayLike) -> JointTrajectory:
    """Joint set-points at ``t_ns + offsets_ns[j]`` (row 0 = now, rows 1.. = preview), rad, rad/s, rad/s^2."""
    q = np.atleast_2d(np.asarray(position, dtype=np.float64))
    qd = np.atleast_2d(np.asarray(velocity, dtype=np.float64))
    qdd = np.atleast_2d(np.asarray(acceleration, dtype=np.float64))
    off = np.atleast_1d(np.asarray(offsets_ns, dtype=np.int64))
    msg = JointTrajectory()
    msg.header.stamp = time_msg(t_ns)
    msg.joint_names = list(JOINT_NAMES)
    msg.points = [JointTrajectoryPoint(positions=q[j].tolist(), velocities=qd[j].tolist(),
                                       accelerations=qdd[j].tolist(), time_from_start=duration_msg(int(off[j])))
                  for j in range(q.shape[0])]
    return msg


def joint_setpoint_arrays(msg: JointTrajectory
                          ) -> tuple[int, NDArray[np.int64], FloatArray, FloatArray, FloatArray]:
    """``(t_ns, offsets_ns (N,), position, velocity, acceleration (N, 3))`` in shoulder_1..3 order.

    Raises:
        InputError: wrong joint names, no points, fields of the wrong length, NaN/inf.
    """
    names = list(msg.joint_names)
    if sorted(names) != sorted(JOINT_NAMES) or len(names) != 3:
        raise InputError(f"joint set-point must name {list(JOINT_NAMES)}, got {names!r}")
    idx = [names.index(n) for n in JOINT_NAMES]
    if not msg.points:
        raise InputError("joint set-point has no points")
    n = len(msg.points)
    out = [np.empty((n, 3)) for _ in range(3)]
    offsets = np.empty(n, dtype=np.int64)
    for j, pt in enumerate(msg.points):
        for arr, field, what in ((out[0], pt.positions, "positions"), (out[1], pt.velocities, "velocities"),
                                 (out[2], pt.accelerations, "accelerations")):
            if len(field) != 3:
                raise InputError(f"joint set-point point {j} {what} has {len(field)} entries, expected 3")
            arr[j] = [field[i] for i in idx]
        offsets[j] = duration_ns(pt.time_from_start)
    for name, arr in zip(("positions", "velocities", "accelerations"), out, strict=True):
        if not np.isfinite(arr).all():
            raise InputError(f"joint set-point {name} are not finite")
    return time_ns(msg.header.stamp), offsets, out[0], out[1], out[2]


def diagnostic_array(stamp: Time, name: str, hardware_id: str, level: int, message: str,
                     values: Iterable[tuple[str, object]] = ()) -> DiagnosticArray:
    """A ``/diagnostics`` message with one status; ``values`` become string key/values."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg
