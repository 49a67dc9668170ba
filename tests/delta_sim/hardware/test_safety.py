"""The safety supervisor (delta_sim.hardware.safety): scripted STATUS frames, injected time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from delta_description import load_robot
from delta_sim.hardware import protocol as P
from delta_sim.hardware.config import SerialConfig
from delta_sim.hardware.estimator import Estimate, StatusEstimator
from delta_sim.hardware.safety import MISMATCH_FILTER_S, REENABLE_PERIOD_S, SafetySupervisor, check_config_ack
from delta_sim.motor import DCMotor

MOTOR = DCMotor.from_actuator(load_robot("thesis_delta").actuator)
R, L, KN = MOTOR.resistance_ohm, MOTOR.inductance_h, MOTOR.joint_torque_per_amp
T_US = 2000
T = T_US * 1e-6
SUPPLY_V = 24.0
ENABLED, WATCHDOG, FAULTED = int(P.DriverState.ENABLED), int(P.DriverState.WATCHDOG), int(P.DriverState.FAULTED)
CFG = SerialConfig(port="x")
Q = 2.0 * math.pi / (CFG.counts_per_rev[0] * CFG.gear_ratio[0])  # rad per count at the joint


def status(k: int, counts: tuple[int, int, int] = (0, 0, 0), current_ma: tuple[int, int, int] = (0, 0, 0),
           duty: tuple[int, int, int] = (0, 0, 0), state: int = ENABLED,
           flags: tuple[int, int, int] = (0, 0, 0)) -> P.Status:
    m = tuple(P.MotorStatus(counts[j], current_ma[j], duty[j], flags[j]) for j in range(3))
    return P.Status(k * T_US, 0, state, 0, round(SUPPLY_V * 1e3), 0, (m[0], m[1], m[2]))


def ready(sup: SafetySupervisor) -> SafetySupervisor:
    sup.link_up()
    sup.referenced = True
    return sup


def feed(sup: SafetySupervisor, est: StatusEstimator, st: P.Status, now: float) -> tuple[Estimate, object]:
    e = est.update(st)
    return e, sup.on_status(now, st, e)


def test_stale_status_stops_commanding_and_recovers() -> None:
    sup = ready(SafetySupervisor(status_timeout_s=0.1, encoder_mismatch_rad_s=0.02))
    est = StatusEstimator(CFG, MOTOR)
    assert not sup.can_command(0.0) and sup.status_age_s(0.0) == math.inf  # no status yet
    feed(sup, est, status(0), now=1.0)
    assert sup.can_command(1.0) and sup.can_command(1.1 - 1e-9)  # up to the timeout: fresh
    assert not sup.can_command(1.1 + 1e-9) and sup.stale(1.1 + 1e-9)
    assert sup.poll(1.05) is None
    assert sup.poll(1.11) == "stale"  # reported once ...
    assert sup.poll(1.5) is None
    feed(sup, est, status(1), now=1.6)  # ... and its end once
    assert sup.poll(1.6) == "fresh" and sup.poll(1.61) is None
    assert sup.can_command(1.6)


def test_stale_is_not_reported_before_referencing_or_while_disconnected() -> None:
    sup = SafetySupervisor(0.1, 0.02)
    sup.link_up()
    feed(sup, StatusEstimator(CFG, MOTOR), status(0), now=0.0)
    assert sup.poll(1.0) is None  # homing: the referencing reports its own time-outs
    sup.referenced = True
    sup.link_down()
    assert sup.poll(1.0) is None and not sup.can_command(0.0)


def test_frozen_encoder_trips_when_the_filter_says() -> None:
    # The motor turns at w (V = R i + K N w, constant current: no L di/dt), the encoder is stuck.
    # The first status with a speed (k = 1) follows one without: not compared (the inductance
    # term needs two periods). From k = 2 the filter sees w_emf - 0 and m_k = w_emf (1 - (1 - a)^(k - 1)),
    # a = T / (F + T): it latches at the first k with m_k > limit, k = floor(ln(1 - limit / w_emf) /
    # ln(1 - a)) + 2, about one period + -F ln(1 - limit / w) = 8.2 ms at 0.5 rad/s (6 statuses).
    limit, w, i = 0.02, 0.5, 1.0
    sup = ready(SafetySupervisor(0.1, limit))
    est = StatusEstimator(CFG, MOTOR)
    duty = round((R * i + KN * w) / SUPPLY_V * P.DUTY_SCALE)
    st = status(0, current_ma=(1000, 0, 0), duty=(duty, 0, 0))
    feed(sup, est, st, 0.0)
    a = T / (MISMATCH_FILTER_S + T)
    tripped_at = None
    w_emf = math.nan
    for k in range(1, 100):
        e, latch = feed(sup, est, status(k, current_ma=(1000, 0, 0), duty=(duty, 0, 0)), k * T)
        assert e.emf_velocity_rad_s is not None
        w_emf = float(e.emf_velocity_rad_s[0])
        # (the filter's recursion against its closed form: rounding over at most 100 steps)
        np.testing.assert_allclose(sup.mismatch_rad_s[0], w_emf * (1.0 - (1.0 - a) ** (k - 1)), rtol=1e-12)
        if latch is not None:
            tripped_at = k
            assert latch.disable and "encoder mismatch on joint 1" in latch.text
            break
    assert abs(w_emf - w) < 0.5 / P.DUTY_SCALE * SUPPLY_V / KN  # duty rounding only
    assert tripped_at == math.floor(math.log(1.0 - limit / w_emf) / math.log(1.0 - a)) + 2 == 6
    assert abs((tripped_at - 1) * T + MISMATCH_FILTER_S * math.log(1.0 - limit / w)) < T
    assert sup.latched is not None and not sup.can_command(tripped_at * T)


def test_a_healthy_joint_never_trips() -> None:
    # 10 s of 1 Hz, 0.5 rad sine motion (peak pi rad/s, 2 A) with statuses that satisfy the
    # armature equation exactly between samples, then quantized as on the wire: counts (q/2),
    # duty Q15 (0.5/32767 of 24 V) and current (0.5 mA). Bound on the filtered mismatch (its
    # weights sum to <= 1): encoder rounding telescopes to a q / h = q / (F + h); volts and
    # current give (dV + R di + 2 L di / h) / (N K). About 0.74 mrad/s against a 20 mrad/s limit.
    sup = ready(SafetySupervisor(0.1, 0.02))
    est = StatusEstimator(CFG, MOTOR)
    a = T / (MISMATCH_FILTER_S + T)
    bound = a * Q / T + (0.5 / P.DUTY_SCALE * SUPPLY_V + R * 0.5e-3 + 2 * L * 0.5e-3 / T) / KN
    theta_prev, i_prev, worst = 0.0, 0.0, 0.0
    for k in range(5000):
        t = k * T
        theta = 0.5 * math.sin(2 * math.pi * t)
        i = 2.0 * math.cos(2 * math.pi * 0.7 * t)
        v = R * i + L * (i - i_prev) / T + KN * (theta - theta_prev) / T if k else R * i
        counts = round(theta / Q)
        st = status(k, counts=(counts, counts, counts), current_ma=(round(i * 1e3),) * 3,
                    duty=(round(v / SUPPLY_V * P.DUTY_SCALE),) * 3)
        _, latch = feed(sup, est, st, t)
        assert latch is None, f"tripped at t = {t:.3f} s: {latch}"
        worst = max(worst, float(np.abs(sup.mismatch_rad_s).max()))
        theta_prev, i_prev = theta, i
    assert worst <= bound, (worst, bound)
    assert bound < 0.02 / 10


def test_a_gap_and_the_period_after_it_are_not_compared() -> None:
    # The back-EMF speed of a period takes L (i_k - i_(k-1)) / h from two period-mean currents, so
    # after statuses went missing (an interval > 1.5 T) the next period's mean current is set
    # against a mean over the whole gap: neither the gap nor that period enters the filter, the one
    # after does. Statuses with the encoder stuck at 0 and the motor turning (duty for 0.5 rad/s).
    sup = ready(SafetySupervisor(0.1, 0.02))
    est = StatusEstimator(CFG, MOTOR)
    duty = round((R * 1.0 + KN * 0.5) / SUPPLY_V * P.DUTY_SCALE)

    def at(k: int) -> np.ndarray:
        feed(sup, est, status(k, current_ma=(1000, 0, 0), duty=(duty, 0, 0)), k * T)
        return sup.mismatch_rad_s.copy()

    at(0)
    assert at(1)[0] == 0.0  # the first speed: no previous period
    m2 = at(2)
    assert m2[0] > 0.0
    assert at(5)[0] == m2[0]  # a gap of 3 T: not compared ...
    assert at(6)[0] == m2[0]  # ... nor the period after it
    assert at(7)[0] > m2[0]  # a run again


def test_motor_fault_latches_until_cleared() -> None:
    sup = ready(SafetySupervisor(0.1, 0.02))
    est = StatusEstimator(CFG, MOTOR)
    fault = (0, int(P.MotorFlag.DRIVER_FAULT), 0)
    _, latch = feed(sup, est, status(0, state=FAULTED, flags=fault), 0.0)
    assert latch is None  # a fault left from before the drivers were enabled: referencing clears it
    feed(sup, est, status(1), T)
    assert sup.can_command(T)
    _, latch = feed(sup, est, status(2, state=FAULTED, flags=fault), 2 * T)
    assert latch is not None and latch.text == "driver fault: joint 2: driver fault" and not latch.disable
    _, again = feed(sup, est, status(3, state=FAULTED, flags=(int(P.MotorFlag.OVER_CURRENT), 0, 0)), 3 * T)
    assert again is None and sup.latched == latch.text  # the first cause stays
    feed(sup, est, status(4), 4 * T)  # the flags are gone, the drivers enabled: still latched
    assert not sup.can_command(4 * T) and sup.latched is not None
    sup.clear()  # a new referencing
    assert sup.latched is None and not sup.referenced
    sup.referenced = True
    feed(sup, est, status(5), 5 * T)
    assert sup.can_command(5 * T)


def _ack(boot: int, result: int = 0, version: int = P.PROTOCOL_VERSION) -> P.ConfigAck:
    return P.ConfigAck(result, version, boot, P.Config())


def test_driver_reboot_latches_after_referencing() -> None:
    sup = SafetySupervisor(0.1, 0.02)
    assert sup.on_config_ack(_ack(0x11)) is None and sup.boot_id == 0x11
    assert sup.on_config_ack(_ack(0x22)) is None and sup.boot_id == 0x22  # not referenced yet: adopt it
    sup.referenced = True
    assert sup.on_config_ack(_ack(0x22)) is None  # a reconnect to the same boards
    latch = sup.on_config_ack(_ack(0x33))
    assert latch is not None and "restarted (boot id 00000022 -> 00000033)" in latch.text
    assert sup.boot_id == 0x22 and sup.latched == latch.text
    sup.clear()  # re-homing adopts the boards as they are now
    assert sup.boot_id == 0x33 and sup.latched is None
    sup.referenced = True
    assert sup.on_config_ack(_ack(0x33)) is None


def test_refused_configuration_latches() -> None:
    sup = SafetySupervisor(0.1, 0.02)
    latch = sup.on_config_ack(_ack(1, result=1), "Config(...)")
    assert latch is not None and sup.latched == "the drivers refused the configuration Config(...)"


def test_config_ack_checks() -> None:
    cfg = P.Config()
    assert check_config_ack(_ack(7), cfg) is None
    assert check_config_ack(_ack(7), cfg, expected_boot_id=7) is None
    assert "refused" in (check_config_ack(_ack(7, result=1), P.Config(status_period_us=100)) or "")
    assert "status_period_us 100" in (check_config_ack(_ack(7, result=1), P.Config(status_period_us=100)) or "")
    assert "protocol version 2" in (check_config_ack(_ack(7, version=2), cfg) or "")
    assert "boot id 00000007, expected 00000008" in (check_config_ack(_ack(7), cfg, expected_boot_id=8) or "")


@pytest.mark.parametrize("what", ["ok", "stale", "latched", "unreferenced", "disconnected", "enabled"])
def test_driver_watchdog_recovery_decision(what: str) -> None:
    sup = ready(SafetySupervisor(0.1, 0.02))
    est = StatusEstimator(CFG, MOTOR)
    feed(sup, est, status(0, state=ENABLED if what == "enabled" else WATCHDOG), 0.0)
    now = 0.05
    if what == "stale":
        now = 0.2
    elif what == "latched":
        sup.latched = "something"
    elif what == "unreferenced":
        sup.referenced = False
    elif what == "disconnected":
        sup.link_down()
    assert sup.should_reenable(now) == (what == "ok")
    if what == "ok":
        sup.enable_sent(now)
        assert not sup.should_reenable(now + REENABLE_PERIOD_S * 0.99)  # not twice in a period
        feed(sup, est, status(1, state=WATCHDOG), now + REENABLE_PERIOD_S)
        assert sup.should_reenable(now + REENABLE_PERIOD_S)


def test_no_encoder_check_across_lost_statuses() -> None:
    # After a gap (statuses lost, or silent drivers) the counts' difference spans the gap while the
    # period means cover the last period only: no comparison then (1.5 periods at most).
    sup = ready(SafetySupervisor(0.1, 0.02, status_period_s=T))
    est = StatusEstimator(CFG, MOTOR)
    feed(sup, est, status(0), 0.0)
    big = 10_000  # 1 rad of travel during the gap, with zero duty in the last period
    feed(sup, est, status(300, counts=(big, big, big)), 0.6)
    np.testing.assert_array_equal(sup.mismatch_rad_s, 0.0)
    assert sup.latched is None
    feed(sup, est, status(301, counts=(big, big, big)), 0.602)  # consecutive again: compared
    assert sup.latched is None and np.all(sup.mismatch_rad_s == 0.0)
