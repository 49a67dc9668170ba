"""``delta view BAG`` (view/bag_server.py) with the real Foxglove client (tests/js/view_client.mjs):
a bag that carries the robot (``/delta/robot_markers``, as ``delta sim --record`` / ``delta bag
scene`` write it) is served with that scene alone -- no ``/delta/scene`` of the server's own, which
would draw the robot twice -- and a bag without one gets the scene drawn from its joint states.

The bag is synthetic (no DDS): 2 s of joint states at 200 Hz along a 50 mm circle, serialized by
rosbags. Tolerance: a served frame's tool is forward kinematics of the joint state it was drawn at,
read back from CDR / protobuf doubles: 1e-9 m (rounding only)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from delta_bringup_scripts.bag.scene import ROBOT_MARKERS, ROBOT_TRAILS, add_scene
from delta_bringup_scripts.bag.writer import BagWriter
from delta_bringup_scripts.view import scene as sc
from delta_bringup_scripts.view.bag_server import draws_scene
from delta_description import load_robot
from delta_kinematics import DeltaKinematics

JS = Path(__file__).resolve().parents[1] / "js"
NODE = shutil.which("node")
STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
ROBOT = load_robot("thesis_delta")
KIN = DeltaKinematics.from_robot(ROBOT)
HZ, N = 200, 400  # joint states: 2 s at 200 Hz
T0 = 1_700_000_000_000_000_000  # log times, ns
TOL_M = 1e-9


def _bag(path: Path) -> tuple[Path, np.ndarray]:
    """The synthetic bag and its joint angles (N, 3); stamp of state k = k / HZ s."""
    w = BagWriter(path, custom_data={"params": "plant_node:\n  ros__parameters:\n    robot: thesis_delta\n"})
    w.add_topic("/delta/joint_states", "sensor_msgs/msg/JointState")
    a = 2 * np.pi * np.arange(N) / N
    theta = KIN.inverse(np.column_stack([0.05 * np.cos(a), 0.05 * np.sin(a), np.full(N, -0.7)]))
    for k in range(N):
        ns = k * (1_000_000_000 // HZ)
        js = T["sensor_msgs/msg/JointState"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                            frame_id=""),
            name=["shoulder_1", "shoulder_2", "shoulder_3"], position=theta[k], velocity=np.zeros(3),
            effort=np.zeros(3))
        w.write("/delta/joint_states", bytes(STORE.serialize_cdr(js, "sensor_msgs/msg/JointState")), T0 + ns)
    return w.close(), theta


def _serve(bag: Path, seconds: float = 2.5) -> tuple[list[str], list[dict[str, Any]], dict[str, int]]:
    """``delta view BAG --port 0 --loop`` and the client subscribed to every channel for ``seconds``:
    (advertised topics, decoded messages, messages per topic)."""
    view = subprocess.Popen([sys.executable, "-m", "delta_bringup_scripts.cli", "view", str(bag), "--port", "0",
                             "--loop"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = None
    try:
        assert view.stdout is not None
        head = ""
        while (m := re.search(r"on ws://127\.0\.0\.1:(\d+)", head)) is None:
            line = view.stdout.readline()
            assert line, f"delta view ended: {head}"
            head += line
        client = subprocess.Popen([str(NODE), str(JS / "view_client.mjs"), f"ws://127.0.0.1:{m.group(1)}"],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(client.stdout or []), daemon=True)
        reader.start()
        assert client.stdin is not None
        client.stdin.write(json.dumps({"op": "subscribe", "topics": ["*"], "every_ms": 100}) + "\n")
        client.stdin.flush()
        time.sleep(seconds)
        client.stdin.write(json.dumps({"op": "topics"}) + "\n" + json.dumps({"op": "close"}) + "\n")
        client.stdin.flush()
        client.wait(timeout=10)
        reader.join(timeout=5)
    finally:
        if client is not None and client.poll() is None:
            client.kill()
        view.terminate()
        view.wait(timeout=10)
    events = [json.loads(s) for s in lines if s.startswith("{")]
    assert not [e for e in events if e["ev"] == "error"]
    topics = next(e["topics"] for e in events if e["ev"] == "topics")
    counts: dict[str, int] = next(e["counts"] for e in events if e["ev"] == "counts")
    return topics, [e for e in events if e["ev"] == "msg"], counts


def test_the_scene_comes_from_the_bag_when_it_has_one() -> None:
    assert draws_scene(["/delta/joint_states", "/delta/cartesian_setpoint"])
    assert not draws_scene(["/delta/joint_states", ROBOT_MARKERS, ROBOT_TRAILS])
    assert not draws_scene(["/delta/joint_states", sc.SCENE_TOPIC])


@pytest.mark.skipif(NODE is None or not (JS / "node_modules" / "@foxglove" / "ws-protocol").is_dir(),
                    reason="node or tests/js/node_modules missing (make test runs npm ci in tests/js)")
def test_delta_view_bag_draws_the_robot_once(tmp_path: Path) -> None:
    plain, theta = _bag(tmp_path / "plain")
    drawn = tmp_path / "drawn"
    add_scene(plain, drawn)

    # the bag's own robot: its markers forwarded, no scene of the server's
    topics, msgs, counts = _serve(drawn)
    assert ROBOT_MARKERS in topics and ROBOT_TRAILS in topics
    assert not {sc.SCENE_TOPIC, sc.TRAILS_TOPIC, sc.TRANSFORMS_TOPIC} & set(topics)
    frames = [m["msg"] for m in msgs if m["topic"] == ROBOT_MARKERS]
    assert counts[ROBOT_MARKERS] >= 10 and frames  # 30 Hz of bag time, played in a loop
    for f in frames:
        head = f["markers"][0]["header"]
        k = round((head["stamp"]["sec"] + head["stamp"]["nanosec"] * 1e-9) * HZ)
        tool = next(m["pose"]["position"] for m in f["markers"] if m["type"] == 2 and m["scale"]["x"] == sc.TOOL_BALL)
        want = KIN.forward(theta[k]) + np.asarray(ROBOT.geometry.tool_offset)
        np.testing.assert_allclose([tool["x"], tool["y"], tool["z"]], want, rtol=0, atol=TOL_M)

    # no robot in the bag: the server draws one from the joint states
    topics, msgs, counts = _serve(plain)
    assert sc.SCENE_TOPIC in topics and ROBOT_MARKERS not in topics
    assert counts[sc.SCENE_TOPIC] >= 10
    scene = next(m["msg"] for m in msgs if m["topic"] == sc.SCENE_TOPIC)
    assert {"base", "arm_1", "forearm_1", "platform"} <= {e["id"] for e in scene["entities"]}
