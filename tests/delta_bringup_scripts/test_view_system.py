"""The live view with a real Foxglove client: ``delta sim --view`` and the official WebSocket client
(``@foxglove/ws-protocol``'s FoxgloveClient, run with node: tests/js/view_client.mjs).

The view subscribes a topic on the ROS side only while a client watches its channel (checked in the
ROS graph by a probe node of the test); its RViz markers go to ROS subscribers only, never to its
Foxglove clients (the layout shows a bag's markers: the live robot must come once, from the scene).

Tolerances: the scene's tool point is forward kinematics of a joint state the view drew; at rest the
joints move by < 1e-4 rad between two frames, i.e. < 0.1 mm at the tool (links ~0.3-0.7 m); arrival is
the motion commands' 1 mm tolerance (``delta target``)."""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from delta_bringup_scripts.bag.schema import message_type
from delta_description import load_robot
from delta_kinematics import DeltaKinematics

JS = Path(__file__).resolve().parents[1] / "js"
NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None or not (JS / "node_modules" / "@foxglove" / "ws-protocol").is_dir(),
                                reason="node or tests/js/node_modules missing (make test runs npm ci in tests/js)")


class Lines:
    """A process's stdout lines on a queue (read by a thread)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.q: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.q.put(line)

    def until(self, match: Callable[[str], Any], timeout_s: float) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                line = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            got = match(line)
            if got:
                return got
        raise AssertionError(f"not seen within {timeout_s} s; last lines: {''.join(self.seen[-15:])}")


@pytest.fixture
def sim_with_view(ros_env: dict[str, str]) -> Iterator[int]:
    proc = subprocess.Popen([sys.executable, "-m", "delta_bringup_scripts.cli", "sim", "--view", "--view-port", "0"],
                            env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = Lines(proc)
    try:
        # the view (its own process, at a lower priority) and the suite come up in either order
        got: dict[str, int] = {}

        def both(line: str) -> bool:
            if m := re.search(r"serving ws://127\.0\.0\.1:(\d+)", line):
                got["port"] = int(m.group(1))
            if "Ctrl-C to stop" in line:
                got["up"] = 1
            return len(got) == 2

        out.until(both, 60)
        yield got["port"]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


class Probe:
    """A test-side ROS node in its own context: the graph, and the view's RViz markers."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from visualization_msgs.msg import MarkerArray

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("test_view_probe", context=self.context, start_parameter_services=False)
        self.markers: list[Any] = []
        self.node.create_subscription(MarkerArray, "/delta/robot_markers", self.markers.append, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def view_subscribes(self, topic: str) -> bool:
        return any(i.node_name == "delta_view" for i in self.node.get_subscriptions_info_by_topic(topic))

    def spin_until(self, cond: Callable[[], bool], timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if cond():
                return True
        return False

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_foxglove_client_sees_the_robot_moves_it_and_is_refused_a_nan(sim_with_view: int) -> None:
    robot = load_robot("thesis_delta")
    kin = DeltaKinematics.from_robot(robot)
    client = subprocess.Popen([str(NODE), str(JS / "view_client.mjs"), f"ws://127.0.0.1:{sim_with_view}"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = Lines(client)
    assert client.stdin is not None

    def send(cmd: dict[str, Any]) -> None:
        assert client.stdin is not None
        client.stdin.write(json.dumps(cmd) + "\n")
        client.stdin.flush()

    def event(pred: Callable[[dict[str, Any]], bool], timeout_s: float = 15.0) -> dict[str, Any]:
        def match(line: str) -> dict[str, Any] | None:
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                return None
            return ev if pred(ev) else None
        got: dict[str, Any] = out.until(match, timeout_s)
        return got

    def msg_on(topic: str) -> Callable[[dict[str, Any]], bool]:
        return lambda ev: ev.get("ev") == "msg" and ev["topic"] == topic

    try:
        info = event(lambda ev: ev.get("ev") == "serverInfo")
        assert {"clientPublish", "services"} <= set(info["capabilities"])
        # every status line (the client shows at most one message per topic every every_ms)
        send({"op": "subscribe", "topics": ["/delta/motion_status"], "every_ms": 0})
        send({"op": "subscribe", "topics": ["/delta/joint_states", "/delta/scene"], "every_ms": 30})
        # the scene decodes (protobuf, schema from the server) and draws the robot where FK puts it
        js = event(msg_on("/delta/joint_states"))["msg"]
        assert js["name"] == ["shoulder_1", "shoulder_2", "shoulder_3"]
        scene = event(msg_on("/delta/scene"))["msg"]
        ents = {e["id"]: e for e in scene["entities"]}
        assert {"base", "arm_1", "arm_2", "arm_3", "forearm_1", "forearm_2", "forearm_3", "platform"} <= set(ents)
        assert len(ents["forearm_1"]["cylinders"]) == 4  # two rods and two cross bars
        p = ents["platform"]["spheres"][0]["pose"]["position"]
        tool = np.array([p["x"], p["y"], p["z"]])
        np.testing.assert_allclose(tool, kin.forward(np.array(js["position"])), atol=1e-4)

        point = {"schemaName": "geometry_msgs/msg/Point", "definition": message_type("geometry_msgs/msg/Point")
                 .definition, "topic": "/delta/target", "op": "publish"}
        send({**point, "msg": {"x": "NaN", "y": 0.0, "z": -0.7}})
        st = event(lambda ev: ev.get("ev") == "status")
        assert st["level"] == 2 and "not finite" in st["message"]  # level 2: error
        event(lambda ev: ev.get("ev") == "msg" and ev["topic"] == "/delta/motion_status"
              and ev["msg"]["data"].startswith("refused by delta view: target [nan, 0.0, -0.7] m is not finite"))
        send({**point, "msg": {"x": 0.05, "y": 0.0, "z": -2.0}})  # below the reach: refused too
        st = event(lambda ev: ev.get("ev") == "status")
        assert "unreachable" in st["message"] or "misses" in st["message"], st

        # the lockstep loop runs (simulated time advances) before a goal is sent: the trajectory node
        # refuses goals while it does not, and "Ctrl-C to stop" may come before the first steps
        def stamp(ev: dict[str, Any]) -> float:
            h = ev["msg"]["header"]["stamp"]
            return float(h["sec"] + h["nanosec"] * 1e-9)
        t0 = stamp(event(msg_on("/delta/joint_states")))
        event(lambda ev: msg_on("/delta/joint_states")(ev) and stamp(ev) > t0 + 0.2, 30)
        goal = np.array([0.05, 0.05, -0.7])
        send({**point, "msg": {"x": goal[0], "y": goal[1], "z": goal[2]}})
        event(lambda ev: ev.get("ev") == "msg" and ev["topic"] == "/delta/motion_status"
              and ev["msg"]["data"].startswith("accepted") and "target [0.05, 0.05, -0.7]" in ev["msg"]["data"])
        arrived = event(lambda ev: ev.get("ev") == "msg" and ev["topic"] == "/delta/joint_states"
                        and float(np.linalg.norm(kin.forward(np.array(ev["msg"]["position"])) - goal)) < 1e-3, 30)
        assert np.linalg.norm(kin.forward(np.array(arrived["msg"]["position"])) - goal) < 1e-3
        scene = event(lambda ev: msg_on("/delta/scene")(ev) and any(e["id"] == "goal" for e in ev["msg"]["entities"]))
        g = next(e for e in scene["msg"]["entities"] if e["id"] == "goal")["spheres"][0]["pose"]["position"]
        np.testing.assert_allclose([g["x"], g["y"], g["z"]], goal, atol=1e-9)

        # a topic is subscribed on the ROS side only while the client watches its channel
        probe = Probe()
        try:
            send({"op": "topics"})
            advertised = event(lambda ev: ev.get("ev") == "topics")["topics"]
            # the probe has discovered the view once it sees the scene's input subscribed
            assert probe.spin_until(lambda: probe.view_subscribes("/delta/joint_states"), 5.0)
            assert "/delta/joint_command" in advertised  # advertised, nobody watches it: not subscribed
            assert not probe.view_subscribes("/delta/joint_command")
            send({"op": "subscribe", "topics": ["/delta/joint_command"]})
            cmd = event(msg_on("/delta/joint_command"))["msg"]
            assert cmd["name"] == ["shoulder_1", "shoulder_2", "shoulder_3"]
            assert probe.spin_until(lambda: probe.view_subscribes("/delta/joint_command"), 5.0)
            send({"op": "unsubscribe", "topics": ["/delta/joint_command"]})
            assert probe.spin_until(lambda: not probe.view_subscribes("/delta/joint_command"), 5.0)
            # RViz markers while a ROS node subscribes (the probe), the robot at FK of a joint state;
            # never advertised to Foxglove (the view re-scans the graph every second: wait 1.5 s)
            assert probe.spin_until(lambda: len(probe.markers) >= 3, 5.0)
            markers = probe.markers[-1].markers
            assert markers[0].header.frame_id == "base_link" and len(markers) == 22  # as in a bag (bag/scene.py)
            probe.spin_until(lambda: False, 1.5)
            send({"op": "topics"})
            advertised = event(lambda ev: ev.get("ev") == "topics")["topics"]
            assert "/delta/robot_markers" not in advertised and "/delta/scene" in advertised
        finally:
            probe.close()
    finally:
        send({"op": "close"})
        try:
            client.wait(timeout=5)
        except subprocess.TimeoutExpired:
            client.kill()
