"""Is the control loop running? The trajectory node's view of it, ROS-free, time as an argument.

A motion sent while the loop does not run would be accepted and never move the robot, so the
trajectory node refuses motions while :meth:`LoopMonitor.problem` names a reason, and reports on
``/delta/motion_status`` when the loop stops and starts again. What it goes by:

* **lockstep**: ``/clock`` (which the node follows anyway). Simulated time advances only when the
  plant receives the command for the current tick, so a clock that has not advanced for
  :data:`STALL_S` of wall time means the loop stopped: a clock still arriving but not advancing
  (the plant re-sends its state every ``resend_period_s`` while it waits) means the plant waits
  for a command (controller node gone, or the plant paused / in a fault); no clock at all means
  the plant node is silent or gone.
* **realtime** (and ``delta hw``): the plant steps on its own clock whether commands come or not,
  so the plant node's ``/diagnostics`` (``delta: plant``, sent every ``diagnostics_period_s`` and
  at once when its condition changes) is what says the loop runs: its lifecycle state, a fault,
  a hold (controller silent, set-points silent, the in-loop controller refusing readings), the
  pause. No report for :meth:`LoopMonitor.stale_after_s` means the plant node is silent or gone.

In lockstep the plant's report only adds its words to the reason.

Not seen from here (documented in docs/ros_interfaces.md): in lockstep a dead IK node does not stop
simulated time (the controller holds its last set-point after ``setpoint_timeout_s`` and answers
on its own), so motions are accepted and the robot holds.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

#: Lockstep: wall time without simulated time advancing that means the loop stopped, s. A
#: running loop advances every few ms (~4 ms per tick on a 2-core machine, VM stalls ~0.1 s);
#: the plant's own ``command_timeout_s`` defaults to the same 1 s.
STALL_S = 1.0
#: Realtime: shortest wall time without a plant report that means the plant is silent, s (it
#: reports every ``diagnostics_period_s``, 1 s by default): see :meth:`LoopMonitor.stale_after_s`.
REPORT_STALE_MIN_S = 3.0
#: The ``/diagnostics`` status name of the plant node.
PLANT_STATUS_NAME = "delta: plant"


@dataclass(frozen=True)
class PlantReport:
    """One ``delta: plant`` status: level (0 OK, 1 WARN, 2 ERROR, 3 STALE), message, key/values,
    and the wall time it arrived, s."""

    level: int
    message: str
    values: Mapping[str, str]
    time_s: float

    def problem(self) -> str | None:
        """Why, by this report, the loop does not move the robot (``None``: it does)."""
        state = self.values.get("lifecycle_state", "active")
        if state != "active":
            return f"the plant node is {state} (not active)"
        if self.values.get("paused") == "True" or self.message == "paused":
            return "the plant is paused (it waits for /delta/plant/start)"
        if self.level >= 2:
            return f"the plant reports: {self.message}"
        if self.level >= 1 and "hold" in self.message:
            return f"the plant reports: {self.message}"
        hold = self.values.get("setpoint_hold", "no")
        if hold not in ("", "no"):
            return f"the plant holds: {hold}"
        return None


#: Advancing ``/clock`` messages the simulated-time rate is measured over (:meth:`LoopMonitor.ticks_per_s`).
CLOCK_RATE_MARKS = 50


class LoopMonitor:
    """Whether the loop runs, from the clock ticks and plant reports the node hears.

    Args:
        lockstep: the time mode (see the module docstring).
        dt_s: the control period, s (to state simulated times).
        stall_s: lockstep: wall time without an advancing clock that means stopped, s.
        stale_min_s: realtime: shortest silence of the plant's reports that means it is gone, s.
    """

    def __init__(self, lockstep: bool, dt_s: float, stall_s: float = STALL_S,
                 stale_min_s: float = REPORT_STALE_MIN_S) -> None:
        for name, v in (("dt_s", dt_s), ("stall_s", stall_s), ("stale_min_s", stale_min_s)):
            if not (math.isfinite(v) and v > 0.0):
                from delta_description.errors import ParameterError

                raise ParameterError(f"LoopMonitor: {name} must be a positive number of seconds, got {v!r}")
        self.lockstep = bool(lockstep)
        self.dt_s = float(dt_s)
        self.stall_s = float(stall_s)
        self.stale_min_s = float(stale_min_s)
        self.k: int | None = None          # newest tick heard
        self.clock_s: float | None = None  # wall time of the newest clock message
        self.advanced_s: float | None = None  # wall time the clock last advanced
        self.report: PlantReport | None = None
        self._intervals: deque[float] = deque(maxlen=5)
        self._marks: deque[tuple[int, float]] = deque(maxlen=CLOCK_RATE_MARKS)  # (tick, wall s) as it advanced

    # ----- inputs ----------------------------------------------------------------------------
    def clock(self, k: int, now_s: float) -> None:
        """A ``/clock`` message for tick ``k`` arrived (lockstep)."""
        if self.k is not None and k > self.k:
            self.advanced_s = now_s
        if self.k is None or k > self.k:
            self.k = k
            self._marks.append((k, now_s))
        self.clock_s = now_s

    def ticks_per_s(self) -> float | None:
        """Ticks per wall second over the last :data:`CLOCK_RATE_MARKS` advancing clock messages
        (~0.5 s with ``/clock`` every 10 ticks at 1 kHz); ``None`` until two have come."""
        marks = self._marks
        if len(marks) < 2 or not (marks[-1][1] > marks[0][1] and marks[-1][0] > marks[0][0]):
            return None
        return (marks[-1][0] - marks[0][0]) / (marks[-1][1] - marks[0][1])

    def plant_report(self, level: int, message: str, values: Mapping[str, str], now_s: float) -> None:
        """A ``delta: plant`` status arrived on ``/diagnostics``."""
        if self.report is not None:
            self._intervals.append(now_s - self.report.time_s)
        self.report = PlantReport(int(level), str(message), dict(values), now_s)

    # ----- verdict ---------------------------------------------------------------------------
    def stale_after_s(self) -> float:
        """Silence of the plant's reports that means it is gone, s: 2.5 of its recent longest
        interval (it follows ``diagnostics_period_s``), at least ``stale_min_s``."""
        return max(self.stale_min_s, 2.5 * max(self._intervals, default=0.0))

    def _fresh_report(self, now_s: float) -> PlantReport | None:
        r = self.report
        return r if r is not None and now_s - r.time_s <= self.stale_after_s() else None

    def problem(self, now_s: float) -> str | None:
        """``None`` while the loop runs, else why it does not (one sentence, for the user)."""
        return self._lockstep_problem(now_s) if self.lockstep else self._realtime_problem(now_s)

    def _lockstep_problem(self, now_s: float) -> str | None:
        report = self._fresh_report(now_s)
        said = report.problem() if report is not None else None
        if self.k is None or self.clock_s is None:
            return "no /clock from the plant node (is it running and active?)" + (f"; {said}" if said else "")
        if self.advanced_s is not None and now_s - self.advanced_s <= self.stall_s:
            return None
        t = self.k * self.dt_s
        if self.advanced_s is None:
            what = f"simulated time has not started (t = {t:.3f} s)"
        else:
            what = f"simulated time has stood still at t = {t:.3f} s for {now_s - self.advanced_s:.1f} s"
        if now_s - self.clock_s > self.stall_s:
            return (f"{what} and no /clock came for {now_s - self.clock_s:.1f} s: the plant node is silent "
                    "or gone")
        if said:
            return f"{what}: {said}"
        return f"{what}: the plant waits for the command of that tick (is the controller node running?)"

    def _realtime_problem(self, now_s: float) -> str | None:
        r = self.report
        if r is None:
            return "no /diagnostics from the plant node (is it running and active?)"
        if now_s - r.time_s > self.stale_after_s():
            return f"no /diagnostics from the plant node for {now_s - r.time_s:.1f} s: it is silent or gone"
        return r.problem()


__all__ = ["PLANT_STATUS_NAME", "REPORT_STALE_MIN_S", "STALL_S", "LoopMonitor", "PlantReport"]
