"""``delta view BAG``: a bag served to Foxglove over WebSocket with its timing.

Every channel of the MCAP file goes out with its own schema and encoding (the suite's ROS 2 topics
as ``ros2msg`` / ``cdr``, a recorded scene as it was written), each message at its log time, paced
against the wall clock at ``rate`` x real time. The server advertises the bag's time range, so
Foxglove shows its playback bar: play, pause, speed and seek act on the server
(:class:`Playback`, the SDK's playback-control requests). A bag that carries the robot -- a
``foxglove.SceneUpdate`` channel :data:`~.scene.SCENE_TOPIC`, or the MarkerArray
``/delta/robot_markers`` that ``delta sim --record`` / ``delta bag scene`` write
(:mod:`delta_bringup_scripts.bag.scene`) -- is served as it is, its scene being the recorded one
(drawing one more would show the robot twice: the shipped layout shows both kinds). A bag with
neither gets a scene drawn from its joint states, at 30 Hz of bag time (the live view's
:class:`~.state.ViewState` and :mod:`.scene`); after a seek the trails start afresh.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from foxglove.websocket import ServerListener

from delta_bringup_scripts.view.node import ViewSettings
from delta_description.errors import InputError


@dataclass
class Playback:
    """Bag time as a function of wall time (ns), ROS-free: ``bag = anchor_bag + speed (wall - anchor_wall)``
    while playing, frozen while paused; ``seek`` moves it (and is noted until :meth:`take_seek`)."""

    start_ns: int
    end_ns: int
    speed: float = 1.0
    playing: bool = True
    anchor_bag: int = 0
    anchor_wall: int = 0
    sought: bool = False

    def __post_init__(self) -> None:
        if self.end_ns < self.start_ns:
            raise InputError(f"bag time range is empty: {self.start_ns} .. {self.end_ns} ns")
        if not 0.01 <= self.speed <= 100.0:
            raise InputError(f"playback speed must be in [0.01, 100] x real time, got {self.speed!r}")
        self.anchor_bag = self.start_ns

    def now(self, wall_ns: int) -> int:
        if not self.playing:
            return self.anchor_bag
        return min(self.end_ns, self.anchor_bag + round((wall_ns - self.anchor_wall) * self.speed))

    def play(self, wall_ns: int) -> None:
        if not self.playing:
            self.anchor_wall, self.playing = wall_ns, True

    def pause(self, wall_ns: int) -> None:
        if self.playing:
            self.anchor_bag, self.playing = self.now(wall_ns), False

    def set_speed(self, speed: float, wall_ns: int) -> None:
        if not 0.01 <= speed <= 100.0:
            return
        self.anchor_bag, self.anchor_wall, self.speed = self.now(wall_ns), wall_ns, speed

    def seek(self, bag_ns: int, wall_ns: int) -> None:
        self.anchor_bag = min(max(bag_ns, self.start_ns), self.end_ns)
        self.anchor_wall, self.sought = wall_ns, True

    def take_seek(self) -> bool:
        s, self.sought = self.sought, False
        return s

    def ended(self, wall_ns: int) -> bool:
        return self.now(wall_ns) >= self.end_ns


def draws_scene(topics: Iterable[str]) -> bool:
    """Whether ``delta view BAG`` draws a scene for a bag of these topics: only when it carries no robot
    of its own (no :data:`~.scene.SCENE_TOPIC`, no ``/delta/robot_markers``)."""
    from delta_bringup_scripts.bag.scene import ROBOT_MARKERS
    from delta_bringup_scripts.view.scene import SCENE_TOPIC

    return not {SCENE_TOPIC, ROBOT_MARKERS} & set(topics)


def mcap_file(bag: Path) -> Path:
    """The MCAP file of a bag folder (its first ``*.mcap``) or the file itself."""
    if bag.is_file():
        return bag
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise InputError(f"no .mcap file in {bag}")
    return files[0]


class _PlaybackListener(ServerListener):
    """Applies Foxglove's playback-control requests to the :class:`Playback` (SDK thread, under a lock)."""

    def __init__(self, playback: Playback, lock: threading.Lock) -> None:
        self.playback, self.lock = playback, lock

    def on_playback_control_request(self, req: Any) -> Any:
        from foxglove.websocket import PlaybackCommand

        wall = time.monotonic_ns()
        with self.lock:
            pb = self.playback
            if req.seek_time is not None:
                pb.seek(int(req.seek_time), wall)
            pb.set_speed(float(req.playback_speed), wall)
            if req.playback_command == PlaybackCommand.Play:
                if pb.ended(wall):
                    pb.seek(pb.start_ns, wall)
                pb.play(wall)
            else:
                pb.pause(wall)
            return _state(pb, wall, req.seek_time is not None, req.request_id)


def _state(pb: Playback, wall: int, did_seek: bool, request_id: str | None) -> Any:
    from foxglove.websocket import PlaybackState, PlaybackStatus

    status = (PlaybackStatus.Ended if pb.ended(wall) else PlaybackStatus.Playing if pb.playing
              else PlaybackStatus.Paused)
    return PlaybackState(status=status, current_time=pb.now(wall), playback_speed=pb.speed, did_seek=did_seek,
                         request_id=request_id)


def serve_bag(bag: Path, settings: ViewSettings, rate: float = 1.0, loop: bool = False,
              stop: Any = None, label: str = "delta view") -> int:
    """Serve ``bag`` until SIGINT / SIGTERM (or ``stop()``); see the module docstring."""
    import signal

    import foxglove
    from foxglove import Capability, Channel, Context, Schema
    from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
    from mcap.reader import make_reader

    from delta_bringup_scripts.view import scene as sc
    from delta_bringup_scripts.view.state import ViewState
    from delta_description import load_robot

    path = mcap_file(bag)
    robot = load_robot(settings.robot)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    stats = None if summary is None else summary.statistics
    if summary is None or stats is None or stats.message_count == 0:
        raise InputError(f"{path} has no summary statistics (a bag whose recorder was killed: run delta bag "
                         "reindex on it first) or no messages")
    playback = Playback(int(stats.message_start_time), int(stats.message_end_time), speed=rate)
    lock = threading.Lock()
    ctx = Context()
    server = foxglove.start_server(name=f"delta view: {path.name}", host=settings.host, port=settings.port,
                                   capabilities=[Capability.Time], server_listener=_PlaybackListener(playback, lock),
                                   context=ctx, message_backlog_size=settings.backlog,
                                   playback_time_range=(playback.start_ns, playback.end_ns))
    channels: dict[int, Any] = {}
    drawn = None
    if draws_scene(c.topic for c in summary.channels.values()):
        drawn = (SceneUpdateChannel(sc.SCENE_TOPIC, context=ctx), SceneUpdateChannel(sc.TRAILS_TOPIC, context=ctx),
                 FrameTransformsChannel(sc.TRANSFORMS_TOPIC, context=ctx))
    halt = threading.Event()
    saved: dict[int, Any] = {}
    if stop is None and threading.current_thread() is threading.main_thread():
        saved = {s: signal.signal(s, lambda *_: halt.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    should_stop = stop if stop is not None else halt.is_set
    print(f"{label}: serving {path} on ws://{settings.host}:{server.port} "
          f"({stats.message_count} messages, {(playback.end_ns - playback.start_ns) * 1e-9:.2f} s; "
          f"{'the bag' + chr(39) + 's own scene' if drawn is None else 'scene drawn from its joint states'})",
          flush=True)
    sent = 0
    f = path.open("rb")
    try:
        wall = time.monotonic_ns()
        with lock:
            playback.anchor_wall = wall
        while not should_stop():
            state = ViewState(robot, settings.trail_s)
            with lock:
                start = playback.now(time.monotonic_ns())
                playback.take_seek()
            f.seek(0)  # a new reader after a seek or a loop reads the file from its magic on
            it = make_reader(f).iter_messages(start_time=start, log_time_order=True)
            next_frame = start
            frame_ns = round(1e9 / settings.scene_rate_hz)
            sought = False
            for schema, channel, message in it:
                while True:
                    wall = time.monotonic_ns()
                    with lock:
                        now = playback.now(wall)
                        sought = playback.take_seek()
                    if sought or should_stop() or message.log_time <= now:
                        break
                    time.sleep(min(0.02, (message.log_time - now) * 1e-9 / max(playback.speed, 0.01)))
                    server.broadcast_time(now)
                if sought or should_stop():
                    break
                ch = channels.get(channel.id)
                if ch is None:
                    sch = None if schema is None else Schema(name=schema.name, encoding=schema.encoding,
                                                             data=schema.data)
                    ch = channels[channel.id] = Channel(channel.topic, schema=sch,
                                                        message_encoding=channel.message_encoding, context=ctx)
                ch.log(message.data, log_time=message.log_time)
                sent += 1
                if drawn is not None:
                    _feed(state, channel.topic, message.data)
                    if message.log_time >= next_frame and state.theta is not None:
                        next_frame = message.log_time + frame_ns
                        _draw(robot, state, drawn, message.log_time, settings.workspace)
            else:  # the end of the bag
                if loop:
                    with lock:
                        playback.seek(playback.start_ns, time.monotonic_ns())
                    continue
                with lock:
                    playback.pause(time.monotonic_ns())
                    server.broadcast_playback_state(_state(playback, time.monotonic_ns(), False, None))
                while not should_stop():
                    with lock:
                        if playback.take_seek() or playback.playing:
                            break
                    time.sleep(0.05)
    finally:
        f.close()
        server.stop()
        for s, h in saved.items():
            signal.signal(s, h)
    print(f"{label}: stopped ({sent} messages sent)", flush=True)
    return 0


def _feed(state: Any, topic: str, data: bytes) -> None:
    """Joint states and set-points of the bag into the view state (from their CDR bytes:
    :mod:`delta_description.ros.cdr`, rclpy for the status line)."""
    from rclpy.serialization import deserialize_message

    from delta_description.errors import DeltaError
    from delta_description.ros import interfaces as ifc
    from delta_description.ros.cdr import decode_cartesian_setpoint, decode_joint_state

    try:
        if topic == ifc.JOINT_STATES:
            stamp, theta, _, _ = decode_joint_state(data, need="p")
            state.measured(theta, stamp)
        elif topic == ifc.CARTESIAN_SETPOINT:
            t0, offsets, p, _, _ = decode_cartesian_setpoint(data)
            state.desired([int(t0 + o) for o in offsets], p)
        elif topic == ifc.MOTION_STATUS:
            from std_msgs.msg import String

            state.status(deserialize_message(data, String).data)
    except DeltaError:
        return


def _draw(robot: Any, state: Any, channels: tuple[Any, Any, Any], log_ns: int, workspace: bool) -> None:
    from delta_bringup_scripts.view import scene as sc
    from delta_description.errors import DeltaError

    scene_ch, trails_ch, tf_ch = channels
    try:
        scene_ch.log(sc.scene_update(robot, state.theta, stamp_ns=log_ns, goal=state.goal, workspace=workspace),
                     log_time=log_ns)
        tf_ch.log(sc.frame_transforms(robot, state.theta, stamp_ns=log_ns), log_time=log_ns)
        desired, measured = state.trails()
        trails_ch.log(sc.trails_update(stamp_ns=log_ns, desired_trail=desired, measured_trail=measured),
                      log_time=log_ns)
    except DeltaError:
        return
