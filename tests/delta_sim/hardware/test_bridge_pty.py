"""The serial bridge against the driver emulator over real pseudo-terminals (smoke tests of the real
serial path: threads, pyserial, the pty relay; no ROS).

A listener here plays the plant node's in-loop controller: on the bridge's I/O thread it answers
every reading with the hold law's torque (torque mode). Every injected fault must be detected and
reported by the bridge's health, leave the robot safe (no command leaves the bridge while it says
it cannot command, nothing non-finite) and recover where the fault is a link fault.

The decisions themselves are tested deterministically elsewhere (test_safety, test_homing,
test_link, test_bridge); here the bounds come from the same mechanisms, evaluated with what the
run measured (e.g. the statuses that bracketed each home switch), and the time-outs only bound how
long a test may wait for something that must happen.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from delta_description import load_robot
from delta_description.errors import HardwareError
from delta_sim.backend import JointSample
from delta_sim.dynamics import DeltaDynamics
from delta_sim.hardware import protocol as P
from delta_sim.hardware.bridge import SerialConfig, SerialDriverBackend
from delta_sim.hardware.emulator import DriverEmulator
from delta_sim.hardware.firmware import HOLD_KP_V_PER_RAD
from delta_sim.hardware.health import LINK_ERROR_STEP_S, LINK_ERROR_WINDOW_S
from delta_sim.hardware.homing import SETTLE_TOLERANCE_RAD
from delta_sim.hardware.safety import MISMATCH_FILTER_S
from delta_sim.hold import HoldLaw

pytestmark = pytest.mark.system  # real pseudo-terminals and threads
START = (0.5, 0.5, 0.5)
ROBOT = load_robot("thesis_delta")
Q = 2.0 * math.pi / (ROBOT.actuator.encoder_counts_per_rev * ROBOT.actuator.gear_ratio)  # rad per count


@pytest.fixture(scope="module")
def dynamics() -> DeltaDynamics:
    return DeltaDynamics(ROBOT, "rigid", include_actuator_inertia=True)


@pytest.fixture(scope="module")
def hold_band(dynamics: DeltaDynamics) -> float:
    """How far the robot may sag while the drivers' own watchdog holds it, rad: the P-only droop of
    their HOLD loop under the gravity load at START, |G| / k_p with k_p = N K KP / R (an upper bound
    of the PI's peak error: test_firmware), plus two counts. 13.7 mrad here."""
    from delta_sim.motor import DCMotor

    m = DCMotor.from_actuator(ROBOT.actuator)
    kp = m.joint_torque_per_amp * HOLD_KP_V_PER_RAD / m.resistance_ohm
    return float(np.abs(dynamics.gravity_torque(np.array(START))).max() / kp + 2 * Q)


class Loop:
    """The plant node's part: a hold torque answering every reading, on the bridge's I/O thread."""

    def __init__(self, bridge: SerialDriverBackend, dynamics: DeltaDynamics,
                 target: tuple[float, float, float] = START) -> None:
        self.b = bridge
        self.dynamics = dynamics
        self.target = np.array(target)
        self.hold = HoldLaw()
        self.nonfinite = 0
        self.calls = 0
        self.lock = threading.Lock()
        #: called after each answer (on the I/O thread)
        self.probe: Callable[[JointSample], None] | None = None
        bridge.release()
        bridge.set_listener(self.on_sample)

    def on_sample(self, s: JointSample, recv_s: float) -> None:
        with self.lock:
            self.calls += 1
            if not (np.isfinite(s.position_rad).all() and np.isfinite(s.velocity_rad_s).all()):
                self.nonfinite += 1
                return
            self.b.send(self.hold.torque(self.dynamics, self.target, np.asarray(s.position_rad),
                                         np.asarray(s.velocity_rad_s)))
            if self.probe is not None:
                self.probe(s)

    def stop(self) -> None:
        self.b.set_listener(None)


def wait_until(cond: Callable[[], bool], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.fixture
def rig(dynamics: DeltaDynamics) -> Iterator[tuple[DriverEmulator, SerialDriverBackend, Loop]]:
    """Emulator + bridge referenced with homing 'none' (the offsets are the emulator's power-up pose)."""
    emu = DriverEmulator(ROBOT, initial_theta=START).start()
    bridge = SerialDriverBackend(ROBOT, SerialConfig(port=emu.device, homing="none", offset_rad=START,
                                                     homing_timeout_s=30.0), log=lambda lv, t: None)
    bridge.connect()
    bridge.reference(START)
    loop = Loop(bridge, dynamics)
    try:
        yield emu, bridge, loop
    finally:
        loop.stop()
        bridge.close()
        emu.stop()


def _holding(emu: DriverEmulator, tol_rad: float) -> bool:
    return bool(np.abs(emu.true_theta() - np.array(START)).max() < tol_rad)


def test_homing_finds_the_offsets_with_a_reversed_joint() -> None:
    direction = (1, -1, 1)
    with DriverEmulator(ROBOT, initial_theta=(0.3, 0.6, 0.9), direction=direction) as emu:
        cfg = SerialConfig(port=emu.device, direction=(1.0, -1.0, 1.0), homing_speed_rad_s=0.8)
        b = SerialDriverBackend(ROBOT, cfg, log=lambda lv, t: None)
        try:
            b.connect()
            s = b.reference(START)
            assert b.referenced and b.holding and b.homing_result is not None
            # offsets = the true angle at zero counts. The true switch point lies between the two
            # statuses that bracket the capture (counts and switch are sampled together), each count
            # rounded by q/2: good to their travel (slow speed x one status period, more if a loaded
            # machine delays a STATUS) + 1.5 q. Measured over 10 runs (5 with two busy CPU loops):
            # errors 1.3e-5..5.4e-4 rad against bounds of 2.5e-4..1.7e-3 (the old fixed bound was 6e-4).
            err = np.abs(b.offset_rad - emu.encoder_offset_rad())
            assert np.all(err <= b.homing_result.uncertainty_rad + 1.5 * Q), (err, b.homing_result.uncertainty_rad)
            # referencing ends at the first status with every profile error below the tolerance
            # (measured 1.7..1.94 mrad of 2 mrad: the settling creeps in from one side)
            np.testing.assert_allclose(s.position_rad, START, atol=SETTLE_TOLERANCE_RAD)
            assert b.health().level == 0 and b.can_command()
        finally:
            b.close()


def test_not_referenced_means_no_commands() -> None:
    with DriverEmulator(ROBOT) as emu:
        b = SerialDriverBackend(ROBOT, SerialConfig(port=emu.device), log=lambda lv, t: None)
        try:
            b.connect()
            assert b.send(np.full(3, 2.0)) is False and b.step(np.full(3, 2.0), 0.002) is not None
            assert not b.can_command() and b.commands_sent == 0 and emu.stats.commands_applied == 0
            assert "not referenced" in b.health().message
        finally:
            b.close()


def test_connect_fails_on_a_wrong_port_or_boot_id() -> None:
    b = SerialDriverBackend(ROBOT, SerialConfig(port="/nonexistent/ttyDELTA"), log=lambda lv, t: None)
    with pytest.raises(HardwareError, match=r"no driver boards answer on /nonexistent/ttyDELTA within 0.5 s .*"
                                            r"cannot open it: .*No such file"):
        b.connect(timeout_s=0.5)
    b.close()
    with DriverEmulator(ROBOT) as emu:
        wrong = (emu.boot_id + 1) & 0xFFFFFFFF or 1
        b = SerialDriverBackend(ROBOT, SerialConfig(port=emu.device, expected_boot_id=wrong), log=lambda lv, t: None)
        with pytest.raises(HardwareError, match=f"boot id {emu.boot_id:08x}, expected {wrong:08x}"):
            b.connect()
        b.close()
        b.close()  # idempotent
        assert emu.state == P.DriverState.DISABLED and not b.connected


def test_step_returns_the_reading_dt_later(rig: tuple) -> None:
    _, b, loop = rig
    loop.stop()
    period = b.config.status_period_s
    for dt in (0.002, 0.01):
        for _ in range(3):  # a VM stall beyond status_timeout_s makes step() raise (its contract): retry
            n = b.status_count
            t0 = time.monotonic()
            try:
                s = b.step(np.zeros(3), dt)
            except HardwareError as exc:
                assert "no status" in str(exc)
                continue
            break
        # the first reading received at least dt - T/2 after the call: at least that many periods
        assert b.status_count - n >= max(1, math.floor((dt - period / 2) / period))
        assert b.last_status_time_s >= t0 + dt - period / 2 and s is b.read()


def test_corrupt_dropped_duplicated_bytes_are_counted_and_the_robot_holds(rig: tuple, hold_band: float) -> None:
    emu, b, loop = rig
    rate = 2e-3 + 1e-3 + 1e-3  # flipped, dropped, duplicated: per byte
    emu.set_link_faults("both", bit_flip_rate=2e-3, drop_rate=1e-3, duplicate_rate=1e-3)
    n_status = b.status_count
    time.sleep(2.0)
    h = b.health()
    emu.clear_faults()
    ps = b.parser.stats
    bad = ps.dropped + b.seq_filter.duplicates + b.seq_filter.out_of_order + b.seq_filter.gaps
    # a 49-byte STATUS survives with probability (1 - rate)^49 = 0.82: of the ~500-1000 sent in
    # 2 s, 100-180 are damaged (counted as dropped, or lost: a gap); measured 150-294 (a dropped
    # delimiter or a byte flipped to 0x00 damages two frames). A quarter of the per-frame
    # expectation is far outside the Poisson spread.
    sent = b.status_count - n_status + bad
    assert bad > 0.25 * sent * (1.0 - (1.0 - rate) ** 49), (ps, sent)
    assert emu.parser.stats.dropped + emu.stats.out_of_order > 0
    assert h.level >= 1 and ("link errors" in h.message or "no status" in h.message)
    assert _holding(emu, hold_band) and loop.nonfinite == 0  # measured <= 0.8 mrad
    # the link is clean again: OK once the last bad frame left the report's window (2 s, sampled
    # every 0.25 s; measured 1.79-1.92 s)
    t_clean = time.monotonic()
    assert wait_until(lambda: b.health().level == 0, 5.0), b.health().message
    assert time.monotonic() - t_clean <= LINK_ERROR_WINDOW_S + 2 * LINK_ERROR_STEP_S
    n = emu.stats.commands_applied
    assert wait_until(lambda: emu.stats.commands_applied > n + 50, 5.0)


def test_silent_driver_stops_the_bridge_then_recovers(rig: tuple, hold_band: float) -> None:
    emu, b, loop = rig
    emu.set_silent(True)
    assert wait_until(lambda: "no status" in b.health().message, 2.0)
    assert b.health().level == 2 and not b.can_command()
    sent, calls = b.commands_sent, loop.calls
    # the gate: nothing left the bridge later than status_timeout_s after the newest STATUS
    assert b.last_command_time_s <= b.last_status_time_s + b.config.status_timeout_s
    # the drivers' watchdog trips and they hold where they were
    assert wait_until(lambda: emu.state == P.DriverState.WATCHDOG, 3.0)
    time.sleep(0.3)
    assert b.commands_sent == sent and loop.calls == calls  # no command, no wake-up with an old reading
    assert _holding(emu, hold_band)  # the drivers' HOLD sags: measured 5.2-7.8 mrad
    emu.set_silent(False)
    assert wait_until(lambda: emu.state == P.DriverState.ENABLED and b.health().level == 0, 5.0), b.health().message
    n = emu.stats.commands_applied
    assert wait_until(lambda: emu.stats.commands_applied > n + 50, 5.0)
    assert _holding(emu, hold_band) and loop.nonfinite == 0


def test_added_latency_beyond_the_status_timeout_stops_commanding(rig: tuple) -> None:
    emu, b, _ = rig
    emu.set_link_faults("to_pc", latency_s=0.3)
    assert wait_until(lambda: "no status" in b.health().message, 3.0)
    time.sleep(0.5)
    # the bridge commands again once the delayed statuses flow (each fresh on arrival), on readings
    # 0.3 s old: no derived bound for that loop; measured 4.5-9.8 mrad
    assert _holding(emu, 0.02)
    emu.clear_faults()
    assert wait_until(lambda: b.health().level == 0 and emu.state == P.DriverState.ENABLED, 5.0), b.health().message


def test_unplugged_port_is_reported_and_reconnected(rig: tuple, hold_band: float) -> None:
    emu, b, loop = rig
    emu.unplug()
    assert wait_until(lambda: not b.connected, 3.0)
    assert "lost" in b.health().message and b.health().level == 2
    assert wait_until(lambda: emu.state == P.DriverState.WATCHDOG, 3.0)
    time.sleep(0.3)
    emu.replug()
    assert wait_until(lambda: b.connected and b.health().level == 0, 5.0), b.health().message
    assert b.reconnects >= 1
    n = emu.stats.commands_applied
    assert wait_until(lambda: emu.stats.commands_applied > n + 50, 5.0)
    assert _holding(emu, hold_band) and loop.nonfinite == 0  # measured 0.08-2.1 mrad


def test_driver_fault_flag_latches_and_nothing_is_commanded(rig: tuple) -> None:
    emu, b, _ = rig
    emu.set_motor_fault(1, P.MotorFlag.DRIVER_FAULT)
    assert wait_until(lambda: b.latched is not None, 2.0)
    assert b.health().message == "driver fault: joint 2: driver fault" and not b.can_command()
    sent, applied = b.commands_sent, emu.stats.commands_applied
    time.sleep(0.5)
    assert b.commands_sent == sent and emu.stats.commands_applied == applied
    assert emu.state == P.DriverState.FAULTED and b.commands_suppressed > 0


def test_frozen_encoder_while_moving_is_detected_and_the_drivers_disabled(rig: tuple) -> None:
    emu, b, loop = rig
    period = b.config.status_period_s
    seen: dict[str, float] = {}
    times: list[float] = []
    top_speed = [0.0]

    def probe(s: JointSample) -> None:  # on the I/O thread, right after the reading
        times.append(s.time_s)
        theta, omega, _ = emu.true_state()
        top_speed[0] = max(top_speed[0], abs(float(omega[0])))
        if b.latched is not None and "travel" not in seen:
            late = emu.firmware.driver_time_us(time.monotonic()) * 1e-6 - s.time_s  # how old the reading is
            h = np.diff(times)
            seen.update(travel=0.5 - float(theta[0]), late=late, k=int(np.sum(h <= 1.5 * period)),
                        gaps=float(np.sum(h[h > 1.5 * period])))

    with loop.lock:
        emu.freeze_encoder(0)  # broken: the hold loop sees joint 1 stuck at 0.5 rad ...
        loop.target = np.array([0.3, 0.5, 0.5])  # ... while it drives it up (it never "arrives")
        loop.probe = probe
    assert wait_until(lambda: b.latched is not None and "travel" in seen, 3.0)
    assert b.latched is not None and b.latched.startswith("encoder mismatch on joint 1")
    # As in test_bridge: the filter m_k = sum a (1 - a)^(k - i) w_i (a = T / (F + T), w_i the
    # back-EMF speed of period i = its travel / T) had |m| <= limit at the status before the trip,
    # so the travel it had seen was at most (F + T) limit (1 - a)^-(k - 1), k = the compared
    # statuses since the motion started. Not seen by it: the last period, intervals it skips (lost
    # or late statuses, > 1.5 T), and the motion until the truth was read ("late": the reading's
    # age then, in driver time), each at most at the top speed. Measured (6 runs, 3 with two busy
    # CPU loops): 4.0-8.7 mrad of travel against bounds of 9.7-15.7 mrad (k = 88-98 statuses: the
    # hold torque saturates, the joint creeps up at ~0.04 rad/s; skipped intervals 0-0.13 s).
    lim = b.config.encoder_mismatch_rad_s
    a = period / (MISMATCH_FILTER_S + period)
    k = int(seen["k"])
    unseen_s = period + seen["gaps"] + max(seen["late"], 0.0)
    bound = (MISMATCH_FILTER_S + period) * lim * (1.0 - a) ** -(k - 1) + top_speed[0] * unseen_s
    assert 0.0 < seen["travel"] < bound, (seen, bound, top_speed)
    assert "encoder mismatch on joint 1" in b.health().message
    assert wait_until(lambda: emu.state == P.DriverState.DISABLED, 2.0)
    sent, applied = b.commands_sent, emu.stats.commands_applied
    time.sleep(0.3)
    assert b.commands_sent == sent and emu.stats.commands_applied == applied and loop.nonfinite == 0
    assert np.isfinite(emu.true_theta()).all()


def test_readings_are_stamped_when_the_boards_took_them(rig: tuple) -> None:
    """The emulator runs in this process on the same monotonic clock, so the instant the boards
    sampled each STATUS is known exactly: its driver time plus the firmware's clock origin (found to 1 us). The
    bridge's stamp (``taken_s``, from PING/PONG and the arrivals) is within half its best PING round
    trip of it (+ 2 us: the origin and driver_time_us are whole microseconds) and never after the arrival; the
    arrival itself is later by the transport (measured 0.1-1 ms here)."""
    emu, b, loop = rig
    got: list[tuple[float, float, float, float]] = []  # (true taken, stamp, arrival, best round trip then)
    now = time.monotonic()
    origin = now - emu.firmware.driver_time_us(now) * 1e-6  # driver time 0 on our clock, within 1 us
    real = loop.on_sample

    def listener(s: JointSample, taken_s: float) -> None:
        got.append((origin + s.time_s, taken_s, b.last_status_time_s, b.driver_clock.round_trip_s or math.inf))
        real(s, taken_s)

    assert wait_until(lambda: b.driver_clock.synchronized, 2.0)  # a PING every clock_sync_period_s
    b.set_listener(listener)
    time.sleep(1.0)
    b.set_listener(real)
    assert len(got) > 200
    true_s, stamp, arrival, rtt = (np.array(x) for x in zip(*got[50:], strict=True))
    assert np.all(stamp <= arrival) and np.all(rtt < 0.05)
    assert np.all(np.abs(stamp - true_s) <= 0.5 * rtt + 2e-6), (np.abs(stamp - true_s).max(), rtt)
    assert np.median(arrival - true_s) > np.median(np.abs(stamp - true_s))
