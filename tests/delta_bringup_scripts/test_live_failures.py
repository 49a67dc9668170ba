"""The live path as a new user meets it when something is wrong (real processes over DDS, own ROS
domain, localhost discovery):

* no suite running: every motion command fails within its ``--connect-timeout`` (exit 2, reason);
* SIGINT / SIGTERM end a waiting motion command cleanly (130 / 143, one line, no traceback);
* a goal of 1e308 m (and a duration of 2^31 s) is refused as such by the CLI and by the
  trajectory node, without a numpy warning anywhere;
* the controller node killed: every motion command is refused at once with the reason (exit 3);
* ``delta sim --respawn``: the controller killed in the middle of a move is restarted, simulated
  time stands still meanwhile, and the move completes where it should.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Point, PointStamped
from rclpy.context import Context
from rclpy.node import Node
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from delta_bringup_scripts.cli_process import DeltaProcess, delta_executable, run_delta
from delta_description.ros import interfaces as ifc
from delta_description.ros.convert import cartesian_setpoint_msg

pytestmark = pytest.mark.system

#: What must never appear in a command's output.
NOT_CLEAN = ("Traceback", "RuntimeWarning", "ExternalShutdownException")


class Probe:
    """A test-side node in its own context: hears statuses and the tool position, publishes goals."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("test_live_probe", context=self.context)
        self.status: list[str] = []
        self.ee: list[np.ndarray] = []
        n = self.node
        n.create_subscription(String, ifc.MOTION_STATUS, lambda m: self.status.append(m.data), ifc.LATCHED_QOS)
        n.create_subscription(PointStamped, ifc.EE_POSITION,
                              lambda m: self.ee.append(np.array([m.point.x, m.point.y, m.point.z])), ifc.CONTROL_QOS)
        self.pub_target = n.create_publisher(Point, ifc.TARGET, ifc.GOAL_QOS)
        self.pub_timed = n.create_publisher(MultiDOFJointTrajectory, ifc.TARGET_TIMED, ifc.GOAL_QOS)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)

    def spin(self, seconds: float, until: object = None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if callable(until) and until():
                return True
        return False

    def publish(self, pub: object, msg: object) -> None:
        assert self.spin(10.0, until=lambda: pub.get_subscription_count() >= 1)  # type: ignore[attr-defined]
        pub.publish(msg)  # type: ignore[attr-defined]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def probe(ros_env: dict[str, str]) -> Iterator[Probe]:
    p = Probe()
    yield p
    p.close()


def _clean(text: str) -> None:
    for bad in NOT_CLEAN:
        assert bad not in text, text


def _start_sim(env: dict[str, str], *args: str) -> tuple[DeltaProcess, dict[str, int]]:
    sim = DeltaProcess(["sim", *args], env)
    sim.expect("Ctrl-C to stop", 90.0)
    return sim, sim.pids()


def _stop_sim(sim: DeltaProcess) -> None:
    code = sim.stop(signal.SIGTERM)
    assert code == 0, sim.tail()
    assert "delta sim: stopped" in sim.lines[-1]


def test_no_suite_fails_fast_and_absurd_goals_are_refused_before_sending(ros_env: dict[str, str]) -> None:
    # Nothing runs on this session's domain now (the tests start their suites one at a time).
    t0 = time.monotonic()
    procs = {name: subprocess.Popen([delta_executable(), *args], env=ros_env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
             for name, args in [("target", ["target", "0.05", "0.05", "-0.7", "--connect-timeout", "2"]),
                                ("circle", ["circle", "--connect-timeout", "2"]),
                                ("huge", ["target", "1e308", "0", "-0.7"]),
                                ("long", ["target", "0", "0", "-0.7", "--duration", "1e308"])]}
    out = {name: p.communicate(timeout=60) for name, p in procs.items()}
    took = time.monotonic() - t0
    for name, p in procs.items():
        assert p.returncode == 2, (name, out[name])
        _clean(out[name][0] + out[name][1])
    for name in ("target", "circle"):
        assert "no trajectory node is listening on" in out[name][1]
        assert f"this ROS_DOMAIN_ID ({ros_env['ROS_DOMAIN_ID']})" in out[name][1]
    assert "error: unreachable: position = (1e+308, 0, -0.7) m (arm 1 misses by 1e+308 m)" in out["huge"][1]
    assert "--duration must be a positive number of seconds up to 60 (the longest move), got 1e+308" in out["long"][1]
    # 2 s of looking for the trajectory node, plus start-up (imports, node: ~1-2 s each, 4 at once on 2 cores)
    assert took < 20.0, took


def test_controller_down_refuses_motions_and_signals_end_commands(ros_env: dict[str, str], probe: Probe) -> None:
    sim, pids = _start_sim(ros_env)
    try:
        # A waiting command ends cleanly on SIGTERM (as `timeout` sends it) and on Ctrl-C.
        for sig, code, goal in ((signal.SIGTERM, 143, "0.03"), (signal.SIGINT, 130, "-0.03")):
            cmd = DeltaProcess(["target", goal, "0", "-0.7", "--duration", "6"], ros_env)
            cmd.expect(r"delta target: accepted #\d+", 30.0)
            assert cmd.stop(sig, timeout_s=10.0) == code, cmd.tail()
            assert f"delta target: {'stopped (SIGTERM)' if code == 143 else 'interrupted (SIGINT)'}" in cmd.lines
            _clean("\n".join(cmd.lines))

        # Absurd goals from another publisher: refused by the trajectory node, naming the value.
        huge = cartesian_setpoint_msg(0, 0, np.array([0.0, 0.0, -0.7]), np.zeros(3), np.zeros(3))
        huge.points[0].time_from_start.sec = 2**31 - 1
        probe.publish(probe.pub_target, Point(x=1e308, y=0.0, z=-0.7))
        probe.publish(probe.pub_timed, huge)
        assert probe.spin(10.0, until=lambda: sum("1e+308" in s or "longer than" in s for s in probe.status) >= 2)
        rejected = [s for s in probe.status if s.startswith("rejected")]
        assert any("target [1e+308, 0.0, -0.7]: unreachable: position = (1e+308, 0, -0.7) m (arm 1 misses by "
                   "1e+308 m)" in s for s in rejected), rejected
        assert any("is longer than the longest move, 60 s" in s for s in rejected), rejected

        # The controller crashes: simulated time stops; every motion is refused with the reason.
        before = len(sim.lines)  # (a busy moment earlier may have logged a stall and its end)
        os.kill(pids["controller_node"], signal.SIGKILL)
        sim.expect("the control loop stopped: simulated time has stood still", 15.0, start=before)
        t0 = time.monotonic()
        commands = [["target", "0", "0", "-0.7"], ["circle"], ["home"], ["pick-place"]]
        procs = [subprocess.Popen([delta_executable(), *c], env=ros_env, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True) for c in commands]
        outs = [p.communicate(timeout=60)[0] for p in procs]
        took = time.monotonic() - t0
        for c, p, text in zip(commands, procs, outs, strict=True):
            assert p.returncode == 3, (c, text)
            m = re.search(rf"delta {c[0]}: rejected #\d+: .*: the control loop is not running: simulated time has "
                          r"stood still at t = ([0-9.]+) s for ([0-9.]+) s: (.*)", text)
            assert m is not None, text
            # the plant's own words once its command_timeout_s (1 s) has passed, else the node's guess
            assert ("controller silent" in m.group(3) or "is the controller node running?" in m.group(3)), text
            _clean(text)
        # four command start-ups at once on 2 cores (~2 s each alone); no waiting on the robot
        assert took < 20.0, took
        _clean("\n".join(sim.lines))
    finally:
        _stop_sim(sim)


def test_respawned_controller_finishes_the_move(ros_env: dict[str, str], probe: Probe) -> None:
    sim, pids = _start_sim(ros_env, "--respawn")
    goal = np.array([0.06, 0.0, -0.7])
    try:
        assert probe.spin(20.0, until=lambda: len(probe.ee) > 10)
        start = probe.ee[-1].copy()
        # 6 s of simulated motion: lockstep runs at up to ~2x real time here, and the probe must see it mid-move
        cmd = DeltaProcess(["target", *(str(c) for c in goal), "--duration", "6", "--timeout", "120"], ros_env)
        cmd.expect(r"delta target: accepted #\d+", 30.0)
        # kill it in the middle: once the tool has covered a fifth of the way
        span = float(np.linalg.norm(goal - start))
        assert probe.spin(60.0, until=lambda: np.linalg.norm(probe.ee[-1] - start) > 0.2 * span)
        os.kill(pids["controller_node"], signal.SIGKILL)
        probe.spin(0.2)
        at_kill = float(np.linalg.norm(probe.ee[-1] - start))
        assert 0.2 * span < at_kill < 0.9 * span, (at_kill, span)  # really mid-move
        m = sim.expect(r"controller_node \(pid \d+\) exited with code -9; restarted \(1 of 5\)", 15.0)
        assert m is not None
        code = cmd.proc.wait(timeout=120)
        cmd.stop()
        text = "\n".join(cmd.lines)
        assert code == 0, text + sim.tail()
        assert "the control loop stopped: simulated time has stood still" in text
        assert "the control loop runs again" in text
        err_mm = float(re.search(r"arrived in [0-9.]+ s wall; final error ([0-9.]+) mm", text).group(1))  # type: ignore[union-attr]
        assert err_mm < 1.0  # the arrival tolerance (--tolerance 1 mm); lockstep arrivals measure ~0.01 mm
        _clean(text)
        new_pid = sim.pids()["controller_node"]
        assert new_pid != pids["controller_node"]
        os.kill(new_pid, 0)  # the restarted controller is alive
        # the robot is where it was sent, and holds there
        probe.spin(2.0)  # take the backlog queued while the probe was not spinning (depth 1000)
        probe.ee.clear()
        assert probe.spin(5.0, until=lambda: len(probe.ee) > 20)
        ee = np.array(probe.ee)
        assert float(np.abs(ee - goal).max()) < 1e-3  # the arrival tolerance
        assert float(np.ptp(ee, axis=0).max()) < 1e-4  # holding (encoder resolution)
        _clean("\n".join(sim.lines))
    finally:
        _stop_sim(sim)


def test_respawn_is_lockstep_only(ros_env: dict[str, str]) -> None:
    out = run_delta(["sim", "--respawn", "--mode", "realtime"], ros_env, 60.0)
    assert out.returncode == 2
    assert "--respawn needs lockstep (got --mode realtime)" in out.stderr
    _clean(out.stdout + out.stderr)
