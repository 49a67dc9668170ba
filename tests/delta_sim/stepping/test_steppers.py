"""The plant node's ROS-free steppers, on the real simulated plant, with scripted commands and
injected times (no rclpy, no threads, no sleeps)."""

from __future__ import annotations

import numpy as np
import pytest

from delta_control.loop import make_control_loop
from delta_description import Robot
from delta_description.errors import DeltaError
from delta_sim.nodes.plant_config import PlantNodeConfig
from delta_sim.nodes.plant_node import make_hold
from delta_sim.plant import DeltaPlant
from delta_sim.stepping import LockstepStepper, RealtimeStepper
from delta_sim.stepping.realtime import MAX_TICK_S, TickTimes

Q0 = np.array([0.5, 0.5, 0.5])
DT_NS = 1_000_000


def _plant(robot: Robot, quantized: bool = True) -> DeltaPlant:
    p = DeltaPlant(robot, mode="torque", encoder_quantization=quantized)
    p.reset(Q0)
    return p


def _gravity(robot: Robot) -> np.ndarray:
    from delta_sim.dynamics import DeltaDynamics

    return np.asarray(DeltaDynamics(robot).gravity_torque(Q0))


# ----- lockstep ----------------------------------------------------------------------------------
def test_lockstep_steps_only_on_the_command_for_now_and_equals_the_plant(thesis_robot: Robot) -> None:
    plant, twin = _plant(thesis_robot), _plant(thesis_robot)
    st = LockstepStepper(plant, DT_NS, command_timeout_s=1.0, resend_period_s=0.1, max_steps=0, paused=False,
                         now_s=0.0)
    first = st.state(0.0).publications
    assert [(p.stamp_ns, p.clock) for p in first] == [(0, True)]
    tau = _gravity(thesis_robot) + np.array([0.3, -0.2, 0.1])
    assert st.on_command(DT_NS, tau, 0.001).publications == []  # not the awaited stamp
    assert st.stale_commands == 1 and st.k == 0
    for k in range(50):
        out = st.on_command(k * DT_NS, tau, 0.001 * k)
        ref = twin.step(tau, 1e-3)
        assert [p.stamp_ns for p in out.publications] == [(k + 1) * DT_NS]
        np.testing.assert_array_equal(out.publications[0].sample.position_rad, ref.position_rad)  # exact
    assert st.on_command(49 * DT_NS, tau, 0.06).publications == []  # a duplicate of an applied one
    assert st.stale_commands == 2


def test_lockstep_resends_and_reports_a_silent_controller_once(thesis_robot: Robot) -> None:
    st = LockstepStepper(_plant(thesis_robot), DT_NS, command_timeout_s=1.0, resend_period_s=0.1, max_steps=0,
                         paused=False, now_s=0.0)
    st.state(0.0)
    assert st.watchdog(0.05).publications == []  # not yet due
    assert [p.stamp_ns for p in st.watchdog(0.1).publications] == [0]  # state 0 again
    silent = st.watchdog(1.05)
    assert [n.level for n in silent.notices] == ["warn"] and "controller silent" in silent.notices[0].text
    assert silent.diagnostics and st.condition().level == 1
    assert st.watchdog(2.0).notices == []  # said once
    back = st.on_command(0, _gravity(thesis_robot), 2.1)
    assert [n.text for n in back.notices] == ["controller is back"] and st.k == 1
    assert st.condition().level == 0


def test_lockstep_paused_ignores_commands_until_started(thesis_robot: Robot) -> None:
    st = LockstepStepper(_plant(thesis_robot), DT_NS, 1.0, 0.1, max_steps=3, paused=True, now_s=0.0)
    g = _gravity(thesis_robot)
    assert st.on_command(0, g, 0.01).publications == [] and st.k == 0
    assert st.watchdog(5.0).notices == []  # paused is not silent
    assert [p.stamp_ns for p in st.start(5.0).publications] == [0]
    for k in range(5):
        st.on_command(k * DT_NS, g, 5.0 + k * 1e-3)
    assert st.k == 3 and st.done  # max_steps


def test_lockstep_refuses_a_nan_command_and_faults_safely(thesis_robot: Robot) -> None:
    st = LockstepStepper(_plant(thesis_robot), DT_NS, 1.0, 0.1, 0, False, 0.0)
    out = st.on_command(0, np.array([np.nan, 0.0, 0.0]), 0.0)
    assert out.publications == [] and out.notices[0].level == "error" and st.fault is not None
    assert st.on_command(0, _gravity(thesis_robot), 0.01).publications == []  # latched: nothing applied
    assert st.condition().level == 2


# ----- realtime ----------------------------------------------------------------------------------
def _realtime(robot: Robot, loop: bool = False) -> tuple[RealtimeStepper, DeltaPlant]:
    cfg = PlantNodeConfig(time_mode="realtime")
    plant = _plant(robot, quantized=False)
    ctl = make_control_loop({"robot": "thesis_delta", "controller": "pdg", "model_error": 0.0, "actuation": "torque",
                             "rate_hz": 1000.0, "initial_position_rad": list(Q0), "setpoint_timeout_s": 1.0}) \
        if loop else None
    return RealtimeStepper(plant, make_hold(robot, cfg), command_timeout_s=0.1, loop=ctl), plant


def test_realtime_integrates_the_elapsed_time_with_the_newest_command(thesis_robot: Robot) -> None:
    st, _ = _realtime(thesis_robot)
    twin = _plant(thesis_robot, quantized=False)
    tau = _gravity(thesis_robot) + 0.2
    assert st.tick(10.0, 1).publications == []  # the first tick only starts the clock
    st.on_command(tau, 10.0)
    times = [10.0013, 10.0021, 10.0040, 10.0049]
    for a, b in zip([10.0, *times], times, strict=False):
        out = st.tick(b, round(b * 1e9))
        ref = twin.step(tau, b - a)
        np.testing.assert_array_equal(out.publications[0].sample.position_rad, ref.position_rad)
        assert out.publications[0].stamp_ns == round(b * 1e9) and out.publications[0].command is None
    out = st.tick(11.0, 0)  # a stalled machine: the step is capped
    assert out.publications[0].sample.time_s == pytest.approx(twin.read().time_s + MAX_TICK_S, abs=1e-12)


def test_realtime_in_whole_periods_owes_the_rest_to_the_next_tick(thesis_robot: Robot) -> None:
    """With a period, a tick integrates round(owed / period) whole periods (at least one unless the
    plant is half a period ahead): late and early ticks average out, simulated time stays within
    [-0.5, 1.5] periods of the wall clock, and each step is exactly what the plant does for n periods
    (one 1 ms internal step each, not two 0.65 ms ones)."""
    st, _ = _realtime(thesis_robot)
    st.period_s = 1e-3
    twin = _plant(thesis_robot, quantized=False)
    tau = _gravity(thesis_robot) + 0.2
    st.tick(10.0, 0)
    st.on_command(tau, 10.0)
    walls = [10.0013, 10.0021, 10.0029, 10.0049, 10.0052, 10.0054, 10.0076]
    # owed (ms): 1.3 -> 1 (0.3 left), 1.1 -> 1, 0.9 -> 1 (-0.1), 1.9 -> 2 (-0.1), 0.2 -> still 1 (-0.8: an
    # early tick gives a reading), -0.6 -> none (the plant is half a period ahead), 1.6 -> 2 (-0.4)
    periods = [1, 1, 1, 2, 1, 0, 2]
    for wall, n in zip(walls, periods, strict=True):
        out = st.tick(wall, round(wall * 1e9))
        if n == 0:
            assert out.publications == []
            continue
        ref = twin.step(tau, n * 1e-3)
        np.testing.assert_array_equal(out.publications[0].sample.position_rad, ref.position_rad)
        lead = twin.read().time_s - (wall - 10.0)
        assert -0.5e-3 - 1e-12 <= lead <= 1.5e-3 + 1e-12
    with pytest.raises(DeltaError, match=r"period_s must be in \(0, 0.2\] s, got 0.0"):
        RealtimeStepper(twin, make_hold(thesis_robot, PlantNodeConfig(time_mode="realtime")), 0.1, period_s=0.0)


def test_realtime_times_its_ticks_for_diagnostics(thesis_robot: Robot) -> None:
    """The loop's own timing on /diagnostics: rate and period percentiles since the last report, ticks
    and late ticks (period over LATE_PERIODS = 2 control periods) since the start. The tick times are
    given, so the numbers are exact up to the printed digits (0.1 Hz, 1 us)."""
    hold = make_hold(thesis_robot, PlantNodeConfig(time_mode="realtime"))
    st = RealtimeStepper(_plant(thesis_robot, quantized=False), hold, 0.1, period_s=1e-3)
    t = 10.0
    st.tick(t, 0)  # starts the clock: no period yet
    periods = [1e-3] * 98 + [2.5e-3, 1.5e-3]  # one late tick (2.5 ms > 2 ms); 1.5 ms is not late
    for dt in periods:
        t += dt
        st.tick(t, round(t * 1e9))
    v = dict(st.condition().values)
    assert v["ticks"] == 100 and v["late_ticks"] == 1
    assert float(str(v["tick_rate_hz"])) == pytest.approx(100 / sum(periods), abs=0.05)
    assert float(str(v["tick_period_p50_ms"])) == pytest.approx(1.0, abs=1e-3)
    # numpy's p99 of 100 periods: 1.5 ms + 0.01 of the way to the largest, 2.5 ms
    assert float(str(v["tick_period_p99_ms"])) == pytest.approx(1.51, abs=1e-3)
    assert float(str(v["tick_period_max_ms"])) == pytest.approx(2.5, abs=1e-3)
    for _ in range(10):  # a new report covers only what came since the last one
        t += 1e-3
        st.tick(t, round(t * 1e9))
    v = dict(st.condition().values)
    assert v["ticks"] == 110 and v["late_ticks"] == 1 and float(str(v["tick_rate_hz"])) == pytest.approx(1000.0)
    assert float(str(v["tick_period_max_ms"])) == pytest.approx(1.0, abs=1e-3)
    assert "tick_rate_hz" not in dict(st.condition().values)  # no tick since: counts only
    with pytest.raises(DeltaError, match=r"period_s must be in \(0, 0.2\] s, got -1"):
        TickTimes(-1)


def test_realtime_holds_when_commands_stop(thesis_robot: Robot) -> None:
    """The hold law compensates gravity with the same model and adds 200 N m/rad of stiffness: the
    joints stay where the commands stopped to within the friction the PD must overcome
    (static friction / stiffness, well below 1e-3 rad) after 0.5 s."""
    st, _ = _realtime(thesis_robot)
    st.tick(0.0, 0)
    st.on_command(_gravity(thesis_robot), 0.0)
    out = st.tick(0.001, 1)
    q_stop = out.publications[0].sample.position_rad.copy()
    notices = []
    for k in range(2, 600):
        notices += st.tick(k * 1e-3, k).notices
    assert [n.level for n in notices] == ["warn"] and "controller silent, holding" in notices[0].text
    assert st.holding and st.condition().level == 1
    np.testing.assert_allclose(st.sample.position_rad, q_stop, atol=1e-3)
    back = st.on_command(_gravity(thesis_robot), 0.7)
    assert [n.text for n in back.notices] == ["controller is back"] and not st.holding


def test_realtime_in_loop_controller_answers_each_reading(thesis_robot: Robot) -> None:
    st, _ = _realtime(thesis_robot, loop=True)
    st.tick(0.0, 0)
    out = st.tick(0.001, 1_000_000)
    pub = out.publications[0]
    assert pub.command is not None and pub.command.shape == (3,)
    assert np.all(np.isfinite(pub.command))
    assert st.report.hold_reason == "no set-point yet" and st.condition().level == 0
