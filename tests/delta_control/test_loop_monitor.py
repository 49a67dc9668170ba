"""The trajectory node's view of the control loop (delta_control.loop_monitor): scripted clock
ticks and plant reports, injected wall times (no ROS, no sleeps)."""

from __future__ import annotations

import pytest

from delta_control.loop_monitor import CLOCK_RATE_MARKS, REPORT_STALE_MIN_S, STALL_S, LoopMonitor
from delta_description.errors import ParameterError

DT = 0.001
RUNNING = {"lifecycle_state": "active", "step": "10", "holding": "False", "paused": "False"}


def _run_lockstep(m: LoopMonitor, t0: float, t1: float, tick_s: float = 0.004) -> int:
    """Clock ticks k = 0, 1, ... every ``tick_s`` of wall time from ``t0`` to ``t1`` (the last one at
    ``t1``); returns the last tick."""
    n = round((t1 - t0) / tick_s)
    for k in range(n + 1):
        m.clock(k, t0 + (t1 - t0) * k / n)
    return n


def test_lockstep_no_clock_yet_names_the_plant() -> None:
    m = LoopMonitor(lockstep=True, dt_s=DT)
    why = m.problem(0.0)
    assert why is not None and "no /clock from the plant node" in why


def test_lockstep_advancing_clock_is_running_and_a_frozen_one_is_not() -> None:
    m = LoopMonitor(lockstep=True, dt_s=DT)
    k = _run_lockstep(m, 0.0, 2.0)
    assert m.problem(2.0) is None
    # the controller is gone: the plant re-sends state k every 0.1 s (resend_period_s), time stands
    for i in range(1, 40):
        m.clock(k, 2.0 + 0.1 * i)
        # running until STALL_S of wall time has passed without an advance (the last at t = 2.0)
        assert (m.problem(2.0 + 0.1 * i) is None) == (0.1 * i <= STALL_S + 1e-12)
    why = m.problem(5.9)
    assert why is not None
    assert f"stood still at t = {k * DT:.3f} s for 3.9 s" in why
    assert "the plant waits for the command of that tick (is the controller node running?)" in why
    # the controller is back (a restart): the clock advances again
    m.clock(k + 1, 6.0)
    assert m.problem(6.0) is None


def test_lockstep_reason_takes_the_plants_words() -> None:
    m = LoopMonitor(lockstep=True, dt_s=DT)
    k = _run_lockstep(m, 0.0, 1.0)
    m.clock(k, 2.0)
    m.plant_report(1, "controller silent: simulated time frozen, holding", {**RUNNING, "holding": "True"}, 2.05)
    m.clock(k, 2.1)
    why = m.problem(2.2)
    assert why is not None
    assert why.endswith("for 1.2 s: the plant reports: controller silent: simulated time frozen, holding")


def test_lockstep_paused_plant_has_not_started() -> None:
    m = LoopMonitor(lockstep=True, dt_s=DT)
    m.plant_report(0, "paused", {**RUNNING, "paused": "True"}, 0.0)
    for i in range(30):  # a paused plant only re-sends state 0
        m.clock(0, 0.1 * i)
    why = m.problem(3.0)
    assert why is not None
    assert why == ("simulated time has not started (t = 0.000 s): the plant is paused (it waits for "
                   "/delta/plant/start)")


def test_lockstep_silent_plant() -> None:
    m = LoopMonitor(lockstep=True, dt_s=DT)
    k = _run_lockstep(m, 0.0, 1.0)
    why = m.problem(1.0 + STALL_S + 0.5)
    assert why is not None
    assert f"stood still at t = {k * DT:.3f} s" in why and "no /clock came for 1.5 s" in why
    assert "the plant node is silent or gone" in why


def test_realtime_goes_by_the_plants_reports() -> None:
    m = LoopMonitor(lockstep=False, dt_s=DT)
    assert "no /diagnostics from the plant node" in (m.problem(0.0) or "")
    m.plant_report(0, "running", {**RUNNING, "setpoint_hold": "no"}, 0.0)
    assert m.problem(0.5) is None
    # a held robot, in each of the ways the plant says it
    for level, message, values, expected in [
        (1, "controller silent: holding", RUNNING, "the plant reports: controller silent: holding"),
        (1, "set-points silent for 1.02 s: holding", RUNNING, "set-points silent for 1.02 s: holding"),
        (1, "controller silent: the drivers hold", RUNNING, "the drivers hold"),
        (2, "fault: plant diverged", RUNNING, "the plant reports: fault: plant diverged"),
        (0, "running", {**RUNNING, "setpoint_hold": "no set-point yet"}, "the plant holds: no set-point yet"),
        (0, "lifecycle state inactive", {"lifecycle_state": "inactive"}, "the plant node is inactive (not active)"),
        (0, "paused", {**RUNNING, "paused": "True"}, "the plant is paused"),
    ]:
        m.plant_report(level, message, values, 1.0)
        why = m.problem(1.1)
        assert why is not None and expected in why, (message, why)
    # a joint in a hard stop is a warning, not a stopped loop
    m.plant_report(1, "joint in a hard stop", RUNNING, 2.0)
    assert m.problem(2.1) is None
    m.plant_report(0, "running", RUNNING, 3.0)
    assert m.problem(3.0) is None


def test_realtime_stale_reports_follow_the_plants_period() -> None:
    m = LoopMonitor(lockstep=False, dt_s=DT)
    for i in range(6):  # the default diagnostics_period_s: 1 s
        m.plant_report(0, "running", RUNNING, float(i))
    assert m.stale_after_s() == REPORT_STALE_MIN_S  # 2.5 x 1 s < 3 s
    assert m.problem(5.0 + REPORT_STALE_MIN_S) is None
    why = m.problem(5.0 + REPORT_STALE_MIN_S + 0.1)
    assert why == "no /diagnostics from the plant node for 3.1 s: it is silent or gone"
    # a plant reporting every 4 s is stale after 2.5 x 4 s = 10 s
    slow = LoopMonitor(lockstep=False, dt_s=DT)
    for i in range(6):
        slow.plant_report(0, "running", RUNNING, 4.0 * i)
    assert slow.stale_after_s() == pytest.approx(10.0)
    assert slow.problem(20.0 + 9.9) is None and slow.problem(20.0 + 10.1) is not None


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_times_are_refused(bad: float) -> None:
    with pytest.raises(ParameterError, match=r"stall_s must be a positive number of seconds, got"):
        LoopMonitor(lockstep=True, dt_s=DT, stall_s=bad)


def test_ticks_per_s_is_the_clock_rate_over_the_recent_advancing_messages() -> None:
    """/clock every 10 ticks: at 2x real time (10 ticks per 5 ms) the rate is 2000 ticks/s; repeated
    stamps (a waiting plant re-sends) do not count; after a change of pace the estimate follows
    within CLOCK_RATE_MARKS messages. Exact arithmetic on the given times (1e-9 relative)."""
    m = LoopMonitor(True, 1e-3)
    assert m.ticks_per_s() is None
    m.clock(0, 100.0)
    assert m.ticks_per_s() is None  # one message: no rate yet
    for i in range(1, 30):
        m.clock(10 * i, 100.0 + 0.005 * i)
        m.clock(10 * i, 100.0 + 0.005 * i + 0.001)  # a re-send of the same stamp
    rate = m.ticks_per_s()
    # (tick difference) / (time difference) of given doubles: rounding of ~100.145 s stamps, ~1e-13 relative
    assert rate is not None and abs(rate - 2000.0) < 2000.0 * 1e-9
    t = 100.0 + 0.005 * 29
    for i in range(30, 30 + CLOCK_RATE_MARKS):  # now at half real time: 10 ticks per 20 ms
        t += 0.020
        m.clock(10 * i, t)
    rate = m.ticks_per_s()
    assert rate is not None and abs(rate - 500.0) < 500.0 * 1e-9
