"""System tests of the node suite: real processes over DDS (own ROS domain, localhost discovery).

* lockstep over DDS gives the in-process ``delta run`` trajectory;
* ``delta sim`` + ``delta target`` reaches a target; an unreachable one is refused (by the CLI
  before sending, and by the trajectory node when another publisher sends it) and the robot
  does not move; a killed controller is noticed and the plant holds; SIGTERM stops everything;
* ``--single-process`` runs the same suite on one executor.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Point, PointStamped
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from delta_bringup_scripts.bringup import (
    SUITE,
    SuiteConfig,
    pipeline_links,
    start_processes,
    suite_parameters,
    wait_connected,
    write_params_file,
)
from delta_bringup_scripts.cli_process import DeltaProcess, run_delta
from delta_bringup_scripts.supervisor import Supervisor
from delta_control.scenarios import run_scenario
from delta_description.ros import interfaces as ifc
from delta_description.ros.convert import joint_state_arrays

BIN = Path(sys.executable).parent
pytestmark = pytest.mark.system


class Probe:
    """A test-side node in its own context that records what the suite publishes."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("test_probe", context=self.context)
        self.states: dict[int, np.ndarray] = {}
        self.commands: dict[int, np.ndarray] = {}
        self.ee: list[np.ndarray] = []
        self.status: list[str] = []
        n = self.node
        self.sub_states = n.create_subscription(JointState, ifc.JOINT_STATES, self._state, ifc.CONTROL_QOS)
        self.sub_commands = n.create_subscription(JointState, ifc.JOINT_COMMAND, self._command, ifc.CONTROL_QOS)
        self.start = n.create_client(Trigger, ifc.PLANT_START)
        n.create_subscription(PointStamped, ifc.EE_POSITION,
                              lambda m: self.ee.append(np.array([m.point.x, m.point.y, m.point.z])), ifc.CONTROL_QOS)
        n.create_subscription(String, ifc.MOTION_STATUS, lambda m: self.status.append(m.data), ifc.LATCHED_QOS)
        self.pub_target = n.create_publisher(Point, ifc.TARGET, ifc.GOAL_QOS)

    def start_plant(self, timeout_s: float = 60.0) -> None:
        """Wait until the probe is matched with the plant's and the controller's publishers, then
        start the (paused) plant through its service."""
        ok = self.spin(timeout_s, until=lambda: self.sub_states.get_publisher_count() >= 1
                       and self.sub_commands.get_publisher_count() >= 1 and self.start.service_is_ready())
        assert ok, "probe did not match the suite's publishers"
        future = self.start.call_async(Trigger.Request())
        assert self.spin(30.0, until=future.done)
        assert future.result().success

    def _state(self, m: JointState) -> None:
        t, q, _, _ = joint_state_arrays(m)
        self.states[t] = q

    def _command(self, m: JointState) -> None:
        t, _, _, e = joint_state_arrays(m, need="e")
        self.commands[t] = e

    def spin(self, seconds: float, until: object = None) -> bool:
        end = time.monotonic() + seconds
        executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)
        try:
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
                if callable(until) and until():
                    return True
        finally:
            executor.remove_node(self.node)
        return False

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def probe(ros_env: dict[str, str]) -> Iterator[Probe]:
    p = Probe()
    yield p
    p.close()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _delta(env: dict[str, str], *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return run_delta(args, env, timeout)


def test_lockstep_over_dds_equals_in_process_run(ros_env: dict[str, str], probe: Probe) -> None:
    """thesis-circle with MPC (preview over the wire), first 700 steps: measured angles equal to 1e-9."""
    ref = run_scenario("thesis-circle", "mpc", short=True)
    n = 700
    params = suite_parameters(SuiteConfig(controller="mpc", scenario="thesis-circle", scenario_short=True,
                                          max_steps=n, start_paused=True))
    assert params["trajectory_node"]["preview_steps"] > 0
    with Supervisor(ros_env) as sup:
        start_processes(sup, write_params_file(params))
        wait_connected(probe.node, pipeline_links("torque", True), [s.name for s in SUITE], 60.0, sup)
        probe.start_plant()  # once the probe hears the plant and the controller: no sample can be missed
        probe.spin(120.0, until=lambda: len(probe.commands) >= n)
    ks = np.arange(n) * 1_000_000
    assert all(k in probe.states for k in ks) and all(k in probe.commands for k in ks)
    q = np.array([probe.states[k] for k in ks])
    u = np.array([probe.commands[k] for k in ks])
    np.testing.assert_allclose(q, ref.log.theta_measured[:n], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(u, ref.log.command[:n], rtol=0.0, atol=1e-8)
    # the robot really moved along the circle's ramp (not a trivially equal hold)
    assert np.abs(q[-1] - q[0]).max() > 0.01


def test_sim_target_refusal_crash_and_shutdown(ros_env: dict[str, str], probe: Probe) -> None:
    sim = DeltaProcess(["sim"], ros_env)
    try:
        sim.expect("Ctrl-C to stop", 90.0)
        pids = sim.pids()
        assert set(pids) == {s.name for s in SUITE}

        out = _delta(ros_env, "target", "0.05", "0.05", "-0.7", "--timeout", "90")
        assert out.returncode == 0, out.stdout + out.stderr
        line = next(x for x in out.stdout.splitlines() if "arrived" in x)
        err_mm = float(line.split("final error")[1].split()[0])
        assert err_mm < 1.0

        # Refused by the CLI before anything is sent.
        out = _delta(ros_env, "target", "0", "0", "-2")
        assert out.returncode == 2
        assert "unreachable" in out.stderr and "misses by" in out.stderr

        # Refused by the trajectory node when another publisher sends it; the robot holds.
        assert probe.spin(10.0, until=lambda: len(probe.ee) > 10)
        probe.spin(2.0)  # take the backlog queued while the probe was not spinning
        probe.status.clear()
        for goal in (Point(x=0.0, y=0.0, z=-2.0), Point(x=math.nan, y=0.0, z=-0.7)):
            while probe.pub_target.get_subscription_count() < 1:
                probe.spin(0.1)
            probe.pub_target.publish(goal)
        assert probe.spin(10.0, until=lambda: sum(s.startswith("rejected") for s in probe.status) >= 2)
        rejected = [s for s in probe.status if s.startswith("rejected")]
        assert "misses by" in rejected[0] and "not finite" in rejected[1]
        probe.ee.clear()
        probe.spin(1.5)
        assert len(probe.ee) > 10  # still running
        ee = np.array(probe.ee)
        assert np.abs(ee - [0.05, 0.05, -0.7]).max() < 1e-3  # still at the last accepted target
        assert np.ptp(ee, axis=0).max() < 1e-4  # and holding there (encoder resolution)

        # A crashed controller is noticed; the plant holds (simulated time stops).
        before = len(sim.lines)
        os.kill(pids["controller_node"], signal.SIGKILL)
        sim.expect("controller silent", 10.0, start=before)
        sim.expect(re.escape("controller_node (pid"), 10.0, start=before)
        assert _alive(pids["plant_node"]) and _alive(pids["trajectory_node"])
    finally:
        code = sim.stop(signal.SIGTERM)
    assert code == 0
    assert "delta sim: stopped" in sim.lines[-1]
    time.sleep(0.5)
    assert not [n for n, pid in pids.items() if _alive(pid)]


def test_single_process_suite_reaches_a_target(ros_env: dict[str, str]) -> None:
    sim = DeltaProcess(["sim", "--single-process", "--controller", "pdg"], ros_env)
    try:
        sim.expect("in one process", 60.0)
        out = _delta(ros_env, "target", "-0.05", "0.03", "-0.72", "--timeout", "90")
        assert out.returncode == 0, out.stdout + out.stderr
        assert "arrived" in out.stdout
    finally:
        code = sim.stop(signal.SIGINT)
    assert code == 0


# Wall-clock smoke test: on this 2-core VM a loaded moment (another process's burst, a VM stall
# over the 350 ms budget) can spoil one run (issue #12); one rerun, and the rerun must pass.
@pytest.mark.flaky(reruns=1)
def test_realtime_suite_closes_the_loop_in_the_plant(ros_env: dict[str, str], tmp_path: Path,
                                                     circle_bounds: Callable[..., tuple[float, float, float]]
                                                     ) -> None:
    """``delta sim --mode realtime`` (1 kHz): no controller node; the plant runs the controller on its
    wall clock with set-points looked up by stamp, sent ``lead_s`` = 0.2 s ahead; motions are planned
    off the node's streaming thread, so the set-points never run out while the circle is planned
    (~0.5 s of CPU at 1 kHz, more than the lead)."""
    sim = DeltaProcess(["sim", "--mode", "realtime", "--record", str(tmp_path)], ros_env)
    try:
        sim.expect("Ctrl-C to stop", 90.0)
        assert "controller ctc in the plant loop" in "\n".join(sim.lines)
        assert set(sim.pids()) == {"plant_node", "ik_node", "trajectory_node"}
        out = _delta(ros_env, "target", "0.05", "0.05", "-0.7", "--timeout", "60")
        assert out.returncode == 0, out.stdout + out.stderr + sim.tail()
        err_mm = float(re.search(r"final error ([0-9.]+) mm", out.stdout).group(1))  # type: ignore[union-attr]
        assert err_mm < 0.5
        out = _delta(ros_env, "circle", "--timeout", "60")
        m = re.search(r"over (\d+) samples: RMS ([0-9.]+) mm, median ([0-9.]+) mm, max ([0-9.]+) mm", out.stdout)
        assert out.returncode == 0 and m is not None, out.stdout + out.stderr
        n, rms, med, mx = int(m.group(1)), float(m.group(2)), float(m.group(3)), float(m.group(4))
        # realtime, 1 kHz, measured on the project VM (2026-12-15, load 3-7 from other agents, a
        # SCHED_FIFO driver emulator among them): median 0.036-0.060 mm, RMS 0.067-0.77 mm, max
        # 0.34-8.1 mm. Bounds: tests/conftest.py (twice the worst median; worst RMS / max plus one
        # 350 ms stall) on the 200 Hz figures of a full CI run while two other test suites shared the
        # 2 cores (median 1.17 mm, RMS 7.5 mm, max 70 mm), which 1 kHz stays under: this is a smoke
        # test of the wall-clock path; its precision is the quiet figure, shown by delta bench ros.
        med_max, rms_max, max_max = circle_bounds(1.17, 7.5, 70.0)
        assert n > 1000 and med < med_max and rms < rms_max and mx < max_max, out.stdout
    finally:
        code = sim.stop(signal.SIGINT)
    assert code == 0, sim.tail()
    bag = next(tmp_path.glob("delta_*"))
    # the trajectory node kept streaming while it planned the circle (~0.5 s of CPU at 1 kHz, more
    # than the 0.2 s lead; its log says how long it took): its set-point chunks (one per 50 ms) went
    # out at most 0.4 s apart (lead + one chunk + 0.15 s for a busy moment; 0.10 s measured quiet,
    # 0.29-0.32 s under load 3-8), or half the planning time on a machine so busy that planning took
    # longer. Planned on the node's executor, the stream stopped for the whole planning (measured:
    # 1.03 s at load 7, circle RMS 6.8 mm, max 72 mm)
    from delta_bringup_scripts.bag.reader import read_bag

    planned = re.search(r"accepted #\d+: circle: .* \(planned in ([0-9.]+) s\)", "\n".join(sim.lines))
    assert planned is not None, sim.tail()
    sent = np.array([c.publish_time_ns for c in read_bag(bag, [ifc.CARTESIAN_SETPOINT]).by_topic(
        ifc.CARTESIAN_SETPOINT)]) * 1e-9
    longest = float(np.diff(sent).max())
    assert sent.size > 100 and longest < max(0.4, 0.5 * float(planned.group(1))), (longest, planned.group(0))
    # the real-time bag analyses like a lockstep one: set-points interpolated at the plant's stamps
    out = _delta(ros_env, "analyze", str(bag), "--json", str(tmp_path / "a.json"))
    assert out.returncode == 0, out.stdout + out.stderr
    metrics = json.loads((tmp_path / "a.json").read_text())["metrics"]
    # (the bag also holds the 0.3 s target move, which the client's circle figure does not; its
    # RMS stays within the client's bound)
    assert metrics["rms_error_m"] < rms_max * 1e-3, (metrics["rms_error_m"], rms)


def test_crashed_plant_is_reported_by_the_controller(ros_env: dict[str, str], probe: Probe) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    messages: list[str] = []
    probe.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS,
                                   lambda m: messages.extend(s.message for s in m.status), 50)
    params = suite_parameters(SuiteConfig(controller="pdg"))
    with Supervisor(ros_env) as sup:
        start_processes(sup, write_params_file(params))
        wait_connected(probe.node, pipeline_links("torque", True), [s.name for s in SUITE], 60.0, sup)
        assert probe.spin(30.0, until=lambda: len(probe.commands) > 50)
        plant = next(c for c in sup.children if c.name == "plant_node")
        os.kill(plant.pid, signal.SIGKILL)
        t0 = time.monotonic()
        assert probe.spin(15.0, until=lambda: any("plant silent" in m for m in messages))
        assert time.monotonic() - t0 < 10.0
        assert all(c.alive() for c in sup.children if c.name != "plant_node")


@pytest.mark.parametrize(("override", "message"), [
    ("rate_hz:=-5.0", "rate_hz"),
    ("robot:=/nonexistent/robot.yaml", "cannot read robot description"),
    ("actuation:=hydraulic", "is not one of ['torque', 'motor']"),
])
def test_a_node_with_a_bad_parameter_refuses_to_start(ros_env: dict[str, str], override: str, message: str) -> None:
    out = subprocess.run([str(BIN / "delta_plant_node"), "--ros-args", "-p", override], env=ros_env,
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 2
    assert "plant_node: refusing to start" in out.stderr and message in out.stderr
