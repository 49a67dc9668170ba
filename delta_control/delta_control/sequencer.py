"""The motion sequencer: goals and named motions in, one set-point per control tick out.

This is the trajectory node's brain, kept ROS-free so it is tested (and used by the runner)
without DDS. Time is the integer control tick ``k`` (``t_k = k dt``).

* A goal or named motion is planned at once against every limit (:func:`plan`): an unreachable,
  non-finite or infeasible request raises a :class:`~delta_description.errors.DeltaError` that
  says which limit, and the queue is left as it was, so the robot keeps doing what it did (or
  holds).
* Accepted motions are **queued**: each starts where the previous one ends (at rest), no earlier
  than the next tick. A goal that arrives while a motion runs is therefore executed after it
  (bounded queue, ``max_queue``); :meth:`stop` drops every queued motion that has not started and
  lets the running one finish (motions here are rest-to-rest, so cutting one short would be a
  velocity jump).
* A **preempting** goal (``submit_goal(..., preempt=True)``) replaces the running motion and the
  queue at the next tick: a jerk-limited online trajectory (:mod:`delta_control.trajectory.online`,
  ruckig) from the set-point's position, velocity and acceleration at that tick, so the stream
  stays continuous in all three. :meth:`halt` is the fastest jerk-limited stop from the state at
  the next tick, then a hold. A preempting goal that fails any check is refused and the running
  motion goes on unchanged.
* Planning and queueing are two steps, so that planning may run on another thread while the
  set-points stream (the trajectory node does; at 1 kHz the circle's check alone takes longer than
  the realtime lead): :meth:`prepare_goal`, :meth:`prepare_motion` and :meth:`prepare_pick` plan a
  request from a given start point into a :class:`PlannedMotion` (pure computation: the queue is
  not touched, refusals are raised there); :meth:`commit` queues it from the tick it is given
  (cheap). :meth:`submit_goal`, :meth:`submit_motion` and :meth:`submit_pick` do both at once.
  :meth:`preempt_goal` and :meth:`halt` are immediate: they start from the set-point's state at
  the next tick, which only the caller's thread knows.
* Between motions the set-point holds the last position (zero velocity and acceleration).
* :meth:`setpoints` returns the sample at tick ``k`` and a preview of the next ``preview``
  ticks for predictive controllers; the preview runs across queued motions.

Goal durations: ``"fastest"`` (:data:`~delta_control.trajectory.time_optimal.FASTEST`): the same
straight line (or named motion, approach included) re-timed time-optimally by TOPP-RA under every
limit, the torque at ``fastest_torque_margin`` of the limit
(:func:`~delta_control.trajectory.time_optimal.time_optimal`), then the usual check; or given; or
chosen as the shortest of a geometric series (x1.5) starting from the
duration at which a quintic move reaches ``speed_fraction`` of the Cartesian speed limit, that
passes every check (joint speed and acceleration, torque through inverse dynamics).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from delta_control.conveyor import ConveyorPicker, Item
from delta_control.trajectory.base import Trajectory, TrajectorySamples
from delta_control.trajectory.cartesian import CircleTrajectory, LinearMove, PickPlaceCycle
from delta_control.trajectory.feasibility import plan
from delta_control.trajectory.online import CartesianState, OnlinePlanner
from delta_control.trajectory.time_optimal import (
    DEFAULT_TORQUE_MARGIN,
    FASTEST,
    TimeOptimalSettings,
    is_fastest,
    time_optimal,
)
from delta_description import Robot
from delta_description.errors import DeltaError, InputError, LimitError, ParameterError
from delta_description.validation import FloatArray, check_finite, check_positive
from delta_kinematics import DeltaKinematics

#: Quintic rest-to-rest move: peak speed = 15/8 distance / duration.
_QUINTIC_PEAK_SPEED = 1.875
MOTIONS: tuple[str, ...] = ("home", "circle", "pick-place")
#: Default longest move, s (:attr:`MotionSettings.max_move_s`).
MAX_MOVE_S = 60.0


@dataclass(frozen=True)
class Segment:
    """A planned motion on the control grid, starting at tick ``start_k``."""

    name: str
    samples: TrajectorySamples
    start_k: int

    @property
    def end_k(self) -> int:
        """Tick of the last sample (the motion holds it afterwards)."""
        return self.start_k + len(self.samples) - 1

    @property
    def final_position(self) -> FloatArray:
        return np.asarray(self.samples.cartesian_position[-1], dtype=np.float64)


@dataclass(frozen=True)
class PlannedMotion:
    """A request planned but not queued yet (:meth:`MotionSequencer.prepare_goal`,
    :meth:`~MotionSequencer.prepare_motion`, :meth:`~MotionSequencer.prepare_pick`; queued by
    :meth:`~MotionSequencer.commit`). Pure data: planning may run on another thread.

    Attributes:
        name: what was asked (for messages).
        start: the tool position it was planned from, m (where the queue ended then).
        parts: its motions in order, ``(name, samples)`` each (none: nothing to do, already there).
        describe: the one-line description, given the queued segments.
        at_k: a conveyor pick: planned to start at this tick (it meets an item that moves); None:
            starts when the queue is done.
    """

    name: str
    start: FloatArray
    parts: tuple[tuple[str, TrajectorySamples], ...]
    describe: Callable[[tuple[Segment, ...]], str]
    at_k: int | None = None


@dataclass(frozen=True)
class MotionSettings:
    """Parameters of the named motions and of automatic goal timing.

    Attributes:
        home_position: tool position of ``home``, m.
        circle_center: centre of the thesis circle ``(0, 0, z0)``, m.
        circle_radius_m, circle_frequency_hz, circle_cycles, circle_ramp_s: the circle.
        pick_position: start (pick) point of the pick-and-place cycle, m.
        pick_cycles: there-and-back cycles.
        speed_fraction: automatic goal timing aims at this fraction of the speed limit.
        min_move_s: shortest automatic move, s.
        max_move_s: longest move, given or automatic, s (planning costs ~0.02 s of CPU per second
            of motion at 1 kHz with the torque check, the circle's 6.4 s ~0.12 s; a duration of
            1e9 s would plan for ever).
        max_queue: most motions waiting at once.
        fastest_torque_margin: fraction of the torque limit a ``"fastest"`` motion may plan with.
    """

    home_position: tuple[float, float, float]
    circle_center: tuple[float, float, float]
    pick_position: tuple[float, float, float]
    circle_radius_m: float = 0.1
    circle_frequency_hz: float = 0.5
    circle_cycles: float = 2.0
    circle_ramp_s: float = 1.0
    pick_cycles: int = 1
    speed_fraction: float = 0.5
    min_move_s: float = 0.3
    max_move_s: float = MAX_MOVE_S
    max_queue: int = 16
    fastest_torque_margin: float = DEFAULT_TORQUE_MARGIN

    def __post_init__(self) -> None:
        for name in ("home_position", "circle_center", "pick_position"):
            v = getattr(self, name)
            if len(v) != 3:
                raise ParameterError(f"{name} must be 3 numbers (m), got {v!r}")
            object.__setattr__(self, name, tuple(check_finite(f"{name}[{i}]", x) for i, x in enumerate(v)))
        for name in ("circle_radius_m", "circle_frequency_hz", "circle_cycles", "circle_ramp_s", "min_move_s",
                     "max_move_s"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        if self.max_move_s < self.min_move_s:
            raise ParameterError(f"max_move_s = {self.max_move_s!r} s is shorter than min_move_s = "
                                 f"{self.min_move_s!r} s")
        if not 0.0 < check_finite("speed_fraction", self.speed_fraction) <= 1.0:
            raise ParameterError(f"speed_fraction must be in (0, 1], got {self.speed_fraction!r}")
        if not 0.0 < check_finite("fastest_torque_margin", self.fastest_torque_margin) <= 1.0:
            raise ParameterError(f"fastest_torque_margin must be in (0, 1], got {self.fastest_torque_margin!r}")
        for name in ("pick_cycles", "max_queue"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {v!r}")


class MotionSequencer:
    """Queue of planned motions, sampled tick by tick (see the module docstring).

    Args:
        robot: limits and, through ``dynamics``, the torque check.
        kinematics: the robot's kinematics.
        dt: control period, s.
        settings: named motions and timing.
        start_position: tool position held before the first motion, m.
        dynamics: a ``delta_sim.DeltaDynamics`` for the torque check (``None``: unchecked).
        planning_dynamics: the one the ``prepare_*`` methods check with (default: ``dynamics``);
            give another when they run on another thread than :meth:`preempt_goal` and
            :meth:`halt` (a ``DeltaDynamics`` is not thread-safe).
    """

    def __init__(self, robot: Robot, kinematics: DeltaKinematics, dt: float, settings: MotionSettings,
                 start_position: Any, dynamics: Any | None = None, planning_dynamics: Any | None = None) -> None:
        if not (isinstance(dt, float) and math.isfinite(dt) and dt > 0.0):
            raise ParameterError(f"dt must be a positive number of seconds, got {dt!r}")
        self.robot, self.kin, self.dt, self.settings, self.dynamics = robot, kinematics, dt, settings, dynamics
        p0 = self._check_point(start_position, "start position")
        self.hold_position: FloatArray = p0
        self.queue: deque[Segment] = deque()
        self.online = OnlinePlanner(robot, kinematics, dt, dynamics)
        self.planning_dynamics = dynamics if planning_dynamics is None else planning_dynamics
        self._fastest_dynamics: Any = None  # TOPP-RA's, created by the first 'fastest' request (planning only)

    # ----- requests --------------------------------------------------------------------------
    def _check_point(self, p: Any, what: str) -> FloatArray:
        arr = np.asarray(p, dtype=np.float64)
        if arr.shape != (3,):
            raise InputError(f"{what} must be 3 numbers (x, y, z) in metres, got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise InputError(f"{what} = {arr.tolist()} m is not finite")
        self.kin.inverse(arr)  # UnreachableError names the point and how far out it is
        return arr

    @property
    def tail_position(self) -> FloatArray:
        """Where the last queued motion ends (or the hold position when idle)."""
        return self.queue[-1].final_position if self.queue else self.hold_position

    def _planned_samples(self, trajectory: Trajectory) -> TrajectorySamples:
        """``trajectory`` sampled on the control grid and checked (the planning thread's dynamics)."""
        samples, _ = plan(trajectory, self.robot, self.kin, self.dt, self.planning_dynamics)
        return samples

    def next_start(self, k_now: int) -> int:
        """The tick a motion queued at tick ``k_now`` starts at: the next tick, or when the queue is done."""
        return max(k_now + 1, self.queue[-1].end_k + 1) if self.queue else k_now + 1

    def commit(self, planned: PlannedMotion, k_now: int) -> str:
        """Queue ``planned`` (from :meth:`prepare_goal`, :meth:`prepare_motion`, :meth:`prepare_pick`):
        its motions one after the other from :meth:`next_start` ``(k_now)`` on (a pick: at the tick
        it was planned for). All or nothing; returns the one-line description.

        Raises:
            InputError: the queue no longer ends where it was planned from (a stop or a preempting
                goal came meanwhile), or a pick's planned start has passed.
            LimitError: the queue is full.
        """
        tail = self.tail_position
        if float(np.max(np.abs(tail - planned.start))) > 1e-12:
            raise InputError(f"'{planned.name}' was planned from {np.round(planned.start, 4).tolist()} m, but the "
                             f"motions now end at {np.round(tail, 4).tolist()} m (replaced meanwhile)")
        for i, (name, _) in enumerate(planned.parts):
            if len(self.queue) + i >= self.settings.max_queue:
                raise LimitError(f"motion queue is full ({self.settings.max_queue} motions waiting); "
                                 f"'{name}' refused")
        start_k = self.next_start(k_now)
        if planned.at_k is not None:
            if planned.at_k < start_k:
                raise InputError(f"'{planned.name}' was planned to start at t = {planned.at_k * self.dt:.3f} s, "
                                 f"but the earliest start is now t = {start_k * self.dt:.3f} s")
            start_k = planned.at_k
        segments = []
        for name, samples in planned.parts:
            seg = Segment(name, samples, start_k)
            segments.append(seg)
            start_k = seg.end_k + 1
        self.queue.extend(segments)
        return planned.describe(tuple(segments))

    def _motion_path(self, name: str) -> tuple[Trajectory, FloatArray]:
        """The named motion's trajectory (circle, pick-place) and its start point."""
        s = self.settings
        if name == "circle":
            circle = CircleTrajectory(s.circle_center, s.circle_radius_m, s.circle_frequency_hz, s.circle_cycles,
                                      s.circle_ramp_s)
            return circle, np.asarray(circle.evaluate(0.0)[0][0], dtype=np.float64)
        if name == "pick-place":
            return PickPlaceCycle(s.pick_position, cycles=s.pick_cycles), np.asarray(s.pick_position, dtype=np.float64)
        raise InputError(f"unknown motion {name!r}; known: {list(MOTIONS)}")

    def _fastest(self, trajectory: Trajectory) -> Trajectory:
        """``trajectory``'s path at its time-optimal timing (the torque at the configured margin)."""
        if self._fastest_dynamics is None:  # its own: the torque check may be off (dynamics None)
            from delta_sim.dynamics import DeltaDynamics

            self._fastest_dynamics = DeltaDynamics(self.robot)
        return time_optimal(trajectory, self.robot, self.kin, self._fastest_dynamics,
                            TimeOptimalSettings(torque_margin=self.settings.fastest_torque_margin))

    def _timed_line(self, name: str, start: FloatArray, goal: FloatArray, duration_s: float | None
                    ) -> LinearMove | None:
        distance = float(np.linalg.norm(goal - start))
        if distance < 1e-9:
            return None
        longest = self.settings.max_move_s
        if duration_s is not None:
            if not (math.isfinite(duration_s) and duration_s > 0.0):
                raise InputError(f"duration of '{name}' must be a positive number of seconds, got {duration_s!r}")
            if duration_s > longest:
                raise InputError(f"duration of '{name}' = {duration_s:g} s is longer than the longest move, "
                                 f"{longest:g} s")
            return LinearMove(start, goal, duration_s)
        v = self.settings.speed_fraction * self.robot.limits.cartesian_speed_max_m_s
        return LinearMove(start, goal, min(longest, max(self.settings.min_move_s, _QUINTIC_PEAK_SPEED * distance / v)))

    def _plan_line(self, name: str, start: FloatArray, goal: FloatArray, duration_s: float | str | None
                   ) -> TrajectorySamples | None:
        """The straight move from ``start`` to ``goal``, planned (None: already there)."""
        if isinstance(duration_s, str):
            if not is_fastest(duration_s):
                raise InputError(f"duration of '{name}' must be a number of seconds or 'fastest', got {duration_s!r}")
            if float(np.linalg.norm(goal - start)) < 1e-9:
                return None
            return self._planned_samples(self._fastest(LinearMove(start, goal, 1.0)))
        line = self._timed_line(name, start, goal, duration_s)
        if line is None:
            return None
        if duration_s is not None:
            return self._planned_samples(line)
        t = line.duration
        for _ in range(8):  # lengthen until speed, acceleration and torque limits hold
            try:
                return self._planned_samples(LinearMove(start, goal, t))
            except LimitError as exc:
                if "joint limit" in str(exc) or t >= self.settings.max_move_s:
                    raise
                t = min(t * 1.5, self.settings.max_move_s)
        return self._planned_samples(LinearMove(start, goal, t))  # raises the binding limit

    def _start(self, start: Any) -> FloatArray:
        return self.tail_position if start is None else self._check_point(start, "start position")

    def prepare_goal(self, goal: Any, duration_s: float | str | None = None, start: Any = None) -> PlannedMotion:
        """Plan a straight move to ``goal`` (m, base frame) from ``start`` (default: where the queue
        ends); :meth:`commit` queues it. ``duration_s``: seconds, ``None`` (timed automatically) or
        ``"fastest"`` (time-optimal). Raises as :meth:`submit_goal`."""
        g = self._check_point(goal, "goal")
        p0 = self._start(start)
        samples = self._plan_line("target", p0, g, duration_s)
        dt = self.dt

        def describe(segs: tuple[Segment, ...]) -> str:
            if not segs:
                return f"already at {np.round(g, 4).tolist()} m"
            seg = segs[0]
            return (f"target {np.round(g, 4).tolist()} m in {(len(seg.samples) - 1) * dt:.3f} s, "
                    f"starting at t = {seg.start_k * dt:.3f} s")

        return PlannedMotion("target", p0, () if samples is None else (("target", samples),), describe)

    def prepare_motion(self, name: str, fastest: bool = False, start: Any = None) -> PlannedMotion:
        """Plan a named motion (``home``, ``circle``, ``pick-place``), approach move included, from
        ``start`` (default: where the queue ends); ``fastest``: the motion and its approach at their
        time-optimal timing. :meth:`commit` queues it (all or nothing)."""
        s, dt = self.settings, self.dt
        p0 = self._start(start)
        timing = FASTEST if fastest else None
        if name == "home":
            samples = self._plan_line("home", p0, self._check_point(s.home_position, "home position"), timing)

            def describe_home(segs: tuple[Segment, ...]) -> str:
                return "home: already there" if not segs else f"home in {(len(segs[0].samples) - 1) * dt:.3f} s"

            return PlannedMotion("home", p0, () if samples is None else (("home", samples),), describe_home)
        trajectory, first = self._motion_path(name)
        approach = self._plan_line(f"{name} approach", p0, self._check_point(first, f"{name} start"), timing)
        motion = self._planned_samples(self._fastest(trajectory) if fastest else trajectory)
        parts = ((f"{name} approach", approach),) if approach is not None else ()

        def describe(segs: tuple[Segment, ...]) -> str:
            seg = segs[-1]
            lead = "" if len(segs) == 1 else f"approach {(len(segs[0].samples) - 1) * dt:.3f} s, then "
            return f"{name}: {lead}{(len(seg.samples) - 1) * dt:.3f} s from t = {seg.start_k * dt:.3f} s"

        return PlannedMotion(name, p0, (*parts, (name, motion)), describe)

    def prepare_pick(self, picker: ConveyorPicker, item: Item, start_k: int, start: Any = None) -> PlannedMotion:
        """Plan the pick of a conveyor item (:meth:`ConveyorPicker.plan_pick`) starting at rest at
        ``start`` (default: where the queue ends) at tick ``start_k`` (the item moves: the pick is
        for that start only; :meth:`commit` queues it there). The item's time ``t_s`` is on the
        control grid's time line (s). Raises as :meth:`submit_pick`."""
        p0 = self._start(start)
        pick = picker.plan_pick(item, start_k * self.dt, start=p0)
        d0, d1 = pick.dwell_s
        text = (f"pick item {item.index}: from t = {pick.t_start_s:.3f} s, meet at t = {pick.t_meet_s:.4f} s, "
                f"dwell [{d0:.4f}, {d1:.4f}] s, placed by t = {pick.t_end_s:.3f} s")
        return PlannedMotion(f"pick item {item.index}", p0, ((f"pick item {item.index}", pick.samples),),
                             lambda segs: text, at_k=start_k)

    def submit_goal(self, goal: Any, k_now: int, duration_s: float | str | None = None, preempt: bool = False) -> str:
        """Queue a straight move to ``goal`` (m, base frame). Returns a one-line description.

        ``duration_s``: seconds, ``None`` (timed automatically) or ``"fastest"`` (time-optimal).

        With ``preempt`` the goal replaces the running motion and the queue from tick ``k_now + 1``
        (:meth:`preempt_goal`).

        Raises:
            InputError: non-finite goal, duration neither 'fastest' nor in (0, ``max_move_s``]. UnreachableError:
            outside the workspace
            (the goal, or the straight line to it). LimitError / SingularityError: no duration
            satisfies the limits (or the given one does not), or the queue is full.
        """
        g = self._check_point(goal, "goal")
        if preempt:
            if isinstance(duration_s, str):
                raise InputError("a preempting goal is always as fast as the limits allow (jerk-limited): give it no "
                                 f"duration, not {duration_s!r}")
            return self.preempt_goal(g, k_now, duration_s)
        return self.commit(self.prepare_goal(g, duration_s), k_now)

    def submit_motion(self, name: str, k_now: int, fastest: bool = False) -> str:
        """Queue a named motion (``home``, ``circle``, ``pick-place``), approach move included;
        ``fastest``: the motion and its approach at their time-optimal timing."""
        return self.commit(self.prepare_motion(name, fastest), k_now)

    def submit_pick(self, picker: ConveyorPicker, item: Item, k_now: int) -> str:
        """Queue the pick of a conveyor item (:meth:`ConveyorPicker.plan_pick`): it starts when the
        queue is done (at rest), no earlier than tick ``k_now + 1``; the item's time ``t_s`` is on
        the control grid's time line (s). Returns a one-line description with the meeting time
        and the dwell window (absolute, s).

        Raises:
            SkippedItem: the item cannot be picked in time, or is outside the reachable zone.
            LimitError / UnreachableError / SingularityError: the pick fails a check, or the queue is full.
        """
        return self.commit(self.prepare_pick(picker, item, self.next_start(k_now)), k_now)

    # ----- replacing the running motion --------------------------------------------------------
    def state_at(self, k: int) -> CartesianState:
        """The set-point's tool position, velocity and acceleration at tick ``k``."""
        p, v, a = self.setpoints(k, 0)
        return CartesianState(p[0], v[0], a[0])

    def _replace_from(self, k_switch: int, seg: Segment | None) -> int:
        """From tick ``k_switch`` on, play ``seg`` (or hold) instead of what was planned: the
        running motion keeps its samples before ``k_switch``, later motions are dropped.
        Returns how many motions were dropped or cut."""
        self._advance(k_switch)
        kept: deque[Segment] = deque()
        changed = 0
        for old in self.queue:
            if old.start_k >= k_switch:
                changed += 1
            elif old.end_k >= k_switch:  # running at the switch: keep what comes before it
                n = k_switch - old.start_k
                s = old.samples
                cut = TrajectorySamples(*(getattr(s, f)[:n] for f in (
                    "t", "joint_position", "joint_velocity", "joint_acceleration", "cartesian_position",
                    "cartesian_velocity", "cartesian_acceleration")))
                kept.append(Segment(old.name, cut, old.start_k))
                changed += 1
            else:
                kept.append(old)
        if seg is not None:
            kept.append(seg)
        self.queue = kept
        return changed

    def preempt_goal(self, goal: Any, k_now: int, duration_s: float | None = None) -> str:
        """Replace the running motion and the queue with the fastest jerk-limited trajectory (at
        least ``duration_s`` long, if given) from the set-point's state at tick ``k_now + 1`` to
        rest at ``goal``. On any refusal nothing changes.

        Raises:
            InputError: a bad goal or duration. UnreachableError / LimitError / SingularityError:
                the trajectory fails a check (which limit, where, by how much).
        """
        g = self._check_point(goal, "goal")
        if duration_s is not None and not (math.isfinite(duration_s) and 0.0 < duration_s <= self.settings.max_move_s):
            raise InputError(f"duration of a preempting target must be in (0, {self.settings.max_move_s:g}] s, "
                             f"got {duration_s!r}")
        k_switch = k_now + 1
        start = self.state_at(k_switch)
        if float(np.linalg.norm(g - start.position)) < 1e-9 and start.speed == 0.0 \
                and not np.any(start.acceleration):
            self._replace_from(k_switch, None)
            return f"already at {np.round(g, 4).tolist()} m (queue cleared)"
        try:
            online = self.online.plan(start, g, minimum_duration_s=duration_s)
        except DeltaError as exc:
            raise type(exc)(f"preempting target {np.round(g, 4).tolist()} m from the state at t = "
                            f"{k_switch * self.dt:.3f} s (p = {np.round(start.position, 4).tolist()} m, v = "
                            f"{np.round(start.velocity, 3).tolist()} m/s): {exc}") from exc
        changed = self._replace_from(k_switch, Segment("target (now)", online.samples, k_switch))
        return (f"target {np.round(g, 4).tolist()} m now: from t = {k_switch * self.dt:.3f} s at "
                f"{start.speed:.3f} m/s, {online.trajectory.duration:.3f} s jerk-limited, "
                f"{changed} motion(s) replaced")

    def halt(self, k_now: int) -> str:
        """The fastest jerk-limited stop from the set-point's state at tick ``k_now + 1``, then
        hold there; every queued motion is dropped. Returns a one-line description.

        Raises:
            UnreachableError / LimitError / SingularityError: the stop itself fails a check (the
                motion then goes on unchanged).
        """
        k_switch = k_now + 1
        start = self.state_at(k_switch)
        if start.speed == 0.0 and not np.any(start.acceleration):
            dropped = self._replace_from(k_switch, None)
            return f"stop: at rest at {np.round(start.position, 4).tolist()} m, {dropped} motion(s) dropped"
        online = self.online.plan(start, stop=True)
        dropped = self._replace_from(k_switch, Segment("stop", online.samples, k_switch))
        return (f"stop: from {start.speed:.3f} m/s at t = {k_switch * self.dt:.3f} s in "
                f"{online.trajectory.duration:.3f} s, holding at "
                f"{np.round(online.trajectory.end.position, 4).tolist()} m, {dropped} motion(s) dropped or cut")

    def stop(self, k_now: int) -> int:
        """Drop the motions that have not started by tick ``k_now``; returns how many."""
        dropped = 0
        while self.queue and self.queue[-1].start_k > k_now:
            self.queue.pop()
            dropped += 1
        return dropped

    # ----- sampling --------------------------------------------------------------------------
    def _advance(self, k: int) -> None:
        while self.queue and self.queue[0].end_k < k:
            self.hold_position = self.queue.popleft().final_position

    def active(self, k: int) -> Segment | None:
        """The motion running at tick ``k`` (None when holding)."""
        self._advance(k)
        if self.queue and self.queue[0].start_k <= k:
            return self.queue[0]
        return None

    def idle(self, k: int) -> bool:
        """Nothing running or queued at tick ``k``."""
        self._advance(k)
        return not self.queue

    def setpoints(self, k: int, preview: int = 0) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Tool position, velocity, acceleration at ticks ``k .. k + preview``, each (preview + 1, 3)."""
        self._advance(k)
        n = preview + 1
        p = np.tile(self.hold_position, (n, 1))
        v = np.zeros((n, 3))
        a = np.zeros((n, 3))
        ticks = np.arange(k, k + n)
        # Segments are in time order: each one fills its own ticks and holds its end position
        # on every later tick, until a later segment overwrites its own span.
        for seg in self.queue:
            inside = (ticks >= seg.start_k) & (ticks <= seg.end_k)
            after = ticks > seg.end_k
            idx = ticks[inside] - seg.start_k
            smp = seg.samples
            p[inside] = smp.cartesian_position[idx]
            v[inside] = smp.cartesian_velocity[idx]
            a[inside] = smp.cartesian_acceleration[idx]
            p[after] = seg.final_position
            v[after] = 0.0
            a[after] = 0.0
        return p, v, a


__all__ = ["MAX_MOVE_S", "MOTIONS", "MotionSequencer", "MotionSettings", "PlannedMotion", "Segment"]
