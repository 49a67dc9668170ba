"""The motor-driver boards' firmware: the state machine of docs/serial_protocol.md on the emulated robot.

:class:`DriverFirmware` is what the three boards' microcontroller does: it parses the PC's frames
(COMMAND, ENABLE, CONFIG, PING), runs the driver state machine (DISABLED / ENABLED / WATCHDOG /
FAULTED: the command watchdog with its safe action COAST, BRAKE or HOLD, the current limit, the
latched fault flags), answers CONFIG and PING, and streams a STATUS every ``status_period_us``
with the period means of the applied duty and of the armature current. The robot behind the
H-bridges is :class:`delta_sim.DeltaPlant` in motor mode, integrated with the armature voltage each
bridge applies (piecewise constant between the instants at which frames arrive or a STATUS is
due). Incremental encoders count from zero at power-up, and each joint has a home switch on its
upper (negative) side, pressed for ``theta <= home_switch_rad``.

Firmware-side faults can be injected: a frozen encoder (the counts stop changing, the driver cannot
tell), a motor fault condition (DRIVER_FAULT / OVER_CURRENT / ENCODER_ERROR: latches, FAULTED), a
silent driver (transmits nothing, still runs its watchdog).

No threads, no clock, no I/O: every call takes the time ``t`` (s, any monotonic origin) from its
caller, so a test scripts frames and times exactly::

    fw = DriverFirmware(plant, t=0.0)
    fw.receive(P.encode_frame(P.Enable(0b111), 1), t=0.001)   # act on the PC's bytes
    out = fw.poll(t=0.002)     # the bytes to transmit now: answers, and a STATUS when one is due
    fw.next_status_s           # when the next STATUS is due (the caller wakes up then)

:class:`delta_sim.hardware.emulator.DriverEmulator` wires it to a pseudo-terminal in a thread.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from delta_description.errors import DeltaError, ParameterError
from delta_sim.hardware import protocol as P

if TYPE_CHECKING:  # the caller brings the plant: importing this module needs no Pinocchio
    from delta_sim.plant import DeltaPlant

#: Driver-side hold loop in the WATCHDOG/HOLD state: ``V = KP e + KI int(e)``, e in rad at the joint.
HOLD_KP_V_PER_RAD = 20.0
HOLD_KI_V_PER_RAD_S = 40.0
#: Clamp of the hold loop's integral, rad s (anti-windup: KI x 0.5 = 20 V at most).
HOLD_INTEGRAL_LIMIT_RAD_S = 0.5
#: Longest physics step, s: a longer gap between two calls (a stalled caller) is integrated as
#: this much (the clock moves on regardless).
MAX_PHYSICS_GAP_S = 0.5
#: Most STATUS frames sent at once after a stalled caller (the older ones due are lost): 64 x 49
#: bytes on the wire, 3.1 KB, under the 4 KB a pseudo-terminal's line discipline buffers.
MAX_BUNCH = 64
#: UNDER_VOLTAGE is set while the supply is below this fraction of the motors' nominal supply.
UNDER_VOLTAGE_FRACTION = 0.8
#: The message types the boards accept (the PC's).
ACCEPTED = frozenset({P.MsgType.COMMAND, P.MsgType.ENABLE, P.MsgType.CONFIG, P.MsgType.PING})

#: One trace record per STATUS: (t s, state, commanded duty per motor, true theta rad, ack_seq).
TraceRecord = tuple[float, int, tuple[float, ...], tuple[float, ...], int]


def _i16(x: float) -> int:
    return max(-32767, min(32767, round(x)))


@dataclass
class FirmwareStats:
    """What the firmware did (for tests and the benchmark)."""

    status_sent: int = 0  #: STATUS periods (also counted while silent)
    commands_applied: int = 0
    commands_rejected: int = 0  #: COMMANDs while not ENABLED
    out_of_order: int = 0  #: frames dropped by the sequence filter (repeats, older)
    watchdog_trips: int = 0
    enables: int = 0
    configs: int = 0
    pings: int = 0
    #: caller's times (s) of the last applied commands
    command_times: deque[float] = field(default_factory=lambda: deque(maxlen=20000))


class DriverFirmware:
    """The driver boards' state machine and the robot they drive (see the module docstring).

    Args:
        plant: the robot, in motor mode (armature volts in); its state at construction is the
            power-up pose, where the encoders read 0.
        t: power-up time, s (the driver clock's zero; physics, watchdog and the first STATUS
            start here).
        direction: +1/-1 per joint: how motor and encoder are mounted (driver frame = direction
            x joint frame; the bridge's ``joint_direction`` must match).
        home_switch_rad: angle of each joint's home switch, rad.
        supply_v: bridge supply voltage, V (``None`` = the motors' nominal supply).
        boot_id: the 32-bit id reported in CONFIG_ACK (random per power-up on real boards).

    Raises:
        ParameterError: a plant not in motor mode, a direction other than +1/-1, a supply <= 0.
    """

    def __init__(self, plant: DeltaPlant, t: float, *, direction: tuple[int, int, int] = (1, 1, 1),
                 home_switch_rad: tuple[float, float, float] = (-0.5, -0.5, -0.5),
                 supply_v: float | None = None, boot_id: int = 0) -> None:
        if plant.mode != "motor":
            raise ParameterError(f"the driver firmware drives a plant in motor mode, got mode {plant.mode!r}")
        if len(direction) != 3 or any(d not in (1, -1) for d in direction):
            raise ParameterError(f"direction must be +1 or -1 per joint, got {direction!r}")
        if len(home_switch_rad) != 3:
            raise ParameterError(f"home_switch_rad needs 3 angles, got {home_switch_rad!r}")
        self.plant = plant
        self.motor = plant.motor
        self.direction = (int(direction[0]), int(direction[1]), int(direction[2]))
        self.home_switch_rad = tuple(float(x) for x in home_switch_rad)
        self.supply_v = float(supply_v if supply_v is not None else self.motor.supply_voltage_v)
        if not (math.isfinite(self.supply_v) and self.supply_v > 0.0):
            raise ParameterError(f"supply_v must be finite and > 0 V, got {self.supply_v!r}")
        #: Encoder counts per radian at the joint (quadrature counts per motor revolution x gear ratio / 2 pi).
        self.counts_per_rad = plant.robot.actuator.encoder_counts_per_rev * self.motor.gear_ratio / (2.0 * math.pi)
        #: True joint angles at power-up, rad: where each encoder reads 0 (what homing must find).
        self.theta0: tuple[float, float, float] = plant.true_joints[0]
        self.boot_id = int(boot_id) & 0xFFFFFFFF
        self.parser = P.FrameParser(accept=ACCEPTED)
        self.seq_filter = P.SequenceFilter()
        self.stats = FirmwareStats()
        self.config = P.Config()
        self.state = P.DriverState.DISABLED
        self.global_flags = 0
        self.motor_flags = [0, 0, 0]
        self.enable_mask = 0
        #: Commanded duty per motor, fraction of the supply, driver frame.
        self.duty = [0.0, 0.0, 0.0]
        #: seq of the last COMMAND received in sequence (reported as STATUS.ack_seq).
        self.ack_seq = 0
        self.silent = False
        #: Why the physics stopped (the robot left its reachable set), or ``None``.
        self.physics_error: str | None = None
        #: Notable events (faults), oldest first, for the console and tests.
        self.events: deque[str] = deque(maxlen=100)
        #: Per-STATUS records when not ``None`` (set it to a list to record).
        self.trace: list[TraceRecord] | None = None
        self._tx_seq = 0
        self._t0 = float(t)
        self._t_phys = self._last_command = self._next_status = float(t)
        self._hold_counts = [0, 0, 0]
        self._hold_int = [0.0, 0.0, 0.0]
        self._frozen: dict[int, int] = {}
        self._injected = [0, 0, 0]
        self._acc_v, self._acc_i, self._acc_t = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0
        self._out = bytearray()

    # ----- the caller's interface ----------------------------------------------------------
    def start(self, t: float) -> None:
        """Start running at ``t`` (s): the physics integrates from here (not over the time since
        construction), the watchdog counts from here and the first STATUS is due now."""
        self._t_phys = self._last_command = self._next_status = float(t)

    def receive(self, data: bytes, t: float) -> None:
        """Bytes from the PC, arrived at ``t`` (s): parse them and act on every valid frame.
        Answers (CONFIG_ACK, PONG) are queued for the next :meth:`poll`."""
        if data:
            self._advance(t, through=False)  # the statuses due before the bytes came go out first
            for seq, msg in self.parser.feed(data):
                self._handle(seq, msg, t)

    def poll(self, t: float) -> bytes:
        """The bytes to transmit at ``t`` (s): the queued answers and every STATUS due by ``t``, in the
        order they arose. Each STATUS is taken at its own due time on the period grid, as the
        boards' loop runs whether or not anyone polls them: after a stalled caller (the emulator's
        process was not scheduled) the ones it missed go out at once, up to :data:`MAX_BUNCH`
        (older ones are lost). Empty when silent."""
        if t >= self._next_status - 1e-9:
            self._advance(t)
        out = bytes(self._out)
        self._out.clear()
        return out

    @property
    def next_status_s(self) -> float:
        """Time (s) at which the next STATUS is due."""
        return self._next_status

    def driver_time_us(self, t: float) -> int:
        """The driver clock at ``t``: us since power-up, wrapping at 2^32."""
        return int((t - self._t0) * 1e6) & 0xFFFFFFFF

    # ----- fault injection -----------------------------------------------------------------
    def freeze_encoder(self, joint: int, frozen: bool = True) -> None:
        """Joint ``joint`` (0..2)'s counts stop changing (a broken encoder the driver cannot see)."""
        j = _joint(joint)
        if frozen:
            self._frozen[j] = self._counts_true(j)
        else:
            self._frozen.pop(j, None)

    def set_motor_fault(self, joint: int, flag: int = P.MotorFlag.DRIVER_FAULT, active: bool = True) -> None:
        """Raise (or remove) a motor fault condition on joint ``joint`` (0..2): DRIVER_FAULT,
        OVER_CURRENT or ENCODER_ERROR. The flag latches at the next STATUS and the boards go
        FAULTED; ENABLE with clear_faults clears it only once the condition is gone.

        Raises:
            ParameterError: a joint outside 0..2, a flag that is not a latching motor flag.
        """
        j = _joint(joint)
        if isinstance(flag, bool) or not isinstance(flag, int) or not flag or flag & ~int(P.MotorFlag.LATCHED):
            known = ", ".join(P.flag_names(P.MotorFlag.LATCHED, P.MotorFlag))
            raise ParameterError(f"motor fault flag must be a combination of {known} "
                                 f"(mask {int(P.MotorFlag.LATCHED):#04x}), got {flag!r}")
        if active:
            self._injected[j] |= int(flag)
        else:
            self._injected[j] &= ~int(flag)

    def set_silent(self, silent: bool = True) -> None:
        """The boards stop transmitting (they still receive and run their watchdog)."""
        self.silent = bool(silent)

    def clear_injected_faults(self) -> None:
        """Remove every firmware-side injected fault (latched flags stay until the PC clears them)."""
        self._frozen.clear()
        self._injected = [0, 0, 0]
        self.silent = False

    # ----- what the boards measure and apply -----------------------------------------------
    def counts(self, joint: int) -> int:
        """Encoder counts of joint ``joint`` (0..2) now, driver frame (frozen if injected)."""
        return self._counts(_joint(joint))

    def applied_voltages(self) -> tuple[float, float, float]:
        """Armature voltage each bridge applies now, joint frame, V (clipped to ``max_duty``)."""
        theta_dot = self.plant.true_joints[1]
        lim = self.supply_v * self.config.max_duty / P.DUTY_SCALE
        out = []
        for j in range(3):
            d = self.direction[j]
            if self.state == P.DriverState.ENABLED and self.enable_mask & (1 << j):
                v = d * self.duty[j] * self.supply_v
            elif self.state == P.DriverState.WATCHDOG:
                action = self.config.watchdog_action
                if action == P.WatchdogAction.HOLD:
                    e = d * (self._hold_counts[j] - self._counts(j)) / self.counts_per_rad
                    v = HOLD_KP_V_PER_RAD * e + HOLD_KI_V_PER_RAD_S * self._hold_int[j]
                elif action == P.WatchdogAction.COAST:  # bridge off: the terminals float at the back-EMF
                    v = self.motor.torque_constant_nm_per_a * self.motor.gear_ratio * theta_dot[j]
                else:  # BRAKE: armature shorted
                    v = 0.0
            else:  # DISABLED, FAULTED or this motor masked off: brake
                v = 0.0
            out.append(max(-lim, min(lim, v)))
        return out[0], out[1], out[2]

    # ----- internals -----------------------------------------------------------------------
    def _counts(self, j: int) -> int:
        frozen = self._frozen.get(j)
        return frozen if frozen is not None else self._counts_true(j)

    def _counts_true(self, j: int) -> int:
        theta = self.plant.true_joints[0][j]
        return round(self.direction[j] * (theta - self.theta0[j]) * self.counts_per_rad)

    def _queue(self, msg: P.Message) -> None:
        if self.silent:
            return
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        self._out += P.encode_frame(msg, self._tx_seq)

    def _advance(self, t: float, through: bool = True) -> None:
        """Run the boards' loop from the last physics time to ``t``: the robot integrated with the
        voltages applied (evaluated anew every status period: the watchdog's hold law, the coasting
        bridge's back-EMF), the period means (what a PWM/ADC firmware averages) accumulated, and at
        each status time on the way the fault checks and the STATUS (:meth:`poll`). A gap longer
        than :data:`MAX_PHYSICS_GAP_S` is integrated as that much (its start is lost). A frame
        arriving at ``t`` comes before a STATUS due then (``through=False``: up to, not at, ``t``)."""
        period = self.config.status_period_us * 1e-6
        if t - self._t_phys > MAX_PHYSICS_GAP_S:
            self._t_phys = t - MAX_PHYSICS_GAP_S
        lost = t - MAX_BUNCH * period + 1e-9  # statuses due up to here are lost
        if self._next_status <= lost:
            self._next_status += (math.floor((lost - self._next_status) / period) + 1) * period
        # (1 ns: the rounding of the grid's running sum, far below the boards' 1 us clock)
        while self._next_status < t - 1e-9 or (through and self._next_status <= t + 1e-9):
            due = self._next_status
            self._integrate(due, period)
            self._check_faults(due)
            self._queue(self._status(due))
            if self.trace is not None:
                self.trace.append((due, int(self.state), tuple(self.duty), self.plant.true_joints[0], self.ack_seq))
            self.stats.status_sent += 1
            self.global_flags &= ~P.GlobalFlag.COMMAND_REJECTED
            self._next_status = due + period
        self._integrate(t, period)

    def _integrate(self, t: float, period: float) -> None:
        """The robot from the last physics time to ``t`` in steps of at most ``period``."""
        dt = t - self._t_phys
        if dt <= 0.0:
            return
        if self.physics_error is None:
            n = max(1, math.ceil(dt / period - 1e-9))
            h = dt / n
            for _ in range(n):
                self._advance_step(h)
                if self.physics_error is not None:
                    break
        self._t_phys = t

    def _advance_step(self, h: float) -> None:
        """One physics step of ``h`` s at the voltages applied now, and the hold law's integral over it."""
        v = self.applied_voltages()
        try:
            self.plant.step(v, h)
        except DeltaError as exc:
            self.physics_error = str(exc)
            self.events.append(f"physics stopped, driver fault on every joint: {exc}")
            self.state = P.DriverState.FAULTED
            self.motor_flags = [f | P.MotorFlag.DRIVER_FAULT for f in self.motor_flags]
            return
        q = self.plant.step_charge  # the current's integral over the step (the ADC's average)
        for j in range(3):
            self._acc_v[j] += v[j] * h
            self._acc_i[j] += q[j]
        self._acc_t += h
        if self.state == P.DriverState.WATCHDOG and self.config.watchdog_action == P.WatchdogAction.HOLD:
            lim = HOLD_INTEGRAL_LIMIT_RAD_S
            for j in range(3):
                e = self.direction[j] * (self._hold_counts[j] - self._counts(j)) / self.counts_per_rad
                self._hold_int[j] = max(-lim, min(lim, self._hold_int[j] + e * h))

    def _check_faults(self, t: float) -> None:
        cur = self.plant.true_joints[2]
        limit = self.config.current_limit_ma * 1e-3
        for j in range(3):
            if abs(cur[j]) > limit and not self.motor_flags[j] & P.MotorFlag.OVER_CURRENT:
                self.motor_flags[j] |= P.MotorFlag.OVER_CURRENT
                self.events.append(f"over-current on joint {j + 1}: {cur[j]:.1f} A at "
                                   f"{self.applied_voltages()[j]:.2f} V, duty {self.duty[j]:.3f}, "
                                   f"state {self.state.name}")
            self.motor_flags[j] |= self._injected[j] & P.MotorFlag.LATCHED
        if any(f & P.MotorFlag.LATCHED for f in self.motor_flags) and self.state != P.DriverState.FAULTED:
            self.state = P.DriverState.FAULTED
            self.duty = [0.0, 0.0, 0.0]
        if self.state == P.DriverState.ENABLED and t - self._last_command > self.config.watchdog_ms * 1e-3:
            self.state = P.DriverState.WATCHDOG
            self.global_flags |= P.GlobalFlag.WATCHDOG_TRIPPED
            self.stats.watchdog_trips += 1
            self._hold_counts = [self._counts(j) for j in range(3)]
            self._hold_int = [0.0, 0.0, 0.0]
            self.duty = [0.0, 0.0, 0.0]

    def _status(self, t: float) -> P.Status:
        theta, _, cur_now = self.plant.true_joints
        if self._acc_t > 0.0:  # means over the period since the last STATUS
            volts = [a / self._acc_t for a in self._acc_v]
            cur = [a / self._acc_t for a in self._acc_i]
        else:
            volts, cur = list(self.applied_voltages()), list(cur_now)
        self._acc_v, self._acc_i, self._acc_t = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0
        driving = self.state in (P.DriverState.ENABLED, P.DriverState.WATCHDOG)
        motors = []
        for j in range(3):
            d = self.direction[j]
            flags = self.motor_flags[j]
            if theta[j] <= self.home_switch_rad[j]:
                flags |= P.MotorFlag.HOME_SWITCH
            if driving and self.enable_mask & (1 << j):
                flags |= P.MotorFlag.ENABLED
            motors.append(P.MotorStatus(counts=self._counts(j), current_ma=_i16(d * cur[j] * 1e3),
                                        duty=_i16(d * volts[j] / self.supply_v * P.DUTY_SCALE), flags=flags))
        low = self.supply_v < UNDER_VOLTAGE_FRACTION * self.motor.supply_voltage_v
        under = P.GlobalFlag.UNDER_VOLTAGE if low else 0
        return P.Status(self.driver_time_us(t), self.ack_seq, int(self.state), self.global_flags | under,
                        round(self.supply_v * 1e3), self.parser.stats.dropped + self.stats.out_of_order,
                        (motors[0], motors[1], motors[2]))

    def _handle(self, seq: int, msg: P.Message, t: float) -> None:
        if isinstance(msg, P.Config):
            self.seq_filter.reset()  # a (re)connecting host starts its sequence with a CONFIG
        if not self.seq_filter.accept(seq):  # repeated or older than the newest frame: dropped
            self.stats.out_of_order += 1
            return
        if isinstance(msg, P.Ping):
            self.stats.pings += 1
            self._queue(P.Pong(msg.host_time_us, self.driver_time_us(t)))
        elif isinstance(msg, P.Config):
            self.stats.configs += 1
            ok = not msg.problems()
            if ok:
                self.config = msg
                self.global_flags &= ~P.GlobalFlag.BAD_CONFIG
            else:
                self.global_flags |= P.GlobalFlag.BAD_CONFIG
            self._queue(P.ConfigAck(0 if ok else 1, P.PROTOCOL_VERSION, self.boot_id, self.config))
        elif isinstance(msg, P.Enable):
            self._enable(msg, t)
        elif isinstance(msg, P.Command):
            self._command(seq, msg, t)

    def _enable(self, msg: P.Enable, t: float) -> None:
        self.stats.enables += 1
        self._advance(t, through=False)
        if msg.clear_faults:
            self.global_flags &= ~(P.GlobalFlag.WATCHDOG_TRIPPED | P.GlobalFlag.COMMAND_REJECTED)
            self.motor_flags = [self._injected[j] & P.MotorFlag.LATCHED for j in range(3)]
        self.duty = [0.0, 0.0, 0.0]
        if msg.enable_mask == 0:
            self.state = P.DriverState.DISABLED
            self.enable_mask = 0
        elif not any(f & P.MotorFlag.LATCHED for f in self.motor_flags):
            self.state = P.DriverState.ENABLED
            self.enable_mask = msg.enable_mask
            self._last_command = t

    def _command(self, seq: int, msg: P.Command, t: float) -> None:
        self.ack_seq = seq
        if self.state != P.DriverState.ENABLED:
            self.stats.commands_rejected += 1
            self.global_flags |= P.GlobalFlag.COMMAND_REJECTED
            return
        self._advance(t, through=False)  # the old duty up to now, the new one from now
        if msg.mode == P.CommandMode.DUTY:
            self.duty = [v / P.DUTY_SCALE for v in msg.values]
        else:
            self.duty = [v * 1e-3 / self.supply_v for v in msg.values]
        self._last_command = t
        self.stats.commands_applied += 1
        self.stats.command_times.append(t)


def _joint(joint: int) -> int:
    if isinstance(joint, bool) or not isinstance(joint, int) or not 0 <= joint <= 2:
        raise ParameterError(f"joint index must be 0, 1 or 2, got {joint!r}")
    return joint


__all__ = ["ACCEPTED", "HOLD_INTEGRAL_LIMIT_RAD_S", "HOLD_KI_V_PER_RAD_S", "HOLD_KP_V_PER_RAD",
           "MAX_BUNCH", "MAX_PHYSICS_GAP_S", "UNDER_VOLTAGE_FRACTION", "DriverFirmware", "FirmwareStats", "TraceRecord"]
