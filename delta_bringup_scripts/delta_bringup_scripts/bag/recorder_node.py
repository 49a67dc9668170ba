"""The recorder node: every ``/delta/...`` topic (and ``/clock``, ``/diagnostics``) into a bag.

Subscriptions are raw (``raw=True``): the callback gets the exact serialized bytes that came
off the wire and the message info (source and receive timestamps, publication sequence
number), which :class:`~delta_bringup_scripts.bag.writer.BagWriter` stores as they are (log
time = receive time, publish time = source time).

Topics: the node subscribes at once to the suite's own topics (names, types and QoS from
:mod:`delta_description.ros.interfaces`) that match the selection, so it is listening before
the suite's publishers exist, and re-scans the ROS graph every ``rescan_period_s`` for other
matching topics (e.g. a late or foreign publisher). For a discovered topic it requests what
the publishers offer, as rosbag2 does: reliable only if every publisher is reliable,
transient-local only if every publisher is. A topic's channel is registered at its first
message, with the publishers' offered QoS profiles as the channel metadata.

Stopping: SIGINT or SIGTERM (rclpy's signal handlers) end the spin; the bag is then closed
(summary, footer, ``metadata.yaml``). After SIGKILL the finished chunks are on disk and
readable (see ``docs/recording.md``).

Executor: rclpy 7.1.6's EventsExecutor fails (``SystemError: null argument to internal
routine``) on subscriptions whose callback takes the message info, so this node spins a
SingleThreadedExecutor.
"""

from __future__ import annotations

import argparse
import fnmatch
import importlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from delta_bringup_scripts.bag.writer import BagWriter, new_bag_dir, qos_profile_dict
from delta_description.errors import DeltaError, InputError

NODE_NAME = "delta_recorder"
#: Default selection: glob patterns of the topics to record.
DEFAULT_TOPICS: tuple[str, ...] = ("/delta/*", "/clock", "/diagnostics")
#: Subscription queue depth: deep, so a burst never overwrites a sample before it is taken.
DEPTH = 1000


def known_topics() -> dict[str, tuple[str, str]]:
    """The suite's topics: name -> (type ``pkg/msg/Type``, QoS kind ``control|latched|goal|default``)."""
    from delta_description.ros import interfaces as ifc

    c, g = "control", "goal"
    return {
        ifc.TARGET: ("geometry_msgs/msg/Point", g),
        ifc.TARGET_TIMED: ("trajectory_msgs/msg/MultiDOFJointTrajectory", g),
        ifc.MOTION: ("std_msgs/msg/String", g),
        ifc.CARTESIAN_SETPOINT: ("trajectory_msgs/msg/MultiDOFJointTrajectory", c),
        ifc.JOINT_SETPOINT: ("trajectory_msgs/msg/JointTrajectory", c),
        ifc.JOINT_COMMAND: ("sensor_msgs/msg/JointState", c),
        ifc.MOTOR_COMMAND: ("sensor_msgs/msg/JointState", c),
        ifc.JOINT_STATES: ("sensor_msgs/msg/JointState", c),
        ifc.EE_POSITION: ("geometry_msgs/msg/PointStamped", c),
        ifc.MOTION_STATUS: ("std_msgs/msg/String", "latched"),
        ifc.CLOCK: ("rosgraph_msgs/msg/Clock", c),
        ifc.DIAGNOSTICS: ("diagnostic_msgs/msg/DiagnosticArray", "default"),
    }


def message_class(type_name: str) -> Any:
    """The Python message class of ``pkg/msg/Type``.

    Raises:
        InputError: the package or type cannot be imported.
    """
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise InputError(f"not a message type: {type_name!r} (expected pkg/msg/Type)")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise InputError(f"cannot import message type {type_name}: {exc}") from None


def profile_dict(q: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile (as offered by a publisher) in rosbag2's metadata form."""
    return qos_profile_dict(
        history=q.history.name.lower(), depth=int(q.depth), reliability=q.reliability.name.lower(),
        durability=q.durability.name.lower(), deadline_ns=q.deadline.nanoseconds,
        lifespan_ns=q.lifespan.nanoseconds, liveliness=q.liveliness.name.lower(),
        liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


def request_for(offered: Sequence[QoSProfile]) -> QoSProfile:
    """The subscription QoS that matches every offer (rosbag2's adaptation), deep keep-last queue."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _known_request(kind: str) -> QoSProfile:
    durability = DurabilityPolicy.TRANSIENT_LOCAL if kind == "latched" else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


def selected(topic: str, patterns: Sequence[str]) -> bool:
    """Whether ``topic`` matches one of the glob ``patterns`` (``*`` also matches ``/``)."""
    return any(fnmatch.fnmatchcase(topic, p) for p in patterns)


class RecorderNode(Node):
    """Raw subscriptions to the selected topics, written to ``writer`` (see the module docstring)."""

    def __init__(self, writer: BagWriter, patterns: Sequence[str] = DEFAULT_TOPICS,
                 rescan_period_s: float = 0.5, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        if not patterns:
            raise InputError("the recorder needs at least one topic or pattern")
        self.writer = writer
        self.patterns = tuple(patterns)
        self.subscribed: dict[str, str] = {}
        self.received = 0
        self.write_errors = 0
        self._subs: list[Any] = []
        for topic, (type_name, kind) in known_topics().items():
            if selected(topic, self.patterns):
                self._subscribe(topic, type_name, _known_request(kind))
        self.matched_file: Path | None = None
        self._matched: list[str] = []
        self.rescan()
        self.create_timer(rescan_period_s, self.rescan)
        self.create_timer(0.05, self._flush)
        self.create_timer(0.05, self._report_matched)

    def matched_topics(self) -> list[str]:
        """Topics whose subscription is matched with at least one publisher."""
        return sorted(s.topic_name for s in self._subs if s.get_publisher_count() > 0)

    def _report_matched(self) -> None:
        if self.matched_file is None:
            return
        now = self.matched_topics()
        if now != self._matched:
            self._matched = now
            tmp = self.matched_file.with_suffix(".tmp")
            tmp.write_text("\n".join(now) + "\n", encoding="utf-8")
            tmp.replace(self.matched_file)

    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        cls = message_class(type_name)

        def callback(data: bytes, info: dict[str, Any]) -> None:
            self._on_message(topic, type_name, data, info)

        # rclpy's stubs only know the one-argument callback; a (msg, info) callback is supported.
        self._subs.append(self.create_subscription(cls, topic, callback, qos, raw=True))  # type: ignore[arg-type]
        self.subscribed[topic] = type_name

    def rescan(self) -> None:
        """Subscribe to every matching topic of the graph not subscribed yet."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscribed or not selected(topic, self.patterns) or len(types) != 1:
                continue
            offered = [p.qos_profile for p in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            try:
                self._subscribe(topic, types[0], request_for(offered))
            except InputError as exc:
                self.get_logger().warn(f"not recording {topic}: {exc}", once=True)
                self.subscribed[topic] = ""
                continue
            self.get_logger().info(f"recording {topic} ({types[0]})")

    def _on_message(self, topic: str, type_name: str, data: bytes, info: dict[str, Any]) -> None:
        self.received += 1
        w = self.writer
        try:
            if topic not in w.topics:
                offered = [profile_dict(p.qos_profile) for p in self.get_publishers_info_by_topic(topic)]
                w.add_topic(topic, type_name, offered)
            received = int(info.get("received_timestamp") or time.time_ns())
            w.write(topic, data, received, int(info.get("source_timestamp") or 0),
                    info.get("publication_sequence_number"))
        except DeltaError as exc:
            self.write_errors += 1
            self.get_logger().error(f"could not record a message on {topic}: {exc}", throttle_duration_sec=1.0)

    def _flush(self) -> None:
        if not self.writer.closed:
            self.writer.flush_if_due()


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``delta record`` and ``python -m delta_bringup_scripts.bag.recorder_node``."""
    parser.add_argument("dir", type=Path, help="folder to put the bag in (the bag is DIR/NAME/)")
    parser.add_argument("--name", default=None, help="bag folder name (default delta_<YYYYmmdd_HHMMSS>)")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="topics or glob patterns to record (default: /delta/* /clock /diagnostics)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds of wall time (default: until Ctrl-C / SIGTERM)")
    parser.add_argument("--chunk-size", type=int, default=256 * 1024, metavar="BYTES",
                        help="MCAP chunk size (default 262144)")
    parser.add_argument("--flush-period", type=float, default=0.5, metavar="S",
                        help="close the open chunk and flush at least every S seconds (default 0.5)")
    parser.add_argument("--compression", choices=("none", "lz4"), default="none", help="chunk compression")
    parser.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE",
                        help="store KEY=VALUE in the bag's custom data (repeatable)")
    parser.add_argument("--meta-file", action="append", default=[], metavar="KEY=PATH",
                        help="store the text of file PATH under KEY in the bag's custom data (repeatable)")
    parser.add_argument("--ready-file", type=Path, default=None, metavar="PATH",
                        help="write the bag path to PATH once the subscriptions exist")
    parser.add_argument("--matched-file", type=Path, default=None, metavar="PATH",
                        help="keep PATH listing the topics matched with a publisher (one per line)")


def _custom_data(args: argparse.Namespace) -> dict[str, str]:
    out: dict[str, str] = {"recorded_by": "delta record", "argv": " ".join(sys.argv)}
    for item in args.meta:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"--meta needs KEY=VALUE, got {item!r}")
        out[key] = value
    for item in args.meta_file:
        key, sep, path = item.partition("=")
        if not sep or not key:
            raise InputError(f"--meta-file needs KEY=PATH, got {item!r}")
        try:
            out[key] = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"--meta-file {key}: cannot read {path}: {exc}") from None
    return out


def record(args: argparse.Namespace) -> int:
    """Record until SIGINT/SIGTERM (or ``--duration``); close the bag; print what was recorded."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    bag_dir = args.dir / args.name if args.name else new_bag_dir(args.dir)
    writer = BagWriter(bag_dir, chunk_size=args.chunk_size, flush_period_s=args.flush_period,
                       compression=args.compression, custom_data=_custom_data(args))
    patterns = tuple(args.topics) if args.topics else DEFAULT_TOPICS
    rclpy.init()
    node: RecorderNode | None = None
    try:
        node = RecorderNode(writer, patterns)
        node.matched_file = args.matched_file
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        print(f"delta record: recording {' '.join(patterns)} to {bag_dir}", flush=True)
        if args.ready_file is not None:
            args.ready_file.write_text(str(bag_dir), encoding="utf-8")
        end = None if args.duration is None else time.monotonic() + args.duration
        try:
            while rclpy.ok() and (end is None or time.monotonic() < end):
                ex.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    finally:
        writer.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    st = writer.stats
    print(f"delta record: closed {bag_dir}: {st.message_count} messages on {len(st.counts)} topics", flush=True)
    for topic, n in sorted(st.counts.items()):
        print(f"  {topic:32s} {n:8d}", flush=True)
    return 0


def start_recorder(sup: Any, directory: Path, params_file: Path | None = None, timeout_s: float = 60.0,
                   extra_args: Sequence[str] = ()) -> Path:
    """Start the recorder as a process of ``sup`` (a :class:`~delta_bringup_scripts.supervisor.Supervisor`)
    and wait until its subscriptions exist; returns the bag folder.

    ``params_file`` (the suite's parameters) is stored in the bag, so ``delta analyze`` knows the
    run's scenario, robot and controller.

    Raises:
        DeltaError: the recorder exited or was not ready within ``timeout_s``.
    """
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="delta_rec_"))
    ready = tmp / "ready"
    argv = [sys.executable, "-m", "delta_bringup_scripts.bag.recorder_node", str(directory),
            "--ready-file", str(ready), "--matched-file", str(tmp / "matched"), *extra_args]
    if params_file is not None:
        argv += ["--meta-file", f"params={params_file}"]
    sup.start("recorder", argv)
    end = time.monotonic() + timeout_s
    while not ready.is_file() or not ready.read_text(encoding="utf-8"):
        sup.check_alive()
        if time.monotonic() > end:
            raise DeltaError(f"the recorder was not ready within {timeout_s:g} s")
        time.sleep(0.05)
    return Path(ready.read_text(encoding="utf-8"))


def wait_recorder_matched(sup: Any, bag_dir: Path, topics: Sequence[str], timeout_s: float = 60.0) -> float:
    """Wait until the recorder started by :func:`start_recorder` for ``bag_dir`` is matched with a
    publisher on every topic of ``topics``; returns the time it took.

    ``delta sim --record`` starts its paused plant only after this, so the bag holds the run from
    its first period; ``delta hw --record`` waits for it before it reports the suite up.

    Raises:
        DeltaError: a supervised process exited, or not matched within ``timeout_s``.
    """
    ready = next(c for c in sup.children if c.name == "recorder").argv
    matched = Path(ready[ready.index("--matched-file") + 1])
    t0 = time.monotonic()
    while True:
        have = set(matched.read_text(encoding="utf-8").split()) if matched.is_file() else set()
        missing = sorted(set(topics) - have)
        if not missing:
            return time.monotonic() - t0
        sup.check_alive()
        if time.monotonic() - t0 > timeout_s:
            raise DeltaError(f"the recorder of {bag_dir} is not matched on {missing} after {timeout_s:g} s")
        time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    """``python -m delta_bringup_scripts.bag.recorder_node DIR [options]`` (as ``delta record``)."""
    parser = argparse.ArgumentParser(prog="delta_recorder", description=__doc__.split("\n\n")[0])
    add_record_arguments(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return record(args)
    except DeltaError as exc:
        print(f"delta record: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
