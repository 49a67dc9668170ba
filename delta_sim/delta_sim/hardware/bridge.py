"""The PC side of the serial motor drivers, behind :class:`~delta_sim.backend.StreamingBackend`.

:class:`SerialDriverBackend` composes one part per concern (docs/serial_protocol.md):

* :class:`~delta_sim.hardware.link.SerialLink` -- the port, its I/O thread, reconnects, the
  locked send;
* :class:`~delta_sim.hardware.protocol.FrameParser` and ``SequenceFilter`` -- frames in;
* :class:`~delta_sim.hardware.estimator.StatusEstimator` -- each STATUS to a
  :class:`~delta_sim.backend.JointSample` (time unwrap, angles, filtered velocity, effort);
* :class:`~delta_sim.hardware.safety.SafetySupervisor` -- stale status, encoder mismatch,
  latched faults: may commands reach the joints now;
* :class:`~delta_sim.hardware.referencing.Referencing` -- the referencing procedure (enable,
  homing, move to the start pose) as a state machine the bridge executes;
* :mod:`delta_sim.hardware.homing` -- homing, the move to the start pose and the hold, with one
  positioning law;
* :mod:`delta_sim.hardware.actuation` -- torques to volts to duty;
* :mod:`delta_sim.hardware.health` -- the ``/diagnostics`` report.

Threads: the link's **I/O thread** parses every frame; for each new STATUS it updates the
reading, runs the supervisor, steps the referencing procedure or the hold (the bridge's own
commands), then calls the listener (without any lock held: it may call :meth:`send`,
:meth:`hold`, :meth:`release`), then -- torque mode, released, a torque command younger than
:attr:`torque_hold_s`, and *no command sent for this STATUS yet* -- re-sends the held torque
with fresh back-EMF compensation: one COMMAND per STATUS. The **caller** (the node's executor)
calls the lifecycle methods, which block: :meth:`connect`, :meth:`reference`, :meth:`reset`,
:meth:`enable`, :meth:`step`; and the ones that do not: :meth:`send`, :meth:`hold`,
:meth:`release`, :meth:`disable`, :meth:`read`, :meth:`drain`, :meth:`health`, :meth:`close`.

Lifecycle: ``connect()`` (port open, CONFIG acknowledged and checked) -> ``reference(theta)``
(enable, home per ``config.homing``, move to ``theta``; the bridge then *holds* there) ->
``release()`` (commands from :meth:`send` apply) ... ``hold()`` / ``disable()`` (brake) /
``enable()`` ... ``close()``. Until referenced, nothing but the referencing is commanded.

Safety, both ways: the drivers' watchdog (``driver_watchdog_s``) applies ``watchdog_action``
when commands stop; the bridge stops commanding when the port is gone, the newest STATUS is
older than ``status_timeout_s``, a fault latched (motor fault flags, a frozen encoder -- it then
disables the drivers --, a driver reboot, a refused configuration). Link faults recover by
themselves (the port is reopened every ``reconnect_period_s``; drivers that tripped their
watchdog are re-enabled at the next command once statuses are fresh); latches stay until the
next referencing.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delta_description import Robot
from delta_description.errors import HardwareError, InputError, ParameterError
from delta_description.validation import joint_array, positive_time
from delta_sim.backend import BackendHealth, BackendMode, JointSample, SampleListener, StreamingBackend
from delta_sim.hardware import protocol as P
from delta_sim.hardware.actuation import supply_voltage, torque_to_volts, volts_to_duty
from delta_sim.hardware.clock import DriverClock
from delta_sim.hardware.config import HOMING_MODES, WATCHDOG_ACTIONS, SerialConfig
from delta_sim.hardware.estimator import Estimate, StatusEstimator
from delta_sim.hardware.health import Counters, LinkErrorWindow, RateMeter, build_health
from delta_sim.hardware.homing import Hold, HomingResult, PositionPI
from delta_sim.hardware.link import Port, SerialLink, open_serial
from delta_sim.hardware.referencing import (
    ENABLE_ATTEMPTS,
    ENABLE_RESEND_S,
    HOMING_TRAVEL_MARGIN_RAD,
    Referencing,
    ReferencingStep,
)
from delta_sim.hardware.safety import SafetySupervisor, check_config_ack
from delta_sim.motor import DCMotor

FloatArray = NDArray[np.float64]

#: While connecting, CONFIG is re-sent this often until acknowledged, s.
CONFIG_RESEND_S = 0.5
#: Readings kept for :meth:`SerialDriverBackend.drain`.
UNREAD_LENGTH = 100
ALL_MOTORS = 0b111


#: The referencing in progress that :meth:`SerialDriverBackend.begin_reference` returns (the
#: name it had before the procedure moved to :mod:`delta_sim.hardware.referencing`).
ReferenceJob = Referencing


class SerialDriverBackend(StreamingBackend):
    """The driver boards over a serial port (see the module docstring).

    Args:
        robot: the robot description (motor model for the conversions, torque limit, joint range).
        config: port, joints and safety settings.
        log: ``log(level, text)`` for events (level "info", "warn", "error"); default: print.
        mode: "torque" (commands are joint torques, N m) or "motor" (armature volts).
        clock: monotonic clock, s (the link's and the I/O thread's time).
        open_port: ``open_port(device, baud) -> Port`` (default: pyserial; tests pass an
            in-memory byte pipe).

    Raises:
        ParameterError: an unknown mode or an empty ``config.port``.
    """

    #: A torque command is re-sent (with fresh back-EMF compensation) at every STATUS for this long, s.
    torque_hold_s = 0.05

    def __init__(self, robot: Robot, config: SerialConfig, log: Callable[[str, str], None] | None = None,
                 mode: str = "torque", clock: Callable[[], float] = time.monotonic,
                 open_port: Callable[[str, int], Port] = open_serial) -> None:
        if mode not in ("torque", "motor"):
            raise ParameterError(f"serial bridge: mode must be 'torque' or 'motor', got {mode!r}")
        if not config.port:
            raise ParameterError("serial bridge: config.port is empty: give the serial device (e.g. /dev/ttyUSB0)")
        self._mode: BackendMode = "torque" if mode == "torque" else "motor"
        self.robot = robot
        self.config = config
        self.motor = DCMotor.from_actuator(robot.actuator)
        self._kn = self.motor.joint_torque_per_amp  # N K: joint torque per ampere = back-EMF V per rad/s
        self._log = log or (lambda level, text: print(f"[{level}] serial bridge: {text}", flush=True))
        self._clock = clock
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self.parser = P.FrameParser(accept=frozenset({P.MsgType.STATUS, P.MsgType.CONFIG_ACK, P.MsgType.PONG}))
        self.seq_filter = P.SequenceFilter()
        self.estimator = StatusEstimator(config, self.motor)
        #: the drivers' clock on ours: when each reading was taken (docs/serial_protocol.md)
        self.driver_clock = DriverClock()
        self._stamp_taken = config.reading_stamp == "taken"
        self._next_ping_s = -math.inf
        self._reading_age_s = 0.0  # running mean of (arrival - taken), s
        self.supervisor = SafetySupervisor(config.status_timeout_s, config.encoder_mismatch_rad_s,
                                           config.status_period_s)
        self.pi = PositionPI(self._kn, config.status_period_s)
        self.link = SerialLink(config.port, config.baud, config.reconnect_period_s, on_open=self._on_open,
                               on_data=self._on_data, on_tick=self._on_tick, on_lost=self._on_lost, log=self._log,
                               clock=clock, open_port=open_port)
        self._errors = LinkErrorWindow()
        self._rate = RateMeter()
        self._listener: SampleListener | None = None
        self._sample = JointSample(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
        self._unread: deque[tuple[float, JointSample]] = deque(maxlen=UNREAD_LENGTH)
        self._torque: tuple[FloatArray, float] | None = None  # (torque N m, time it was commanded)
        self._saturated = False
        self._job: Referencing | None = None
        self._hold: Hold | None = None
        self._sent_for = -1  # status_count when the last COMMAND went out
        self._disabled = False  # disable() braked the drivers: hold() / release() re-enable them
        self._ever_connected = False
        self.config_ack: P.ConfigAck | None = None
        #: where homing found the switches (``None`` before / with homing "none")
        self.homing_result: HomingResult | None = None
        self.status_count = 0
        #: statuses not answered: an older one of several read at once (:meth:`_on_status`)
        self.superseded = 0
        self.commands_sent = 0
        self.commands_suppressed = 0
        #: receive time of the newest STATUS and send time of the newest COMMAND, s (clock)
        self.last_status_time_s = -math.inf
        self.last_command_time_s = -math.inf
        self._sent_at: dict[int, float] = {}
        #: COMMAND sent -> first STATUS acknowledging it, s (includes up to one status period).
        self.rtt_s: deque[float] = deque(maxlen=2000)
        #: PING -> PONG round trips, s.
        self.ping_rtt_s: deque[float] = deque(maxlen=2000)

    # ----- state ----------------------------------------------------------------------------------
    @property
    def mode(self) -> BackendMode:
        return self._mode

    @property
    def referenced(self) -> bool:
        return self.supervisor.referenced

    @property
    def latched(self) -> str | None:
        return self.supervisor.latched

    @property
    def connected(self) -> bool:
        return self.link.connected

    @property
    def boot_id(self) -> int | None:
        return self.supervisor.boot_id

    @property
    def reconnects(self) -> int:
        return self.link.policy.reconnects

    @property
    def offset_rad(self) -> FloatArray:
        """Joint angles at zero counts, rad (3,) (homing measures them)."""
        return self.estimator.offset_rad

    @property
    def status(self) -> P.Status | None:
        """The newest STATUS."""
        return self.supervisor.status

    @property
    def holding(self) -> bool:
        """The bridge holds the joints itself (:meth:`hold`); :meth:`send` returns ``False``."""
        return self._hold is not None

    @property
    def referencing(self) -> Referencing | None:
        """The referencing in progress, if any."""
        return self._job

    def status_age_s(self) -> float:
        return self.supervisor.status_age_s(self._clock())

    def status_rate_hz(self) -> float:
        """Statuses received per second over the last second."""
        with self._lock:
            return self._rate.rate(self._clock())

    def can_command(self) -> bool:
        """Commands would reach the joints now: referenced, port open, status fresh, drivers
        ENABLED, no latched fault (:meth:`send` also refuses while the bridge holds)."""
        return self.supervisor.can_command(self._clock())

    # ----- StreamingBackend -----------------------------------------------------------------------
    def read(self) -> JointSample:
        return self._sample

    def drain(self) -> list[tuple[float, JointSample]]:
        """``(clock time the reading was taken, sample)`` of every sample received since the last
        call, oldest first (at most the last :data:`UNREAD_LENGTH`; none from the referencing). The
        time is when the boards sampled it (:meth:`taken_s`) with ``reading_stamp`` "taken", else
        when it arrived."""
        with self._lock:
            out = list(self._unread)
            self._unread.clear()
        return out

    def set_listener(self, listener: SampleListener | None) -> None:
        """Call ``listener(sample, taken_s)`` on the I/O thread after each new STATUS (only new
        ones: a stale stream calls nothing; see :meth:`health`); ``taken_s`` as in :meth:`drain`.
        No lock is held."""
        self._listener = listener

    def send(self, command: ArrayLike) -> bool:
        """Apply ``command`` (3,) at once: joint torques, N m, saturated at the robot's torque limit
        (torque mode; converted with :meth:`torque_to_volts` and re-sent at every STATUS for
        :attr:`torque_hold_s`), or armature volts saturated at the supply (motor mode).

        Returns ``False`` and sends nothing while the bridge holds or references, or when
        commanding is not allowed now (:meth:`can_command`; counted in ``commands_suppressed``;
        drivers that tripped their watchdog are re-enabled if the link is healthy).

        Raises:
            InputError: NaN/inf or a wrong shape (nothing is sent).
        """
        cmd = joint_array(command, "command", batch=False)
        with self._lock:
            if self._hold is not None or self._job is not None:
                return False
            now = self._clock()
            if self._mode == "torque":
                lim = self.robot.limits.torque_limit_nm
                clipped = np.clip(cmd, -lim, lim)
                self._torque = (clipped, now)
            else:
                supply = supply_voltage(self.status, self.motor)
                clipped = np.clip(cmd, -supply, supply)
            self._saturated = bool(np.any(clipped != cmd))
            if not self.supervisor.can_command(now):
                self.commands_suppressed += 1
                self._maybe_reenable(now)
                return False
            volts = self.torque_to_volts(clipped) if self._mode == "torque" else clipped
            return self._send_volts(volts, now)

    def torque_to_volts(self, torque_nm: ArrayLike) -> FloatArray:
        """Armature volts (3,) for joint torques (3,), N m, at the newest measured speed, saturated
        at the measured supply (:func:`delta_sim.hardware.actuation.torque_to_volts`)."""
        return torque_to_volts(torque_nm, self._sample.velocity_rad_s, self.motor,
                               supply_voltage(self.status, self.motor))

    def hold(self, position_rad: ArrayLike | None = None) -> None:
        """Hold the joints at ``position_rad`` (3,), rad (default: where they are) with the
        positioning law at every STATUS, until :meth:`release`. Starting from commands, the law
        takes over the load's volts (bumpless).

        Raises:
            HardwareError: the joints are not referenced.
            InputError: ``position_rad`` not 3 finite numbers.
        """
        pos = None if position_rad is None else joint_array(position_rad, "position_rad", batch=False)
        with self._lock:
            if not self.referenced:
                raise HardwareError(f"serial bridge on {self.config.port}: cannot hold: the joints are not referenced")
            s = self._sample
            if self._hold is None:
                self.pi.take_over(s.voltage_v if s.voltage_v is not None else np.zeros(3), s.velocity_rad_s)
                self.pi.last_time_s = None
            self._hold = Hold(np.array(s.position_rad) if pos is None else pos, self.pi)
            self._torque = None
            self._resume()

    def release(self) -> None:
        """Stop holding: commands from :meth:`send` apply from now on (after :meth:`disable`, the
        drivers are re-enabled first: :meth:`send` returns ``False`` until a STATUS says ENABLED)."""
        with self._lock:
            self._hold = None
            self._resume()

    def _resume(self) -> None:
        if self._disabled and self.referenced and self.latched is None:
            self._disabled = False
            self._send_enable(self._clock(), clear=False)

    def disable(self) -> None:
        """Disable the drivers (ENABLE 0: brake) and stop holding; :meth:`hold`, :meth:`release`
        or :meth:`enable` re-enable them."""
        with self._lock:
            self._hold = None
            self._torque = None
            self._disabled = True
            if self._job is not None:
                self._job.abort("disabled while referencing")
                self._job = None
                self._cond.notify_all()
            if self.link.connected:
                with contextlib.suppress(HardwareError):
                    self.link.send(P.Enable(0))

    def enable(self, timeout_s: float | None = None) -> None:
        """Re-enable the drivers after :meth:`disable` and hold where the joints are. Blocks until
        a STATUS reports ENABLED.

        Raises:
            HardwareError: not referenced, a latched fault, or no ENABLED status within
                ``timeout_s`` (default ``status_timeout_s`` x 10).
        """
        deadline = self._clock() + (timeout_s if timeout_s is not None else 10.0 * self.config.status_timeout_s)
        with self._lock:
            if not self.referenced:
                raise HardwareError(f"serial bridge on {self.config.port}: cannot enable: the joints are not "
                                    "referenced")
            if self.latched is not None:
                raise HardwareError(f"serial bridge on {self.config.port}: cannot enable: {self.latched}")
            count = self.status_count
            self._disabled = False
            self._send_enable(self._clock(), clear=False)
        self._wait(lambda: self.status_count > count and self.status is not None
                   and self.status.state == P.DriverState.ENABLED, deadline, "the drivers did not enable")
        with self._lock:
            self._hold = Hold(np.array(self._sample.position_rad), self.pi)
            self.pi.last_time_s = None

    def close(self) -> None:
        """Disable the drivers (brake) and release the port (idempotent)."""
        with self._lock:
            self._hold = None
            if self._job is not None:
                self._job.abort("closed while referencing")
                self._job = None
                self._cond.notify_all()
        if self.link.connected:
            with contextlib.suppress(HardwareError):
                self.link.send(P.Enable(0))
        self.link.stop()
        with self._lock:
            self.supervisor.link_down()
            self._cond.notify_all()

    def ping(self) -> None:
        """Send a PING (heartbeat); the PONG's round trip lands in :attr:`ping_rtt_s`.

        Raises:
            HardwareError: the port is not open.
        """
        self.link.send(P.Ping(_host_us(self._clock())))

    def taken_s(self, driver_time_s: float, received_s: float) -> float:
        """Clock time (s) at which the boards took a reading stamped ``driver_time_s`` (unwrapped
        driver time, s) that arrived at ``received_s``: :class:`~delta_sim.hardware.clock.DriverClock`
        (never after the arrival; the arrival while nothing is known)."""
        with self._lock:
            return self.driver_clock.taken_s(driver_time_s, received_s)

    def downlink_s(self) -> float:
        """How long a COMMAND takes to reach the boards, s (half the best recent PING round trip)."""
        with self._lock:
            return self.driver_clock.downlink_s()

    def health(self) -> BackendHealth:
        now = self._clock()
        with self._lock:
            counters = Counters(self.commands_sent, self.commands_suppressed, self.reconnects,
                                self._rate.rate(now), tuple(self.rtt_s), self._reading_age_s,
                                self.driver_clock.round_trip_s, self.superseded)
            return build_health(now, self.config.port, self._ever_connected, self.supervisor, self.holding,
                                self.offset_rad, self.parser, self.seq_filter, self._errors, counters)

    # ----- lifecycle (blocking) -------------------------------------------------------------------
    def connect(self, timeout_s: float | None = None) -> P.ConfigAck:
        """Open the port (start the I/O thread), send CONFIG until acknowledged and a fresh
        STATUS came, and check the answer (:func:`~delta_sim.hardware.safety.check_config_ack`:
        accepted, protocol version, ``config.expected_boot_id``). Blocks; returns the CONFIG_ACK.

        Raises:
            HardwareError: no answer within ``timeout_s`` (default ``homing_timeout_s``), or the
                answer rules commanding out; the message says what was wrong.
        """
        wait_s = timeout_s if timeout_s is not None else self.config.homing_timeout_s
        deadline = self._clock() + wait_s
        with self._lock:
            self.config_ack = None
            if self.link.connected:
                self._send_config()
        self.link.start()
        next_config = self._clock() + CONFIG_RESEND_S

        def ready() -> bool:
            return self.config_ack is not None and not self.supervisor.stale(self._clock())

        while not ready():
            now = self._clock()
            if now > deadline:
                why = f"; cannot open it: {self.link.last_error}" if self.link.last_error else ""
                raise HardwareError(f"serial bridge: no driver boards answer on {self.config.port} within "
                                    f"{wait_s:g} s (connected: {self.connected}, frames: {self.parser.stats.frames}, "
                                    f"dropped: {self.parser.stats.dropped}{why})")
            if self.link.connected and now >= next_config:
                with self._lock:
                    self._send_config()
                next_config = now + CONFIG_RESEND_S
            with self._cond:
                self._cond.wait(min(0.02, max(deadline - now, 0.001)))
        ack = self.config_ack
        assert ack is not None  # ready() checked it
        problem = check_config_ack(ack, self.config.driver_config(), self.config.expected_boot_id)
        if problem is not None:
            raise HardwareError(f"serial bridge on {self.config.port}: {problem}")
        return ack

    def begin_reference(self, theta_start: ArrayLike) -> Referencing:
        """Start referencing (non-blocking; :meth:`reference` waits for it): forget latched
        faults, ENABLE(clear), then -- on the I/O thread, one STATUS at a time -- wait for
        ENABLED, home (``config.homing == "switch"``) and move to ``theta_start`` (rad, (3,)).
        When done the bridge is referenced and holds there.

        Raises:
            HardwareError: not connected (call :meth:`connect` first).
            InputError: ``theta_start`` not 3 finite numbers.
        """
        target = np.array(joint_array(theta_start, "theta_start", batch=False))
        with self._lock:
            if not self.link.connected or self.config_ack is None:
                raise HardwareError(f"serial bridge on {self.config.port}: not connected: connect() first")
            self._hold = None
            self._torque = None
            self.homing_result = None
            self.supervisor.clear()
            if self._job is not None:
                self._job.abort("superseded by another referencing")
            cfg, limits = self.config, self.robot.limits
            job = Referencing(target, self.pi, cfg.homing, cfg.home_switch_rad, cfg.homing_speed_rad_s,
                              cfg.homing_timeout_s, limits.joint_max_rad - limits.joint_min_rad)
            self._job = job
            self._disabled = False
            now = self._clock()
            self._execute(job, job.start(now), now)
            return job

    def reference(self, theta_start: ArrayLike, timeout_s: float | None = None) -> JointSample:
        """Enable, home (per ``config.homing``) and move to ``theta_start`` (rad, (3,)); then the
        bridge holds there (:meth:`release` to command). Blocks until done (a few seconds).

        Raises:
            HardwareError: a driver fault, a latched fault, homing failed (switch not found,
                timeout), no statuses, or not done within ``timeout_s`` (default
                ``homing_timeout_s``); the drivers are disabled first.
            InputError: ``theta_start`` not 3 finite numbers.
        """
        wait_s = timeout_s if timeout_s is not None else self.config.homing_timeout_s
        deadline = self._clock() + wait_s
        job = self.begin_reference(theta_start)
        try:
            self._wait(lambda: job.finished, deadline, f"referencing did not finish within {wait_s:g} s")
        except HardwareError:
            if job.error is None:
                job.abort("timed out")
            self.disable()
            raise
        finally:
            with self._lock:
                if self._job is job:
                    self._job = None
                self._unread.clear()
        if job.error is not None:
            self.disable()
            raise HardwareError(f"serial bridge on {self.config.port}: referencing failed: {job.error}")
        assert job.sample is not None  # set when done
        self._log("info", f"referenced: offsets {np.round(self.offset_rad, 5).tolist()} rad; holding at "
                          f"{np.round(job.sample.position_rad, 4).tolist()} rad")
        return job.sample

    def reset(self, theta: ArrayLike, theta_dot: ArrayLike | None = None) -> JointSample:
        """:meth:`connect` + :meth:`reference` ``theta`` (rad) within ``homing_timeout_s`` in all;
        the bridge then holds there.

        Raises:
            HardwareError: see :meth:`connect` and :meth:`reference`.
            InputError: ``theta`` not 3 finite numbers, or a non-zero ``theta_dot``.
        """
        joint_array(theta, "theta", batch=False)
        if theta_dot is not None and np.any(joint_array(theta_dot, "theta_dot", batch=False) != 0.0):
            raise InputError("the hardware starts at rest: theta_dot must be zero")
        deadline = self._clock() + self.config.homing_timeout_s
        self.connect()
        return self.reference(theta, timeout_s=max(deadline - self._clock(), 0.001))

    def step(self, command: ArrayLike, dt: float) -> JointSample:
        """Send ``command`` (:meth:`send`), then wait for the reading about ``dt`` (s) later: the
        first STATUS received at least ``dt`` minus half a status period after the call. Blocks.
        Not from the listener (the I/O thread delivers the readings): use :meth:`send` there.

        Raises:
            HardwareError: no such STATUS within ``dt + status_timeout_s``, or called on the I/O thread.
            InputError: a bad command or ``dt``.
        """
        dt = positive_time(dt)
        if self.link.on_io_thread():
            raise HardwareError("serial bridge: step() blocks for the next reading; from the listener use send()")
        t0 = self._clock()
        with self._lock:
            count = self.status_count
        self.send(command)
        due = t0 + dt - 0.5 * self.config.status_period_s
        self._wait(lambda: self.status_count > count and self.last_status_time_s >= due,
                   t0 + dt + self.config.status_timeout_s, f"no status {dt:g} s after the command")
        return self._sample

    def _wait(self, cond: Callable[[], bool], deadline: float, what: str) -> None:
        with self._cond:
            while not cond():
                left = deadline - self._clock()
                if left <= 0:
                    raise HardwareError(f"serial bridge on {self.config.port}: {what} "
                                        f"(state: {self.health().message})")
                self._cond.wait(min(left, 0.05))

    # ----- sending (any thread, under the lock) ---------------------------------------------------
    def _send_volts(self, volts: FloatArray, now: float) -> bool:
        supply = supply_voltage(self.status, self.motor)
        try:
            seq = self.link.send(P.Command.duty(volts_to_duty(volts, self.estimator.direction, supply)))
        except HardwareError:
            self.commands_suppressed += 1
            return False
        self.commands_sent += 1
        self._sent_for = self.status_count
        self.last_command_time_s = now
        self._sent_at[seq] = now
        if len(self._sent_at) > 256:
            for k in list(self._sent_at)[:128]:
                del self._sent_at[k]
        return True

    def _send_enable(self, now: float, clear: bool) -> None:
        self.supervisor.enable_sent(now)
        with contextlib.suppress(HardwareError):
            self.link.send(P.Enable(ALL_MOTORS, clear_faults=clear))

    def _send_config(self) -> None:
        with contextlib.suppress(HardwareError):
            self.link.send(self.config.driver_config())

    def _maybe_reenable(self, now: float) -> None:
        """Re-enable drivers that tripped their watchdog once the link is healthy again."""
        if self.supervisor.should_reenable(now):
            self._send_enable(now, clear=True)
            self._log("info", "re-enabling the drivers after their watchdog tripped")

    # ----- I/O thread -----------------------------------------------------------------------------
    def _on_open(self, now: float) -> None:
        with self._lock:
            self.seq_filter.reset()
            self.estimator.restart()
            self.driver_clock.reset()  # the boards may have restarted while the link was down
            self._next_ping_s = now
            self.supervisor.link_up()
            self._ever_connected = True
            self._send_config()
            self._cond.notify_all()

    def _on_lost(self, why: str, now: float) -> None:
        with self._lock:
            self.supervisor.link_down()
            self._cond.notify_all()

    def _on_tick(self, now: float) -> None:
        with self._lock:
            self._errors.update(now, self.parser.stats.dropped + self.seq_filter.out_of_order
                                + self.seq_filter.duplicates)
            change = self.supervisor.poll(now)
            if self._stamp_taken and now >= self._next_ping_s and self.link.connected:
                self._next_ping_s = now + self.config.clock_sync_period_s
                with contextlib.suppress(HardwareError):
                    self.link.send(P.Ping(_host_us(now)))
        if change == "stale":
            self._log("error", f"no status from the drivers for {self.supervisor.status_age_s(now) * 1e3:.0f} ms: "
                               "stopped commanding (the drivers' watchdog takes over)")
        elif change == "fresh":
            self._log("info", "driver status stream is back")

    def _on_data(self, data: bytes, now: float) -> None:
        # One sequence counter per sender, over every frame type: repeats and old frames are
        # dropped, gaps are frames lost on the way.
        frames = [msg for seq, msg in self.parser.feed(data) if self.seq_filter.accept(seq)]
        newest = max((k for k, msg in enumerate(frames) if isinstance(msg, P.Status)), default=-1)
        for k, msg in enumerate(frames):
            if isinstance(msg, P.Status):
                self._on_status(msg, now, answer=k == newest)
            elif isinstance(msg, P.ConfigAck):
                self._on_config_ack(msg)
            elif isinstance(msg, P.Pong):
                self._on_pong(msg, now)

    def _on_pong(self, pong: P.Pong, now: float) -> None:
        rtt = ((_host_us(now) - pong.host_time_us) & 0xFFFFFFFF) * 1e-6
        self.ping_rtt_s.append(rtt)
        with self._lock:
            self.driver_clock.on_pong(now - rtt, now, self.estimator.nearby_driver_time_s(pong.driver_time_us))

    def _on_config_ack(self, ack: P.ConfigAck) -> None:
        with self._lock:
            latch = self.supervisor.on_config_ack(ack, str(self.config.driver_config()))
            self.config_ack = ack
            self._cond.notify_all()
        if latch is not None:
            self._log("error", latch.text)

    def _on_status(self, st: P.Status, now: float, answer: bool = True) -> None:
        """A STATUS read at ``now``. Every one updates the reading, the supervisor and the
        referencing; only an ``answer``ed one -- the newest of the bytes read at once -- steps the
        hold, calls the listener and re-sends the held torque: the older ones of a burst (the I/O
        thread was held up, or the drivers' statuses bunched) are superseded by it, and a command
        computed from them would be overwritten on arrival while its compute delayed the one that
        counts (counted in :attr:`superseded`)."""
        with self._lock:
            est = self.estimator.update(st, self._saturated)
            latch = self.supervisor.on_status(now, st, est)
            if latch is not None:
                self._log("error", latch.text)
                if latch.disable:
                    with contextlib.suppress(HardwareError):
                        self.link.send(P.Enable(0))
            sample = est.sample
            self.driver_clock.on_status(now, sample.time_s)
            taken = self.driver_clock.taken_s(sample.time_s, now) if self._stamp_taken else now
            self._reading_age_s += 0.02 * ((now - taken) - self._reading_age_s)
            self.status_count += 1
            count = self.status_count
            self.last_status_time_s = now
            self._rate.add(now)
            sent = self._sent_at.pop(st.ack_seq, None)
            if sent is not None:
                self.rtt_s.append(now - sent)
            job = self._job
            if job is not None:
                step = job.step(now, st, est, self.supervisor.latched)
                self._execute(job, step, now)
                if step.sample is not None:
                    sample = step.sample
            elif self._hold is not None and answer:
                self._step_hold(self._hold, est, now)
            self._sample = sample
            self._unread.append((taken, sample))
            listener = self._listener
            self._cond.notify_all()
            if not answer:
                self.superseded += 1
                return
        if listener is not None:
            listener(sample, taken)  # no lock held: it may send(), hold(), release()
        if self._mode != "torque":
            return
        with self._lock:
            tq = self._torque
            if (tq is not None and self._hold is None and self._job is None and self._sent_for < count
                    and now - tq[1] <= self.torque_hold_s and self.supervisor.can_command(now)):
                self._send_volts(self.torque_to_volts(tq[0]), now)

    def _step_hold(self, hold: Hold, est: Estimate, now: float) -> None:
        if self.supervisor.can_command(now):
            self._send_volts(hold.step(est.sample.time_s, est.sample.position_rad, est.supply_v), now)
        else:
            self._maybe_reenable(now)

    def _execute(self, job: Referencing, step: ReferencingStep, now: float) -> None:
        """Do what the referencing asks (lock held; the I/O thread, or the caller at its start)."""
        if step.homed is not None:
            self.homing_result = step.homed
            self.estimator.set_offset(step.homed.offset_rad)
        for line in step.log:
            self._log("info", line)
        if step.enable:
            self._send_enable(now, clear=True)
        if step.volts is not None:
            self._send_volts(step.volts, now)
        if step.error is not None:
            self._job = None
            with contextlib.suppress(HardwareError):
                self.link.send(P.Enable(0))
            self._cond.notify_all()
        elif step.done:
            self.supervisor.referenced = True
            self._hold = Hold(job.target_rad, self.pi)
            self._job = None
            self._cond.notify_all()


def _host_us(t: float) -> int:
    return int(t * 1e6) & 0xFFFFFFFF


__all__ = ["ENABLE_ATTEMPTS", "ENABLE_RESEND_S", "HOMING_MODES", "HOMING_TRAVEL_MARGIN_RAD", "WATCHDOG_ACTIONS",
           "ReferenceJob", "SerialConfig", "SerialDriverBackend"]
