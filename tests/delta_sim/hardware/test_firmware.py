"""The driver boards' firmware state machine, deterministically: scripted frames at scripted times.

No threads, no pseudo-terminal, no sleeps: each test builds a :class:`DriverFirmware` on the thesis
robot (DeltaPlant in motor mode), feeds it frames made with ``protocol.encode_frame`` at chosen
times and decodes what :meth:`DriverFirmware.poll` returns with the PC's own ``FrameParser``.

Mechanism numbers used for the bounds (thesis robot, from its description; computed in
:func:`_constants`): N K = 5.92 N m/A, R = 0.587 ohm, L = 1.6 mH (L/R = 2.7 ms), N^2 B = 5.07
N m s/rad, gravity at theta = 0.5 rad |g| = 2.73 N m per joint, joint inertia M_ii = 0.166 kg m^2,
10 104 encoder counts per rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from delta_description import load_robot
from delta_description.errors import ParameterError
from delta_sim import DeltaPlant
from delta_sim.hardware import protocol as P
from delta_sim.hardware.firmware import (
    HOLD_KI_V_PER_RAD_S,
    HOLD_KP_V_PER_RAD,
    MAX_BUNCH,
    MAX_PHYSICS_GAP_S,
    DriverFirmware,
)

ROBOT = load_robot("thesis_delta")
START = (0.5, 0.5, 0.5)
PERIOD = P.Config().status_period_us * 1e-6  # 2 ms, the default status period
Q15 = P.DUTY_SCALE
FROM_PC = frozenset({P.MsgType.STATUS, P.MsgType.CONFIG_ACK, P.MsgType.PONG})


@dataclass(frozen=True)
class Constants:
    nk: float  # N K, N m/A
    r: float  # ohm
    l_over_r: float  # s
    rotor_damping: float  # N^2 B, N m s/rad (joint side)
    viscous: float  # joint friction b, N m s/rad
    coulomb: float  # joint friction c, N m
    gravity: np.ndarray  # g(theta) at START, N m (M theta_ddot + g = tau)
    inertia: float  # largest diagonal of M at START, kg m^2
    supply: float  # V


def _constants() -> Constants:
    plant = DeltaPlant(ROBOT, mode="motor", encoder_quantization=False)
    m = plant.motor
    return Constants(nk=m.joint_torque_per_amp, r=m.resistance_ohm, l_over_r=m.inductance_h / m.resistance_ohm,
                     rotor_damping=m.reflected_damping_nm_s_per_rad, viscous=ROBOT.friction.viscous_nm_s_per_rad,
                     coulomb=ROBOT.friction.coulomb_nm, gravity=plant.dynamics.gravity_torque(np.array(START)),
                     inertia=float(np.max(np.diag(plant.dynamics.mass_matrix(np.array(START))))),
                     supply=m.supply_voltage_v)


C = _constants()


class Rig:
    """A firmware powered up at t = 0 and the PC's end of the protocol (its seq and parser)."""

    def __init__(self, theta: tuple[float, float, float] = START, direction: tuple[int, int, int] = (1, 1, 1),
                 current: np.ndarray | None = None, home_switch_rad: tuple[float, float, float] = (-0.5, -0.5, -0.5),
                 supply_v: float | None = None, t0: float = 0.0) -> None:
        self.plant = DeltaPlant(ROBOT, mode="motor", encoder_quantization=False)
        self.plant.reset(np.array(theta), current_a=current)
        self.fw = DriverFirmware(self.plant, t0, direction=direction, home_switch_rad=home_switch_rad,
                                 supply_v=supply_v, boot_id=0x1234ABCD)
        self.direction = direction
        self.seq = 0
        self.pc = P.FrameParser(accept=FROM_PC)
        self.pc_seq = P.SequenceFilter()

    def send(self, msg: P.Message, t: float, seq: int | None = None) -> int:
        """Deliver ``msg`` at ``t`` with the next sequence number (or ``seq``); returns the seq used."""
        if seq is None:
            self.seq += 1
            seq = self.seq
        self.fw.receive(P.encode_frame(msg, seq), t)
        return seq

    def poll(self, t: float) -> list[P.Message]:
        """What the boards transmit at ``t``, decoded (every frame checked by the PC's sequence filter)."""
        out = []
        for seq, m in self.pc.feed(self.fw.poll(t)):
            assert self.pc_seq.accept(seq)
            out.append(m)
        return out

    def status(self, t: float) -> P.Status:
        """The one STATUS due at ``t``."""
        got = [m for m in self.poll(t) if isinstance(m, P.Status)]
        assert len(got) == 1, (t, got)
        return got[0]

    def run(self, until: float) -> list[tuple[float, P.Status]]:
        """Poll at every due instant up to ``until``; the STATUS frames with their times."""
        out = []
        while self.fw.next_status_s <= until:
            t = self.fw.next_status_s
            out.append((t, self.status(t)))
        return out

    def angle(self, counts: int, j: int) -> float:
        """Joint angle (rad, relative to power-up) from driver counts."""
        return self.direction[j] * counts / self.fw.counts_per_rad


def _equilibrium() -> tuple[np.ndarray, np.ndarray]:
    """Currents (A) that hold the arms still at START against gravity, and the voltages (V, = R i)
    that keep those currents at standstill: the plant then stays exactly at rest."""
    i = C.gravity / C.nk
    return i, i * C.r


def _volts_mv(v: np.ndarray, direction: tuple[int, int, int]) -> tuple[int, int, int]:
    """A VOLTAGE command's values (driver frame, mV)."""
    mv = [round(direction[j] * float(v[j]) * 1e3) for j in range(3)]
    return mv[0], mv[1], mv[2]


# ----- enable, commands, acknowledgement -------------------------------------------------------
def test_power_up_status_then_enable_and_disable() -> None:
    rig = Rig(t0=100.0)  # the driver clock counts from power-up, whatever the caller's origin
    s = rig.status(100.0)
    assert s.state == P.DriverState.DISABLED and s.driver_time_us == 0 and s.ack_seq == 0
    assert s.supply_mv == 24000 and s.rx_errors == 0 and s.flags == 0
    assert [m.counts for m in s.motors] == [0, 0, 0]  # incremental encoders read 0 at power-up
    assert not any(m.flags & P.MotorFlag.ENABLED for m in s.motors)
    rig.send(P.Enable(0b101), 100.001)
    s = rig.status(100.002)
    assert s.state == P.DriverState.ENABLED and abs(s.driver_time_us - 2000) <= 1  # us, truncated
    assert [bool(m.flags & P.MotorFlag.ENABLED) for m in s.motors] == [True, False, True]
    rig.send(P.Enable(0), 100.003)
    s = rig.status(100.004)
    assert s.state == P.DriverState.DISABLED and not any(m.flags & P.MotorFlag.ENABLED for m in s.motors)
    assert rig.fw.stats.enables == 2


def test_command_is_applied_acknowledged_and_reported_as_period_means() -> None:
    """At the gravity equilibrium (currents g / (N K), command R i) the applied voltage and the
    current are constant, so the period means in STATUS equal them: duty = V / supply in Q15 (the
    mV command rounds to < 0.5 mV: < 1 Q15 step), current = i to the mA (the 0.5 mV rounding
    moves the arms by ~1e-6 rad in 10 ms: the current changes by far less than 1 mA)."""
    direction = (1, -1, 1)
    i_eq, v_eq = _equilibrium()
    rig = Rig(direction=direction, current=i_eq)
    mv = _volts_mv(v_eq, direction)
    rig.send(P.Enable(0b111), 0.0)
    seq = rig.send(P.Command(P.CommandMode.VOLTAGE, mv), 0.0)  # no time at 0 V in between
    for _t, s in rig.run(0.010):
        assert s.state == P.DriverState.ENABLED and s.ack_seq == seq
        for j, m in enumerate(s.motors):
            assert abs(m.duty - mv[j] * 1e-3 / C.supply * Q15) <= 1.0, (j, m)
            assert abs(m.current_ma - direction[j] * i_eq[j] * 1e3) <= 1.0, (j, m)
            assert m.counts == 0  # at rest
    assert rig.fw.stats.commands_applied == 1 and list(rig.fw.stats.command_times) == [0.0]
    # a duty command changed mid-period: the STATUS reports the time-weighted mean of the two duties
    t = rig.fw.next_status_s
    rig.send(P.Command.duty([0.2, 0.2, 0.2]), t - PERIOD)  # right at the start of the period ...
    rig.send(P.Command.duty([0.6, -0.4, 0.0]), t - 0.25 * PERIOD)  # ... and for its last quarter
    s = rig.status(t)
    expected = [0.75 * 0.2 + 0.25 * 0.6, 0.75 * 0.2 - 0.25 * 0.4, 0.75 * 0.2]
    for j, m in enumerate(s.motors):
        assert abs(m.duty - expected[j] * Q15) <= 1.0, (j, m.duty, expected[j] * Q15)


def test_command_while_not_enabled_is_rejected_and_flagged_for_one_status() -> None:
    rig = Rig()
    rig.status(0.0)
    seq = rig.send(P.Command.duty([0.5, 0.5, 0.5]), 0.001)
    s = rig.status(0.002)
    assert s.flags & P.GlobalFlag.COMMAND_REJECTED and s.state == P.DriverState.DISABLED
    assert [m.duty for m in s.motors] == [0, 0, 0]  # DISABLED brakes: 0 V
    assert s.ack_seq == seq  # acknowledged as received (the firmware's rule today), not applied
    assert rig.fw.stats.commands_rejected == 1 and rig.fw.stats.commands_applied == 0
    assert not rig.status(0.004).flags & P.GlobalFlag.COMMAND_REJECTED  # "since the last STATUS"


def test_repeated_old_and_corrupt_frames_are_dropped_and_counted() -> None:
    rig = Rig()
    rig.send(P.Enable(0b111), 0.0, seq=10)
    rig.send(P.Command.duty([0.1, 0.1, 0.1]), 0.0001, seq=11)
    rig.send(P.Command.duty([0.9, 0.9, 0.9]), 0.0002, seq=11)  # repeated seq: dropped
    rig.send(P.Command.duty([0.9, 0.9, 0.9]), 0.0003, seq=9)  # older: dropped
    bad = bytearray(P.encode_frame(P.Command.duty([0.9, 0.9, 0.9]), 12))
    bad[3] ^= 0x01  # a flipped bit: CRC error
    rig.fw.receive(bytes(bad), 0.0004)
    assert rig.status(0.0).ack_seq == 0  # the power-up STATUS went out before those frames came
    s = rig.status(0.002)
    assert s.ack_seq == 11 and s.rx_errors == 3
    assert rig.fw.stats.out_of_order == 2 and rig.fw.parser.stats.crc_errors == 1
    assert all(abs(m.duty - 0.1 * (0.002 - 0.0001) / 0.002 * Q15) <= 1 for m in s.motors)  # 0.1 from 0.1 ms
    # a CONFIG restarts the sequence (a host that reconnects starts again low)
    rig.send(P.Config(), 0.003, seq=1)
    rig.send(P.Command.duty([0.3, 0.3, 0.3]), 0.003, seq=2)
    assert rig.status(0.004).ack_seq == 2


# ----- the command watchdog and its safe actions --------------------------------------------------
def _trip(rig: Rig, action: P.WatchdogAction, watchdog_ms: int = 20) -> float:
    """CONFIG with ``action``, ENABLE and a COMMAND holding the equilibrium at t = 0 (STATUS polled
    there), the same COMMAND once more at 0.5 ms, then silence from the PC; returns that last
    command's time."""
    _, v_eq = _equilibrium()
    command = P.Command(P.CommandMode.VOLTAGE, _volts_mv(v_eq, rig.direction))
    rig.send(P.Config(watchdog_ms=watchdog_ms, watchdog_action=action), 0.0)
    rig.send(P.Enable(0b111), 0.0)
    rig.send(command, 0.0)
    rig.poll(0.0)
    t_cmd = 0.0005
    rig.send(command, t_cmd)
    return t_cmd


def _until_tripped(rig: Rig) -> float:
    """Poll every STATUS until the watchdog has tripped; returns that STATUS's time."""
    while rig.fw.state != P.DriverState.WATCHDOG:
        t = rig.fw.next_status_s
        rig.status(t)
    return t


def test_watchdog_trips_after_watchdog_ms_and_pings_do_not_feed_it() -> None:
    """The watchdog is checked at every STATUS: it trips at the first STATUS more than
    watchdog_ms after the last COMMAND, i.e. within one status period after the timeout."""
    i_eq, _ = _equilibrium()
    rig = Rig(current=i_eq)
    t_cmd = _trip(rig, P.WatchdogAction.BRAKE, watchdog_ms=20)
    states = []
    while rig.fw.next_status_s < 0.1:
        t = rig.fw.next_status_s
        rig.send(P.Ping(int(t * 1e6)), t - 0.001)  # a live host pinging: not a command
        msgs = rig.poll(t)
        s = next(m for m in msgs if isinstance(m, P.Status))
        states.append((t, s))
    tripped = [t for t, s in states if s.state == P.DriverState.WATCHDOG]
    assert tripped and 0.020 < tripped[0] - t_cmd <= 0.020 + PERIOD
    assert all(s.state == P.DriverState.ENABLED for t, s in states if t < tripped[0])
    assert all(s.flags & P.GlobalFlag.WATCHDOG_TRIPPED for t, s in states if t >= tripped[0])  # latched
    assert rig.fw.stats.watchdog_trips == 1 and rig.fw.stats.pings == len(states)
    rig.send(P.Enable(0b111, clear_faults=True), 0.1)
    s = rig.status(rig.fw.next_status_s)
    assert s.state == P.DriverState.ENABLED and not s.flags & P.GlobalFlag.WATCHDOG_TRIPPED


def test_watchdog_brake_shorts_the_armature() -> None:
    """BRAKE applies 0 V: then R i = -K N w (plus L di/dt, negligible once the current settles)
    and the arms sink at w = (|g| - c) / ((N K)^2 / R + N^2 B + b) = 0.042 rad/s. Measured over
    0.2..0.8 s: the speed from the counts (+/-1 count over ~250: 0.4 %) and the mean current agree
    with those laws within 2 % (|g| falls by ~1 % over the 25 mrad of travel)."""
    i_eq, _ = _equilibrium()
    rig = Rig(current=i_eq)
    _trip(rig, P.WatchdogAction.BRAKE)
    rec = [(t, s) for t, s in rig.run(0.8) if t >= 0.2]
    assert all(s.state == P.DriverState.WATCHDOG for _, s in rec)
    assert all(m.duty == 0 for _, s in rec for m in s.motors)
    (t0, s0), (t1, s1) = rec[0], rec[-1]
    g_mean = np.abs(C.gravity)  # at START; the change over the travel is inside the tolerance
    w_law = (g_mean - C.coulomb) / (C.nk**2 / C.r + C.rotor_damping + C.viscous)
    for j in range(3):
        w = (rig.angle(s1.motors[j].counts, j) - rig.angle(s0.motors[j].counts, j)) / (t1 - t0)
        i_mean = np.mean([s.motors[j].current_ma for _, s in rec]) * 1e-3
        assert w == pytest.approx(w_law[j], rel=0.02)
        assert i_mean == pytest.approx(-C.nk * w / C.r, rel=0.02)


def test_watchdog_coast_floats_the_bridge_at_the_back_emf() -> None:
    """COAST applies the back-EMF K N w (the bridge is open: no current is driven), refreshed at
    every STATUS from the speed at the start of the period (one integration step per period here:
    the reported duty is that voltage exactly, to one Q15 step). The current then decays with L/R
    (2.7 ms) except for the lag of that sample-and-hold: w changes by at most alpha T per period,
    alpha <= |g| / M_ii = 16 rad/s^2, so |i| <= K N alpha T / R = 0.32 A while accelerating and
    ~0 at constant speed; the arms fall freely (rotor damping only), >5x faster than braked."""
    i_eq, _ = _equilibrium()
    rig = Rig(current=i_eq)
    _trip(rig, P.WatchdogAction.COAST)
    t_trip = _until_tripped(rig)
    w_prev = rig.plant.true_joints[1]
    alpha = float(np.max(np.abs(C.gravity))) / C.inertia
    i_bound = C.nk * alpha * PERIOD / C.r
    rec = []
    while rig.fw.next_status_s <= 0.3:
        t = rig.fw.next_status_s
        s = rig.status(t)
        for j, m in enumerate(s.motors):
            assert abs(m.duty - C.nk * w_prev[j] / C.supply * Q15) <= 1.0, (t, j)
            if t > t_trip + 10 * C.l_over_r:  # the equilibrium current has decayed (e^-10)
                assert abs(m.current_ma) * 1e-3 <= i_bound, (t, j, m.current_ma)
        w_prev = rig.plant.true_joints[1]
        rec.append((t, s))
    assert all(abs(m.current_ma) <= 5 for m in rec[-1][1].motors)  # steady fall: no current
    w_brake = float(np.abs(C.gravity[0])) / (C.nk**2 / C.r + C.rotor_damping)
    travel = rig.angle(rec[-1][1].motors[0].counts, 0)
    assert travel > 5 * w_brake * 0.28


def test_watchdog_hold_keeps_the_counts() -> None:
    """HOLD runs V = KP e + KI int(e) on the counts where it tripped. At the trip the voltage
    drops from R i_eq to 0: a step of gravity torque d = |g| against the loop. With the
    electrical damping b = (N K)^2 / R + N^2 B = 64.8 N m s/rad and the loop gains
    k_p = N K KP / R = 202 N m/rad, k_i = N K KI / R = 404 N m/(rad s), b e' + k_p e + k_i int(e) = d
    (inertia and inductance are negligible at these rates) gives a damped response with
    sigma = k_p / 2b = 1.56 1/s, omega_d = 1.95 rad/s; the error peaks at
    e_max = d / (b omega_d) exp(-sigma t_p) sin(omega_d t_p) = 8.2 mrad (t_p = 0.46 s), below the
    P-only droop d / k_p = 13.5 mrad, and decays under d / (b omega_d) exp(-sigma t) = 2 counts by
    3 s. Tolerances: 5 % on the peak (Coulomb friction 0.7 % of d, one count 1.2 %, the 2 ms
    voltage updates), one count on the final error."""
    direction = (1, -1, 1)
    i_eq, _ = _equilibrium()
    rig = Rig(direction=direction, current=i_eq)
    _trip(rig, P.WatchdogAction.HOLD)
    rec = rig.run(3.0)
    t_trip = next(t for t, s in rec if s.state == P.DriverState.WATCHDOG)
    held = [(t, s) for t, s in rec if t >= t_trip]
    assert all(s.state == P.DriverState.WATCHDOG for _, s in held)
    d = np.abs(C.gravity)
    b = C.nk**2 / C.r + C.rotor_damping + C.viscous
    kp, ki = C.nk * HOLD_KP_V_PER_RAD / C.r, C.nk * HOLD_KI_V_PER_RAD_S / C.r
    sigma = kp / (2 * b)
    wd = math.sqrt(ki / b - sigma**2)
    tp = math.atan2(wd, sigma) / wd
    for j in range(3):
        hold = held[0][1].motors[j].counts
        e = np.array([rig.angle(s.motors[j].counts - hold, j) for _, s in held])
        e_max = d[j] / (b * wd) * math.exp(-sigma * tp) * math.sin(wd * tp)
        assert np.max(np.abs(e)) == pytest.approx(e_max, rel=0.05), j
        assert np.max(np.abs(e)) < d[j] / kp  # below the P-only droop
        envelope = d[j] / (b * wd) * math.exp(-sigma * (held[-1][0] - t_trip))
        assert abs(e[-1]) <= envelope + 1.0 / rig.fw.counts_per_rad, j


# ----- faults --------------------------------------------------------------------------------------
def test_injected_motor_fault_latches_and_clears_only_once_gone() -> None:
    rig = Rig()
    rig.send(P.Enable(0b111), 0.0)
    rig.send(P.Command.duty([0.05, 0.05, 0.05]), 0.0)
    rig.status(0.0)
    rig.fw.set_motor_fault(1, P.MotorFlag.DRIVER_FAULT)
    s = rig.status(0.002)
    assert s.state == P.DriverState.FAULTED and s.motors[1].flags & P.MotorFlag.DRIVER_FAULT
    assert not s.motors[0].flags & P.MotorFlag.LATCHED
    assert [m.duty for m in rig.status(0.004).motors] == [0, 0, 0]  # FAULTED brakes
    rig.send(P.Command.duty([0.5, 0.5, 0.5]), 0.005)
    assert rig.status(0.006).flags & P.GlobalFlag.COMMAND_REJECTED
    rig.send(P.Enable(0b111, clear_faults=True), 0.007)  # the condition is still there
    s = rig.status(0.008)
    assert s.state == P.DriverState.FAULTED and s.motors[1].flags & P.MotorFlag.DRIVER_FAULT
    rig.fw.set_motor_fault(1, P.MotorFlag.DRIVER_FAULT, active=False)  # repaired ...
    rig.send(P.Enable(0b111), 0.009)  # ... but the flag stays latched until cleared
    s = rig.status(0.010)
    assert s.state == P.DriverState.FAULTED and s.motors[1].flags & P.MotorFlag.DRIVER_FAULT
    rig.send(P.Enable(0b111, clear_faults=True), 0.011)
    s = rig.status(0.012)
    assert s.state == P.DriverState.ENABLED and not any(m.flags & P.MotorFlag.LATCHED for m in s.motors)
    with pytest.raises(ParameterError, match="joint index"):
        rig.fw.set_motor_fault(3)
    with pytest.raises(ParameterError, match="motor fault flag"):
        rig.fw.set_motor_fault(0, P.MotorFlag.HOME_SWITCH)


def test_over_current_trips_latches_and_needs_the_current_gone() -> None:
    """12 V on the arms at rest drives i towards V / R = 20 A with L/R = 2.7 ms: ~10 A after one
    2 ms period, above a 1 A limit, so the first STATUS trips. FAULTED brakes (0 V): the current
    decays with L/R, ~5 A after another 1.9 ms, so a clear at once re-latches at the next STATUS;
    after 20 L/R only the braking current of the sinking arms is left (K N w / R = 0.4 A at the
    braked 0.042 rad/s), below the limit, and a clear holds."""
    rig = Rig()
    rig.send(P.Config(current_limit_ma=1000), 0.0)
    rig.send(P.Enable(0b111), 0.0)
    rig.send(P.Command(P.CommandMode.VOLTAGE, (-12000, -12000, -12000)), 0.0)
    rig.poll(0.0)
    s = rig.status(0.002)
    assert s.state == P.DriverState.FAULTED
    assert all(m.flags & P.MotorFlag.OVER_CURRENT for m in s.motors)
    assert all(abs(m.current_ma) > 1000 for m in s.motors)
    assert rig.fw.events[0].startswith("over-current on joint 1: -")
    rig.send(P.Command.duty([0.5, 0.5, 0.5]), 0.0021)
    rig.send(P.Enable(0b111), 0.0021)  # no clear: stays FAULTED
    s = rig.status(0.004)
    assert s.state == P.DriverState.FAULTED and s.flags & P.GlobalFlag.COMMAND_REJECTED
    rig.send(P.Enable(0b111, clear_faults=True), 0.0041)  # the current is still above the limit
    s = rig.status(0.006)
    assert s.state == P.DriverState.FAULTED and all(m.flags & P.MotorFlag.OVER_CURRENT for m in s.motors)
    assert all(abs(i) > 1.0 for i in rig.plant.true_joints[2])
    rig.run(0.006 + 20 * C.l_over_r)
    assert all(abs(i) < 1.0 for i in rig.plant.true_joints[2])
    rig.send(P.Enable(0b111, clear_faults=True), rig.fw.next_status_s - 0.001)
    s = rig.status(rig.fw.next_status_s)
    assert s.state == P.DriverState.ENABLED and not any(m.flags & P.MotorFlag.LATCHED for m in s.motors)


# ----- configuration, ping, status cadence ---------------------------------------------------------
def test_config_is_accepted_or_refused_whole_and_acknowledged() -> None:
    rig = Rig()
    good = P.Config(status_period_us=5000, watchdog_ms=100, watchdog_action=P.WatchdogAction.COAST,
                    current_limit_ma=20000, max_duty=16384)
    rig.send(good, 0.0)
    (ack,) = [m for m in rig.poll(0.0) if isinstance(m, P.ConfigAck)]
    assert ack == P.ConfigAck(0, P.PROTOCOL_VERSION, 0x1234ABCD, good)
    times = [t for t, _ in rig.run(0.05)]
    assert np.allclose(np.diff(times), 0.005)  # the new status period
    rig.send(P.Enable(0b111), 0.051)
    rig.send(P.Command.duty([1.0, -1.0, 0.5]), 0.051)
    rig.poll(0.051)
    rig.status(rig.fw.next_status_s)  # the period of the command: partly at 0 V
    s = rig.status(rig.fw.next_status_s)  # a whole period at the command
    assert [m.duty for m in s.motors] == [16384, -16384, 16384]  # clipped to max_duty (50 %)
    bad = P.Config(status_period_us=100)
    rig.send(bad, 0.06)
    (ack,) = [m for m in rig.poll(0.06) if isinstance(m, P.ConfigAck)]
    assert ack.result == 1 and ack.config == good  # refused, nothing changed
    assert rig.status(rig.fw.next_status_s).flags & P.GlobalFlag.BAD_CONFIG
    rig.send(P.Config(), 0.07)
    (ack,) = [m for m in rig.poll(0.07) if isinstance(m, P.ConfigAck)]
    assert ack.result == 0 and not rig.status(rig.fw.next_status_s).flags & P.GlobalFlag.BAD_CONFIG
    assert rig.fw.stats.configs == 3


def test_ping_is_answered_at_once_with_both_clocks() -> None:
    rig = Rig(t0=50.0)
    rig.run(50.0104)  # every STATUS up to (and including) the one at 10 ms
    rig.send(P.Ping(0xFFFFFFF0), 50.0105)
    assert rig.poll(50.0105) == [P.Pong(0xFFFFFFF0, 10500)]  # not a STATUS time: the answer alone
    assert rig.fw.stats.pings == 1


def test_status_cadence_and_a_stalled_caller() -> None:
    """STATUS every status_period_us however often the caller polls, each taken at its due time;
    after a stall the missed ones at once (the boards' loop ran), on the same grid; after a stall
    longer than MAX_BUNCH periods only the newest MAX_BUNCH (the older ones are lost)."""
    rig = Rig()
    times = []
    for k in range(0, 1006):  # poll every 0.1 ms for 0.1005 s
        t = k * 1e-4
        for m in rig.poll(t):
            assert isinstance(m, P.Status)
            times.append((t, m.driver_time_us))
    assert len(times) == 51
    assert all(abs(us - 1e6 * k * PERIOD) <= 1 for k, (_, us) in enumerate(times))  # on the grid
    assert all(0.0 <= t - us * 1e-6 < 1.01e-4 for t, us in times)  # sent at the first poll after
    burst = rig.poll(0.1111)  # late: the ones due at 102, 104, ..., 110 ms at once
    assert [m.driver_time_us for m in burst if isinstance(m, P.Status)] == [102000, 104000, 106000, 108000, 110000]
    assert rig.fw.next_status_s == pytest.approx(0.112) and rig.poll(0.1119) == []
    assert rig.fw.stats.status_sent == 56
    burst = rig.poll(0.112 + (MAX_BUNCH + 10) * PERIOD)
    us = [m.driver_time_us for m in burst if isinstance(m, P.Status)]
    assert len(us) == MAX_BUNCH and us[-1] == round((0.112 + (MAX_BUNCH + 10) * PERIOD) * 1e6)
    assert np.all(np.diff(us) == round(PERIOD * 1e6))


def test_long_gap_is_integrated_as_at_most_max_physics_gap() -> None:
    rig = Rig()
    rig.poll(0.0)
    rig.poll(10.0)
    assert rig.plant.true_state.time_s == pytest.approx(MAX_PHYSICS_GAP_S)


# ----- sensors and injected firmware faults ---------------------------------------------------------
def test_home_switch_flag_at_home_switch_rad() -> None:
    """The switch is pressed for theta <= home_switch_rad, per joint. Within the first period the
    arms move less than alpha T^2 / 2 = 3e-5 rad (alpha <= |g| / M_ii), far inside the 5e-4 rad margins."""
    rig = Rig(theta=(-0.4995, -0.6005, 0.5), home_switch_rad=(-0.5, -0.6, 0.4995), direction=(1, -1, 1))
    for t in (0.0, PERIOD):
        s = rig.status(t)
        assert [bool(m.flags & P.MotorFlag.HOME_SWITCH) for m in s.motors] == [False, True, False], t
    rig = Rig(theta=(-0.5005, -0.5995, 0.4990), home_switch_rad=(-0.5, -0.6, 0.4995))
    s = rig.status(0.0)
    assert [bool(m.flags & P.MotorFlag.HOME_SWITCH) for m in s.motors] == [True, False, True]


def test_frozen_encoder_stops_counting_while_the_arm_moves() -> None:
    """Braked (DISABLED) the arms sink at ~0.042 rad/s: ~170 counts in 0.4 s. A frozen encoder
    keeps its count; unfrozen, it reports the true angle again (to one count)."""
    rig = Rig()
    rig.status(0.0)
    rig.fw.freeze_encoder(0)
    rec = rig.run(0.4)
    last = rec[-1][1]
    assert all(s.motors[0].counts == 0 for _, s in rec)
    assert last.motors[1].counts > 150 and last.motors[2].counts > 150
    true_counts = (rig.plant.true_joints[0][0] - START[0]) * rig.fw.counts_per_rad
    assert true_counts > 150  # the frozen joint moved like the others
    rig.fw.freeze_encoder(0, False)
    s = rig.status(rig.fw.next_status_s)
    assert abs(s.motors[0].counts - (rig.plant.true_joints[0][0] - START[0]) * rig.fw.counts_per_rad) <= 0.5


def test_silent_driver_sends_nothing_but_its_watchdog_runs() -> None:
    i_eq, _ = _equilibrium()
    rig = Rig(current=i_eq)
    _trip(rig, P.WatchdogAction.HOLD, watchdog_ms=20)
    rig.fw.set_silent(True)
    rig.send(P.Ping(1), 0.001)  # received, not answered
    polls = 0
    while rig.fw.next_status_s < 0.05:
        assert rig.fw.poll(rig.fw.next_status_s) == b""
        polls += 1
    assert rig.fw.state == P.DriverState.WATCHDOG and rig.fw.stats.watchdog_trips == 1
    assert rig.fw.stats.status_sent == 1 + polls and rig.fw.stats.pings == 1  # periods run on
    rig.fw.set_silent(False)
    s = rig.status(rig.fw.next_status_s)
    assert s.state == P.DriverState.WATCHDOG and s.flags & P.GlobalFlag.WATCHDOG_TRIPPED
    assert rig.pc_seq.gaps == 0  # a silent board consumes no sequence numbers


def test_under_voltage_is_flagged_below_80_percent_of_nominal() -> None:
    s = Rig(supply_v=19.0).status(0.0)
    assert s.supply_mv == 19000 and s.flags & P.GlobalFlag.UNDER_VOLTAGE
    assert not Rig(supply_v=19.3).status(0.0).flags & P.GlobalFlag.UNDER_VOLTAGE


def test_bad_construction_is_refused() -> None:
    torque_plant = DeltaPlant(ROBOT, mode="torque")
    with pytest.raises(ParameterError, match="motor mode"):
        DriverFirmware(torque_plant, 0.0)
    plant = DeltaPlant(ROBOT, mode="motor", theta0=START)
    with pytest.raises(ParameterError, match=r"\+1 or -1"):
        DriverFirmware(plant, 0.0, direction=(1, 0, 1))


def test_a_stalled_caller_does_not_stall_the_boards_own_loop() -> None:
    """The watchdog's HOLD law runs on the boards whether or not their emulator's process is
    scheduled: a 300 ms gap between two polls (a starved process) is integrated in steps of one
    status period with the law evaluated at each, so the arm ends where it ends when polled every
    period. Held for the whole gap (the voltage at the gap's start), the law ran open-loop and the
    arms swung (the live "encoder mismatch" latches on a starved VM). Tolerance: one encoder count
    (the law acts on counts; the two runs' steps differ by rounding of the step length only)."""
    i_eq, _ = _equilibrium()
    polled, stalled = Rig(current=i_eq), Rig(current=i_eq)
    for rig in (polled, stalled):
        _trip(rig, P.WatchdogAction.HOLD)
        rig.run(0.03)  # the watchdog (20 ms) has tripped: the boards hold
        assert rig.fw.state == P.DriverState.WATCHDOG
    polled.run(0.33)
    stalled.poll(0.33)  # nothing in between: the gap's statuses at once at its end
    count = 1.0 / polled.fw.counts_per_rad
    a, b = np.array(polled.plant.true_joints[0]), np.array(stalled.plant.true_joints[0])
    assert np.max(np.abs(a - b)) < count, (a - b, count)
    assert np.max(np.abs(a - np.array(START))) > 2 * count  # the hold law had something to do
