"""'fastest' over DDS (real processes, own ROS domain, lockstep): ``delta target --fastest`` arrives
faster than the automatic timing would take; a fastest goal beyond a joint limit is refused by the
trajectory node with the joint, the value and by how much, and the robot keeps its course; then
``delta pick-place --fastest`` is accepted at the time-optimal timing and tracked.
"""

from __future__ import annotations

import re
import signal

import pytest

from delta_bringup_scripts.cli_process import DeltaProcess, run_delta

pytestmark = pytest.mark.system


def test_fastest_goal_refusal_and_pick_place_over_dds(ros_env: dict[str, str]) -> None:
    sim = DeltaProcess(["sim"], ros_env)
    try:
        sim.expect("Ctrl-C to stop", 90.0)
        out = run_delta(["target", "0.05", "0.05", "-0.7", "--fastest", "--timeout", "90"], ros_env, 120.0)
        assert out.returncode == 0, out.stdout + out.stderr
        # 71 mm from the start (0, 0, -0.689): the automatic timing (half the tool speed limit,
        # quintic) takes 0.3 s; the time-optimal one ~0.17 s (the 10 ms smoothing included)
        took = float(re.search(r"in (\d+\.\d+) s, starting", out.stdout).group(1))  # type: ignore[union-attr]
        assert 0.1 < took < 0.25, out.stdout
        assert "arrived" in out.stdout

        # shoulder_1 would go to -0.755 rad, beyond joint_min_rad = -0.7: no timing helps
        out = run_delta(["target", "0.3", "0", "-0.45", "--fastest"], ros_env, 60.0)
        assert out.returncode == 3, out.stdout + out.stderr
        assert re.search(r"joint limit exceeded: shoulder_1 = -0\.75\d+ rad .* by 0\.05\d+ rad", out.stdout)

        out = run_delta(["pick-place", "--fastest", "--timeout", "120"], ros_env, 150.0)
        assert out.returncode == 0, out.stdout + out.stderr
        # the cycle (two legs and the 0.1 s dwell) in ~1.3 s instead of 1.9 s at the fixed timing
        cycle = float(re.search(r"then (\d+\.\d+) s from", out.stdout).group(1))  # type: ignore[union-attr]
        assert cycle < 1.4, out.stdout
        rms_mm = float(re.search(r"RMS (\d+\.\d+) mm", out.stdout).group(1))  # type: ignore[union-attr]
        assert rms_mm < 0.1, out.stdout  # the in-process target, over DDS (lockstep: the same loop)
    finally:
        code = sim.stop(signal.SIGTERM)
    assert code == 0
