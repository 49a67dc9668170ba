"""Picking items from a moving conveyor belt: the belt, its items, and the pick plan (no ROS).

A straight belt moves items at a constant velocity ``v`` (``speed_m_s`` along ``direction``, at
the height of ``origin``). An item is known by its position at one time (``PointStamped`` in the
suite: what a vision system reports), so it is at ``p(t) = p_0 + v (t - t_0)`` afterwards.

A pick (:meth:`ConveyorPicker.plan_pick`), from the robot at rest at time ``t_start``:

1. wait (hold) if the item is still upstream of the reachable stretch of its path;
2. **intercept**: the time-optimal jerk-limited trajectory (ruckig, :mod:`.trajectory.online`)
   to ``hover_m`` above where the item will be at the meeting time ``t_m``, arriving with the
   item's velocity and zero acceleration. ``t_m`` is the earliest time the robot can be there:
   the fixed point of ``t_m = max(t_in, t_start + D(p(t_m)))`` (``D``: ruckig's duration to a
   target at that point; it grows with ``t_m`` only at the belt speed, much slower than time, so
   the iteration converges in a few rounds);
3. **track**: descend ``hover_m`` onto the item in ``descend_s`` (quintic) while moving with it,
   stay on it for the pick dwell ``dwell_s`` (the set-point *is* the item's position there), lift
   back in ``lift_s`` (quintic), still moving with it;
4. **place**: the fastest jerk-limited trajectory from there (at the belt's velocity) to rest at
   the place point, then rest there ``place_dwell_s``.

The whole pick is one :class:`~.trajectory.online.ChainedTrajectory`, continuous in position,
velocity and acceleration, and goes through the feasibility check. An item whose pick cannot
finish inside the reachable stretch of its path (it is reached too late, or its path never
enters the workspace) is refused with the reason: :class:`SkippedItem`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from delta_control.trajectory.base import Trajectory, TrajectorySamples, sample_trajectory
from delta_control.trajectory.feasibility import FeasibilityReport, inverse_dynamics_batch, plan
from delta_control.trajectory.online import (
    CartesianLimits,
    CartesianState,
    ChainedTrajectory,
    OnlinePlanner,
    OnlineSettings,
    RuckigTrajectory,
)
from delta_control.trajectory.timescaling import QuinticTimeScaling
from delta_description import Robot
from delta_description.errors import DeltaError, InputError, LimitError, ParameterError
from delta_description.validation import BoolArray, FloatArray, as_times, as_vector3, check_finite, check_positive

if TYPE_CHECKING:
    from delta_kinematics import DeltaKinematics

#: Fastest belt accepted, as a fraction of the robot's Cartesian speed limit: the tool has to
#: catch up with items and come back, so it needs speed beyond the belt's.
MAX_BELT_SPEED_FRACTION = 0.5


class SkippedItem(LimitError):
    """An item that cannot be picked (in time, or at all); the message says why."""


class _TrackTooHard(LimitError):
    """The descent/lift on the item needs more torque than the pick may use (try slower)."""


def belt_velocity(direction: Any, speed_m_s: float, robot: Robot) -> FloatArray:
    """The belt's velocity vector (m/s) from a horizontal ``direction`` and a ``speed_m_s``.

    Raises:
        ParameterError: a non-finite, negative or too high speed (more than
            :data:`MAX_BELT_SPEED_FRACTION` of ``limits.cartesian_speed_max_m_s``), a direction
            that is not horizontal or zero; the message names the value and the limit.
    """
    speed = check_finite("belt speed_m_s", speed_m_s)
    limit = MAX_BELT_SPEED_FRACTION * robot.limits.cartesian_speed_max_m_s
    if speed < 0.0:
        raise ParameterError(f"belt speed {speed!r} m/s is negative: it must be >= 0 m/s (reverse the direction "
                             "instead)")
    if speed > limit:
        raise ParameterError(f"belt speed {speed:g} m/s exceeds the limit {limit:g} m/s ({MAX_BELT_SPEED_FRACTION:g} x "
                             f"limits.cartesian_speed_max_m_s = {robot.limits.cartesian_speed_max_m_s:g} m/s)")
    d = as_vector3(direction, "belt direction")  # refuses NaN / inf, naming them
    n = float(np.linalg.norm(d))
    if n == 0.0 or abs(d[2]) > 1e-9 * n:
        raise ParameterError(f"belt direction {d.tolist()} must be horizontal and non-zero (z component 0)")
    return np.asarray(d / n * speed, dtype=np.float64)


@dataclass(frozen=True)
class Belt:
    """A straight belt: items appear on it at ``origin`` (+ a lateral offset within ``width_m``),
    m, base frame; it moves them along ``direction`` (horizontal) at ``speed_m_s``; its surface
    is at ``origin``'s height."""

    origin: tuple[float, float, float]
    direction: tuple[float, float, float]
    speed_m_s: float
    width_m: float = 0.1

    def __post_init__(self) -> None:
        for name in ("origin", "direction"):
            v = getattr(self, name)
            if len(v) != 3:
                raise ParameterError(f"belt {name} must be 3 numbers, got {v!r}")
            object.__setattr__(self, name, tuple(check_finite(f"belt {name}[{i}]", x) for i, x in enumerate(v)))
        sp = check_finite("belt speed_m_s", self.speed_m_s)
        if sp < 0.0:
            raise ParameterError(f"belt speed {sp!r} m/s is negative: it must be >= 0 m/s")
        check_positive("belt width_m", self.width_m)

    @property
    def height_m(self) -> float:
        return self.origin[2]

    def velocity(self, robot: Robot) -> FloatArray:
        """m/s; checked against the robot (:func:`belt_velocity`)."""
        return belt_velocity(self.direction, self.speed_m_s, robot)

    @property
    def lateral(self) -> FloatArray:
        """Horizontal unit vector across the belt (direction turned by +90 deg)."""
        d = np.asarray(self.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        return np.array([-d[1], d[0], 0.0])


@dataclass(frozen=True, eq=False)
class Item:
    """An item: ``position`` (m) at time ``t_s`` (s), moving with the belt's velocity."""

    index: int
    position: FloatArray
    t_s: float

    def __post_init__(self) -> None:
        p = as_vector3(self.position, f"item {self.index} position")  # refuses NaN / inf, naming them
        t = float(self.t_s)
        if not math.isfinite(t):
            raise InputError(f"item {self.index} time {self.t_s!r} s is not finite")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "t_s", t)

    def at(self, t: Any, velocity: FloatArray) -> FloatArray:
        """Positions (N, 3) at times ``t`` (s) for a belt velocity (m/s)."""
        return self.position + (as_times(t) - self.t_s)[:, None] * velocity


def seeded_items(belt: Belt, count: int, period_s: float, seed: int, first_s: float = 0.0,
                 jitter_s: float = 0.0) -> list[Item]:
    """``count`` items appearing at ``first_s + k period_s`` (+ a uniform jitter in
    ``[0, jitter_s)``), each at ``origin`` plus a uniform lateral offset within the belt's width."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ParameterError(f"item count must be an integer >= 1, got {count!r}")
    period = check_positive("item period_s", period_s)
    jit = check_finite("item jitter_s", jitter_s)
    if not 0.0 <= jit < period:
        raise ParameterError(f"item jitter_s = {jit!r} s must be in [0, period_s = {period:g} s)")
    rng = np.random.default_rng(seed)
    o = np.asarray(belt.origin, dtype=np.float64)
    out = []
    for k in range(count):
        t = check_finite("first_s", first_s) + k * period + (rng.uniform(0.0, jit) if jit > 0 else 0.0)
        lateral = rng.uniform(-0.5, 0.5) * belt.width_m
        out.append(Item(k, o + lateral * belt.lateral, t))
    return out


@dataclass(frozen=True)
class PickSettings:
    """How items are picked and placed (see the module docstring).

    Attributes:
        place_position: where items are put down, m (the robot rests there between picks).
        hover_m: height above the item where the intercept ends and the lift returns to, m.
        descend_s, lift_s: the vertical moves onto the item and off it (quintic), s.
        dwell_s: the pick dwell: time on the item, moving with it, s.
        place_dwell_s: rest at the place point after each pick, s.
        zone_margin: reachable means inside the workspace with the singularity margin at least
            ``limits.min_inverse_condition + zone_margin`` (kept away from the boundary).
        max_wait_s: an item further than this from reach is refused (announced far too early).
        limit_fraction: the intercept and the place move may use this fraction of each limit
            (torque, joint speed and acceleration, tool speed): the rest is the feedback's
            authority while the tool must follow the item closely. 0.9: at 0.99 the computed
            torque control touched the 5 N m limit in 0.13 % of the ticks of the short scenario.
    """

    place_position: tuple[float, float, float]
    hover_m: float = 0.025
    descend_s: float = 0.15
    dwell_s: float = 0.1
    lift_s: float = 0.15
    place_dwell_s: float = 0.05
    zone_margin: float = 0.02
    max_wait_s: float = 30.0
    limit_fraction: float = 0.9

    def __post_init__(self) -> None:
        v = self.place_position
        if len(v) != 3:
            raise ParameterError(f"place_position must be 3 numbers (m), got {v!r}")
        object.__setattr__(self, "place_position",
                           tuple(check_finite(f"place_position[{i}]", x) for i, x in enumerate(v)))
        for name in ("hover_m", "descend_s", "dwell_s", "lift_s", "max_wait_s"):
            object.__setattr__(self, name, check_positive(f"PickSettings.{name}", getattr(self, name)))
        if not 0.5 <= check_finite("PickSettings.limit_fraction", self.limit_fraction) <= 1.0:
            raise ParameterError(f"PickSettings.limit_fraction must be in [0.5, 1], got {self.limit_fraction!r}")
        for name in ("place_dwell_s", "zone_margin"):
            x = check_finite(f"PickSettings.{name}", getattr(self, name))
            if x < 0.0:
                raise ParameterError(f"PickSettings.{name} must be >= 0, got {x!r}")
            object.__setattr__(self, name, x)

    @property
    def track_s(self) -> float:
        """Time on the item: descend + dwell + lift, s."""
        return self.descend_s + self.dwell_s + self.lift_s


class _Hold(Trajectory):
    """Stand still at ``position`` for ``duration_s`` (zero velocity and acceleration)."""

    space = "cartesian"

    def __init__(self, position: FloatArray, duration_s: float) -> None:
        self.position = as_vector3(position, "hold position")
        self._t = check_positive("hold duration_s", duration_s)

    @property
    def duration(self) -> float:
        return self._t

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = as_times(t).size
        return np.tile(self.position, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))


class TrackItem(Trajectory):
    """On a moving item from ``t_meet_s`` on: hover above it, descend onto it, dwell, lift back to
    hover, all while moving with it. Local time 0 = ``t_meet_s`` (absolute, s)."""

    space = "cartesian"

    def __init__(self, item: Item, velocity: FloatArray, t_meet_s: float, settings: PickSettings) -> None:
        self.item, self.velocity, self.t_meet, self.settings = item, np.asarray(velocity, float), t_meet_s, settings
        self._down = QuinticTimeScaling(settings.descend_s)
        self._up = QuinticTimeScaling(settings.lift_s)

    @property
    def duration(self) -> float:
        return self.settings.track_s

    @property
    def dwell_window(self) -> tuple[float, float]:
        """Local times of the dwell (on the item), s."""
        s = self.settings
        return s.descend_s, s.descend_s + s.dwell_s

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        tau = np.clip(as_times(t), 0.0, self.duration)
        s = self.settings
        d0, d1, dd0 = self._down.evaluate(tau)
        u0, u1, uu0 = self._up.evaluate(tau - s.descend_s - s.dwell_s)
        z = s.hover_m * (1.0 - d0 + u0)
        zd = s.hover_m * (-d1 + u1)
        zdd = s.hover_m * (-dd0 + uu0)
        pos = self.item.at(self.t_meet + tau, self.velocity)
        pos[:, 2] += z
        vel = np.tile(self.velocity, (tau.size, 1))
        vel[:, 2] += zd
        acc = np.zeros((tau.size, 3))
        acc[:, 2] = zdd
        return pos, vel, acc


@dataclass(frozen=True, eq=False)
class PickPlan:
    """A planned pick: the trajectory from ``t_start_s`` (absolute), its control-grid samples and
    feasibility report, the meeting time and the dwell window (absolute times, s)."""

    item: Item
    trajectory: ChainedTrajectory
    samples: TrajectorySamples
    report: FeasibilityReport
    t_start_s: float
    t_meet_s: float
    dwell_s: tuple[float, float]
    wait_s: float

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.trajectory.duration


class ConveyorPicker:
    """Plans picks of items from a belt moving at ``velocity`` (m/s) (see the module docstring).

    Args:
        robot, kinematics, dt: the robot and the control period (s).
        velocity: the belt's velocity, m/s (:func:`belt_velocity` checks it).
        settings: pick and place. dynamics: for the torque check (``None``: unchecked).
    """

    def __init__(self, robot: Robot, kinematics: DeltaKinematics, dt: float, velocity: Any, settings: PickSettings,
                 dynamics: Any | None = None) -> None:
        self.robot, self.kinematics, self.settings, self.dynamics = robot, kinematics, settings, dynamics
        self.dt = check_positive("dt", dt)
        v = as_vector3(velocity, "belt velocity")  # refuses NaN / inf, naming them
        self.velocity = belt_velocity(v, float(np.linalg.norm(v)), robot) if np.any(v) else np.zeros(3)
        self.online = OnlinePlanner(robot, kinematics, self.dt, dynamics,
                                    OnlineSettings(limit_fraction=settings.limit_fraction))
        self.place = np.asarray(settings.place_position, dtype=np.float64)
        kinematics.inverse(self.place)  # UnreachableError names the place point

    # ----- where the item can be picked ------------------------------------------------------------
    def _reachable(self, points: FloatArray) -> BoolArray:
        theta = np.asarray(self.kinematics.inverse(points, strict=False), dtype=np.float64).reshape(-1, 3)
        ok = np.isfinite(theta).all(axis=1)
        lim = self.robot.limits
        ok &= np.all((theta >= lim.joint_min_rad) & (theta <= lim.joint_max_rad), axis=1)
        margin = np.zeros(ok.shape)
        if ok.any():
            margin[ok] = np.asarray(self.kinematics.singularity_margin(theta[ok]), dtype=np.float64).reshape(-1)
        return np.asarray(ok & (margin >= lim.min_inverse_condition + self.settings.zone_margin))

    def reach_window(self, item: Item, t_from_s: float) -> tuple[float, float]:
        """The first interval of times ``[t_in, t_out]`` (s) ending after ``t_from_s`` when the item
        and the point ``hover_m`` above it are both reachable (5 ms resolution, inside).

        Raises:
            SkippedItem: its path does not come within reach within ``max_wait_s``, or it has left
                reach by ``t_from_s``.
        """
        s = self.settings
        step = 0.005
        t0 = min(item.t_s, t_from_s)
        t = t0 + np.arange(0.0, (t_from_s - t0) + s.max_wait_s + s.track_s + 10.0, step)
        p = item.at(t, self.velocity)
        ok = self._reachable(p) & self._reachable(p + [0.0, 0.0, s.hover_m])
        if not ok.any():
            where = "stands" if not np.any(self.velocity) else "moves"
            raise SkippedItem(
                f"item {item.index} at {np.round(item.position, 4).tolist()} m (t = {item.t_s:.3f} s) is outside the "
                f"reachable belt zone: it {where} where the tool cannot reach it (with {s.hover_m * 1e3:g} mm above "
                f"it, inside the joint limits, singularity margin >= {self.robot.limits.min_inverse_condition:g} + "
                f"{s.zone_margin:g}) within {s.max_wait_s:g} s")
        edges = np.flatnonzero(np.diff(np.concatenate([[False], ok, [False]]).astype(np.int8)))
        for a, b in zip(edges[0::2], edges[1::2], strict=True):  # runs ok[a:b]
            t_in, t_out = float(t[a]), float(t[b - 1])
            if t_out <= t_from_s:
                continue
            if t_in - t_from_s > s.max_wait_s:
                raise SkippedItem(f"item {item.index} enters reach at t = {t_in:.3f} s, more than max_wait_s = "
                                  f"{s.max_wait_s:g} s after t = {t_from_s:.3f} s")
            return t_in, t_out
        raise SkippedItem(f"item {item.index} cannot be reached in time: it left the reachable zone at "
                          f"t = {float(t[edges[-1] - 1]):.3f} s, before the robot is free at t = {t_from_s:.3f} s")

    # ----- planning ----------------------------------------------------------------------------------
    def _hover(self, item: Item, t: float) -> FloatArray:
        return item.at(t, self.velocity)[0] + [0.0, 0.0, self.settings.hover_m]

    def _meeting(self, rest: CartesianState, item: Item, t_in: float, t_start_s: float, t_m: float,
                 box: CartesianLimits) -> tuple[float, float]:
        """The fixed point ``t_m = max(t_in, t_start + D(t_m))`` from below, and ``D`` there (s)."""
        duration = math.inf
        for _ in range(50):
            target = CartesianState(self._hover(item, t_m), self.velocity, np.zeros(3))
            duration = RuckigTrajectory(rest, target, box).duration
            t_next = max(t_in, t_start_s + duration)
            if t_next <= t_m + 1e-9:
                return t_m, duration
            t_m = t_next
        raise LimitError(f"item {item.index}: the meeting time did not converge (last t = {t_m:.4f} s); the belt is "
                         "too fast for the robot")

    def plan_pick(self, item: Item, t_start_s: float, start: FloatArray | None = None) -> PickPlan:
        """Pick ``item`` starting at rest at ``start`` (default: the place point) at ``t_start_s``.

        The descent and the lift take ``descend_s`` and ``lift_s``, lengthened by 1.25x (up to
        three times) where they would need more than ``limit_fraction`` of the torque limit
        (moving with the item, far out in the workspace).

        Raises:
            SkippedItem: the pick cannot finish while the item is within reach (the reason and
                the times), or its path never comes within reach.
            LimitError / UnreachableError / SingularityError: the pick trajectory fails a check.
        """
        s = self.settings
        err: LimitError | None = None
        for k in range(4):
            f = 1.25**k
            try:
                return self._plan_pick(item, t_start_s, start, replace(s, descend_s=s.descend_s * f,
                                                                         lift_s=s.lift_s * f))
            except _TrackTooHard as exc:
                err = exc
        raise LimitError(f"item {item.index}: {err}")

    def _track_torque(self, track: TrackItem) -> float:
        if self.dynamics is None:
            return 0.0
        step = self.online.settings.coarse_dt_s  # the whole pick is checked on the control grid afterwards
        smp = sample_trajectory(track, self.kinematics, np.append(np.arange(0.0, track.duration, step),
                                                                  track.duration))
        tau = inverse_dynamics_batch(self.dynamics, smp.joint_position, smp.joint_velocity, smp.joint_acceleration)
        return float(np.max(np.abs(tau)))

    def _plan_pick(self, item: Item, t_start_s: float, start: FloatArray | None, s: PickSettings) -> PickPlan:
        """The pick with the intercept and the place move fitted on the coarse grid, the whole
        checked on the control grid; if that check finds a peak between the coarse samples, again
        with both fitted on the control grid."""
        try:
            return self._plan_pick_once(item, t_start_s, start, s, careful=False)
        except (_TrackTooHard, SkippedItem):
            raise
        except LimitError:
            return self._plan_pick_once(item, t_start_s, start, s, careful=True)

    def _plan_pick_once(self, item: Item, t_start_s: float, start: FloatArray | None, s: PickSettings,
                        careful: bool) -> PickPlan:
        p0 = self.place if start is None else as_vector3(start, "pick start")
        rest = CartesianState.at_rest(p0)
        t_in, t_out = self.reach_window(item, t_start_s)
        latest_meet = t_out - s.track_s
        if latest_meet < t_in:
            raise SkippedItem(f"item {item.index}: its reachable stretch lasts {t_out - t_in:.3f} s, shorter than the "
                              f"{s.track_s:.3f} s on it (descend, dwell, lift)")
        t_m = max(t_in, t_start_s)
        fit = self.online.fit
        _, box, _ = fit(rest, self._hover(item, t_m), self.velocity, fine=careful)
        intercept_box = box
        for _ in range(4):  # the box the joint limits allow for the intercept found, then the meeting
            t_m, duration = self._meeting(rest, item, t_in, t_start_s, t_m, box)
            if t_m > latest_meet:
                break
            intercept, intercept_box, _ = fit(rest, self._hover(item, t_m), self.velocity, limits=box, fine=careful)
            if intercept_box == box:
                break
            box = intercept_box  # lowered for this target: find the meeting again
        if t_m > latest_meet:
            raise SkippedItem(
                f"item {item.index} cannot be reached in time: the earliest meeting is at t = {t_m:.3f} s (from "
                f"t = {t_start_s:.3f} s, {duration:.3f} s to get there), but it leaves the reachable zone at "
                f"t = {t_out:.3f} s, so the pick must start by t = {latest_meet:.3f} s")
        if intercept_box != box:
            raise LimitError(f"item {item.index}: no intercept box settled within the joint limits in 4 rounds "
                             f"(last {intercept_box})")
        wait = t_m - t_start_s - intercept.duration
        pieces: list[Trajectory] = []
        if wait > 1e-9:  # hold at rest, then the time-optimal intercept
            pieces.append(_Hold(p0, wait))
        track = TrackItem(item, self.velocity, t_m, s)
        tau = self._track_torque(track)
        tau_max = s.limit_fraction * self.robot.limits.torque_limit_nm
        if tau > tau_max:
            raise _TrackTooHard(f"descending onto it and lifting in {s.descend_s:.3f} / {s.lift_s:.3f} s needs "
                                f"{tau:.3f} N m, more than limit_fraction x limits.torque_limit_nm = {tau_max:.3f} N m")
        lift_end = track.evaluate(track.duration)
        leave = CartesianState(lift_end[0][0], lift_end[1][0], np.zeros(3))
        place, _, _ = fit(leave, self.place, fine=careful)
        pieces += [intercept, track, place]
        if s.place_dwell_s > 0.0:
            pieces.append(_Hold(self.place, s.place_dwell_s))
        chain = ChainedTrajectory(pieces)
        samples, report = plan(chain, self.robot, self.kinematics, self.dt, self.dynamics)
        d0, d1 = track.dwell_window
        return PickPlan(item, chain, samples, report, t_start_s, t_m, (t_m + d0, t_m + d1), max(wait, 0.0))


@dataclass(frozen=True, eq=False)
class ConveyorSchedule:
    """Items picked one after the other as they are announced (:func:`schedule_picks`).

    Attributes:
        trajectory: the whole run from t = 0 (holds at the place point between picks).
        picks: the planned picks, in order. missed: ``(item, reason, reachable)`` for each item
            skipped; ``reachable``: a robot idle at the place point when the item was announced
            would have picked it (so it was missed because the robot was busy).
        velocity: the belt's velocity, m/s.
    """

    trajectory: ChainedTrajectory
    picks: list[PickPlan]
    missed: list[tuple[Item, str, bool]]
    velocity: FloatArray


def schedule_picks(picker: ConveyorPicker, items: list[Item], end_hold_s: float = 0.2) -> ConveyorSchedule:
    """Plan every item in the order of its announcement time ``t_s``, each pick starting when the
    robot is free (back at rest at the place point) but not before the item is announced; an item
    that cannot be picked is skipped with the reason. The robot starts at rest at the place point
    at t = 0."""
    pieces: list[Trajectory] = []
    picks: list[PickPlan] = []
    missed: list[tuple[Item, str, bool]] = []
    t_free = 0.0
    for item in sorted(items, key=lambda it: it.t_s):
        t0 = max(t_free, item.t_s)
        try:
            pick = picker.plan_pick(item, t0)
        except DeltaError as exc:
            try:
                picker.plan_pick(item, item.t_s)
                reachable = True
            except DeltaError:
                reachable = False
            missed.append((item, str(exc), reachable))
            continue
        if t0 > t_free:
            pieces.append(_Hold(picker.place, t0 - t_free))
        pieces.append(pick.trajectory)
        picks.append(pick)
        t_free = pick.t_end_s
    pieces.append(_Hold(picker.place, check_positive("end_hold_s", end_hold_s)))
    return ConveyorSchedule(ChainedTrajectory(pieces), picks, missed, picker.velocity)


def conveyor_metrics(schedule: ConveyorSchedule, t: FloatArray, tool_position: FloatArray) -> dict[str, Any]:
    """Picks, misses and the tool-to-item error during the pick dwells, from the true tool
    positions (N, 3) at times ``t`` (N,) of a closed-loop run.

    ``picks_per_min``: picks per minute from the first pick's start to the last pick's end;
    ``dwell_error_*``: |tool - item| over every sample inside a dwell window (RMS, max), m.
    """
    errs = []
    for pick in schedule.picks:
        d0, d1 = pick.dwell_s
        sel = (t >= d0 - 1e-9) & (t <= d1 + 1e-9)
        if sel.any():
            errs.append(np.linalg.norm(tool_position[sel] - pick.item.at(t[sel], schedule.velocity), axis=1))
    e = np.concatenate(errs) if errs else np.zeros(0)
    span = schedule.picks[-1].t_end_s - schedule.picks[0].t_start_s if schedule.picks else 0.0
    cycles = [p.t_end_s - p.t_start_s - p.wait_s for p in schedule.picks]
    return {
        "picks": len(schedule.picks),
        "missed_items": len(schedule.missed),
        "missed_reachable_items": sum(1 for _, _, r in schedule.missed if r),
        "missed": [f"item {it.index}: {why}" for it, why, _ in schedule.missed],
        "picks_per_min": 60.0 * len(schedule.picks) / span if span > 0 else 0.0,
        "mean_pick_cycle_s": float(np.mean(cycles)) if cycles else None,
        "belt_speed_m_s": float(np.linalg.norm(schedule.velocity)),
        "dwell_samples": int(e.size),
        "dwell_error_rms_m": float(np.sqrt(np.mean(e**2))) if e.size else None,
        "dwell_error_max_m": float(np.max(e)) if e.size else None,
    }


__all__ = ["MAX_BELT_SPEED_FRACTION", "Belt", "ConveyorPicker", "ConveyorSchedule", "Item", "PickPlan", "PickSettings",
           "SkippedItem", "TrackItem", "belt_velocity", "conveyor_metrics", "schedule_picks", "seeded_items"]
