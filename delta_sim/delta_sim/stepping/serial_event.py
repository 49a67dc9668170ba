"""Serial drivers: event-driven stepping on the drivers' STATUS stream.

The drivers set the pace: every STATUS becomes a reading (:class:`~delta_sim.StreamingBackend`).

* With an in-loop controller, :meth:`SerialEventStepper.on_sample` runs on the bridge's I/O
  thread right after each reading: it steps the controller and sends the command at once (no
  executor hop between reading and command), and queues the reading for the executor, which
  publishes it (with the command) in :meth:`SerialEventStepper.collect`.
* Without, :meth:`collect` publishes every reading that arrived (stamped when it arrived), and
  each command from the controller node goes to the drivers the moment it comes
  (:meth:`on_command`), unless it answers a reading older than ``command_max_age_s``.

When commands stop (the controller node silent for ``command_timeout_s``, or the in-loop
controller refusing a reading) the bridge holds the joints itself (its positioning law at every
STATUS, on its I/O thread), and the first command that comes again releases it. With an in-loop
controller only the I/O thread holds and releases; without, only the executor does. Link and driver
faults are the bridge's to handle (it stops commanding); :meth:`watch` reports each change of its
health once.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from delta_description.errors import DeltaError
from delta_sim.backend import JointSample, StreamingBackend
from delta_sim.stepping.base import (
    CommandWatch,
    Condition,
    FloatArray,
    InLoopController,
    LoopReport,
    Outcome,
    Publication,
    loop_values,
)

#: Readings queued between the I/O thread and the executor (a stalled executor loses the oldest).
QUEUE_LENGTH = 1000
#: Weight of each new compute time in the running mean the look-ahead uses.
COMPUTE_SMOOTHING = 0.05


class SerialEventStepper:
    """Stepping driven by the drivers' readings (see the module docstring).

    Args:
        bridge: the serial drivers (connected, referenced).
        command_timeout_s: external commands older than this make the bridge hold, s.
        command_max_age_s: an external command answering a reading older than this is dropped, s.
        loop: the in-loop controller, or ``None``.
        lock: guards the loop (the node inserts set-points under it); default: a new one.
        delay_compensation: the loop acts for the instant its command reaches the drivers
            (:meth:`on_sample`).
        clock: the monotonic clock the loop's compute time is measured with, s.
        max_age_s: the longest reading age the look-ahead counts, s (the plant node: one status
            period).
    """

    def __init__(self, bridge: StreamingBackend, command_timeout_s: float, command_max_age_s: float,
                 loop: InLoopController | None = None, lock: threading.Lock | None = None,
                 delay_compensation: bool = False, clock: Callable[[], float] = time.monotonic,
                 max_age_s: float = math.inf) -> None:
        self.bridge = bridge
        self.max_age_s = float(max_age_s)
        self._clock = clock
        self.loop = loop
        self.delay_compensation = bool(delay_compensation)
        #: running mean of the loop's compute time per reading, s
        self.compute_s = 0.0
        #: the newest look-ahead the loop was stepped with, s
        self.lookahead_s = 0.0
        self.command_max_age_s = float(command_max_age_s)
        self.watch_commands = CommandWatch(command_timeout_s)
        self.report = LoopReport()
        self.lock = lock or threading.Lock()  # the loop and the queue: I/O thread vs executor
        self._queue: deque[tuple[int, JointSample, FloatArray | None, str | None, str]] = deque(maxlen=QUEUE_LENGTH)
        self._loop_command: FloatArray | None = None
        self.sample: JointSample = bridge.read()
        self.stamp_ns = 0
        self.k = 0
        self.stale_commands = 0
        #: the bridge holds because commands stopped (released by the next command)
        self.holding = False
        self._health_key: tuple[int, str] = (0, "running")

    # ----- I/O thread (in-loop controller) ----------------------------------------------------------
    def on_sample(self, sample: JointSample, taken_s: float, now_s: float, stamp_now_ns: int) -> None:
        """A new reading, taken at ``taken_s`` (monotonic clock, s; ``now_s`` is now on it,
        ``stamp_now_ns`` now on the ROS clock), on the bridge's I/O thread: answer it at once
        (in-loop controller). The reading is stamped when it was taken.

        With ``delay_compensation`` the loop acts for the instant its command will reach the
        drivers: the reading's age now (at most ``max_age_s``), plus the loop's compute time (a
        running mean), plus the bridge's :meth:`~delta_sim.StreamingBackend.downlink_s`. A reading
        handled later than ``max_age_s`` was held up (a stall: the ones after it follow at once and
        supersede its command); predicting it that far ahead only misleads the controller's
        observer (in scripted time, a 60 ms stall every 0.37 s at 250 Hz: RMS 0.77 mm uncapped,
        0.62 mm capped at one period, 0.64 mm without compensation; ``delta bench hw-delay``).

        Hold and release are decided here too (never on the executor while a loop runs), so the
        two threads never race over the bridge's hold. The bridge calls this without holding any
        lock of its own.
        """
        if self.loop is None:
            return
        error = ""
        stamp_ns = stamp_now_ns - round((now_s - taken_s) * 1e9)
        with self.lock:
            start = self._clock()
            age = min(start - taken_s, self.max_age_s)
            ahead = age + self.compute_s + self.bridge.downlink_s() if self.delay_compensation else 0.0
            try:
                res = self.loop.step(stamp_ns, sample, now_s, ahead)
            except DeltaError as exc:
                res, error = None, str(exc)
                self._loop_command = None
            took = self._clock() - start
            self.compute_s += COMPUTE_SMOOTHING * (took - self.compute_s)
            self.lookahead_s = ahead
            reason: str | None = None
            if res is not None:
                self._loop_command, reason = res
            cmd = self._loop_command if not error else None
            if cmd is not None:
                if self.holding:
                    self.bridge.release()
                    self.holding = False
                try:
                    self.bridge.send(cmd)
                except DeltaError as exc:
                    error, cmd, self._loop_command = f"command not sent: {exc}", None, None
            if cmd is None and not self.holding:
                self.holding = True  # refused (or not sent): the bridge holds where the joints are
                self.bridge.hold(np.array(sample.position_rad))
            self._queue.append((stamp_ns, sample, cmd, reason, error))
            if cmd is not None:  # the command is out: what the next reading's step can do before it comes
                self.loop.prepare()

    # ----- executor -------------------------------------------------------------------------------
    def collect(self, now_s: float, stamp_now_ns: int) -> Outcome:
        """Publish what arrived since the last call; hold if the controller node went silent."""
        out = Outcome()
        if self.loop is not None:
            with self.lock:
                records = list(self._queue)
                self._queue.clear()
            for stamp, s, cmd, reason, error in records:
                self.sample, self.stamp_ns = s, stamp
                self.k += 1
                out.publications.append(Publication(stamp, s, cmd if reason is not None else None))
                self.report.update(out, stamp, reason, error, self.loop)
            return out
        for taken_s, s in self.bridge.drain():  # every reading: a fixed-rate controller sees them evenly spaced
            self.sample = s
            self.k += 1
            self.stamp_ns = stamp_now_ns - round((now_s - taken_s) * 1e9)  # stamped when it was taken
            out.publications.append(Publication(self.stamp_ns, s))
        if out.publications and not self.watch_commands.fresh(now_s):
            self._hold_silent(now_s, out)
        return out

    def on_command(self, t_ns: int, command: FloatArray, now_s: float, stamp_now_ns: int) -> Outcome:
        """A command from the controller node: to the drivers at once, unless it is too old."""
        out = Outcome()
        if (stamp_now_ns - t_ns) * 1e-9 > self.command_max_age_s:
            self.stale_commands += 1  # it answers a reading too old to act on (the controller lags)
            return out
        self.watch_commands.receive(command, now_s, out)
        if self.holding:
            self.bridge.release()
            self.holding = False
        self.bridge.send(command)
        return out

    def watch(self, now_s: float) -> Outcome:
        """Called periodically: report bridge health changes once; hold if the controller node went
        silent while no readings come to notice it."""
        out = Outcome()
        h = self.bridge.health()
        key = (h.level, re.sub(r"[0-9.]+", "#", h.message))  # numbers change; the condition is what counts
        if key != self._health_key:
            self._health_key = key
            out.say("error" if h.level >= 2 else "warn" if h.level == 1 else "info", f"hardware: {h.message}")
        if self.loop is None and self.watch_commands.time_s is not None and not self.watch_commands.fresh(now_s):
            self._hold_silent(now_s, out)
        return out

    def _hold_silent(self, now_s: float, out: Outcome) -> None:
        """Executor side, controller node only: commands stopped, the bridge holds (once)."""
        if self.holding:
            return
        self.holding = True
        self.bridge.hold(np.array(self.sample.position_rad))
        if self.watch_commands.time_s is not None:
            self.watch_commands.silent = True
            out.say("warn", f"no command for {self.watch_commands.silent_for(now_s):.2f} s: controller silent, "
                            f"the drivers hold at {np.round(self.sample.position_rad, 4).tolist()} rad")

    def condition(self) -> Condition:
        """For ``/diagnostics`` (the bridge's own health is reported next to it)."""
        values: tuple[tuple[str, object], ...] = (
            ("step", self.k), ("time_s", f"{self.stamp_ns * 1e-9:.6f}"), ("holding", self.holding),
            ("saturated", self.sample.saturated), ("stale_commands", self.stale_commands),
            ("lookahead_ms", f"{self.lookahead_s * 1e3:.3f}"), ("loop_compute_ms", f"{self.compute_s * 1e3:.3f}"),
            *loop_values(self.loop, self.report, self.stamp_ns))
        if self.watch_commands.silent:
            return Condition(1, "controller silent: the drivers hold", values)
        if self.report.refused:
            return Condition(1, "the in-loop controller refused the readings: the drivers hold", values)
        if self.report.hold_reason.startswith("set-points"):
            return Condition(1, f"{self.report.hold_reason}: holding", values)
        return Condition(0, "running", values)


__all__ = ["COMPUTE_SMOOTHING", "QUEUE_LENGTH", "SerialEventStepper"]
