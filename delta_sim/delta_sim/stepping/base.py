"""What the plant node's steppers share: their outputs, the in-loop controller contract, the hold.

A stepper is the plant node's time logic without ROS: it is fed commands, set-points, readings
and the time (``now_s``: the caller's monotonic clock, s; ``stamp_ns``: the ROS stamp, ns) and
returns an :class:`Outcome` -- the joint states to publish (with the command applied, for
recorders, and whether ``/clock`` goes with it), the log lines, and whether ``/diagnostics``
should go out now. The node converts messages to arrays, calls the stepper, and publishes what it
returns. Nothing here reads a clock, sleeps or starts a thread, so every decision is testable
with scripted inputs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from delta_sim.backend import JointSample

FloatArray = NDArray[np.float64]
Level = Literal["info", "warn", "error"]
#: ``hold(theta_hold, sample) -> command``: what the plant applies to hold ``theta_hold`` (rad).
HoldFunction = Callable[[FloatArray, JointSample], FloatArray]


@dataclass(frozen=True)
class Publication:
    """One joint state to publish.

    Attributes:
        stamp_ns: its ROS stamp, ns (lockstep: simulated time ``k dt``).
        sample: the reading.
        command: the command applied in answer to it (in-loop control: published on the command
            topic for recorders), or ``None``.
        clock: publish ``/clock`` at ``stamp_ns`` with it (lockstep).
    """

    stamp_ns: int
    sample: JointSample
    command: FloatArray | None = None
    clock: bool = False


@dataclass(frozen=True)
class Notice:
    """A log line: level and text (said once, when the condition changes)."""

    level: Level
    text: str


@dataclass
class Outcome:
    """What one call of a stepper asks the node to do."""

    publications: list[Publication] = field(default_factory=list)
    notices: list[Notice] = field(default_factory=list)
    #: something that ``/diagnostics`` reports changed: publish it now
    diagnostics: bool = False

    def say(self, level: Level, text: str, diagnostics: bool = True) -> None:
        self.notices.append(Notice(level, text))
        self.diagnostics = self.diagnostics or diagnostics

    def extend(self, other: Outcome) -> None:
        self.publications.extend(other.publications)
        self.notices.extend(other.notices)
        self.diagnostics = self.diagnostics or other.diagnostics


@dataclass(frozen=True)
class Condition:
    """What ``/diagnostics`` says about a stepper: level (0 OK, 1 WARN, 2 ERROR), one line, and
    ``(key, value)`` pairs."""

    level: int
    message: str
    values: tuple[tuple[str, object], ...] = ()


def loop_values(loop: InLoopController | None, report: LoopReport, stamp_ns: int) -> tuple[tuple[str, object], ...]:
    """The in-loop controller's ``/diagnostics`` values (none without one)."""
    if loop is None:
        return ()
    lead = loop.setpoint_lead_s(stamp_ns)
    return (("setpoint_lead_ms", "none" if lead is None else f"{lead * 1e3:.1f}"),
            ("setpoint_hold", report.hold_reason or "no"), ("controller_resets", loop.resets))


class InLoopController(Protocol):
    """A controller closed inside the plant's loop (``delta_control.loop.ControlLoop``, found
    through the ``delta.control_loops`` entry point: delta_sim does not depend on delta_control)."""

    resets: int

    def step(self, t_ns: int, sample: JointSample, wall_s: float,
             lookahead_s: float = 0.0) -> tuple[FloatArray, str] | None:
        """Command for the reading stamped ``t_ns`` and the hold reason ("" if none); ``None`` if
        no control period ended with it; ``lookahead_s``: the command takes effect that long after
        the reading was taken (the loop acts for that instant where its controller can predict).
        Raises DeltaError if it refuses the reading."""

    def prepare(self) -> None:
        """Compute what the next step needs before its reading arrives (after a command went out:
        it leaves the reading-to-command path; the commands are the same without it)."""

    def prepare_setpoint(self, t_ns: int, offsets_ns: NDArray[np.int64], q: FloatArray, qd: FloatArray,
                         qdd: FloatArray) -> list[tuple[int, object]]:
        """The samples of one set-point message (pure)."""

    def insert_setpoint(self, samples: list[tuple[int, object]], wall_s: float) -> None:
        """Keep prepared samples (cheap)."""

    @property
    def hold_position_rad(self) -> FloatArray:
        """Where the loop holds while set-points are missing, rad."""

    def setpoint_lead_s(self, t_ns: int) -> float | None:
        """How far the newest set-point is ahead of ``t_ns``, s."""


@dataclass
class LoopReport:
    """The in-loop controller's state changes, said once each (shared by the realtime and the
    serial steppers)."""

    hold_reason: str = ""
    refused: bool = False

    def update(self, out: Outcome, stamp_ns: int, reason: str | None, error: str,
               loop: InLoopController) -> None:
        """Say what changed (once): a refusal (``error``), a hold starting or ending (``reason``);
        the loop's hold position is read only when a hold starts (not per sample)."""
        if error:
            if not self.refused:
                out.say("error", f"in-loop controller refused the sample at t = {stamp_ns * 1e-9:.3f} s: {error}")
            self.refused = True
            return
        self.refused = False
        if reason is None or reason == self.hold_reason:
            return
        if reason.startswith("set-points"):
            out.say("warn", f"{reason}: holding {np.round(loop.hold_position_rad, 4).tolist()} rad")
        elif not reason and self.hold_reason:
            out.say("info", "set-points are streaming")
        else:
            out.diagnostics = True
        self.hold_reason = reason


class CommandWatch:
    """The newest external command and whether the controller that sends it is silent.

    Args:
        timeout_s: a command older than this means the controller is silent, s.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self.command: FloatArray | None = None
        self.time_s: float | None = None
        #: the silence was reported (cleared when a command comes back)
        self.silent = False

    def receive(self, command: FloatArray, now_s: float, out: Outcome) -> None:
        if self.silent:
            out.say("info", "controller is back")
            self.silent = False
        self.command, self.time_s = command, now_s

    def fresh(self, now_s: float) -> bool:
        return self.time_s is not None and now_s - self.time_s <= self.timeout_s

    def silent_for(self, now_s: float) -> float:
        return 0.0 if self.time_s is None else now_s - self.time_s


__all__ = ["CommandWatch", "Condition", "FloatArray", "HoldFunction", "InLoopController", "LoopReport", "Notice",
           "Outcome", "Publication", "loop_values"]
