"""Emulator of the three motor-driver boards on a pseudo-terminal, with fault injection.

The thin, threaded wiring of two parts:

* the **cable** (:class:`~delta_sim.hardware.pty_link.PtyLink`): two pseudo-terminals joined by a
  relay thread where byte faults and unplugging happen. The PC opens :attr:`DriverEmulator.device`
  (a stable symlink);
* the **firmware** (:class:`~delta_sim.hardware.firmware.DriverFirmware`): the driver state machine
  of docs/serial_protocol.md and the robot (:class:`delta_sim.DeltaPlant`, motor mode) it drives.
  It has no clock and no I/O of its own: the firmware thread here reads the driver end of the
  cable through pyserial, passes the bytes and ``time.monotonic()`` to it, and writes what it
  returns.

:class:`EmulatorConfig` holds the options of ``delta driver-emulator`` (one declaration per field,
from which the command builds its flags). With ``DELTA_EMU_TRACE=<file>`` that command records,
per STATUS, the time, state, commanded duties, true joint angles and acknowledged sequence number,
and pickles the list to that file when it stops (:attr:`DriverEmulator.trace` in the API).
"""

from __future__ import annotations

import contextlib
import random
import select
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import serial  # pyserial
from numpy.typing import NDArray

from delta_description import Robot, load_robot
from delta_description.errors import ParameterError
from delta_description.settings import setting, validate_settings
from delta_sim.hardware import protocol as P
from delta_sim.hardware.firmware import DriverFirmware, FirmwareStats, TraceRecord
from delta_sim.hardware.pty_link import LinkFaults, PtyLink
from delta_sim.plant import DeltaPlant

#: Baud rate the driver end opens its pseudo-terminal with (a pty ignores it; a real UART would not).
DRIVER_BAUD = 921600
#: What the firmware thread waits after a read error before trying again, s.
READ_ERROR_BACKOFF_S = 0.001


@dataclass(frozen=True)
class EmulatorConfig:
    """Options of the emulated driver boards (``delta driver-emulator``'s flags)."""

    robot: str = setting("thesis_delta", "robot description (physics): YAML file or packaged name", flag="--robot")
    link: str = setting("", "symlink to create for the PC side (empty: a fresh one in the temp directory)",
                        flag="--link")
    initial_theta: tuple[float, float, float] = setting(
        (0.5, 0.5, 0.5), "joint angles at power-up (the encoders read 0 there)", unit="rad", flag="--initial")
    direction: tuple[float, float, float] = setting(
        (1.0, 1.0, 1.0), "motor/encoder mounting per joint, +1 or -1 (bridge parameter joint_direction)",
        min=-1.0, max=1.0, flag="--direction")
    home_switch_rad: tuple[float, float, float] = setting(
        (-0.5, -0.5, -0.5), "angle of each joint's home switch (bridge parameter home_switch_rad)", unit="rad",
        flag="--home-switch")
    bit_flip_rate: float = setting(0.0, "probability per byte of a flipped bit", min=0.0, max=1.0,
                                   flag="--bit-flip-rate")
    drop_rate: float = setting(0.0, "probability per byte of losing it", min=0.0, max=1.0, flag="--drop-rate")
    duplicate_rate: float = setting(0.0, "probability per byte of doubling it", min=0.0, max=1.0,
                                    flag="--duplicate-rate")
    latency_ms: float = setting(0.0, "added one-way latency", unit="ms", min=0.0, flag="--latency-ms")
    seed: int = setting(0, "seed of the byte faults and of the boot id", flag="--seed")
    realtime_priority: int = setting(
        45, "run the firmware and link threads under SCHED_FIFO at this priority when the OS allows (a firmware "
            "runs on its own MCU; on a shared machine this keeps planners and clients from delaying it); "
            "0 = normal scheduling", min=0, max=99, flag="--realtime-priority")

    def __post_init__(self) -> None:
        validate_settings(self, "driver emulator")
        if any(d not in (1.0, -1.0) for d in self.direction):
            raise ParameterError(f"driver emulator: direction must be +1 or -1 per joint, got {list(self.direction)}")

    @property
    def direction_signs(self) -> tuple[int, int, int]:
        """:attr:`direction` as integers."""
        d = self.direction
        return int(d[0]), int(d[1]), int(d[2])


class DriverEmulator:
    """The three driver boards and the robot they drive, on a pseudo-terminal (module docstring).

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

    Raises:
        ParameterError: a direction other than +1/-1 (before any device is created).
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
        self.firmware = DriverFirmware(self.plant, time.monotonic(), direction=direction,
                                       home_switch_rad=home_switch_rad, supply_v=supply_v,
                                       boot_id=random.Random(seed ^ 0x5EED).getrandbits(32))
        self.link = PtyLink(link_path, seed)
        self.ser = serial.Serial(self.link.driver_device, baudrate=DRIVER_BAUD, timeout=0)
        self._lock = threading.RLock()
        self._running = False
        self._stopped = False
        self._thread: threading.Thread | None = None

    @classmethod
    def from_config(cls, config: EmulatorConfig, robot: Robot | None = None) -> DriverEmulator:
        """The emulator of ``config`` (``robot`` = the already loaded ``config.robot``, or ``None``
        to load it), its link faults set."""
        emu = cls(robot or load_robot(config.robot), config.link or None, config.initial_theta,
                  config.direction_signs, config.home_switch_rad, seed=config.seed)
        emu.set_link_faults("both", bit_flip_rate=config.bit_flip_rate, drop_rate=config.drop_rate,
                            duplicate_rate=config.duplicate_rate, latency_s=config.latency_ms * 1e-3)
        return emu

    # ----- the firmware's state, for tests and the console ------------------------------------
    @property
    def device(self) -> str:
        """The serial device the PC opens (a symlink to the current pseudo-terminal)."""
        return self.link.link_path

    @property
    def boot_id(self) -> int:
        return self.firmware.boot_id

    @property
    def state(self) -> P.DriverState:
        return self.firmware.state

    @property
    def stats(self) -> FirmwareStats:
        return self.firmware.stats

    @property
    def events(self) -> deque[str]:
        """Notable firmware events (faults), oldest first; the console pops them."""
        return self.firmware.events

    @property
    def parser(self) -> P.FrameParser:
        return self.firmware.parser

    @property
    def seq_filter(self) -> P.SequenceFilter:
        return self.firmware.seq_filter

    @property
    def config(self) -> P.Config:
        """The active driver configuration (the last accepted CONFIG)."""
        return self.firmware.config

    @property
    def trace(self) -> list[TraceRecord] | None:
        """Per-STATUS records (t, state, duty, true theta, ack seq) when set to a list."""
        return self.firmware.trace

    @trace.setter
    def trace(self, value: list[TraceRecord] | None) -> None:
        self.firmware.trace = value

    @property
    def silent(self) -> bool:
        return self.firmware.silent

    @property
    def physics_error(self) -> str | None:
        return self.firmware.physics_error

    # ----- lifecycle -------------------------------------------------------------------------
    def start(self) -> DriverEmulator:
        """Start the firmware thread (the link relays from construction on)."""
        with self._lock:
            self.firmware.start(time.monotonic())
        self._running = True
        self._thread = threading.Thread(target=self._run, name="driver-firmware", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the firmware thread, close the driver end and the link (idempotent)."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._stopped:
            return
        self._stopped = True
        self.ser.close()
        self.link.close()

    def __enter__(self) -> DriverEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----- fault injection (test API) ----------------------------------------------------------
    def set_link_faults(self, direction: str = "both", **kw: float) -> None:
        """Byte faults on the cable (fields of :class:`LinkFaults`): ``bit_flip_rate``,
        ``drop_rate``, ``duplicate_rate`` (per byte) and ``latency_s``, for "to_driver", "to_pc"
        or "both"."""
        self.link.set_faults(direction, **kw)

    def freeze_encoder(self, joint: int, frozen: bool = True) -> None:
        """Joint ``joint`` (0..2)'s counts stop changing (a broken encoder the driver cannot see)."""
        with self._lock:
            self.firmware.freeze_encoder(joint, frozen)

    def set_motor_fault(self, joint: int, flag: int = P.MotorFlag.DRIVER_FAULT, active: bool = True) -> None:
        """Raise (or remove) a motor fault condition on joint ``joint`` (0..2): DRIVER_FAULT,
        OVER_CURRENT or ENCODER_ERROR. The flag latches and the boards go FAULTED; clearing needs
        the condition gone."""
        with self._lock:
            self.firmware.set_motor_fault(joint, flag, active)

    def set_silent(self, silent: bool = True) -> None:
        """The boards stop transmitting (they still receive and run their watchdog)."""
        with self._lock:
            self.firmware.set_silent(silent)

    def unplug(self) -> None:
        """The PC-side device disappears (see :meth:`PtyLink.unplug`)."""
        self.link.unplug()

    def replug(self) -> None:
        """A new PC-side device appears at the same symlink."""
        self.link.replug()

    def clear_faults(self) -> None:
        """Remove every injected fault, link and firmware (latched flags stay until the PC clears them)."""
        self.link.set_faults("both", bit_flip_rate=0.0, drop_rate=0.0, duplicate_rate=0.0, latency_s=0.0)
        with self._lock:
            self.firmware.clear_injected_faults()

    # ----- truth (tests) -----------------------------------------------------------------------
    def true_theta(self) -> NDArray[np.float64]:
        """True joint angles of the emulated robot, rad (3,)."""
        with self._lock:
            return np.array(self.plant.true_joints[0])

    def true_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(theta rad, theta_dot rad/s, current A) of the emulated robot, joint frame, each (3,)."""
        with self._lock:
            theta, theta_dot, current = self.plant.true_joints
        return np.array(theta), np.array(theta_dot), np.array(current)

    def encoder_offset_rad(self) -> NDArray[np.float64]:
        """The true angle at which each encoder reads 0 (what homing must find), rad (3,)."""
        return np.array(self.firmware.theta0)

    # ----- the firmware thread -----------------------------------------------------------------
    def _run(self) -> None:
        fw = self.firmware
        fd = self.ser.fileno()
        while self._running:
            timeout = max(0.0, fw.next_status_s - time.monotonic())
            try:
                ready, _, _ = select.select([fd], [], [], timeout)
                data = self.ser.read(self.ser.in_waiting or 1) if ready else b""
            except (serial.SerialException, OSError, ValueError):
                data = b""
                time.sleep(READ_ERROR_BACKOFF_S)
            with self._lock:
                t = time.monotonic()
                fw.receive(data, t)
                out = fw.poll(t)
            if out:
                with contextlib.suppress(serial.SerialException, OSError):
                    self.ser.write(out)


__all__ = ["DriverEmulator", "EmulatorConfig", "LinkFaults", "PtyLink"]


if __name__ == "__main__":  # ``python -m delta_sim.hardware.emulator`` = ``delta driver-emulator`` (delta bench hw)
    from delta_bringup_scripts.cli import main

    sys.exit(main(["driver-emulator", *sys.argv[1:]]))
