"""Re-targeting and conveyor picking over DDS (real processes, own ROS domain, lockstep):

* ``delta target --now`` in the middle of a timed move replaces it: the set-point stream on
  ``/delta/cartesian_setpoint`` has no step in position, velocity or acceleration at the switch
  (beyond what the jerk bound allows per tick), and the tool arrives at the new goal;
* ``delta conveyor``: items announced on ``/delta/conveyor/items`` are picked; during the pick
  dwells the measured tool stays within 0.1 mm of the item (the issue's target, ctc at 0.2 m/s).
"""

from __future__ import annotations

import re
import signal
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from trajectory_msgs.msg import MultiDOFJointTrajectory

from delta_bringup_scripts.cli_process import DeltaProcess
from delta_description.ros import interfaces as ifc
from delta_description.ros.convert import cartesian_setpoint_arrays

pytestmark = pytest.mark.system

DT = 1e-3
#: the online planner's jerk bound is acceleration / 20 ms; its acceleration box on the thesis robot
#: stays below 20 m/s^2 (joint acceleration limit 60 rad/s^2 through the Jacobian), so 1000 m/s^3
JERK_BOUND = 1000.0


class SetpointProbe:
    """Records every Cartesian set-point sample by its stamp."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("test_conveyor_probe", context=self.context)
        self.samples: dict[int, np.ndarray] = {}

        def on_sp(m: MultiDOFJointTrajectory) -> None:
            t, off, p, v, a = cartesian_setpoint_arrays(m)
            for j in range(len(off)):  # the last chunk's samples win (a re-sent stamp replaces)
                self.samples[int(t + off[j])] = np.concatenate([p[j], v[j], a[j]])

        self.node.create_subscription(MultiDOFJointTrajectory, ifc.CARTESIAN_SETPOINT, on_sp, ifc.CONTROL_QOS)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)  # while the test waits for processes
        self.thread.start()

    def _spin(self) -> None:
        while self.running:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_preempting_target_and_conveyor_over_dds(ros_env: dict[str, str]) -> None:
    sim = DeltaProcess(["sim"], ros_env)
    probe = SetpointProbe()
    try:
        sim.expect("Ctrl-C to stop", 90.0)
        # a long move, so that the preempting goal arrives in its middle however fast the loop runs here
        # (lockstep runs at up to ~2x real time here; starting the next client takes 2-3 s of wall time)
        move = DeltaProcess(["target", "0.15", "0.0", "-0.7", "--duration", "12", "--no-wait"], ros_env)
        move.expect(r"accepted #\d+: target", 30.0)
        assert move.proc.wait(timeout=30) == 0
        now = DeltaProcess(["target", "-0.1", "0.05", "-0.68", "--now", "--timeout", "120"], ros_env)
        m = now.expect(r"accepted #\d+: target \[-0.1, 0.05, -0.68\] m now: from t = ([0-9.]+) s at ([0-9.]+) m/s, "
                       r"[0-9.]+ s jerk-limited, 1 motion\(s\) replaced", 30.0)
        k_switch, speed = round(float(m.group(1)) / DT), float(m.group(2))
        assert speed >= 0.001  # it replaced a moving set-point (a 12 s quintic is slow at first)
        assert now.proc.wait(timeout=120) == 0, now.tail()
        now.stop()
        assert re.search(r"arrived in [0-9.]+ s wall; final error 0\.0[0-9]+ mm", "\n".join(now.lines))
        time.sleep(1.0)
        keys = [round((k_switch + j) * DT * 1e9) for j in range(-3, 4)]
        assert all(k in probe.samples for k in keys), (k_switch, len(probe.samples), min(probe.samples, default=None),
                                                       max(probe.samples, default=None))
        x = np.array([probe.samples[k] for k in keys])
        dx = np.abs(np.diff(x, axis=0))
        vmax, amax = np.abs(x[:, 3:6]).max(), np.abs(x[:, 6:]).max()
        assert dx[:, 6:].max() <= JERK_BOUND * DT  # acceleration: no step
        assert dx[:, 3:6].max() <= amax * DT + 0.5 * JERK_BOUND * DT**2  # velocity
        assert dx[:, :3].max() <= vmax * DT + 0.5 * amax * DT**2  # position
        conv = DeltaProcess(["conveyor", "--items", "1", "--timeout", "240"], ros_env)
        assert conv.proc.wait(timeout=240) == 0, conv.tail()
        conv.stop()
        text = "\n".join(conv.lines)
        assert "1 picked, 0 missed of 1" in text, text
        m = re.search(r"pick dwells over (\d+) samples: RMS ([0-9.]+) mm, max ([0-9.]+) mm", text)
        assert m is not None, text
        assert int(m.group(1)) >= 50 and float(m.group(3)) <= 0.1, text  # 101 ticks in the dwell; most arrive
        assert "Traceback" not in text + "\n".join(sim.lines)
    finally:
        probe.close()
        assert sim.stop(signal.SIGTERM) == 0, sim.tail()
