"""The live view: a Foxglove WebSocket server (``foxglove-sdk``) on the running suite.

Forwarding: every ``/delta/...`` topic and ``/diagnostics`` on the ROS graph (a re-scan every
second) is advertised as a channel with the topic's ROS 2 schema (encoding ``ros2msg``, the
``.msg`` definition with its dependencies, as rosbag2 stores it:
:func:`delta_bringup_scripts.bag.schema.message_type`) and message encoding ``cdr``. As
``foxglove_bridge`` does, the topic is subscribed on the ROS side only while at least one client
subscribes its channel (the server listener's ``on_subscribe`` / ``on_unsubscribe``, counted per
client), and its messages go out as the raw CDR bytes that came off the wire, logged at the receive
time; an unwatched topic costs the suite nothing. Subscriptions are raw (no Python message is
built). The view's own inputs (:data:`INPUTS`: joint states, Cartesian set-points, motion status)
stay subscribed for the scene and the status messages; they are forwarded only while watched too,
and a client that subscribes ``/delta/motion_status`` gets its latest line at once.

Scene: :data:`~.scene.SCENE_TOPIC` (``foxglove.SceneUpdate``: the robot from the newest measured
joint angles, forward kinematics and the passive angles, the current goal, optionally the
workspace boundary) and :data:`~.scene.TRANSFORMS_TOPIC` (``foxglove.FrameTransforms``, every URDF
joint) at ``scene_rate_hz`` (30), :data:`~.scene.TRAILS_TOPIC` (desired and measured tool paths)
at ``trail_rate_hz`` (5); ``/robot_description`` (``std_msgs/msg/String``, the URDF ``delta
urdf`` prints) every 2 s and when a client subscribes, also served as the asset
``package://delta_description/urdf/<robot>.urdf``. For RViz, the same robot as
``visualization_msgs/MarkerArray`` on ``/delta/robot_markers`` (a ROS topic, published only while
a ROS subscriber -- RViz, a recorder -- is matched; drawn from the frame's figure only then). The
view never advertises ``/delta/robot_markers`` or ``/delta/robot_trails`` (:data:`OWN_TOPICS`) to
its Foxglove clients: the shipped layout shows those topics for bags (``delta bag scene``), and on
the live view the robot comes once, from the scene. A scene channel nobody watches is not drawn.

Clients: publishing on ``/delta/target`` and ``/delta/motion`` (:mod:`.client_input`: the checks
of ``delta target``; a refused request is a server status message of level error and a line
``refused by delta view: ...`` on ``/delta/motion_status``); services ``/delta/view/home``,
``/delta/view/circle``, ``/delta/view/pick_place``, ``/delta/view/stop`` (``std_srvs/srv/Trigger``,
CDR) send that motion. The trajectory node's own rejections are also shown as status messages.

Cost and slow clients: one thread, one wait set of the raw subscriptions (no executor), messages
taken in batches, at most every ``poll_s`` (10 ms: one wake-up of the view per period instead of one
per message, the keep-last queues of ``DEPTH`` hold them meanwhile); only watched topics subscribed;
joint states and set-point chunks read from their CDR bytes by :mod:`delta_description.ros.cdr` (no
Python message built); the control streams are subscribed best effort (the suite's publishers never
wait for the view); a frame that falls behind is skipped, not made
up; each client has a backlog of ``backlog`` messages in the SDK, the oldest dropped when it is
full (``docs/benchmarks.md``, view).
"""

from __future__ import annotations

import argparse
import os
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove import Capability, Channel, Context, Schema, StatusLevel
from foxglove.messages import FrameTransforms, SceneUpdate
from foxglove.websocket import ServerListener
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from delta_bringup_scripts.bag.recorder_node import known_topics, message_class, request_for, selected
from delta_bringup_scripts.bag.scene import ROBOT_MARKERS, ROBOT_TRAILS
from delta_bringup_scripts.view import scene as sc
from delta_bringup_scripts.view.client_input import MOTIONS, client_request
from delta_bringup_scripts.view.figure import robot_figure
from delta_bringup_scripts.view.scene_wire import SceneWire, protobuf_channel
from delta_bringup_scripts.view.state import ViewState, thin
from delta_description import Robot, load_robot
from delta_description.errors import DeltaError, InputError
from delta_description.ros.cdr import decode_cartesian_setpoint, decode_joint_state

NODE_NAME = "delta_view"
#: Topics forwarded (glob patterns).
FORWARDED: tuple[str, ...] = ("/delta/*", "/diagnostics")
MARKERS_TOPIC = ROBOT_MARKERS
DESCRIPTION_TOPIC = "/robot_description"
#: The robot as markers (the view's RViz topic; the trails of a bag's scene, e.g. one played back by
#: ``delta replay``): never forwarded, the live view's clients get the robot from the scene alone.
OWN_TOPICS = frozenset({MARKERS_TOPIC, ROBOT_TRAILS})
#: What the view itself reads (subscribed while the view runs, forwarded only while watched).
INPUTS = frozenset({"/delta/joint_states", "/delta/cartesian_setpoint", "/delta/motion_status"})
#: Service name -> motion.
SERVICES: dict[str, str] = {f"/delta/view/{m.replace('-', '_')}": m for m in MOTIONS}
#: Keep-last depth of a forwarded subscription (messages; a slow view drops the oldest).
DEPTH = 200
#: At most this many messages taken from one subscription per wake-up.
BATCH = 500
#: Most points drawn per trail line (evenly thinned beyond, the newest kept: the set-points come at
#: the control rate, up to 2,000 points a line; each costs the view a protobuf point at 5 Hz).
TRAIL_POINTS = 500


@dataclass(frozen=True)
class ViewSettings:
    """The view's options (validated here: the node's and ``delta view``'s flags)."""

    robot: str = "thesis_delta"
    host: str = "127.0.0.1"
    port: int = 8765
    scene_rate_hz: float = 30.0
    trail_rate_hz: float = 5.0
    trail_s: float = 10.0
    workspace: bool = False
    backlog: int = 256
    markers: bool = True
    poll_s: float = 0.01
    #: lower the view's CPU priority by this much (``os.nice``): on a busy machine the robot's loop
    #: (plant, controller) goes first and the view takes what is left; 0 = leave it
    nice: int = 10

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise InputError(f"port must be in [0, 65535] (0 = any free port), got {self.port}")
        if not 1.0 <= self.scene_rate_hz <= 120.0:
            raise InputError(f"scene rate must be in [1, 120] Hz, got {self.scene_rate_hz!r}")
        if not 0.1 <= self.trail_rate_hz <= self.scene_rate_hz:
            raise InputError(f"trail rate must be in [0.1, scene rate {self.scene_rate_hz:g}] Hz, "
                             f"got {self.trail_rate_hz!r}")
        if not 0.1 <= self.trail_s <= 600.0:
            raise InputError(f"trail length must be in [0.1, 600] s, got {self.trail_s!r}")
        if not 8 <= self.backlog <= 100_000:
            raise InputError(f"backlog must be in [8, 100000] messages, got {self.backlog}")
        if not 0.0 <= self.poll_s <= 0.05:  # 50 ms of a 1 kHz topic, 50 messages: well within DEPTH
            raise InputError(f"poll period must be in [0, 50] ms, got {self.poll_s * 1e3:g} ms")
        if not 0 <= self.nice <= 19:
            raise InputError(f"nice must be in [0, 19] (a lower CPU priority), got {self.nice}")


def ros2msg_schema(type_name: str) -> Schema:
    """The Foxglove schema of a ROS 2 message type (ros2msg text, as rosbag2 stores it)."""
    from delta_bringup_scripts.bag.schema import message_type

    return Schema(name=type_name, encoding="ros2msg", data=message_type(type_name).definition.encode())


def _qos(kind: str) -> QoSProfile:
    """The view's subscription QoS for a suite topic of QoS ``kind`` (recorder_node.known_topics)."""
    if kind == "control":  # best effort: the publisher never waits for the view; a late sample is dropped
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if kind == "latched" else DurabilityPolicy.VOLATILE)


class _Forward:
    """One forwarded topic: its Foxglove channel (advertised when the topic is found), the clients
    subscribed to it, and its raw ROS subscription (only while watched, or always for :data:`INPUTS`)."""

    __slots__ = ("channel", "clients", "cls", "input", "last", "pointer", "qos", "sub", "take", "topic", "type_name")

    def __init__(self, topic: str, type_name: str, channel: Channel, qos: QoSProfile | None, is_input: bool) -> None:
        self.topic, self.type_name, self.channel, self.qos, self.input = topic, type_name, channel, qos, is_input
        self.cls = message_class(type_name)
        self.clients: set[int] = set()
        self.sub: Any = None
        self.take: Any = None
        self.pointer: Any = None
        self.last: bytes | None = None  # the newest message of a latched input (sent to a client that joins)


class _Listener(ServerListener):
    """Foxglove server callbacks (SDK threads): hand everything to the node's loop through a queue."""

    def __init__(self, inbox: queue.SimpleQueue[tuple[str, Any]]) -> None:
        self.inbox = inbox
        self.channels: dict[tuple[int, int], tuple[str, str]] = {}

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == DESCRIPTION_TOPIC:
            self.inbox.put(("describe", None))
        else:
            self.inbox.put(("watch", (client.id, channel.topic, True)))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:  # also when the client disconnects
        self.inbox.put(("watch", (client.id, channel.topic, False)))

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        self.channels[(client.id, channel.id)] = (channel.topic, channel.encoding)

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        self.channels.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        topic, encoding = self.channels.get((client.id, client_channel_id), ("?", "?"))
        self.inbox.put(("publish", (topic, encoding, bytes(data))))


class ViewNode(Node):
    """The live view (see the module docstring). Drive it with :meth:`spin_until`."""

    def __init__(self, settings: ViewSettings, **node_kwargs: Any) -> None:
        from rclpy.parameter import Parameter
        from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM
        from std_msgs.msg import String

        node_kwargs.setdefault("start_parameter_services", False)
        overrides = [Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM, value=False)]
        super().__init__(NODE_NAME, parameter_overrides=overrides, **node_kwargs)
        from delta_description.ros import interfaces as ifc

        self.settings = settings
        self.robot: Robot = load_robot(settings.robot)
        self.state = ViewState(self.robot, settings.trail_s)
        self.inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.listener = _Listener(self.inbox)
        self.context_fg = Context()
        self._entries: list[_Forward] = []  # the subscribed ones (the wait set's)
        self._by_topic: dict[str, _Forward] = {}  # every advertised one
        self._wait_set: Any = None
        self.frames = 0
        self.frames_skipped = 0
        self.forwarded = 0
        self._latest_state: bytes | None = None
        self._latest_state_recv = 0
        self._marker_readers = 0
        from delta_description.urdf import robot_urdf

        self.urdf = robot_urdf(self.robot)
        self.urdf_uri = f"package://delta_description/urdf/{self.robot.name}.urdf"
        services = [foxglove.Service(name, schema=_TRIGGER_SCHEMA, handler=self._service_handler(motion))
                    for name, motion in SERVICES.items()]
        self.server = foxglove.start_server(
            name=f"delta view ({self.robot.name})", host=settings.host, port=settings.port,
            capabilities=[Capability.ClientPublish, Capability.Services], supported_encodings=["cdr", "json"],
            server_listener=self.listener, services=services, asset_handler=self._asset,
            context=self.context_fg, message_backlog_size=settings.backlog)
        ctx = self.context_fg
        # the scene channels carry bytes from templates (:mod:`.scene_wire`), under the SDK's own schemas
        self.wire = SceneWire(self.robot, workspace=settings.workspace)
        self.scene_channel = protobuf_channel(sc.SCENE_TOPIC, SceneUpdate, ctx)
        self.trails_channel = protobuf_channel(sc.TRAILS_TOPIC, SceneUpdate, ctx)
        self.tf_channel = protobuf_channel(sc.TRANSFORMS_TOPIC, FrameTransforms, ctx)
        self.description_channel = Channel(DESCRIPTION_TOPIC, schema=ros2msg_schema("std_msgs/msg/String"),
                                           message_encoding="cdr", context=ctx)
        self._description_cdr = serialize_message(String(data=self.urdf))
        self.pub_target = self.create_publisher(message_class("geometry_msgs/msg/Point"), ifc.TARGET, ifc.GOAL_QOS)
        self.pub_motion = self.create_publisher(String, ifc.MOTION, ifc.GOAL_QOS)
        self.pub_status = self.create_publisher(String, ifc.MOTION_STATUS, ifc.LATCHED_QOS)
        self.pub_markers = None
        if settings.markers:
            markers = message_class("visualization_msgs/msg/MarkerArray")
            self.pub_markers = self.create_publisher(markers, MARKERS_TOPIC, 10)
        self._known = {topic: (type_name, _qos(kind)) for topic, (type_name, kind) in known_topics().items()
                       if selected(topic, FORWARDED)}
        for topic in sorted(INPUTS):
            self._advertise(topic, *self._known[topic])
        self.rescan()

    # ----- Foxglove side ----------------------------------------------------------------------------
    @property
    def port(self) -> int:
        return int(self.server.port)

    def _asset(self, uri: str) -> bytes | None:
        return self.urdf.encode() if uri == self.urdf_uri else None

    def _service_handler(self, motion: str) -> Any:
        def handle(request: Any) -> bytes:
            from std_srvs.srv import Trigger

            self.inbox.put(("motion", motion))
            return bytes(serialize_message(Trigger.Response(
                success=True,
                message=f"{motion} sent to the trajectory node; its verdict follows on /delta/motion_status")))
        return handle

    def _refuse(self, why: str) -> None:
        from std_msgs.msg import String

        text = f"refused by delta view: {why}"
        self.get_logger().warn(text)
        self.server.publish_status(text, StatusLevel.Error, id="delta-view-refused")
        self.pub_status.publish(String(data=text))

    def _handle_inbox(self) -> None:
        from geometry_msgs.msg import Point
        from std_msgs.msg import String

        while True:
            try:
                kind, item = self.inbox.get_nowait()
            except queue.Empty:
                return
            if kind == "describe":
                self.description_channel.log(self._description_cdr, log_time=time.time_ns())
            elif kind == "watch":
                self._watch(*item)
            elif kind == "motion":
                self.pub_motion.publish(String(data=item))
            elif kind == "publish":
                topic, encoding, data = item
                try:
                    req = client_request(self.state.kin, topic, encoding, data)
                except DeltaError as exc:
                    self._refuse(str(exc))
                    continue
                if req.goal is not None:
                    g = req.goal
                    self.pub_target.publish(Point(x=float(g[0]), y=float(g[1]), z=float(g[2])))
                else:
                    self.pub_motion.publish(String(data=req.motion))

    # ----- ROS side ---------------------------------------------------------------------------------
    def _advertise(self, topic: str, type_name: str, qos: QoSProfile | None) -> None:
        """A channel for ``topic`` (subscribed on the ROS side at once if the view reads it)."""
        channel = Channel(topic, schema=ros2msg_schema(type_name), message_encoding="cdr", context=self.context_fg)
        e = self._by_topic[topic] = _Forward(topic, type_name, channel, qos, topic in INPUTS)
        if e.input:
            self._subscribe(e)

    def _subscribe(self, e: _Forward) -> None:
        qos = e.qos
        if qos is None:  # a topic the suite does not declare: the QoS its publishers offer (rosbag2's rule)
            qos = request_for([p.qos_profile for p in self.get_publishers_info_by_topic(e.topic)], DEPTH)
        e.sub = self.create_subscription(e.cls, e.topic, lambda *_: None, qos, raw=True)
        e.take, e.pointer = e.sub.handle.take_message, e.sub.handle.pointer
        self._entries.append(e)
        self._wait_set = None

    def _unsubscribe(self, e: _Forward) -> None:
        self._entries.remove(e)
        self.destroy_subscription(e.sub)
        e.sub = e.take = e.pointer = None
        self._wait_set = None

    def _watch(self, client: int, topic: str, on: bool) -> None:
        """A client subscribed (``on``) or unsubscribed a channel: subscribe the ROS topic while watched."""
        e = self._by_topic.get(topic)
        if e is None:  # the scene's channels: drawn while they have sinks (draw)
            return
        if on:
            e.clients.add(client)
            if e.sub is None:
                self._subscribe(e)
            if e.last is not None:
                e.channel.log(e.last, log_time=time.time_ns())
        else:
            e.clients.discard(client)
            if not e.clients and not e.input and e.sub is not None:
                self._unsubscribe(e)

    @property
    def subscribed(self) -> list[str]:
        """The topics subscribed on the ROS side now."""
        return sorted(e.topic for e in self._entries)

    def rescan(self) -> None:
        """Advertise every forwarded topic of the graph not advertised yet (one type; the suite's topics
        with their declared QoS, others with the QoS their publishers offer when subscribed), and count the
        ROS readers of the markers (asked once a scan, not every frame: ~1 ms each on a busy machine)."""
        self._marker_readers = 0 if self.pub_markers is None else self.pub_markers.get_subscription_count()
        for topic, types in self.get_topic_names_and_types():
            if topic in self._by_topic or topic in OWN_TOPICS or not selected(topic, FORWARDED) or len(types) != 1:
                continue
            type_name, qos = self._known.get(topic, (types[0], None))
            if type_name != types[0]:
                continue
            try:
                self._advertise(topic, type_name, qos)
            except InputError as exc:
                self.get_logger().warn(f"not forwarding {topic}: {exc}", once=True)

    def _on_message(self, e: _Forward, data: bytes, recv_ns: int) -> None:
        from delta_description.ros import interfaces as ifc

        t = e.topic
        if t == ifc.JOINT_STATES:
            self._latest_state, self._latest_state_recv = data, recv_ns
        elif t == ifc.CARTESIAN_SETPOINT:
            try:
                t0, offsets, p, _, _ = decode_cartesian_setpoint(data)
            except DeltaError:
                return
            self.state.desired([int(t0 + o) for o in offsets], p)
        elif t == ifc.MOTION_STATUS:
            e.last = data
            text = deserialize_message(data, e.cls).data
            self.state.status(text)
            if text.startswith("rejected"):
                self.server.publish_status(text, StatusLevel.Warning, id="delta-trajectory-rejected")
            elif text.startswith("accepted"):
                self.server.remove_status(["delta-trajectory-rejected", "delta-view-refused"])

    def _take(self, e: _Forward) -> int:
        n = 0
        for _ in range(BATCH):
            got = e.take(e.cls, True)
            if got is None:
                break
            data, info = got
            recv = info["received_timestamp"] or time.time_ns()
            if e.clients:
                e.channel.log(data, log_time=recv)
                n += 1
            if e.input:
                self._on_message(e, data, recv)
        self.forwarded += n
        return n

    def _wait(self, timeout_s: float) -> None:
        if not self._entries:
            time.sleep(timeout_s)
            return
        ws = self._wait_set
        if ws is None:
            ws = self._wait_set = _rclpy.WaitSet(len(self._entries), 0, 0, 0, 0, 0, self.context.handle)
        ws.clear_entities()
        for e in self._entries:
            ws.add_subscription(e.sub.handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
        ready = ws.get_ready_entities("subscription")
        if ready:
            for e in self._entries:
                if e.pointer in ready:
                    self._take(e)

    # ----- the scene --------------------------------------------------------------------------------
    def draw(self, now_ns: int, trails: bool) -> bool:
        """Draw the newest joint state (scene, transforms, markers; the trails if ``trails``), each only
        if someone watches it. Returns whether a frame was drawn."""
        if self._latest_state is None:
            return False
        try:
            stamp, theta, _, _ = decode_joint_state(self._latest_state, need="p")
        except DeltaError:
            return False
        self.state.measured(theta, stamp)
        if self.state.theta is None:
            return False
        th, goal = self.state.theta, self.state.goal
        scene, tf = self.scene_channel.has_sinks(), self.tf_channel.has_sinks()
        trails = trails and self.trails_channel.has_sinks()
        markers = self._marker_readers > 0
        if not (scene or tf or trails or markers):
            return False
        try:
            if scene:
                self.scene_channel.log(self.wire.scene(th, now_ns, goal), log_time=now_ns)
            if tf:
                self.tf_channel.log(self.wire.transforms(th, now_ns), log_time=now_ns)
            if trails:
                desired, measured = (thin(a, TRAIL_POINTS) for a in self.state.trails())
                self.trails_channel.log(self.wire.trails(now_ns, desired, measured), log_time=now_ns)
            if markers and self.pub_markers is not None:
                from delta_bringup_scripts.view.markers import robot_markers

                self.pub_markers.publish(robot_markers(self.robot, robot_figure(self.robot, th), stamp, goal))
        except DeltaError as exc:
            self.get_logger().warn(f"cannot draw joint angles {th.tolist()}: {exc}", throttle_duration_sec=5.0)
            return False
        self.frames += 1
        return True

    def spin_until(self, stop: Any) -> None:
        """Forward, draw and serve until ``stop()`` is true."""
        period = 1.0 / self.settings.scene_rate_hz
        trail_every = max(1, round(self.settings.scene_rate_hz / self.settings.trail_rate_hz))
        now = time.monotonic()
        next_frame, next_rescan, next_describe = now, now + 1.0, now
        k = 0
        while not stop():
            woke = time.monotonic()
            self._wait(min(0.05, max(0.0, next_frame - woke)))
            self._handle_inbox()
            now = time.monotonic()
            if now >= next_frame:
                self.draw(time.time_ns(), trails=k % trail_every == 0)
                k += 1
                next_frame += period
                if now - next_frame > period:  # fell behind: skip the missed frames, do not make them up
                    missed = int((now - next_frame) / period)
                    self.frames_skipped += missed
                    next_frame += missed * period
            if now >= next_describe:
                next_describe = now + 2.0
                self.description_channel.log(self._description_cdr, log_time=time.time_ns())
            if now >= next_rescan:
                next_rescan = now + 1.0
                self.rescan()
            # the rest of the poll period off the CPU (not past the next frame): messages wait in the queues
            rest = min(self.settings.poll_s - (time.monotonic() - woke), next_frame - time.monotonic())
            if rest > 0:
                time.sleep(rest)

    def close(self) -> None:
        self.server.stop()
        self.destroy_node()


_TRIGGER_SCHEMA = foxglove.ServiceSchema(
    "std_srvs/srv/Trigger",
    request=foxglove.MessageSchema(encoding="cdr", schema=Schema(name="std_srvs/srv/Trigger_Request",
                                                                 encoding="ros2msg", data=b"")),
    response=foxglove.MessageSchema(encoding="cdr", schema=Schema(name="std_srvs/srv/Trigger_Response",
                                                                  encoding="ros2msg",
                                                                  data=b"bool success\nstring message\n")))


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the live view (``delta view``, ``python -m delta_bringup_scripts.view.node``)."""
    d = ViewSettings()
    parser.add_argument("--host", default=d.host, help=f"address to serve on (default {d.host}: this machine only)")
    parser.add_argument("--port", type=int, default=d.port, help=f"WebSocket port (default {d.port}; 0 = any free)")
    parser.add_argument("--scene-rate", type=float, default=d.scene_rate_hz, metavar="HZ",
                        help=f"robot scene and transforms per second (default {d.scene_rate_hz:g})")
    parser.add_argument("--trail", type=float, default=d.trail_s, metavar="S",
                        help=f"robot time the tool-path trails cover, s (default {d.trail_s:g})")
    parser.add_argument("--workspace", action="store_true", help="draw the workspace boundary")
    parser.add_argument("--backlog", type=int, default=d.backlog, metavar="N",
                        help=f"messages queued per client before the oldest is dropped (default {d.backlog})")
    parser.add_argument("--no-markers", action="store_true", help=f"do not offer {MARKERS_TOPIC} (RViz)")
    parser.add_argument("--poll-ms", type=float, default=d.poll_s * 1e3, metavar="MS",
                        help=f"take messages at most every MS ms, in batches (default {d.poll_s * 1e3:g}; 0 = "
                             "at every message)")
    parser.add_argument("--nice", type=int, default=d.nice, metavar="N",
                        help=f"lower the view's CPU priority by N (default {d.nice}: the robot's loop goes first on a "
                             "busy machine; 0 = leave it)")


def settings_from(args: argparse.Namespace) -> ViewSettings:
    return ViewSettings(robot=args.robot or "thesis_delta", host=args.host, port=args.port,
                        scene_rate_hz=args.scene_rate, trail_rate_hz=min(5.0, args.scene_rate), trail_s=args.trail,
                        workspace=args.workspace, backlog=args.backlog, markers=not args.no_markers,
                        poll_s=args.poll_ms * 1e-3, nice=args.nice)


def serve_live(settings: ViewSettings, label: str = "delta view") -> int:
    """Run the live view until SIGINT / SIGTERM (flag set by our handlers, the loop stops within 50 ms)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    saved: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        saved = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    if settings.nice:
        os.nice(settings.nice)  # this process only: the suite's nodes keep their priority
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node: ViewNode | None = None
    try:
        node = ViewNode(settings)
        print(f"{label}: serving ws://{settings.host}:{node.port} (robot {node.robot.name}; open it in Foxglove: "
              "Open connection -> Foxglove WebSocket)", flush=True)
        node.spin_until(stop.is_set)
        print(f"{label}: stopped: {node.frames} frames drawn ({node.frames_skipped} skipped), "
              f"{node.forwarded} messages forwarded", flush=True)
    finally:
        if node is not None:
            node.close()
        rclpy.try_shutdown()
        for s, h in saved.items():
            signal.signal(s, h)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m delta_bringup_scripts.view.node [options]`` (what ``delta sim --view`` starts)."""
    from delta_bringup_scripts.commands._common import add_robot_argument

    parser = argparse.ArgumentParser(prog="delta_view", description=__doc__.split("\n\n")[0])
    add_robot_argument(parser)
    add_view_arguments(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return serve_live(settings_from(args))
    except DeltaError as exc:
        print(f"delta view: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
