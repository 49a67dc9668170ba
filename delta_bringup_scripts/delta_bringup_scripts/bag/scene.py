"""The robot in 3-D, written into a recorded bag (``delta bag scene``, ``delta analyze --scene``).

The recorder stays what it is (raw bytes of every topic, nothing computed: lossless at 40,000
msg/s, ``docs/benchmarks.md``); the scene is drawn afterwards from what the bag recorded, the way
the live view draws it (:mod:`delta_bringup_scripts.view`: the same figure, colours and sizes), and
the bag is rewritten with two more topics (:func:`~delta_bringup_scripts.bag.reindex.rewrite`, so a
cut-off bag is reindexed on the way):

* ``/delta/robot_markers`` (``visualization_msgs/msg/MarkerArray``, :data:`ROBOT_MARKERS`): the
  robot -- base, upper arms, parallelogram rods, platform, tool, the current goal -- ``rate_hz``
  times per second of log time (the first joint state at or after each point of that grid), each
  frame at the log time of the joint state it draws (so it plays in step with the other topics),
  stamped with that joint state's stamp;
* ``/delta/robot_trails`` (same type, :data:`ROBOT_TRAILS`): the desired (set-point) and measured
  tool paths of the last ``trail_s`` of robot time as two line strips, at ``trail_rate_hz``
  (a few hundred points each: on a topic of their own so the robot frames stay small).

Why MarkerArray and not the live view's ``foxglove.SceneUpdate``: a bag is a ROS 2 bag, and every
tool must still open it. The SDK's scene schemas are protobuf, and ``rosbags`` cannot open a bag
with a protobuf channel (it only knows ``ros2msg``/``ros2idl`` definitions); the ROS 2 flavour,
``foxglove_msgs``, is installed by no package here. ``visualization_msgs/MarkerArray`` is a standard
ROS 2 type: Foxglove's 3-D panel draws it, RViz draws it when the bag is played back, ``rosbags`` and
every ROS 2 reader decode it -- and it is the RViz topic the live view publishes too.

Inputs, decoded with the delta reader: ``/delta/joint_states`` (measured angles),
``/delta/cartesian_setpoint`` (the desired path), ``/delta/motion_status`` (the goal of an accepted
target), through the live view's :class:`~delta_bringup_scripts.view.state.ViewState`. Messages are
built as ``rclpy`` message objects (:func:`~delta_bringup_scripts.view.markers.robot_markers`) and
serialized by rclpy: this module needs the ROS 2 message packages, unlike the rest of ``bag/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from delta_bringup_scripts.bag.reader import Bag, BagMessage, read_bag
from delta_bringup_scripts.bag.reindex import ExtraTopic, ReindexResult, rewrite
from delta_bringup_scripts.bag.writer import qos_profile_dict
from delta_description.errors import DeltaError, InputError
from delta_description.ros import interfaces as ifc

ROBOT_MARKERS = "/delta/robot_markers"
ROBOT_TRAILS = "/delta/robot_trails"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
JOINT_STATES, CARTESIAN_SETPOINT, MOTION_STATUS = ifc.JOINT_STATES, ifc.CARTESIAN_SETPOINT, ifc.MOTION_STATUS
#: Marker namespace of the trails (the robot's is ``delta``, :mod:`~delta_bringup_scripts.view.markers`).
TRAIL_NAMESPACE = "delta_trails"
#: Marker ids of the trails.
DESIRED_ID, MEASURED_ID = 0, 1
NS = 1_000_000_000


@dataclass(frozen=True)
class SceneSettings:
    """How the scene is drawn into a bag.

    Attributes:
        rate_hz: robot frames per second of log time (at most one per joint state), 1..200.
        trail_rate_hz: trail updates per second of log time, 0.5..rate_hz.
        trail_s: robot time the trails cover, s (0, 600].
        trail_points: most points per trail line (evenly thinned beyond), 2..5000.
    """

    rate_hz: float = 30.0
    trail_rate_hz: float = 5.0
    trail_s: float = 10.0
    trail_points: int = 300

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 200.0:
            raise InputError(f"scene rate must be within [1, 200] Hz, got {self.rate_hz!r}")
        if not 0.5 <= self.trail_rate_hz <= self.rate_hz:
            raise InputError(f"trail rate must be within [0.5, {self.rate_hz}] Hz (the scene rate), "
                             f"got {self.trail_rate_hz!r}")
        if not 0.0 < self.trail_s <= 600.0:
            raise InputError(f"trail length must be within (0, 600] s, got {self.trail_s!r}")
        if not 2 <= self.trail_points <= 5000:
            raise InputError(f"trail points must be within [2, 5000], got {self.trail_points!r}")


@dataclass
class SceneResult:
    """What :func:`add_scene` wrote: frames per topic, from how many joint states, and the rewrite."""

    robot: str
    frames: int
    trail_frames: int
    joint_states: int
    rewrite: ReindexResult | None
    already: int = 0

    def summary(self) -> str:
        if self.rewrite is None:
            return f"the bag already has {self.already} messages on {ROBOT_MARKERS}: left as it is"
        r = self.rewrite
        head = (f"drew {self.robot} from {self.joint_states} joint states: {self.frames} frames on {ROBOT_MARKERS}, "
                f"{self.trail_frames} on {ROBOT_TRAILS}")
        lines = [head]
        if not r.was_complete:
            lines.append(f"the bag was cut off: {r.summary().splitlines()[0]}")
        lines.append(f"wrote {r.mcap_path} and {r.bag / 'metadata.yaml'}")
        return "\n".join(lines)


def trail_markers(desired: Any, measured: Any, stamp_ns: int, frame_id: str = "base_link") -> Any:
    """A MarkerArray of the two tool paths (``(N, 3)`` m, or ``None``: that line is deleted)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point, Vector3
    from std_msgs.msg import ColorRGBA, Header
    from visualization_msgs.msg import Marker, MarkerArray

    from delta_bringup_scripts.view import scene as sc

    header = Header(stamp=Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS), frame_id=frame_id)
    out = []
    for mid, path, rgba in ((DESIRED_ID, desired, sc.DESIRED_RGBA), (MEASURED_ID, measured, sc.MEASURED_RGBA)):
        if path is None:
            out.append(Marker(header=header, ns=TRAIL_NAMESPACE, id=mid, action=Marker.DELETE))
            continue
        m = Marker(header=header, ns=TRAIL_NAMESPACE, id=mid, type=Marker.LINE_STRIP, action=Marker.ADD,
                   scale=Vector3(x=sc.TRAIL_WIDTH, y=0.0, z=0.0),
                   color=ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]), frame_locked=False)
        m.pose.orientation.w = 1.0
        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in path]
        out.append(m)
    return MarkerArray(markers=out)


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * NS + int(header.stamp.nanosec)


def _next(due: int, now: int, period: int) -> int:
    """The next due time on a grid of ``period`` (ns) from the first frame at ``now``; after a gap in
    the recording the grid starts again at ``now``."""
    nxt = (now if due < 0 else due) + period
    return nxt if nxt > now else now + period


def _desired(bag: Bag, msg: BagMessage) -> tuple[list[int], Any]:
    """Times (stamp + time from start, ns) and tool positions (m, ``(N, 3)``) of a Cartesian set-point
    message's samples: from its CDR bytes (:func:`~delta_description.ros.cdr.decode_cartesian_setpoint`)
    when it is a full set-point as the trajectory node sends, else decoded, the first transform of each
    point (a point without one is skipped: a bag may hold positions only)."""
    import numpy as np

    from delta_description.ros.cdr import decode_cartesian_setpoint

    try:
        t0, offsets, where, _, _ = decode_cartesian_setpoint(msg.data)
        return [int(t0 + o) for o in offsets], where
    except DeltaError:
        pass
    m = bag.decode(msg)
    t0 = _stamp(m.header)
    times, points = [], []
    for p in m.points:
        if p.transforms:
            tr = p.transforms[0].translation
            times.append(t0 + int(p.time_from_start.sec) * NS + int(p.time_from_start.nanosec))
            points.append((float(tr.x), float(tr.y), float(tr.z)))
    return times, np.array(points).reshape(-1, 3)


def scene_topics(bag: Bag, robot: Any, settings: SceneSettings = SceneSettings()) -> tuple[list[ExtraTopic], int]:
    """The scene topics for ``bag`` (read with at least the input topics) and how many joint states
    they were drawn from."""
    from rclpy.serialization import serialize_message

    from delta_bringup_scripts.view.figure import robot_figure
    from delta_bringup_scripts.view.markers import robot_markers
    from delta_bringup_scripts.view.state import ViewState, thin
    from delta_description.ros.cdr import decode_joint_state

    state = ViewState(robot, settings.trail_s)
    frame_ns, trail_ns = round(NS / settings.rate_hz), round(NS / settings.trail_rate_hz)
    next_frame = next_trail = -1
    frames: list[tuple[int, bytes, int]] = []
    trails: list[tuple[int, bytes, int]] = []
    used = 0
    msgs: list[BagMessage] = sorted((m for m in bag.messages
                                     if m.topic in (JOINT_STATES, CARTESIAN_SETPOINT, MOTION_STATUS)),
                                    key=lambda m: m.log_time_ns)
    for msg in msgs:
        t = msg.log_time_ns
        if msg.topic == JOINT_STATES:
            used += 1
            if t < next_frame:  # only the joint states drawn are decoded
                continue
        try:
            if msg.topic == CARTESIAN_SETPOINT:
                state.desired(*_desired(bag, msg))
                continue
            if msg.topic == MOTION_STATUS:
                state.status(str(bag.decode(msg).data))
                continue
            stamp, theta, _, _ = decode_joint_state(msg.data, need="p")  # from the CDR bytes (or rclpy's)
            state.measured(theta, stamp)
            if state.theta is None:
                continue
            fig = robot_figure(robot, state.theta)
        except DeltaError:  # a message the view cannot draw (bad names, no forward solution): skipped
            continue
        next_frame = _next(next_frame, t, frame_ns)
        frames.append((t, bytes(serialize_message(robot_markers(robot, fig, stamp, state.goal))), t))
        if t >= next_trail:
            next_trail = _next(next_trail, t, trail_ns)
            desired, measured = state.trails()
            trails.append((t, bytes(serialize_message(trail_markers(thin(desired, settings.trail_points),
                                                                    thin(measured, settings.trail_points),
                                                                    stamp))), t))
    qos = [qos_profile_dict(history="unknown", depth=0)]
    return [ExtraTopic(ROBOT_MARKERS, MARKER_ARRAY, frames, qos),
            ExtraTopic(ROBOT_TRAILS, MARKER_ARRAY, trails, qos)], used


def robot_of(bag: Bag, robot: str | None = None) -> str:
    """The robot of the run: ``robot``, else the suite parameters stored in the bag, else the default."""
    from delta_bringup_scripts.bag.analyze import run_config

    cfg = run_config(bag)
    return robot or cfg.get("plant_node", {}).get("robot") or cfg.get("trajectory_node", {}).get("robot") \
        or "thesis_delta"


def add_scene(path: Path | str, out: Path | str | None = None, *, robot: str | None = None,
              settings: SceneSettings = SceneSettings()) -> SceneResult:
    """Draw the robot into the bag at ``path`` (in place, or as the new bag folder ``out``).

    A bag that already has :data:`ROBOT_MARKERS` (recorded from a live view) is left as it is.

    Raises:
        InputError: no bag, or no joint state to draw in it (and what :func:`~.reindex.rewrite` raises).
    """
    from delta_description import load_robot

    bag = read_bag(path, [JOINT_STATES, CARTESIAN_SETPOINT, MOTION_STATUS, ROBOT_MARKERS])
    name = robot_of(bag, robot)
    have = bag.info.topics.get(ROBOT_MARKERS)
    if have is not None and have.count > 0:
        return SceneResult(name, 0, 0, 0, None, have.count)
    extras, used = scene_topics(bag, load_robot(name), settings)
    if not extras[0].messages:
        raise InputError(f"{bag.info.path} has no joint state on {JOINT_STATES} the robot can be drawn at "
                         f"({bag.info.topics[JOINT_STATES].count if JOINT_STATES in bag.info.topics else 0} "
                         "recorded): no scene to add")
    res = rewrite(path, out, extras)
    return SceneResult(name, len(extras[0].messages), len(extras[1].messages), used, res)


def scene_after_recording(bag_dir: Path, label: str) -> SceneResult | None:
    """``delta sim --record`` / ``delta hw --record`` once the recorder has stopped: draw the scene into
    the bag (a recorder that was killed leaves a cut file: it is reindexed on the way). A failure is
    printed and the bag stays as it was recorded (the rewrite replaces it only when complete)."""
    if not any(bag_dir.glob("*.mcap")):
        return None
    print(f"{label}: drawing the 3-D scene into {bag_dir} ...", flush=True)
    try:
        res = add_scene(bag_dir)
    except DeltaError as exc:
        print(f"{label}: no scene added to {bag_dir}: {exc}", flush=True)
        return None
    for line in res.summary().splitlines():
        print(f"{label}: {line}", flush=True)
    return res
