"""Recording real runs over DDS: delta record / delta sim --record / SIGKILL / delta replay / delta analyze.

Every process runs in the session's own ROS domain (``ros_env``)."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from delta_bringup_scripts.bag.analyze import NOT_RECORDED, analyze, measured_view
from delta_bringup_scripts.bag.reader import read_bag
from delta_bringup_scripts.bag.reindex import reindex

pytestmark = pytest.mark.system

PY = sys.executable
JS = Path(__file__).resolve().parents[1] / "js"
NODE = shutil.which("node")
NO_JS_READERS = NODE is None or not (JS / "node_modules" / "@mcap" / "core").is_dir()
# Publishes N JointStates (3 joints, values a function of the index) once the recorder listens.
PUBLISHER = r"""
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
n, forever = int(sys.argv[1]), sys.argv[2] == "forever"
rclpy.init(); node = rclpy.create_node("bag_test_publisher")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(JointState, "/delta/joint_states", qos)
end = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    time.sleep(0.02)
time.sleep(0.3)
k = 0
while k < n or forever:
    m = JointState(name=["shoulder_1", "shoulder_2", "shoulder_3"], position=[0.001 * k, -1.0 * k, 0.5],
                   velocity=[1.0, 2.0, 3.0], effort=[float(k), 0.0, -float(k)])
    m.header.stamp.sec, m.header.stamp.nanosec = k // 1000, (k % 1000) * 1000000
    pub.publish(m); k += 1
    time.sleep(0.001)
time.sleep(1.0)
print(k, flush=True)
"""
# Publishes N JointStates as fast as it can once matched, waits until the subscriber acknowledged
# every one (so all are in its DDS queue), prints "acked" and stays until stdin closes.
BURST = r"""
import sys, time, rclpy
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
n = int(sys.argv[1])
rclpy.init(); node = rclpy.create_node("bag_test_burst")
qos = QoSProfile(depth=n, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(JointState, "/delta/joint_states", qos)
end = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    time.sleep(0.02)
m = JointState(name=["shoulder_1", "shoulder_2", "shoulder_3"], position=[0.0, 0.0, 0.5], velocity=[1.0, 2.0, 3.0])
for k in range(n):
    m.position[0], m.effort = 0.001 * k, [float(k), 0.0, -float(k)]
    pub.publish(m)
print("acked" if pub.wait_for_all_acked(Duration(seconds=30)) else "not acked", flush=True)
sys.stdin.read()
"""
# Collects JointState stamps and receive times, writes them as JSON after N messages or a timeout.
SUBSCRIBER = r"""
import sys, json, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
n, out, ready = int(sys.argv[1]), sys.argv[2], sys.argv[3]
rclpy.init(); node = rclpy.create_node("bag_test_subscriber")
got = []
node.create_subscription(JointState, "/delta/joint_states",
    lambda m: got.append([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, time.monotonic_ns(), list(m.position)]),
    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
open(ready, "w").write("1")
end = time.monotonic() + 60
while len(got) < n and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
json.dump(got, open(out, "w"))
"""


def _record(ros_env: dict[str, str], parent: Path, name: str,
            *extra: str) -> tuple[subprocess.Popen[bytes], Path]:
    ready = parent / f"{name}.ready"
    rec = subprocess.Popen([PY, "-m", "delta_bringup_scripts.cli", "record", str(parent), "--name", name,
                            "--topics", "/delta/joint_states", "--ready-file", str(ready), *extra], env=ros_env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    end = time.monotonic() + 30
    while not ready.is_file() and time.monotonic() < end and rec.poll() is None:
        time.sleep(0.05)
    assert ready.is_file(), "recorder did not start"
    return rec, parent / name


def test_record_reads_back_with_rosbags_equal_to_what_was_published(ros_env: dict[str, str], tmp_path: Path) -> None:
    rec, bag = _record(ros_env, tmp_path, "pub")
    pub = subprocess.run([PY, "-c", PUBLISHER, "300", "once"], env=ros_env, capture_output=True, timeout=60,
                         check=False)
    assert pub.returncode == 0, pub.stderr.decode()
    rec.send_signal(signal.SIGINT)
    out = rec.communicate(timeout=30)[0].decode()
    assert rec.returncode == 0, out
    assert (bag / "metadata.yaml").is_file()
    with AnyReader([bag]) as reader:
        [conn] = reader.connections
        assert (conn.topic, conn.msgtype, conn.msgcount) == ("/delta/joint_states", "sensor_msgs/msg/JointState", 300)
        assert conn.ext.offered_qos_profiles[0].reliability.name == "RELIABLE"
        msgs = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    k = np.arange(300)
    np.testing.assert_array_equal(np.stack([m.position for _, m in msgs]),
                                  np.column_stack([0.001 * k, -1.0 * k, np.full(300, 0.5)]))
    np.testing.assert_array_equal([m.effort[0] for _, m in msgs], k.astype(float))
    assert [m.header.stamp.nanosec for _, m in msgs] == [(i % 1000) * 1_000_000 for i in range(300)]
    times = np.array([t for t, _ in msgs])
    assert np.all(np.diff(times) >= 0) and 0.25 < (times[-1] - times[0]) * 1e-9 < 30  # receive times, ~1 ms apart


def test_sigkill_leaves_a_readable_bag(ros_env: dict[str, str], tmp_path: Path) -> None:
    rec, bag = _record(ros_env, tmp_path, "killed")
    pub = subprocess.Popen([PY, "-c", PUBLISHER, "0", "forever"], env=ros_env, stdout=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and read_bag(bag).info.message_count < 500:
            time.sleep(0.2)
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        pub.terminate()
        pub.wait(timeout=10)
    assert not (bag / "metadata.yaml").exists()
    res = read_bag(bag)
    assert not res.info.complete and "last complete chunk" in (res.info.truncation or "")
    msgs = [res.decode(m) for m in res.messages]
    assert len(msgs) >= 500
    efforts = np.array([m.effort[0] for m in msgs])
    np.testing.assert_array_equal(np.diff(efforts), 1.0)  # no hole: every message up to the cut, in order
    np.testing.assert_array_equal([m.position[0] for m in msgs], 0.001 * efforts)
    # delta bag reindex: the same messages, now readable by rosbags (which refused the cut file)
    assert reindex(bag).messages == len(msgs)
    with AnyReader([bag]) as reader:
        again = [reader.deserialize(raw, c.msgtype).effort[0] for c, _, raw in reader.messages()]
    np.testing.assert_array_equal(again, efforts)


def _efforts_in_order(bag: Path, n: int) -> None:
    """The bag holds exactly the burst's ``n`` messages, in order, with receive and source times."""
    res = read_bag(bag)
    assert res.info.complete and res.info.message_count == n
    msgs = res.messages
    np.testing.assert_array_equal([res.decode(m).effort[0] for m in msgs], np.arange(n, dtype=float))
    log = np.array([m.log_time_ns for m in msgs])
    pub = np.array([m.publish_time_ns for m in msgs])
    assert np.all(np.diff(log) >= 0)  # one topic: taken in the order received
    # Source time (publisher's clock) before receive time (ours): the same machine clock. The upper
    # bound is the callers' own deadline: each waits at most 30 s (communicate(timeout=30)) for the
    # burst to be sent and recorded, so no message can have waited longer in a DDS queue.
    assert np.all(pub <= log) and np.all(log - pub < 30 * 10**9)
    np.testing.assert_array_equal(np.diff([m.sequence for m in msgs]), 1)  # publication sequence numbers


def test_drain_takes_every_queued_message(ros_env: dict[str, str], tmp_path: Path) -> None:
    """A recorder that has not taken anything yet (no spin) holds the burst in its DDS queue; the
    shutdown drain writes all of it. Also: the node offers no services (nothing would answer)."""
    import rclpy

    from delta_bringup_scripts.bag.recorder_node import NODE_NAME, RecorderNode
    from delta_bringup_scripts.bag.writer import BagWriter

    n = 3000
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        writer = BagWriter(tmp_path / "drained")
        node = RecorderNode(writer, ["/delta/joint_states"], depth=n, context=ctx)
        pub = subprocess.Popen([PY, "-c", BURST, str(n)], env=ros_env, stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
        try:
            assert pub.stdout is not None and pub.stdout.readline().strip() == "acked"
            assert node.received == 0  # nothing taken so far
            assert node.drain() == n
            assert node.drain() == 0
        finally:
            pub.communicate("", timeout=30)
        assert node.get_service_names_and_types_by_node(NODE_NAME, "/") == []
        assert node.received == n and node.write_errors == 0
        writer.close()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    _efforts_in_order(tmp_path / "drained", n)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_right_after_a_burst_loses_nothing(ros_env: dict[str, str], tmp_path: Path,
                                                       sig: signal.Signals) -> None:
    """5,000 messages as fast as one publisher sends them (~25,000-40,000 msg/s here), the signal as
    soon as the recorder's DDS reader acknowledged the last one: whatever it had not taken yet is
    taken before the bag closes. 5,000 = the recorder's default depth, and the publisher keeps all
    of them, so DDS cannot drop any: every one must be in the bag."""
    n = 5000
    rec, bag = _record(ros_env, tmp_path, "burst")
    pub = subprocess.Popen([PY, "-c", BURST, str(n)], env=ros_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           text=True)
    try:
        assert pub.stdout is not None and pub.stdout.readline().strip() == "acked"
        rec.send_signal(sig)
        out = rec.communicate(timeout=30)[0].decode()
    finally:
        pub.communicate("", timeout=30)
    assert rec.returncode == 0, out
    assert f"({sig.name}): {n} messages on 1 topics" in out, out
    _efforts_in_order(bag, n)


@pytest.fixture(scope="module")
def scenario_bag(ros_env: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """``delta sim --scenario thesis-step20 --short --controller ctc --record``, stopped with SIGINT
    once the scenario's 601 periods are in the bag."""
    runs = tmp_path_factory.mktemp("runs")
    sim = subprocess.Popen([PY, "-m", "delta_bringup_scripts.cli", "sim", "--scenario", "thesis-step20", "--short",
                            "--controller", "ctc", "--record", str(runs)], env=ros_env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 90
        bag = None
        while time.monotonic() < end and sim.poll() is None:
            found = sorted(runs.glob("delta_*"))
            if found and list(found[0].glob("*.mcap")):
                bag = found[0]
                # every topic the analysis joins must be in: the recorder may trail the run a little
                # (per tick: states, commands, tool positions; set-points: every point of their chunks)
                from delta_bringup_scripts.bag.analyze import point_map, streams

                st = streams(read_bag(bag))
                per_tick = ["/delta/joint_command", "/delta/joint_states", "/delta/ee_position"]
                if (all(len(st[t].values) >= 620 for t in per_tick)
                        and all(len(point_map(st[t], t)) >= 620
                                for t in ("/delta/joint_setpoint", "/delta/cartesian_setpoint"))):
                    break
            time.sleep(0.5)
    finally:
        sim.send_signal(signal.SIGINT)
        out = sim.communicate(timeout=60)[0].decode()
    assert sim.returncode == 0, out
    assert bag is not None and (bag / "metadata.yaml").is_file(), out
    yield bag


def test_analyze_of_recorded_lockstep_run_equals_delta_run(scenario_bag: Path) -> None:
    from delta_control.metrics import compute_metrics
    from delta_control.scenarios import run_scenario
    from delta_description import load_robot
    from delta_kinematics import DeltaKinematics

    res = analyze(scenario_bag)
    assert res.config["scenario"] == "thesis-step20" and res.config["controller"] == "ctc"
    assert res.bag["complete"] and res.bag["rows"] == 601 and res.bag["missing_steps"] == 0
    run = run_scenario("thesis-step20", "ctc", short=True)
    ref = compute_metrics(measured_view(run.log, DeltaKinematics.from_robot(load_robot())), run.setup.window,
                          run.setup.step)
    for key in NOT_RECORDED:
        ref.pop(key, None)
    assert set(res.metrics) == set(ref)
    for key, value in ref.items():
        if isinstance(value, dict):
            for k2, v2 in value.items():
                np.testing.assert_allclose(np.asarray(res.metrics[key][k2], float), np.asarray(v2, float),
                                           rtol=0, atol=1e-9, err_msg=f"{key}.{k2}")
        elif value is None:
            assert res.metrics[key] is None, key
        else:
            np.testing.assert_allclose(np.asarray(res.metrics[key], float), np.asarray(value, float),
                                       rtol=0, atol=1e-9, err_msg=key)
    assert res.metrics["overshoot_pct"] > 1.0 and res.metrics["saturated_fraction"] > 0.1  # a real, hard step
    t = res.timing
    assert t["loop_rate_hz"] > 10 and t["latency_state_to_command_ms"]["count"] == 601
    assert 0 < t["latency_state_to_command_ms"]["p50"] < t["latency_state_to_command_ms"]["max"]


def test_analyze_cli_writes_json_and_plots(scenario_bag: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    out = subprocess.run([PY, "-m", "delta_bringup_scripts.cli", "analyze", str(scenario_bag), "--json",
                          str(tmp_path / "m.json"), "--plot", str(tmp_path / "plots")], env=ros_env,
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    data = json.loads((tmp_path / "m.json").read_text())
    assert data["metrics"]["peak_torque_nm"] == pytest.approx(5.0)
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert len(pngs) == 4 and all((tmp_path / "plots" / p).stat().st_size > 5000 for p in pngs)
    assert "overshoot_pct" in out.stdout and "wrote" in out.stdout


def test_replay_republishes_with_recorded_timing(scenario_bag: Path, tmp_path: Path, ros_env: dict[str, str]) -> None:
    bag = read_bag(scenario_bag, ["/delta/joint_states"])
    everything = [(bag.decode(m), m.log_time_ns) for m in bag.messages]
    # The first second of the recording (at least 400 messages): a span long enough to measure the
    # replayed timing well beyond its tolerance, whatever the lockstep speed was when it was recorded
    # (400 messages were 1.6 s at 0.25x real time, 0.49 s at 0.8x).
    n = max(400, sum(1 for _, t in everything if t - everything[0][1] <= 1_000_000_000))
    recorded = everything[:n]
    # The whole topic is replayed; the first n messages received are compared with the bag's first n.
    out, ready = tmp_path / "got.json", tmp_path / "sub.ready"
    sub = subprocess.Popen([PY, "-c", SUBSCRIBER, str(n), str(out), str(ready)], env=ros_env)
    end = time.monotonic() + 30
    while not ready.is_file() and time.monotonic() < end:
        time.sleep(0.05)
    rep = subprocess.run([PY, "-m", "delta_bringup_scripts.cli", "replay", str(scenario_bag), "--topics",
                          "/delta/joint_states", "--rate", "2", "--wait-subscribers", "20"], env=ros_env,
                         capture_output=True, text=True, timeout=120, check=False)
    assert rep.returncode == 0, rep.stderr
    sub.wait(timeout=60)
    got = json.loads(out.read_text())
    assert len(got) == n
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m, _ in recorded]
    assert [g[0] for g in got] == stamps
    np.testing.assert_array_equal([g[2] for g in got], [list(m.position) for m, _ in recorded])
    rec_span = (recorded[-1][1] - recorded[0][1]) * 1e-9
    got_span = (got[-1][1] - got[0][1]) * 1e-9
    assert rec_span > 0.5
    assert got_span == pytest.approx(rec_span / 2, rel=0.2, abs=0.15)  # recorded timing, at rate 2


def _foxglove_read(mcap: Path, *topics: str) -> dict[str, Any]:
    """The bag read by Foxglove's own readers (tests/js/read_bag.mjs: @mcap/core McapIndexedReader,
    @foxglove/rosmsg, @foxglove/rosmsg2-serialization), every message decoded; ``topics`` dumped."""
    out = subprocess.run([str(NODE), str(JS / "read_bag.mjs"), str(mcap), *topics], capture_output=True,
                         text=True, timeout=120, check=False)
    res: dict[str, Any] = json.loads(out.stdout)
    assert out.returncode == 0 and not res["errors"], (res["errors"], out.stderr)
    assert all(t["decoded"] == t["count"] for t in res["topics"].values())
    assert res["statistics"]["messages"] == sum(t["count"] for t in res["topics"].values())
    return res


@pytest.mark.skipif(NO_JS_READERS, reason="node or tests/js/node_modules missing (make test runs npm ci in tests/js)")
def test_recorded_bag_carries_the_scene_and_opens_with_foxglove_readers(scenario_bag: Path, tmp_path: Path) -> None:
    """delta sim --record draws the robot into the bag when it stops (bag/scene.py): Foxglove's readers
    open it and decode every message, and each frame's tool is where forward kinematics puts it for
    the joint state the frame was drawn from. Cut at a random byte and reindexed, the bag opens with
    them too, with exactly the messages the delta reader recovers."""
    from delta_bringup_scripts.bag.scene import ROBOT_MARKERS, ROBOT_TRAILS
    from delta_bringup_scripts.view import scene as sc
    from delta_description import load_robot
    from delta_kinematics import DeltaKinematics

    [mcap] = scenario_bag.glob("*.mcap")
    ours = read_bag(scenario_bag)
    res = _foxglove_read(mcap, ROBOT_MARKERS, "/delta/joint_states")
    assert res["profile"] == "ros2" and "rosbag2" in res["metadata"]
    assert {t: v["count"] for t, v in res["topics"].items()} == {t: v.count for t, v in ours.info.topics.items()}
    assert res["topics"][ROBOT_MARKERS]["type"] == "visualization_msgs/msg/MarkerArray"
    assert res["topics"][ROBOT_TRAILS]["count"] > 0
    frames = res["messages"][ROBOT_MARKERS]
    states = {(m["msg"]["header"]["stamp"]["sec"], m["msg"]["header"]["stamp"]["nanosec"]): m["msg"]["position"]
              for m in res["messages"]["/delta/joint_states"]}
    log = [int(f["log_time"]) for f in frames]
    # at most 30 frames per second of recording (the first joint state after each point of that grid;
    # a gap in the joint states, a loaded moment of the lockstep run, restarts the grid after it:
    # test_bag_scene checks the exact count on an even recording)
    assert 10 < len(frames) <= (log[-1] - log[0]) * 30e-9 + 1
    robot = load_robot("thesis_delta")
    kin = DeltaKinematics.from_robot(robot)
    for f in frames:
        markers = f["msg"]["markers"]
        head = markers[0]["header"]
        assert head["frame_id"] == sc.BASE_FRAME and len(markers) == 22  # base, 3 x (arm, elbow, 4 rods), platform,
        tool = next(m["pose"]["position"] for m in markers if m["type"] == 2 and m["scale"]["x"] == sc.TOOL_BALL)
        theta = states[(head["stamp"]["sec"], head["stamp"]["nanosec"])]  # tool, goal (deleted)
        want = kin.forward(np.array(theta)) + np.asarray(robot.geometry.tool_offset)
        # the same forward kinematics of the same doubles, read back from CDR: equal to rounding
        np.testing.assert_allclose([tool["x"], tool["y"], tool["z"]], want, rtol=0, atol=1e-12)

    data = mcap.read_bytes()
    cut = int(np.random.default_rng(14).integers(len(data) // 4, len(data)))
    killed = tmp_path / "killed"
    killed.mkdir()
    (killed / "killed_0.mcap").write_bytes(data[:cut])
    rec = reindex(killed)
    again = _foxglove_read(killed / "killed_0.mcap")
    assert {t: v["count"] for t, v in again["topics"].items() if v["count"]} == rec.topics
    assert again["statistics"]["messages"] == rec.messages == read_bag(killed).info.message_count
