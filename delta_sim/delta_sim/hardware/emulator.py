"""Emulator of the three motor-driver boards, on a pseudo-terminal, with fault injection.

What runs (all in this process, three threads):

* the **cable** (:class:`PtyLink`): two pseudo-terminals joined by a relay. The PC opens the
  first one's device (through a stable symlink, :attr:`DriverEmulator.device`), the emulated
  firmware opens the second one; both ends do real serial I/O through pyserial. The relay is
  where byte faults happen: bit flips, dropped and duplicated bytes, added latency, and the
  port closing (the symlink and the device disappear, as when a USB adapter is unplugged; a
  new one appears at the same symlink on :meth:`PtyLink.replug`).
* the **firmware** (:class:`DriverEmulator`): parses PC frames, runs the driver state machine
  of docs/serial_protocol.md (DISABLED / ENABLED / WATCHDOG / FAULTED, watchdog, safe actions,
  current limit), streams STATUS every ``status_period_us``, answers CONFIG and PING.
* the **robot**: :class:`delta_sim.DeltaPlant` in motor mode, stepped by the real elapsed time
  with the armature voltage each H-bridge applies (piecewise constant between the instants at
  which commands arrive). Incremental encoders count from zero at power-up (the bridge must
  home), and each joint has a home switch at a known angle on its upper (negative) side.

Firmware-side faults: a frozen encoder, a motor fault flag (driver fault / over-current /
encoder error), a silent driver (stops transmitting, keeps running its watchdog).

Debugging: with ``DELTA_EMU_TRACE=<file>`` the command line version records, per STATUS, the
time, state, commanded duties, true joint angles and acknowledged sequence number, and pickles
the list to that file when it stops (:attr:`DriverEmulator.trace` in the API).
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import select
import sys
import tempfile
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import serial  # pyserial

from delta_description import Robot, load_robot
from delta_description.errors import DeltaError, ParameterError
from delta_description.validation import check_non_negative
from delta_sim.hardware import protocol as P
from delta_sim.plant import DeltaPlant

#: Driver-side hold loop in the WATCHDOG/HOLD state: V = KP e + KI int(e) (e in rad at the joint).
HOLD_KP_V_PER_RAD = 20.0
HOLD_KI_V_PER_RAD_S = 40.0


@dataclass
class LinkFaults:
    """Byte-level faults of the cable, per direction ("to_driver", "to_pc") or both.

    Rates are probabilities per byte; ``latency_s`` delays every byte.
    """

    bit_flip_rate: float = 0.0
    drop_rate: float = 0.0
    duplicate_rate: float = 0.0
    latency_s: float = 0.0


class PtyLink:
    """Two pseudo-terminals and a relay between their masters (see the module docstring).

    Args:
        link_path: symlink the PC opens (stable across unplug/replug); ``None`` = a fresh one in
            the temp directory.
        seed: seed of the byte faults.
    """

    def __init__(self, link_path: str | None = None, seed: int = 0) -> None:
        self.link_path = link_path or os.path.join(tempfile.gettempdir(), f"ttyDELTA-{os.getpid()}-{id(self):x}")
        self.faults = {"to_driver": LinkFaults(), "to_pc": LinkFaults()}
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._pending: dict[str, deque[tuple[float, bytes]]] = {"to_driver": deque(), "to_pc": deque()}
        # Driver side: opened once, never unplugged.
        self._drv_master, self._drv_slave = os.openpty()
        tty.setraw(self._drv_slave)
        os.set_blocking(self._drv_master, False)
        self.driver_device = os.ttyname(self._drv_slave)
        self._pc_master: int | None = None
        self._pc_slave: int | None = None
        self.pc_device_real = ""
        self.plugged = False
        self.replug()
        self._running = True
        self._thread = threading.Thread(target=self._relay, name="pty-link", daemon=True)
        self._thread.start()

    # ----- plug ----------------------------------------------------------------------------
    def replug(self) -> None:
        """(Re)create the PC-side device and point the symlink at it."""
        with self._lock:
            if self.plugged:
                return
            m, s = os.openpty()
            tty.setraw(s)  # raw until the PC's pyserial configures it (no echo of our bytes)
            os.set_blocking(m, False)
            self._pc_master, self._pc_slave = m, s
            self.pc_device_real = os.ttyname(s)
            tmp = self.link_path + ".new"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.pc_device_real, tmp)
            os.replace(tmp, self.link_path)
            self._pending["to_pc"].clear()
            self.plugged = True

    def unplug(self) -> None:
        """The PC-side device disappears: its reader gets an I/O error, the symlink is removed."""
        with self._lock:
            if not self.plugged:
                return
            self.plugged = False
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link_path)
            for fd in (self._pc_master, self._pc_slave):
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._pc_master = self._pc_slave = None

    def set_faults(self, direction: str = "both", **kw: float) -> None:
        """Set byte faults (fields of :class:`LinkFaults`) for "to_driver", "to_pc" or "both"."""
        dirs = ("to_driver", "to_pc") if direction == "both" else (direction,)
        for d in dirs:
            if d not in self.faults:
                raise ParameterError(f"direction must be 'to_driver', 'to_pc' or 'both', got {direction!r}")
            for k, v in kw.items():
                if not hasattr(self.faults[d], k):
                    raise ParameterError(f"unknown link fault {k!r}; known: {list(vars(LinkFaults()))}")
                setattr(self.faults[d], k, check_non_negative(f"link fault {k}", v))

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self.unplug()
        for fd in (self._drv_master, self._drv_slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    # ----- relay ---------------------------------------------------------------------------
    def _mangle(self, data: bytes, f: LinkFaults) -> bytes:
        if not (f.bit_flip_rate or f.drop_rate or f.duplicate_rate):
            return data
        rnd = self._rng.random
        out = bytearray()
        for b in data:
            if f.drop_rate and rnd() < f.drop_rate:
                continue
            if f.bit_flip_rate and rnd() < f.bit_flip_rate:
                b ^= 1 << self._rng.randrange(8)
            out.append(b)
            if f.duplicate_rate and rnd() < f.duplicate_rate:
                out.append(b)
        return bytes(out)

    def _write(self, fd: int | None, data: bytes) -> None:
        """Pass ``data`` on; bytes nobody can take (unplugged, buffer full) are lost, as on a wire."""
        if fd is None:
            return
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(fd, data)

    def _relay(self) -> None:
        while self._running:
            with self._lock:
                pc = self._pc_master
            fds = [self._drv_master] + ([pc] if pc is not None else [])
            now = time.monotonic()
            wait = 0.02
            for q in self._pending.values():
                if q:
                    wait = max(0.0, min(wait, q[0][0] - now))
            try:
                ready, _, _ = select.select(fds, [], [], wait)
            except (OSError, ValueError):
                continue  # the PC side was closed while we waited
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, OSError):
                    continue
                if not data:
                    continue
                direction = "to_driver" if fd == pc else "to_pc"
                f = self.faults[direction]
                data = self._mangle(data, f)
                if f.latency_s > 0.0 or self._pending[direction]:
                    self._pending[direction].append((time.monotonic() + f.latency_s, data))
                else:
                    self._write(self._drv_master if direction == "to_driver" else pc, data)
            now = time.monotonic()
            for direction, q in self._pending.items():
                while q and q[0][0] <= now:
                    _, data = q.popleft()
                    with self._lock:
                        pc = self._pc_master
                    self._write(self._drv_master if direction == "to_driver" else pc, data)


@dataclass
class EmulatorStats:
    """What the emulated firmware did (for tests and the benchmark)."""

    status_sent: int = 0
    commands_applied: int = 0
    commands_rejected: int = 0
    out_of_order: int = 0
    watchdog_trips: int = 0
    enables: int = 0
    configs: int = 0
    pings: int = 0
    #: monotonic times of the last applied commands
    command_times: deque[float] = field(default_factory=lambda: deque(maxlen=20000))


class DriverEmulator:
    """The three driver boards and the robot they drive (see the module docstring).

    Args:
        robot: robot description (physics); ``None`` = the thesis robot.
        link_path: symlink the PC opens; ``None`` = one in the temp directory.
        initial_theta: joint angles at power-up, rad (the encoders read 0 there).
        direction: +1/-1 per joint: how motor and encoder are mounted (the bridge's
            ``joint_direction`` must match).
        home_switch_rad: angle of each joint's home switch, rad; the switch is pressed for
            ``theta <= home_switch_rad``.
        supply_v: bridge supply voltage, V (``None`` = the robot's actuator supply).
        seed: seed of the byte faults and the boot id.
    """

    def __init__(self, robot: Robot | None = None, link_path: str | None = None,
                 initial_theta: tuple[float, float, float] = (0.5, 0.5, 0.5),
                 direction: tuple[int, int, int] = (1, 1, 1),
                 home_switch_rad: tuple[float, float, float] = (-0.5, -0.5, -0.5),
                 supply_v: float | None = None, seed: int = 0) -> None:
        if any(d not in (1, -1) for d in direction):
            raise ParameterError(f"direction must be +1 or -1 per joint, got {direction!r}")
        self.robot = robot or load_robot("thesis_delta")
        self.plant = DeltaPlant(self.robot, mode="motor", encoder_quantization=False)
        self.plant.reset(np.asarray(initial_theta, dtype=np.float64))
        m = self.plant.motor
        self.motor = m
        self.direction = tuple(int(d) for d in direction)
        self.home_switch_rad = tuple(float(x) for x in home_switch_rad)
        self.supply_v = float(supply_v if supply_v is not None else m.supply_voltage_v)
        self.counts_per_rad = self.robot.actuator.encoder_counts_per_rev * m.gear_ratio / (2.0 * math.pi)
        self._theta0 = tuple(float(x) for x in initial_theta)
        self.boot_id = random.Random(seed ^ 0x5EED).getrandbits(32)
        self.link = PtyLink(link_path, seed)
        self.ser = serial.Serial(self.link.driver_device, baudrate=460800, timeout=0)
        self.parser = P.FrameParser(accept=frozenset({P.MsgType.COMMAND, P.MsgType.ENABLE, P.MsgType.CONFIG,
                                                      P.MsgType.PING}))
        self.seq_filter = P.SequenceFilter()
        self.stats = EmulatorStats()
        self.config = P.Config()
        self.state = P.DriverState.DISABLED
        self.global_flags = 0
        self.motor_flags = [0, 0, 0]
        self.enable_mask = 0
        self.duty = [0.0, 0.0, 0.0]  # commanded duty per motor, fraction (driver frame)
        self.ack_seq = 0
        self._tx_seq = 0
        self._t0 = time.monotonic()
        self._t_phys = self._t0
        self._last_command = self._t0
        self._hold_counts = [0, 0, 0]
        self._hold_int = [0.0, 0.0, 0.0]
        self._frozen: dict[int, int] = {}
        self._injected_flags = [0, 0, 0]
        self._acc_v, self._acc_i, self._acc_t = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0
        self.silent = False
        self.physics_error: str | None = None
        #: Notable firmware events (faults), for the console and tests.
        self.events: deque[str] = deque(maxlen=100)
        #: Per-status record (t, state, duty, true theta, ack seq) when tracing (tests, debugging).
        self.trace: list[tuple[float, int, tuple[float, ...], tuple[float, ...], int]] | None = None
        self._lock = threading.RLock()
        self._running = False
        self._thread: threading.Thread | None = None

    # ----- lifecycle -------------------------------------------------------------------------
    @property
    def device(self) -> str:
        """The serial device the PC opens (a symlink to the current pseudo-terminal)."""
        return self.link.link_path

    def start(self) -> DriverEmulator:
        self._running = True
        self._t_phys = self._last_command = time.monotonic()
        self._thread = threading.Thread(target=self._firmware, name="driver-firmware", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.ser.close()
        self.link.close()

    def __enter__(self) -> DriverEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----- fault injection (test API) ----------------------------------------------------------
    def set_link_faults(self, direction: str = "both", **kw: float) -> None:
        """Byte faults on the cable: ``bit_flip_rate``, ``drop_rate``, ``duplicate_rate`` (per
        byte) and ``latency_s``, for "to_driver", "to_pc" or "both"."""
        self.link.set_faults(direction, **kw)

    def freeze_encoder(self, joint: int, frozen: bool = True) -> None:
        """Joint ``joint``'s counts stop changing (a broken encoder the driver cannot see)."""
        with self._lock:
            if frozen:
                self._frozen[joint] = self._counts_true(joint)
            else:
                self._frozen.pop(joint, None)

    def set_motor_fault(self, joint: int, flag: int = P.MotorFlag.DRIVER_FAULT, active: bool = True) -> None:
        """Raise (or remove) a motor fault condition: DRIVER_FAULT, OVER_CURRENT or ENCODER_ERROR.
        The flag latches and the boards go FAULTED; clearing needs the condition gone."""
        with self._lock:
            if active:
                self._injected_flags[joint] |= flag
            else:
                self._injected_flags[joint] &= ~flag

    def set_silent(self, silent: bool = True) -> None:
        """The boards stop transmitting (they still receive and run their watchdog)."""
        self.silent = silent

    def unplug(self) -> None:
        self.link.unplug()

    def replug(self) -> None:
        self.link.replug()

    def clear_faults(self) -> None:
        """Remove every injected fault (latched flags stay until the PC clears them)."""
        self.link.set_faults("both", bit_flip_rate=0.0, drop_rate=0.0, duplicate_rate=0.0, latency_s=0.0)
        with self._lock:
            self._frozen.clear()
            self._injected_flags = [0, 0, 0]
        self.silent = False

    # ----- truth (tests) -----------------------------------------------------------------------
    def true_theta(self) -> np.ndarray:
        with self._lock:
            return np.array(self.plant.true_state.theta)

    def true_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(theta rad, theta_dot rad/s, current A) of the emulated robot, joint frame."""
        with self._lock:
            s = self.plant.true_state
            assert s.current_a is not None
            return np.array(s.theta), np.array(s.theta_dot), np.array(s.current_a)

    def encoder_offset_rad(self) -> np.ndarray:
        """The true angle at which each encoder reads 0 (what homing must find)."""
        return np.array(self._theta0)

    # ----- firmware ------------------------------------------------------------------------
    def _now_us(self, t: float) -> int:
        return int((t - self._t0) * 1e6) & 0xFFFFFFFF

    def _truth(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(theta, theta_dot, current) of the plant, without building a full PlantState (the
        firmware reads them several times per period; same package, so the private tuples)."""
        p = self.plant
        return p._t, p._td, p._i

    def _counts_true(self, j: int) -> int:
        th = self._truth()[0][j]
        return round(self.direction[j] * (th - self._theta0[j]) * self.counts_per_rad)

    def _counts(self, j: int) -> int:
        frozen = self._frozen.get(j)
        return frozen if frozen is not None else self._counts_true(j)

    def _send(self, msg: P.Message) -> None:
        if self.silent:
            return
        self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        with contextlib.suppress(serial.SerialException, OSError):
            self.ser.write(P.encode_frame(msg, self._tx_seq))

    def _voltages(self) -> list[float]:
        """Armature voltage each bridge applies now, joint frame, V."""
        out = []
        theta_dot = self._truth()[1]
        for j in range(3):
            d = self.direction[j]
            if self.state == P.DriverState.ENABLED and self.enable_mask & (1 << j):
                v = d * self.duty[j] * self.supply_v
            elif self.state == P.DriverState.WATCHDOG:
                action = self.config.watchdog_action
                if action == P.WatchdogAction.HOLD:
                    e = d * (self._hold_counts[j] - self._counts(j)) / self.counts_per_rad
                    v = HOLD_KP_V_PER_RAD * e + HOLD_KI_V_PER_RAD_S * self._hold_int[j]
                elif action == P.WatchdogAction.COAST:
                    v = self.motor.torque_constant_nm_per_a * self.motor.gear_ratio * theta_dot[j]
                else:
                    v = 0.0
            else:  # DISABLED, FAULTED or this motor masked off: brake
                v = 0.0
            lim = self.supply_v * self.config.max_duty / P.DUTY_SCALE
            out.append(max(-lim, min(lim, v)))
        return out

    def _advance(self, t: float) -> None:
        """Integrate the robot from the last physics time to ``t`` with the present voltages."""
        dt = t - self._t_phys
        if dt <= 0.0 or self.physics_error is not None:
            return
        v = self._voltages()
        h = min(dt, 0.5)
        i0 = self._truth()[2]
        try:
            self.plant.step(v, h)
        except DeltaError as exc:
            self.physics_error = str(exc)
            self.state = P.DriverState.FAULTED
            self.motor_flags = [f | P.MotorFlag.DRIVER_FAULT for f in self.motor_flags]
        i1 = self._truth()[2]
        for j in range(3):  # period means for STATUS (what a PWM/ADC firmware averages)
            self._acc_v[j] += v[j] * h
            self._acc_i[j] += 0.5 * (i0[j] + i1[j]) * h
        self._acc_t += h
        self._t_phys = t
        if self.state == P.DriverState.WATCHDOG and self.config.watchdog_action == P.WatchdogAction.HOLD:
            for j in range(3):
                e = self.direction[j] * (self._hold_counts[j] - self._counts(j)) / self.counts_per_rad
                self._hold_int[j] = max(-0.5, min(0.5, self._hold_int[j] + e * dt))

    def _check_faults(self, t: float) -> None:
        cur = self._truth()[2]
        limit = self.config.current_limit_ma * 1e-3
        for j in range(3):
            if abs(float(cur[j])) > limit and not self.motor_flags[j] & P.MotorFlag.OVER_CURRENT:
                self.motor_flags[j] |= P.MotorFlag.OVER_CURRENT
                self.events.append(f"over-current on joint {j + 1}: {float(cur[j]):.1f} A at "
                                   f"{self._voltages()[j]:.2f} V, duty {self.duty[j]:.3f}, state {self.state.name}")
            self.motor_flags[j] |= self._injected_flags[j] & P.MotorFlag.LATCHED
        if any(f & P.MotorFlag.LATCHED for f in self.motor_flags) and self.state != P.DriverState.FAULTED:
            self.state = P.DriverState.FAULTED
            self.duty = [0.0, 0.0, 0.0]
        if (self.state == P.DriverState.ENABLED
                and t - self._last_command > self.config.watchdog_ms * 1e-3):
            self.state = P.DriverState.WATCHDOG
            self.global_flags |= P.GlobalFlag.WATCHDOG_TRIPPED
            self.stats.watchdog_trips += 1
            self._hold_counts = [self._counts(j) for j in range(3)]
            self._hold_int = [0.0, 0.0, 0.0]
            self.duty = [0.0, 0.0, 0.0]

    def _status(self, t: float) -> P.Status:
        theta, _, cur_now = self._truth()
        if self._acc_t > 0.0:  # means over the period since the last STATUS
            volts = [a / self._acc_t for a in self._acc_v]
            cur = [a / self._acc_t for a in self._acc_i]
        else:
            volts, cur = self._voltages(), list(cur_now)
        self._acc_v, self._acc_i, self._acc_t = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0
        motors = []
        for j in range(3):
            d = self.direction[j]
            flags = self.motor_flags[j]
            if theta[j] <= self.home_switch_rad[j]:
                flags |= P.MotorFlag.HOME_SWITCH
            if self.state in (P.DriverState.ENABLED, P.DriverState.WATCHDOG) and self.enable_mask & (1 << j):
                flags |= P.MotorFlag.ENABLED
            motors.append(P.MotorStatus(
                counts=self._counts(j), current_ma=max(-32767, min(32767, round(d * float(cur[j]) * 1e3))),
                duty=max(-32767, min(32767, round(d * volts[j] / self.supply_v * P.DUTY_SCALE))), flags=flags))
        under = P.GlobalFlag.UNDER_VOLTAGE if self.supply_v < 0.8 * self.motor.supply_voltage_v else 0
        return P.Status(self._now_us(t), self.ack_seq, int(self.state), self.global_flags | under,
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
            self._send(P.Pong(msg.host_time_us, self._now_us(t)))
            return
        if isinstance(msg, P.Config):
            self.stats.configs += 1
            ok = not msg.problems()
            if ok:
                self.config = msg
                self.global_flags &= ~P.GlobalFlag.BAD_CONFIG
            else:
                self.global_flags |= P.GlobalFlag.BAD_CONFIG
            self._send(P.ConfigAck(0 if ok else 1, P.PROTOCOL_VERSION, self.boot_id, self.config))
            return
        if isinstance(msg, P.Enable):
            self.stats.enables += 1
            self._advance(t)
            if msg.clear_faults:
                self.global_flags &= ~(P.GlobalFlag.WATCHDOG_TRIPPED | P.GlobalFlag.COMMAND_REJECTED)
                self.motor_flags = [self._injected_flags[j] & P.MotorFlag.LATCHED for j in range(3)]
            self.duty = [0.0, 0.0, 0.0]
            if msg.enable_mask == 0:
                self.state = P.DriverState.DISABLED
                self.enable_mask = 0
            elif not any(f & P.MotorFlag.LATCHED for f in self.motor_flags):
                self.state = P.DriverState.ENABLED
                self.enable_mask = msg.enable_mask
                self._last_command = t
            return
        if isinstance(msg, P.Command):
            self.ack_seq = seq
            if self.state != P.DriverState.ENABLED:
                self.stats.commands_rejected += 1
                self.global_flags |= P.GlobalFlag.COMMAND_REJECTED
                return
            self._advance(t)  # the old duty up to now, the new one from now
            if msg.mode == P.CommandMode.DUTY:
                self.duty = [v / P.DUTY_SCALE for v in msg.values]
            else:
                self.duty = [v * 1e-3 / self.supply_v for v in msg.values]
            self._last_command = t
            self.stats.commands_applied += 1
            self.stats.command_times.append(t)

    def _firmware(self) -> None:
        next_status = time.monotonic()
        fd = self.ser.fileno()
        while self._running:
            now = time.monotonic()
            timeout = max(0.0, next_status - now)
            try:
                ready, _, _ = select.select([fd], [], [], timeout)
                data = self.ser.read(self.ser.in_waiting or 1) if ready else b""
            except (serial.SerialException, OSError, ValueError):
                data = b""
                time.sleep(0.001)
            with self._lock:
                t = time.monotonic()
                for seq, msg in self.parser.feed(data) if data else ():
                    self._handle(seq, msg, t)
                if t >= next_status:
                    self._advance(t)
                    self._check_faults(t)
                    self._send(self._status(t))
                    if self.trace is not None:
                        self.trace.append((t, int(self.state), tuple(self.duty), tuple(self._truth()[0]),
                                           self.ack_seq))
                    self.stats.status_sent += 1
                    self.global_flags &= ~P.GlobalFlag.COMMAND_REJECTED
                    period = self.config.status_period_us * 1e-6
                    next_status += period
                    if next_status < t:
                        next_status = t + period  # missed periods are skipped, not bunched


def _parse_timed_fault(text: str) -> tuple[str, float, float, str]:
    """``KIND@START+DURATION[:ARG]`` (seconds after start) -> (kind, start, duration, arg)."""
    try:
        head, _, arg = text.partition(":")
        kind, _, times = head.partition("@")
        start_s, _, dur_s = times.partition("+")
        return kind, float(start_s), float(dur_s or "inf"), arg
    except ValueError:
        raise ParameterError(f"--fault {text!r}: expected KIND@START+DURATION[:ARG]") from None


FAULT_KINDS = ("bit-flip", "drop", "duplicate", "latency", "freeze-encoder", "driver-fault", "silent", "unplug")


def _apply_timed(emu: DriverEmulator, kind: str, arg: str, on: bool) -> None:
    link = {"bit-flip": "bit_flip_rate", "drop": "drop_rate", "duplicate": "duplicate_rate", "latency": "latency_s"}
    if kind in link:
        value = float(arg or ("0.05" if kind == "latency" else "0.001"))
        emu.set_link_faults("both", **{link[kind]: value if on else 0.0})
    elif kind == "freeze-encoder":
        emu.freeze_encoder(int(arg or "1") - 1, on)
    elif kind == "driver-fault":
        emu.set_motor_fault(int(arg or "1") - 1, P.MotorFlag.DRIVER_FAULT, on)
    elif kind == "silent":
        emu.set_silent(on)
    elif kind == "unplug":
        if on:
            emu.unplug()
        else:
            emu.replug()
    else:
        raise ParameterError(f"unknown fault kind {kind!r}; known: {list(FAULT_KINDS)}")


def main(argv: list[str] | None = None) -> int:
    """``delta driver-emulator``: run the emulated driver boards until Ctrl-C."""
    import argparse

    ap = argparse.ArgumentParser(prog="delta driver-emulator", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return run(ap.parse_args(argv))


def add_arguments(ap: object) -> None:
    import argparse

    assert isinstance(ap, argparse.ArgumentParser)
    ap.add_argument("--robot", default="thesis_delta", help="robot description (physics)")
    ap.add_argument("--link", default=None, metavar="PATH",
                    help="symlink to create for the PC side (default: a fresh one in the temp directory)")
    ap.add_argument("--initial", type=float, nargs=3, default=(0.5, 0.5, 0.5), metavar="RAD",
                    help="joint angles at power-up, rad (encoders read 0 there)")
    ap.add_argument("--direction", type=int, nargs=3, default=(1, 1, 1), metavar="SIGN",
                    help="motor/encoder mounting per joint, +1 or -1 (bridge parameter joint_direction)")
    ap.add_argument("--home-switch", type=float, nargs=3, default=(-0.5, -0.5, -0.5), metavar="RAD",
                    help="angle of each joint's home switch, rad (bridge parameter home_switch_rad)")
    ap.add_argument("--bit-flip-rate", type=float, default=0.0, help="probability per byte of a flipped bit")
    ap.add_argument("--drop-rate", type=float, default=0.0, help="probability per byte of losing it")
    ap.add_argument("--duplicate-rate", type=float, default=0.0, help="probability per byte of doubling it")
    ap.add_argument("--latency-ms", type=float, default=0.0, help="added one-way latency, ms")
    ap.add_argument("--fault", action="append", default=[], metavar="KIND@START+DURATION[:ARG]",
                    help=f"a timed fault, seconds after start; KIND one of {', '.join(FAULT_KINDS)}; ARG = rate, "
                         "latency s, or joint 1..3 (e.g. silent@20+2, freeze-encoder@30+5:2, unplug@40+3)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the byte faults")
    ap.add_argument("--realtime-priority", type=int, default=45, metavar="N",
                    help="run the firmware and link threads under SCHED_FIFO at N when the OS allows (a firmware "
                         "runs on its own MCU; on a shared machine this keeps planners and clients from delaying "
                         "it); 0 = normal scheduling (default 45)")


def run(args: object) -> int:
    import signal

    a = args
    robot = load_robot(a.robot)  # type: ignore[attr-defined]
    timed = [_parse_timed_fault(f) for f in a.fault]  # type: ignore[attr-defined]
    for kind, _, _, _ in timed:
        if kind not in FAULT_KINDS:
            raise ParameterError(f"unknown fault kind {kind!r}; known: {list(FAULT_KINDS)}")
    from delta_description.realtime import set_realtime_priority

    sched = set_realtime_priority(a.realtime_priority)  # type: ignore[attr-defined]  # threads below inherit it
    emu = DriverEmulator(robot, a.link, tuple(a.initial), tuple(a.direction),  # type: ignore[attr-defined]
                         tuple(a.home_switch), seed=a.seed)  # type: ignore[attr-defined]
    emu.set_link_faults("both", bit_flip_rate=a.bit_flip_rate, drop_rate=a.drop_rate,  # type: ignore[attr-defined]
                        duplicate_rate=a.duplicate_rate, latency_s=a.latency_ms * 1e-3)  # type: ignore[attr-defined]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    if os.environ.get("DELTA_EMU_TRACE"):
        emu.trace = []
    emu.start()
    print(f"delta driver-emulator: driver boards on {emu.device} (-> {emu.link.pc_device_real}), "
          f"robot {robot.name}, boot id {emu.boot_id:08x}, {sched}", flush=True)
    print(f"  start the stack with: delta hw --port {emu.device}", flush=True)
    print("Ctrl-C to stop.", flush=True)
    t0 = time.monotonic()
    events = sorted([(s, k, arg, True) for k, s, d, arg in timed]
                    + [(s + d, k, arg, False) for k, s, d, arg in timed if math.isfinite(d)])
    last_state = emu.state
    try:
        while not stop.wait(0.05):
            t = time.monotonic() - t0
            while events and events[0][0] <= t:
                _, kind, arg, on = events.pop(0)
                _apply_timed(emu, kind, arg, on)
                print(f"delta driver-emulator: t = {t:.1f} s: fault {kind} {'on' if on else 'off'}", flush=True)
            while emu.events:
                print(f"delta driver-emulator: t = {t:.1f} s: {emu.events.popleft()}", flush=True)
            if emu.state != last_state:
                last_state = emu.state
                print(f"delta driver-emulator: t = {t:.1f} s: state {P.DriverState(last_state).name}", flush=True)
    finally:
        emu.stop()
        if emu.trace is not None:
            import pickle

            with open(os.environ["DELTA_EMU_TRACE"], "wb") as f:
                pickle.dump(emu.trace, f)
        s = emu.stats
        print(f"delta driver-emulator: stopped; {s.status_sent} status frames sent, {s.commands_applied} commands "
              f"applied, {emu.parser.stats.dropped} bad frames dropped, {s.watchdog_trips} watchdog trips",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
