"""System tests of the hardware path: ``delta hw`` against the driver emulator over a pseudo-terminal.

* a new user's session: ``delta driver-emulator``, ``delta hw --port <printed device>``, ``delta
  target`` arrives, ``delta circle`` tracks within the stated tolerance, Ctrl-C leaves the drivers
  disabled;
* faults injected through the emulator's API while the stack runs: each is reported on
  ``/diagnostics``, the robot stays put (no NaN, no command reaches the drivers while the link is
  down or a driver is faulted) and link faults recover by themselves.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import JointState

from delta_bringup_scripts.bag.reader import read_bag
from delta_bringup_scripts.cli_process import DeltaProcess, run_delta
from delta_description import load_robot
from delta_description.ros import interfaces as ifc
from delta_sim.hardware import protocol as P
from delta_sim.hardware.emulator import DriverEmulator

BIN = Path(sys.executable).parent
pytestmark = pytest.mark.system
#: Tracking of the circle over the emulated hardware (delta hw defaults: computed torque in the
#: bridge's loop, motor actuation, 250 Hz, moves >= 0.6 s), approach included, as this test runs
#: it (recording). Measured on the project VM (2026-12-14): with the recorder (7 runs) median
#: 0.18-1.34 mm, RMS 0.37-5.0 mm, max 3.0-20 mm; without it (5 runs) median 0.09-0.20 mm, RMS
#: 0.17-0.93 mm. The recorder's CPU (2 cores shared by the emulator, three nodes and the recorder)
#: is what spreads it: issue #12 (the live path) is about that. One outlier of 104 mm RMS was
#: seen in ~15 runs (also with the code before the #11 restructuring: 28 mm RMS in 4 runs). In a
#: full CI run with two other test suites sharing the cores: median 0.72, RMS 6.1, max 40 mm.
#: Bounds: tests/conftest.py (twice the worst median; worst RMS / max plus one 350 ms VM stall).
CIRCLE_MEASURED_WORST_MM = (1.34, 6.1, 40.0)  # median, RMS, max


def _delta(env: dict[str, str], *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return run_delta(args, env, timeout)


# Wall-clock smoke test: on this 2-core VM a loaded moment (another process's burst, a VM stall
# over the 350 ms budget) can spoil one run (issue #12); one rerun, and the rerun must pass.
@pytest.mark.flaky(reruns=1)
def test_new_user_session_target_and_circle(ros_env: dict[str, str], tmp_path: Path,
                                            circle_bounds: Callable[..., tuple[float, float, float]]) -> None:
    median_mm, rms_mm, max_mm = circle_bounds(*CIRCLE_MEASURED_WORST_MM)
    link = os.path.join(tempfile.gettempdir(), f"ttyDELTA-test-{os.getpid()}")
    emu = DeltaProcess(["driver-emulator", "--link", link], ros_env)
    hw: DeltaProcess | None = None
    try:
        device = emu.expect(r"driver boards on (\S+)", 30.0).group(1)
        assert device == link
        hw = DeltaProcess(["hw", "--port", device, "--record", str(tmp_path)], ros_env)
        hw.expect("Ctrl-C to stop", 120.0)
        out = _delta(ros_env, "target", "0.05", "0.05", "-0.7", "--timeout", "60")
        assert out.returncode == 0, out.stdout + out.stderr + hw.tail(30)
        err_mm = float(re.search(r"final error ([0-9.]+) mm", out.stdout).group(1))  # type: ignore[union-attr]
        assert err_mm < 0.5  # settled (0.3 s inside the 1 mm tolerance); measured 0.02-0.1 mm
        out = _delta(ros_env, "circle", "--timeout", "60")
        assert out.returncode == 0, out.stdout + out.stderr
        m = re.search(r"over (\d+) samples: RMS ([0-9.]+) mm, median ([0-9.]+) mm, max ([0-9.]+) mm", out.stdout)
        assert m is not None, out.stdout
        n, rms, med, mx = int(m.group(1)), float(m.group(2)), float(m.group(3)), float(m.group(4))
        assert n > 1000 and med < median_mm and rms < rms_mm and mx < max_mm, \
            out.stdout + hw.tail() + emu.tail()
        # (a VM stall can briefly delay the status stream: reported and recovered; no latched fault)
        assert not any(("driver fault" in x or "mismatch" in x) for x in hw.lines), "\n".join(hw.lines)
        assert hw.stop() == 0
        hw = None
        emu.expect(r"state DISABLED", 10.0)  # a clean shutdown disables (brakes) the drivers
    finally:
        if hw is not None:
            hw.stop()
        assert emu.stop() == 0
    assert not os.path.exists(link)
    # the session was recorded: the bridge's readings and the commands it applied
    bag = read_bag(next(tmp_path.glob("delta_*")))
    assert bag.info.complete
    assert bag.info.topics["/delta/joint_states"].count > 2000
    assert bag.info.topics["/delta/motor_command"].count > 2000


# Wall-clock smoke test: on this 2-core VM a loaded moment (another process's burst, a VM stall
# over the 350 ms budget) can spoil one run (issue #12); one rerun, and the rerun must pass.
@pytest.mark.flaky(reruns=1)
def test_controller_node_path_reaches_a_target(ros_env: dict[str, str]) -> None:
    """``delta hw --controller-node``: the loop closed over DDS (PD + gravity, torque actuation)
    still drives the robot to a target; measured 0.3 mm final error, circle ~10 mm RMS."""
    emu = DriverEmulator(load_robot("thesis_delta")).start()
    hw = DeltaProcess(["hw", "--port", emu.device, "--controller-node"], ros_env)
    try:
        hw.expect("Ctrl-C to stop", 120.0)
        assert "controller pdg, torque actuation" in "\n".join(hw.lines)
        out = _delta(ros_env, "target", "0.05", "0.05", "-0.7", "--timeout", "60")
        assert out.returncode == 0, out.stdout + out.stderr + hw.tail()
        assert not any("fault" in x for x in hw.lines), hw.tail()
    finally:
        code = hw.stop()
        emu.stop()
    assert code == 0, hw.tail()


class DiagProbe:
    """Records /diagnostics of the plant node and the joint states, in its own context."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("test_hw_probe", context=self.context)
        self.diag: list[tuple[float, int, str]] = []
        self.states: list[np.ndarray] = []
        self.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._diag, 50)
        self.node.create_subscription(JointState, ifc.JOINT_STATES,
                                      lambda m: self.states.append(np.array(m.position)), ifc.CONTROL_QOS)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _diag(self, m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name == "delta: plant":
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                self.diag.append((time.monotonic(), level, st.message))

    def spin_until(self, cond: object, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if callable(cond) and cond():
                return True
        return False

    def saw(self, level: int, text: str, since: float) -> bool:
        return any(t >= since and lv == level and text in msg for t, lv, msg in self.diag)

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def stack(ros_env: dict[str, str]) -> Iterator[tuple[DriverEmulator, DeltaProcess, DiagProbe]]:
    emu = DriverEmulator(load_robot("thesis_delta")).start()
    probe = DiagProbe()
    hw = DeltaProcess(["hw", "--port", emu.device], ros_env)
    try:
        hw.expect("Ctrl-C to stop", 120.0)
        assert probe.spin_until(lambda: len(probe.states) > 50, 30.0)
        yield emu, hw, probe
    finally:
        code = hw.stop()
        probe.close()
        emu.stop()
        assert code == 0, hw.tail(30)


def test_faults_over_the_stack_are_reported_and_safe(stack: tuple[DriverEmulator, DeltaProcess, DiagProbe]) -> None:
    emu, hw, probe = stack
    start = emu.true_theta()

    def still() -> bool:
        return bool(np.abs(emu.true_theta() - start).max() < 0.02)

    # 1. silent driver: the bridge stops commanding, the drivers' watchdog holds, then recovery
    t = time.monotonic()
    emu.set_silent(True)
    assert probe.spin_until(lambda: probe.saw(2, "no status from the drivers", t), 5.0), probe.diag[-5:]
    assert probe.spin_until(lambda: emu.state == P.DriverState.WATCHDOG, 5.0)
    probe.spin_until(None, 0.5)
    assert not [c for c in emu.stats.command_times if c > t + 0.2]  # nothing after the status timeout
    emu.set_silent(False)
    t = time.monotonic()
    assert probe.spin_until(lambda: probe.saw(0, "running", t) and emu.state == P.DriverState.ENABLED, 10.0)
    assert still()

    # 2. corrupt bytes both ways: counted, reported, robot holds
    t = time.monotonic()
    emu.set_link_faults("both", bit_flip_rate=2e-3, duplicate_rate=1e-3)
    assert probe.spin_until(lambda: probe.saw(1, "link errors", t) or probe.saw(2, "", t), 6.0), probe.diag[-5:]
    emu.clear_faults()
    assert probe.spin_until(lambda: probe.diag and probe.diag[-1][1] == 0, 10.0), probe.diag[-5:]
    assert still()

    # 3. the port disappears and comes back
    t = time.monotonic()
    emu.unplug()
    assert probe.spin_until(lambda: probe.saw(2, "lost", t), 5.0), probe.diag[-5:]
    probe.spin_until(None, 0.5)
    emu.replug()
    t = time.monotonic()
    assert probe.spin_until(lambda: probe.saw(0, "running", t), 10.0), probe.diag[-5:]
    assert still()

    # 4. a driver fault latches: reported, nothing is commanded any more, readings stay finite
    t = time.monotonic()
    emu.set_motor_fault(2, P.MotorFlag.OVER_CURRENT)
    assert probe.spin_until(lambda: probe.saw(2, "driver fault: joint 3: over-current", t), 5.0), probe.diag[-5:]
    n = emu.stats.commands_applied
    probe.spin_until(None, 1.0)
    assert emu.stats.commands_applied == n and emu.state == P.DriverState.FAULTED
    assert all(np.isfinite(q).all() for q in probe.states[-100:])
    assert hw.proc.poll() is None  # no crash anywhere
    assert math.isfinite(float(np.abs(emu.true_theta()).max()))


@pytest.mark.parametrize(("overrides", "text"), [
    ({"time_mode": "lockstep"}, "real time only"),
    ({"serial.direction": [1.0, 0.5, 1.0]}, "+1 or -1"),
    ({"serial.port": ""}, "port"),
])
def test_serial_backend_refuses_bad_parameters(ros_env: dict[str, str], overrides: dict[str, object],
                                               text: str) -> None:
    """The plant node refuses lockstep, bad directions and a missing port before touching any device."""
    from rclpy.parameter import Parameter

    from delta_description.errors import ParameterError
    from delta_sim.nodes.plant_node import PlantNode

    params = {"backend": "serial", "time_mode": "realtime", "serial.port": "/nonexistent/ttyDELTA", **overrides}
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(ParameterError, match=re.escape(text)):
            PlantNode(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()], context=ctx)
    finally:
        rclpy.shutdown(context=ctx)
