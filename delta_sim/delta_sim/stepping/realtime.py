"""Realtime (simulated plant): a wall-clock tick steps the plant by the time that really passed.

Each :meth:`RealtimeStepper.tick` integrates the plant over the elapsed wall time (capped at
0.2 s: a stalled VM can delay a tick by ~0.1 s) with the newest command, as hardware would, and
publishes the new reading. With a ``period_s`` (the plant node gives its control period) it does so
in whole periods: ``n = round(owed / period)`` steps of exactly one period (at least one while the
plant is not half a period ahead), the rest owed to the next tick: simulated time stays between
half a period behind and one and a half ahead of the wall clock, and every tick gives a reading. Without, one step of
the elapsed time: a tick 1.3 ms after the last at 1 kHz then costs the plant two 0.65 ms internal
steps (its internal step is at most 1 ms), which made the next tick later still; in whole periods
it costs one or two 1 ms steps, 1.3 on average (measured: 1 kHz asked, 690 Hz achieved before). The
command is

* with an in-loop controller: the one it computed for the previous reading (it answers each
  reading the moment it exists, so the command is ready at the next tick);
* else the newest command from the controller node, while it is younger than
  ``command_timeout_s``;
* else the hold law about the position where commands stopped (said once).

The stepper also times its own ticks (:class:`TickTimes`, on ``/diagnostics``): the achieved rate
and the period's p50 / p99 / max since the last report, and the ticks and late ticks (period over
``LATE_PERIODS`` control periods) since the start, so the loop's timing is known from the plant
itself, not from a subscriber that may lose messages when the machine is busy.
"""

from __future__ import annotations

import numpy as np

from delta_description.errors import DeltaError
from delta_sim.backend import JointBackend, JointSample
from delta_sim.stepping.base import (
    CommandWatch,
    Condition,
    FloatArray,
    HoldFunction,
    InLoopController,
    LoopReport,
    Outcome,
    Publication,
    loop_values,
)

#: Longest interval integrated in one tick, s.
MAX_TICK_S = 0.2
#: A tick whose period (wall time since the previous one) exceeds this many control periods is late.
LATE_PERIODS = 2.0


class TickTimes:
    """Wall-clock periods between ticks: the loop's achieved rate and jitter.

    Args:
        period_s: the control period (late: a period over ``LATE_PERIODS`` of it), s.
        capacity: periods kept for one report (the older ones of a longer report are dropped).
    """

    def __init__(self, period_s: float, capacity: int = 20000) -> None:
        if not (0.0 < period_s <= MAX_TICK_S):
            raise DeltaError(f"period_s must be in (0, {MAX_TICK_S}] s, got {period_s!r}")
        if capacity < 1:
            raise DeltaError(f"capacity must be at least 1 period, got {capacity!r}")
        self.late_s = LATE_PERIODS * period_s
        self._periods = np.zeros(int(capacity))
        self._count = 0  # periods since the last report
        self._since_s = 0.0  # their sum, s
        self.ticks = 0  # periods since the start
        self.late = 0

    def add(self, dt_s: float) -> None:
        """One tick, ``dt_s`` after the previous."""
        self._periods[self._count % self._periods.size] = dt_s
        self._count += 1
        self._since_s += dt_s
        self.ticks += 1
        if dt_s > self.late_s:
            self.late += 1

    def report(self) -> tuple[tuple[str, object], ...]:
        """Rate and period percentiles since the last report (then a new one starts), ticks and
        late ticks since the start, as ``/diagnostics`` values."""
        n = min(self._count, self._periods.size)
        values: tuple[tuple[str, object], ...] = (("ticks", self.ticks), ("late_ticks", self.late))
        if n:
            p50, p99, mx = np.percentile(self._periods[:n], (50.0, 99.0, 100.0)) * 1e3
            values = (("tick_rate_hz", f"{self._count / self._since_s:.1f}" if self._since_s > 0 else "nan"),
                      ("tick_period_p50_ms", f"{p50:.3f}"), ("tick_period_p99_ms", f"{p99:.3f}"),
                      ("tick_period_max_ms", f"{mx:.3f}"), *values)
        self._count, self._since_s = 0, 0.0
        return values


class RealtimeStepper:
    """The simulated plant against the wall clock (see the module docstring).

    Args:
        plant: the simulated plant (already reset).
        hold: the hold law (``hold(theta_hold, sample) -> command``).
        command_timeout_s: a command older than this makes the plant hold, s.
        loop: the in-loop controller, or ``None`` (commands come from the controller node).
        paused: start paused (publish the state, do not step, until :meth:`start`).
        period_s: integrate in whole periods of this length, s (see the module docstring); None =
            one step of the elapsed time per tick.
    """

    def __init__(self, plant: JointBackend, hold: HoldFunction, command_timeout_s: float,
                 loop: InLoopController | None = None, paused: bool = False, period_s: float | None = None) -> None:
        if period_s is not None and not 0.0 < period_s <= MAX_TICK_S:
            raise DeltaError(f"period_s must be in (0, {MAX_TICK_S}] s, got {period_s!r}")
        self.period_s = period_s
        self.times = TickTimes(period_s) if period_s is not None else None
        self._owed_s = 0.0
        self.plant = plant
        self.hold = hold
        self.loop = loop
        self.paused = bool(paused)
        self.watch = CommandWatch(command_timeout_s)
        self.report = LoopReport()
        self.sample: JointSample = plant.read()
        self.stamp_ns = 0
        self.k = 0
        self.fault: str | None = None
        self.holding = False
        self.theta_hold: FloatArray = np.array(self.sample.position_rad)
        self.loop_command: FloatArray | None = None
        self._last_tick_s: float | None = None

    def start(self) -> Outcome:
        """Leave the pause: the next tick steps."""
        self.paused = False
        return Outcome()

    def on_command(self, command: FloatArray, now_s: float) -> Outcome:
        """A command from the controller node (applied from the next tick on)."""
        out = Outcome()
        if self.fault is not None or self.paused:
            return out
        self.watch.receive(command, now_s, out)
        self.holding = False
        return out

    def tick(self, now_s: float, stamp_ns: int) -> Outcome:
        """Integrate from the last tick to ``now_s`` and publish the reading stamped ``stamp_ns``."""
        out = Outcome()
        if self._last_tick_s is None:
            self._last_tick_s = now_s
            return out
        dt = now_s - self._last_tick_s
        self._last_tick_s = now_s
        if self.times is not None and dt > 0.0:
            self.times.add(dt)
        if self.paused:
            self.stamp_ns = stamp_ns
            out.publications.append(Publication(stamp_ns, self.sample))
            return out
        if self.fault is not None or dt <= 0.0:
            return out
        if self.period_s is not None:  # whole periods, the rest owed to the next tick
            self._owed_s = min(self._owed_s + dt, MAX_TICK_S)
            n = round(self._owed_s / self.period_s)
            if n < 1:  # an early tick: still one period (a reading per tick), unless the plant is
                if self._owed_s <= -0.5 * self.period_s:  # already half a period ahead of the clock
                    return out
                n = 1
            self._owed_s -= n * self.period_s
            dt = n * self.period_s
        if self.loop is not None:
            if self.loop_command is None:  # none yet (start, or the controller refused): try now
                self._loop_step(self.stamp_ns, self.sample, now_s, out)
            command = self.loop_command
        else:
            command = self.watch.command if self.watch.fresh(now_s) else None
        if command is None:
            self._enter_hold(now_s, out)
            command = self.hold(self.theta_hold, self.sample)
        try:
            self.sample = self.plant.step(command, min(dt, MAX_TICK_S))
        except DeltaError as exc:
            self.fault = str(exc)
            out.say("error", f"plant fault, holding still: {exc}")
            return out
        self.k += 1
        self.stamp_ns = stamp_ns
        cmd = self._loop_step(stamp_ns, self.sample, now_s, out) if self.loop is not None else None
        out.publications.append(Publication(stamp_ns, self.sample, cmd))
        return out

    def _loop_step(self, stamp_ns: int, sample: JointSample, now_s: float, out: Outcome) -> FloatArray | None:
        """Answer ``sample`` with the in-loop controller; the command applied from the next tick."""
        if self.loop is None:
            return None
        try:
            res = self.loop.step(stamp_ns, sample, now_s)
        except DeltaError as exc:
            self.loop_command = None
            self.report.update(out, stamp_ns, None, str(exc), self.loop)
            return None
        if res is None:
            return self.loop_command
        self.loop_command, reason = res
        self.holding = False
        self.report.update(out, stamp_ns, reason, "", self.loop)
        return self.loop_command

    def _enter_hold(self, now_s: float, out: Outcome) -> None:
        """Commands stopped: hold where the joints are now (once), and say so if they had come."""
        if self.holding:
            return
        self.holding = True
        self.theta_hold = np.array(self.sample.position_rad)
        if self.watch.time_s is not None and self.loop is None:
            self.watch.silent = True
            out.say("warn", f"no command for {self.watch.silent_for(now_s):.2f} s: controller silent, holding at "
                            f"{np.round(self.theta_hold, 4).tolist()} rad")

    def condition(self) -> Condition:
        """For ``/diagnostics`` (the tick timing since the previous call, :meth:`TickTimes.report`)."""
        values: tuple[tuple[str, object], ...] = (
            ("step", self.k), ("time_s", f"{self.stamp_ns * 1e-9:.6f}"), ("holding", self.holding),
            ("saturated", self.sample.saturated), *loop_values(self.loop, self.report, self.stamp_ns),
            *(self.times.report() if self.times is not None else ()))
        if self.fault is not None:
            return Condition(2, f"fault: {self.fault}", values)
        if self.watch.silent:
            return Condition(1, "controller silent: holding", values)
        if self.report.hold_reason.startswith("set-points"):
            return Condition(1, f"{self.report.hold_reason}: holding", values)
        if self.sample.hit_limit:
            return Condition(1, "joint in a hard stop", values)
        return Condition(0, "paused" if self.paused else "running", values)


__all__ = ["LATE_PERIODS", "MAX_TICK_S", "RealtimeStepper", "TickTimes"]
