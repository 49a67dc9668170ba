"""The motion commands' logic without a running suite: when the client stops waiting (injected
times), which crashed nodes ``delta sim --respawn`` restarts, the refusals the CLI makes before it
sends anything, and the tracking error the commands print (no DDS involved); and the client over
DDS with a publisher process: it takes every tool sample of a fast stream and its service calls
are answered."""

from __future__ import annotations

import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from delta_bringup_scripts.bringup import SuiteConfig
from delta_bringup_scripts.cli import main
from delta_bringup_scripts.commands._motion import LoopProgress, Watch, tracking_error
from delta_bringup_scripts.commands.sim import MAX_RESPAWNS, check_respawn, respawn_refusal
from delta_description.errors import InputError


def test_progress_waits_while_the_loop_runs() -> None:
    p = LoopProgress(stall_timeout_s=15.0, now_s=0.0)
    for i in range(1, 100):  # set-points every 10 ms (a realtime chunk), for 1 s
        p.setpoint(0.01 * i)
        assert p.give_up(0.01 * i) is None
    assert p.status("accepted #2: target ...", 1.0) is None and p.status("idle", 1.0) is None


def test_progress_gives_up_after_the_stall_timeout() -> None:
    p = LoopProgress(stall_timeout_s=15.0, now_s=0.0)
    note = p.status("stalled: simulated time has stood still at t = 2.000 s for 1.0 s: ...", 3.0)
    assert note == ("the control loop stopped: simulated time has stood still at t = 2.000 s for 1.0 s: ...; "
                    "waiting up to 15 s for it to run again")
    assert p.status("stalled: again", 4.0) is None  # said once
    assert p.give_up(18.0) is None  # 15 s after the stall notice, not after the last set-point
    why = p.give_up(18.01)
    assert why == ("the control loop stopped (simulated time has stood still at t = 2.000 s for 1.0 s: ...) and did "
                   "not run again within 15 s")


def test_progress_goes_on_when_the_loop_resumes() -> None:
    p = LoopProgress(stall_timeout_s=15.0, now_s=0.0)
    p.setpoint(2.0)
    p.status("stalled: the controller is gone", 3.0)
    assert p.status("resumed: the control loop runs again after 4.2 s", 7.2) == "the control loop runs again"
    # the silence of set-points counts from the resumption, not from before the stall
    assert p.give_up(7.2 + 15.0) is None
    assert p.give_up(7.2 + 15.1) is not None


def test_progress_notices_silent_setpoints() -> None:
    p = LoopProgress(stall_timeout_s=5.0, now_s=0.0)
    p.setpoint(1.0)
    assert p.give_up(6.0) is None
    assert p.give_up(6.5) == "no set-point from the trajectory node for 5.5 s (is it running?)"


MS = 1_000_000  # ns


def _circle(t_ns: np.ndarray) -> np.ndarray:
    """A tool path (m) at ``t_ns``: 0.1 m radius, 0.5 Hz, so linear interpolation over 1 ms errs by
    h^2 |p''| / 8 = (1e-3)^2 * 0.1 * pi^2 / 8 = 1.234e-7 m at most (plus terms of order h^3 |p'''|, ~3e-10:
    the bounds of 1.3e-7 below)."""
    w = 2.0 * np.pi * 0.5 * t_ns * 1e-9
    return np.stack([0.1 * np.cos(w), 0.1 * np.sin(w), np.full_like(w, -0.7)], axis=1)


def test_tracking_error_lockstep_counts_the_periods_it_missed() -> None:
    ticks = np.arange(1, 3001) * MS  # 3 s at 1 kHz, shared stamps (lockstep)
    desired = _circle(ticks)
    offset = np.array([3e-5, 0.0, -4e-5])  # 0.05 mm
    w = Watch(desired={int(t): p for t, p in zip(ticks, desired, strict=True)})
    w.ee = {int(t): p + offset for t, p in zip(ticks, desired, strict=True)}
    rms, med, mx, n, span = tracking_error(w, since_ns=0)
    assert (n, span) == (3000, 3000)  # every tick, shared stamps: exact
    assert rms == pytest.approx(5e-5, rel=1e-9) and med == pytest.approx(5e-5, rel=1e-9) and mx == pytest.approx(5e-5)
    for t in ticks[1000:2000]:  # a client that fell behind for 1 s
        del w.ee[int(t)]
    assert tracking_error(w, since_ns=0)[3:] == (2000, 3000)
    assert tracking_error(w, since_ns=int(ticks[2500]))[3:] == (499, 499)  # after tick 2501 ms


def test_tracking_error_realtime_interpolates_the_setpoint_at_each_reading() -> None:
    ticks = np.arange(0, 2001) * MS  # the set-point grid
    rng = np.random.default_rng(7)
    # the plant's own stamps, jittered: reading j in [10 + j, 11 + j) ms, between two set-points
    readings = ticks[10:1990] + rng.integers(0, MS, ticks[10:1990].size)
    w = Watch(desired={int(t): p for t, p in zip(ticks, _circle(ticks), strict=True)})
    w.ee = {int(t): p for t, p in zip(readings, _circle(readings), strict=True)}
    _, _, mx, n, span = tracking_error(w, since_ns=0)
    # one reading per period; the span counts the ticks from the first reading (in [10, 11) ms) to
    # the last (in [1989, 1990) ms): 1979, or 1980 if the first fell on 10 ms, against n = 1980
    assert n == readings.size and abs(span - n) <= 1
    assert mx < 1.3e-7  # the interpolation's own error on this path (see _circle)
    for t in readings[::2]:  # every other reading lost
        del w.ee[int(t)]
    rms2, _, _, n2, span2 = tracking_error(w, since_ns=0)
    # readings[1::2] stay: 1980 // 2 = 990, exactly. The span: the ticks from the first kept reading
    # (in [11, 12) ms) to the last (in [1989, 1990) ms), 1978 or 1979, against 2 * n2 = 1980. The RMS
    # is at most the interpolation's own error (see _circle)
    assert n2 == readings.size // 2 and abs(span2 - 2 * n2) <= 2 and rms2 < 1.3e-7
    for t in ticks[500:520]:  # 20 set-points missing: no reading between ticks 499 and 520 is compared
        del w.desired[int(t)]
    inside = sum(1 for t in w.ee if ticks[499] < t < ticks[520])
    # the kept readings in (499, 520) ms: odd j from 489 to 509, 10 or 11 of them (the first may fall on 499 ms)
    assert inside >= 8 and tracking_error(w, since_ns=0)[3] == n2 - inside


def test_respawn_restarts_the_controller_only() -> None:
    assert respawn_refusal("controller_node", -9, 0) is None
    assert respawn_refusal("controller_node", 1, MAX_RESPAWNS - 1) is None
    assert respawn_refusal("controller_node", -9, MAX_RESPAWNS) == (
        f"it was restarted {MAX_RESPAWNS} times already (at most {MAX_RESPAWNS})")
    assert respawn_refusal("controller_node", 2, 0) == "it refused to start (exit code 2): it would again"
    for name in ("plant_node", "trajectory_node", "ik_node", "recorder"):
        assert respawn_refusal(name, -9, 0) == "only controller_node is restarted (see delta sim --help)"


def test_respawn_is_refused_where_it_cannot_work() -> None:
    check_respawn(SuiteConfig(), single_process=False)  # lockstep, processes: fine
    with pytest.raises(InputError, match=r"--respawn needs lockstep \(got --mode realtime\)"):
        check_respawn(SuiteConfig(time_mode="realtime", controller_in_loop=True), single_process=False)
    with pytest.raises(InputError, match=r"--respawn restarts node processes: drop --single-process"):
        check_respawn(SuiteConfig(), single_process=True)


@pytest.mark.parametrize(("args", "message"), [
    (["target", "1e308", "0", "-0.7"], "unreachable: position = (1e+308, 0, -0.7) m (arm 1 misses by 1e+308 m)"),
    (["target", "--", "0", "0", "-1e308"], "unreachable: position = (0, 0, -1e+308) m"),  # (argparse: -1e308 after --)
    (["target", "0", "0", "-0.7", "--duration", "1e308"],
     "--duration must be a positive number of seconds up to 60 (the longest move), got 1e+308"),
    (["target", "0", "0", "-0.7", "--duration", "0"], "--duration must be a positive number of seconds"),
    (["target", "0", "0", "-0.7", "--stall-timeout", "nan"], "--stall-timeout must be a positive number, got nan"),
    (["circle", "--connect-timeout", "-1"], "--connect-timeout must be a positive number, got -1.0"),
])
def test_cli_refuses_before_sending(capsys: pytest.CaptureFixture[str], args: list[str], message: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warning on the way
        assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"delta {args[0]}: error: ") and message in err, err


# Publishes N tool positions (stamps k ms, x = k) on /delta/ee_position and as many set-points on
# /delta/cartesian_setpoint, with the suite's QoS, at RATE Hz once the client listens; serves a
# Trigger all along; prints "sent" and stays (serving) until stdin closes.
TOOL_STREAM = r"""
import sys, time, rclpy
from rclpy.executors import SingleThreadedExecutor
import numpy as np
from geometry_msgs.msg import PointStamped
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory
from delta_description.ros import interfaces as ifc
from delta_description.ros.convert import cartesian_setpoint_msg
n, rate = int(sys.argv[1]), float(sys.argv[2])
rclpy.init(); node = rclpy.create_node("tool_stream")
pub = node.create_publisher(PointStamped, ifc.EE_POSITION, ifc.CONTROL_QOS)
pub_desired = node.create_publisher(MultiDOFJointTrajectory, ifc.CARTESIAN_SETPOINT, ifc.CONTROL_QOS)
def ping(req, resp):
    resp.success, resp.message = True, "pong"
    return resp
node.create_service(Trigger, "/tool_stream/ping", ping)
ex = SingleThreadedExecutor(); ex.add_node(node)
end = time.monotonic() + 30  # discovery between two local processes: well under 1 s quiet, seconds on a slow VM;
# a bound, not a pass condition (an unmatched client then misses samples and the count assertion fails)
while (pub.get_subscription_count() < 1 or pub_desired.get_subscription_count() < 1) and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.02)
t0 = time.monotonic()
while time.monotonic() < t0 + 0.3:
    ex.spin_once(timeout_sec=0.02)
m = PointStamped()
t0 = time.monotonic()
for k in range(n):
    m.header.stamp.sec, m.header.stamp.nanosec = k // 1000, (k % 1000) * 1000000
    m.point.x = float(k)
    pub.publish(m)
    pub_desired.publish(cartesian_setpoint_msg(k * 1000000, 1000000, np.array([float(k), 0.0, -0.7]), np.zeros(3),
                                               np.zeros(3)))
    pause = t0 + (k + 1) / rate - time.monotonic()
    if pause > 0:
        ex.spin_once(timeout_sec=pause)  # (serves the Trigger too)
print("sent", flush=True)
import threading
threading.Thread(target=ex.spin, daemon=True).start()
sys.stdin.read()
"""


def test_client_takes_every_tool_sample_of_a_fast_stream(ros_env: dict[str, str]) -> None:
    """2,000 tool positions and set-points at 5 kHz from another process (lockstep sends 1-2 kHz of
    each; 5 kHz leaves headroom and is more than the client's former spin, rclpy.spin_once, one
    callback per turn, kept up with: 1,519 of the 2,000 here on an idle machine, more lost under
    load, as a fast circle's 3,657 of ~6,600). The subscriptions keep 1,000 (CONTROL_QOS): a client
    that falls further behind loses samples. The client keeps every one (it spins on a
    LeanSpinner), and a service call it makes meanwhile is answered (by the executor pass every
    20 ms)."""
    from std_srvs.srv import Trigger

    from delta_bringup_scripts.commands._motion import MotionClient

    n, rate = 2000, 5000
    client = MotionClient(connect_timeout_s=10.0)
    stream = subprocess.Popen([sys.executable, "-c", TOOL_STREAM, str(n), str(rate)], env=ros_env,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        ping = client.node.create_client(Trigger, "/tool_stream/ping")
        end = time.monotonic() + 30.0
        while not ping.service_is_ready() and time.monotonic() < end:
            client.spin_once(0.05)
        while not client.watch.ee and time.monotonic() < end:
            client.spin_once(0.05)
        future = ping.call_async(Trigger.Request())  # while the stream runs
        while ((len(client.watch.ee) < n or len(client.watch.desired) < n or not future.done())
               and time.monotonic() < end):
            client.spin_once(0.05)
        assert future.done() and future.result().message == "pong"
        assert len(client.watch.ee) == n, f"{len(client.watch.ee)} of {n} tool samples"
        assert len(client.watch.desired) == n, f"{len(client.watch.desired)} of {n} set-points"
        assert sorted(client.watch.ee) == [k * 1_000_000 for k in range(n)]
        assert all(p[0] == k for k, p in enumerate(client.watch.ee[t] for t in sorted(client.watch.ee)))
    finally:
        stream.communicate("", timeout=30)
        client.close()
    assert stream.returncode == 0
