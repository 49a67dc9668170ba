"""The bridge composed (delta_sim.hardware.bridge) against the real firmware, frame for frame.

Deterministic, no thread, no pty, no sleep: the bridge's link reads an in-memory byte pipe
(:class:`~delta_sim.hardware.link.MemoryPort`) of the real protocol; at the other end runs
:class:`~delta_sim.hardware.firmware.DriverFirmware` (the driver state machine and the emulated
robot, clock-free). One exchange per STATUS on a scripted clock: at ``t`` the firmware emits its
STATUS, the bridge reads it at ``t + LATENCY_S`` (its clock) and answers, the firmware receives the
answer at ``t + 2 LATENCY_S``. The I/O thread's loop is :meth:`SerialLink.poll`, called here.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from delta_description import load_robot
from delta_sim.backend import JointSample
from delta_sim.hardware import protocol as P
from delta_sim.hardware.bridge import SerialConfig, SerialDriverBackend
from delta_sim.hardware.firmware import DriverFirmware
from delta_sim.hardware.homing import SETTLE_TOLERANCE_RAD
from delta_sim.hardware.link import MemoryPort
from delta_sim.hardware.referencing import ENABLE_ATTEMPTS
from delta_sim.hardware.safety import MISMATCH_FILTER_S, check_config_ack
from delta_sim.plant import DeltaPlant

ROBOT = load_robot("thesis_delta")
LATENCY_S = 0.0002
START = (0.5, 0.5, 0.5)


class Bench:
    """Bridge + firmware on one scripted clock (module docstring)."""

    def __init__(self, theta0: tuple[float, float, float] = START, direction: tuple[int, int, int] = (1, 1, 1),
                 mode: str = "torque", boot_id: int = 0x5EED0001, **config: object) -> None:
        self.t = 0.0
        self.theta0 = theta0
        self.direction = direction
        self.fw = self._firmware(boot_id)
        self.port: MemoryPort | None = None
        self.logs: list[tuple[str, str]] = []
        cfg = SerialConfig(port="mem", direction=tuple(float(d) for d in direction), **config)  # type: ignore[arg-type]
        self.bridge = SerialDriverBackend(ROBOT, cfg, log=lambda lv, text: self.logs.append((lv, text)), mode=mode,
                                          clock=lambda: self.t, open_port=self._open)
        self.parser = P.FrameParser(accept=frozenset({P.MsgType.COMMAND, P.MsgType.ENABLE, P.MsgType.CONFIG,
                                                      P.MsgType.PING}))
        #: per exchange: the frames the bridge sent in answer to that STATUS
        self.answers: list[list[P.Message]] = []
        self.between: Callable[[], None] | None = None  # runs after each exchange (the "executor")

    def _firmware(self, boot_id: int) -> DriverFirmware:
        plant = DeltaPlant(ROBOT, mode="motor", encoder_quantization=False)
        plant.reset(np.array(self.theta0))
        return DriverFirmware(plant, t=self.t, direction=self.direction, boot_id=boot_id)

    def _open(self, device: str, baud: int) -> MemoryPort:
        self.port = MemoryPort()
        return self.port

    def exchange(self) -> None:
        """One STATUS period: firmware out, bridge in and out, firmware in."""
        ts = self.fw.next_status_s
        out = self.fw.poll(ts)
        self.t = ts + LATENCY_S
        if self.port is not None and not self.port.closed:
            self.port.feed(out)
        self.bridge.link.poll()
        if self.between is not None:
            self.between()
        sent = self.port.take() if self.port is not None else b""
        self.answers.append([m for _, m in self.parser.feed(sent)])
        self.fw.receive(sent, ts + 2 * LATENCY_S)

    def flush(self) -> None:
        """Deliver what the bridge sent outside an exchange (a caller's send) to the firmware now."""
        if self.port is not None:
            self.fw.receive(self.port.take(), self.t)

    def run(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end:
            self.exchange()

    def run_until(self, cond: Callable[[], bool], seconds: float) -> float:
        """Exchange until ``cond()``; returns the clock then. Fails after ``seconds``."""
        end = self.t + seconds
        while not cond():
            assert self.t < end, f"not within {seconds} s: {self.bridge.health().message}; logs {self.logs[-5:]}"
            self.exchange()
        return self.t

    def connect(self) -> None:
        b = self.bridge
        self.run_until(lambda: b.config_ack is not None and not b.supervisor.stale(self.t), 1.0)
        assert b.config_ack is not None
        assert check_config_ack(b.config_ack, b.config.driver_config(), b.config.expected_boot_id) is None

    def reference(self, target: tuple[float, float, float] = START, seconds: float = 30.0) -> JointSample:
        job = self.bridge.begin_reference(target)
        self.run_until(lambda: job.finished, seconds)
        assert job.error is None, job.error
        assert job.sample is not None
        return job.sample

    def commands(self, since: int = 0) -> list[int]:
        """COMMAND frames the bridge sent per STATUS, from exchange ``since`` on."""
        return [sum(isinstance(m, P.Command) for m in a) for a in self.answers[since:]]

    def true_theta(self) -> np.ndarray:
        return np.array(self.fw.plant.true_joints[0])


def q_rad() -> float:
    return 2.0 * math.pi / (ROBOT.actuator.encoder_counts_per_rev * ROBOT.actuator.gear_ratio)


@pytest.mark.parametrize("direction", [(1, 1, 1), (1, -1, 1)], ids=["normal", "reversed joint 2"])
def test_reference_homes_moves_to_the_start_and_holds(direction: tuple[int, int, int]) -> None:
    # joint 3 powers up on its switch (it backs off first); short moves keep the test quick
    target = (-0.2, -0.2, -0.2)
    bench = Bench(theta0=(-0.2, 0.0, -0.55), direction=direction, homing_speed_rad_s=0.8)
    b = bench.bridge
    bench.connect()
    assert not b.referenced and b.send(np.zeros(3)) is False and b.commands_sent == 0
    s = bench.reference(target)
    assert b.referenced and b.holding and b.homing_result is not None
    res = b.homing_result
    assert bench.logs == [("info", "homing: joints move up (negative angles) at 0.8 rad/s to their home switches"),
                          ("info", f"homed: switches at {np.round(res.capture_rad, 5).tolist()} rad of encoder "
                                   f"travel; offsets {np.round(res.offset_rad, 5).tolist()} rad")]
    # Offsets = the true angles at zero counts. The true switch point lies between the two
    # statuses bracketing the capture (counts and switch sampled together), each count rounded by
    # q/2: good to their travel (slow speed x one period) + 1.5 q.
    q = q_rad()
    err = np.abs(b.offset_rad - np.array(bench.fw.theta0))
    assert np.all(err <= b.homing_result.uncertainty_rad + 1.5 * q), (err, b.homing_result.uncertainty_rad)
    # done = every profile error below the settle tolerance; the encoders are good to q/2 on top
    np.testing.assert_allclose(s.position_rad, target, atol=SETTLE_TOLERANCE_RAD)
    np.testing.assert_allclose(bench.true_theta(), target, atol=SETTLE_TOLERANCE_RAD + err.max() + q / 2)
    # it holds there on its own (positioning law at every STATUS): later still within the tolerance
    bench.run(0.5)
    np.testing.assert_allclose(bench.true_theta(), target, atol=SETTLE_TOLERANCE_RAD + err.max() + q / 2)
    assert b.health().level == 0 and b.latched is None
    assert all(n == 1 for n in bench.commands(len(bench.answers) - 200))  # one COMMAND per STATUS


def test_referencing_that_fails_brakes_the_drivers() -> None:
    # an over-current that stays: ENABLE(clear) cannot clear it, the drivers stay FAULTED
    bench = Bench(homing="none", offset_rad=START)
    b = bench.bridge
    bench.connect()
    bench.fw.set_motor_fault(1, P.MotorFlag.OVER_CURRENT)
    n0 = len(bench.answers)
    job = b.begin_reference(START)
    assert b.referencing is job
    bench.run_until(lambda: job.finished, 2.0)
    assert job.error == (f"the drivers did not enable after {ENABLE_ATTEMPTS} ENABLE(clear) "
                         "(state FAULTED: joint 2: over-current)")
    sent = [m for a in bench.answers[n0:] for m in a]
    assert sent.count(P.Enable(0b111, clear_faults=True)) == ENABLE_ATTEMPTS and sent[-1] == P.Enable(0)
    assert not any(isinstance(m, P.Command) for m in sent)  # nothing but ENABLEs reached the drivers
    assert b.referencing is None and not b.referenced and not b.holding and b.send(np.zeros(3)) is False


def _referenced(mode: str = "torque", **config: object) -> Bench:
    bench = Bench(homing="none", offset_rad=START, mode=mode, **config)
    bench.connect()
    bench.reference(START)
    return bench


def _pd(b: SerialDriverBackend, seen: Callable[[JointSample, float], None] | None = None
        ) -> Callable[[JointSample, float], None]:
    """The in-loop controller's part: a PD command for each reading (``seen`` is told of each first)."""
    def listener(sample: JointSample, recv_s: float) -> None:
        if seen is not None:
            seen(sample, recv_s)
        b.send(20.0 * (np.array(START) - sample.position_rad) - 1.0 * np.asarray(sample.velocity_rad_s))
    return listener


def test_statuses_read_at_once_are_answered_once_for_the_newest() -> None:
    # The I/O thread was held up (or the statuses bunched on the way): three STATUS frames arrive
    # in one read. Each updates the reading and the supervisor; only the newest is answered (one
    # listener call, one COMMAND), the two older are counted as superseded.
    bench = _referenced("torque")
    b = bench.bridge
    b.release()
    seen: list[float] = []
    b.set_listener(_pd(b, lambda sample, _recv_s: seen.append(sample.time_s)))
    bench.run(0.1)
    n_seen, n_status, sent = len(seen), b.status_count, b.commands_sent
    burst, times = b"", []
    for _ in range(3):
        times.append(bench.fw.next_status_s)
        burst += bench.fw.poll(times[-1])
    bench.t = times[-1] + LATENCY_S
    assert bench.port is not None
    bench.port.feed(burst)
    bench.bridge.link.poll()
    assert b.status_count == n_status + 3 and b.superseded == 2
    assert len(seen) == n_seen + 1 and b.commands_sent == sent + 1
    assert seen[-1] == pytest.approx(b.read().time_s) and b.read().time_s - seen[-2] == pytest.approx(
        3 * b.config.status_period_s, abs=1e-6)  # the newest, three periods after the last answered
    assert dict(b.health().values)["statuses_superseded"] == "2"
    bench.run(0.1)  # one at a time again: each answered
    assert b.superseded == 2 and len(seen) - n_seen - 1 == b.status_count - n_status - 3


def test_torque_mode_sends_one_command_per_status() -> None:
    bench = _referenced("torque")
    b = bench.bridge
    b.release()
    # in-loop controller: the listener's command is the only one (the held-torque re-send is skipped)
    b.set_listener(_pd(b))
    n0 = len(bench.answers)
    bench.run(0.5)
    assert bench.commands(n0) == [1] * (len(bench.answers) - n0)
    # no listener: the last torque is re-sent at every STATUS (fresh back-EMF) for torque_hold_s
    b.set_listener(None)
    assert b.send(np.zeros(3))
    bench.flush()
    n1 = len(bench.answers)
    bench.run(0.1)
    per_status = bench.commands(n1)
    period = b.config.status_period_s
    fresh = math.floor((b.torque_hold_s - LATENCY_S) / period + 1e-9)  # statuses within 50 ms of the command
    assert per_status[:fresh] == [1] * fresh and set(per_status[fresh + 1:]) == {0}
    # a controller node's command between statuses comes on top of the re-send: two (documented)
    b.send(np.zeros(3))
    bench.flush()
    bench.between = lambda: b.send(np.zeros(3))
    n2 = len(bench.answers)
    bench.run(0.02)
    assert set(bench.commands(n2)) == {2}


def test_motor_mode_sends_the_listener_command_only() -> None:
    bench = _referenced("motor")
    b = bench.bridge
    b.release()
    b.set_listener(lambda s, t: b.send(np.zeros(3)))
    n0 = len(bench.answers)
    bench.run(0.2)
    assert bench.commands(n0) == [1] * (len(bench.answers) - n0)


def test_silent_drivers_stop_commanding_without_waking_the_listener_then_recover() -> None:
    bench = _referenced("torque")
    b = bench.bridge
    b.release()
    calls: list[float] = []
    b.set_listener(_pd(b, lambda _sample, recv_s: calls.append(recv_s)))
    bench.run(0.2)
    bench.fw.set_silent(True)
    last = b.last_status_time_s
    n_calls, n_sent = len(calls), b.commands_sent
    t_stale = bench.run_until(lambda: not b.can_command(), 1.0)
    # commanding stops at the first tick after the newest STATUS is status_timeout_s old (ticks
    # come every status period here)
    timeout, period = b.config.status_timeout_s, b.config.status_period_s
    assert last + timeout - 1e-9 < t_stale <= last + timeout + period + 1e-9
    assert "no status from the drivers" in b.health().message and b.health().level == 2
    assert ("error", f"no status from the drivers for {(t_stale - last) * 1e3:.0f} ms: stopped commanding "
                     "(the drivers' watchdog takes over)") in bench.logs
    bench.run(0.5)
    assert len(calls) == n_calls  # no wake-up with an old reading (it was a duplicate with a new stamp)
    assert b.commands_sent == n_sent  # nothing sent while stale
    assert bench.fw.state == P.DriverState.WATCHDOG  # the drivers' own watchdog took over
    bench.fw.set_silent(False)
    # statuses again: the listener's next command finds the drivers in WATCHDOG and re-enables them
    t_back = bench.run_until(lambda: b.can_command() and bench.fw.state == P.DriverState.ENABLED, 0.1)
    assert t_back - bench.fw.next_status_s < 0.02
    assert ("info", "driver status stream is back") in bench.logs
    n3 = len(bench.answers)
    bench.run(0.2)
    assert bench.commands(n3) == [1] * (len(bench.answers) - n3) and b.health().level == 0


def test_frozen_encoder_latches_and_disables_the_drivers() -> None:
    bench = _referenced("torque")
    b = bench.bridge
    bench.fw.freeze_encoder(0)
    b.hold((0.3, 0.5, 0.5))  # the hold law drives joint 1 up; its encoder never says so
    theta_start = bench.true_theta()[0]
    n0 = b.status_count
    bench.run_until(lambda: b.latched is not None, 1.0)
    assert b.latched is not None and b.latched.startswith("encoder mismatch on joint 1")
    k = b.status_count - n0  # statuses since the motion started; the k-th tripped
    travel = theta_start - bench.true_theta()[0]
    speed = abs(bench.fw.plant.true_joints[1][0])
    # The filter is m_k = sum_i a (1 - a)^(k - i) w_i with a = T / (F + T) and w_i the back-EMF
    # speed over period i (= travel_i / T by the armature equation on period means), so
    # m_k >= (1 - a)^k x_k / (F + T). The status before the trip had |m| <= limit: the travel then
    # was x <= (F + T) limit (1 - a)^-(k - 1); add the last period and the 2 x 0.2 ms until the
    # firmware brakes, at the present speed. Measured 5.85 mrad against 5.99 (k = 7, 0.7 rad/s).
    lim, T = b.config.encoder_mismatch_rad_s, b.config.status_period_s
    a = T / (MISMATCH_FILTER_S + T)
    bound = (MISMATCH_FILTER_S + T) * lim * (1.0 - a) ** -(k - 1) + speed * (T + 2 * LATENCY_S)
    assert 0.0 < travel < bound, (travel, bound, k)
    bench.run(0.05)
    assert bench.fw.state == P.DriverState.DISABLED and not b.can_command()
    assert b.health().level == 2 and "encoder mismatch on joint 1" in b.health().message


def test_motor_fault_latches_until_the_next_referencing() -> None:
    bench = _referenced("torque")
    b = bench.bridge
    b.release()
    b.set_listener(_pd(b))
    bench.run(0.1)
    bench.fw.set_motor_fault(1, P.MotorFlag.DRIVER_FAULT)
    bench.run_until(lambda: b.latched is not None, 0.1)
    assert b.latched == "driver fault: joint 2: driver fault"
    assert not b.send(np.zeros(3)) and b.health().message == "driver fault: joint 2: driver fault"
    n = b.commands_sent
    bench.fw.set_motor_fault(1, P.MotorFlag.DRIVER_FAULT, active=False)  # repaired ...
    bench.run(0.2)
    assert b.latched is not None and b.commands_sent == n  # ... but still latched
    b.set_listener(None)
    bench.reference(START)  # the operator re-references: ENABLE(clear), latch forgotten
    assert b.latched is None and b.referenced and bench.fw.state == P.DriverState.ENABLED


def test_driver_reboot_latches() -> None:
    bench = _referenced("torque")
    b = bench.bridge
    assert b.boot_id == 0x5EED0001
    assert bench.port is not None
    bench.port.fail("unplugged")  # the boards lose power: the port goes, new boards come back
    bench.fw = bench._firmware(boot_id=0x5EED0002)
    t_lost = bench.t
    bench.run_until(lambda: b.latched is not None, 2.0)
    assert b.latched is not None and "restarted (boot id 5eed0001 -> 5eed0002)" in b.latched
    assert b.connected and b.reconnects == 1 and bench.t - t_lost >= b.config.reconnect_period_s
    assert not b.can_command() and b.health().level == 2


def test_hold_and_release() -> None:
    bench = _referenced("torque")
    b = bench.bridge
    assert b.holding and b.send(np.zeros(3)) is False  # holding after referencing
    b.release()
    assert not b.holding and b.send(np.zeros(3)) is True
    b.hold()
    assert b.holding
    b.disable()
    bench.run(0.05)
    assert bench.fw.state == P.DriverState.DISABLED and not b.holding and not b.can_command()
    assert b.send(np.zeros(3)) is False
    b.release()  # activate after a braking deactivate: the drivers are enabled again
    bench.flush()
    bench.run_until(b.can_command, 0.01)
    assert bench.fw.state == P.DriverState.ENABLED and b.send(np.zeros(3)) is True
    with pytest.raises(Exception, match="not referenced"):
        SerialDriverBackend(ROBOT, SerialConfig(port="x")).hold()
