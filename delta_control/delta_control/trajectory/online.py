"""Jerk-limited online trajectories (``ruckig``) from any tool state to a new goal.

A goal that replaces the running motion (``delta target X Y Z --now``), the fastest stop
(``delta stop``) and the conveyor intercept (meet a moving item at its velocity) all start from
a state that is not at rest: the set-point's position, velocity and acceleration at the switch
tick. ``ruckig`` (the online generator MoveIt 2 uses) computes the time-optimal trajectory from
such a state to a target state under per-axis velocity, acceleration and jerk bounds, so the
set-point stream stays continuous in position, velocity and acceleration at the switch (its
jerk is bounded, so the acceleration changes by at most ``jerk dt`` per tick).

Why Cartesian space. The set-point stream, the goals and the conveyor's items are Cartesian;
the conveyor needs the tool to *move with* an item (a Cartesian velocity over an interval, which
no joint-space target velocity expresses: a constant tool velocity is not a constant joint
velocity); and from rest to rest ruckig's phase synchronization gives a straight line, the
path a user expects and the one the workspace check covers best (a joint-space profile curves
through the workspace). The price: the robot's limits are joint limits (speed, acceleration,
torque through inverse dynamics), which a Cartesian box maps to only approximately. So
:class:`OnlinePlanner` derives a first box from the joint limits through the Jacobian along the
way, samples the result, lowers the box by the ratio of the worst violated limit (joint speed,
Cartesian speed, joint acceleration, torque) and repeats; the result then goes through the
ordinary feasibility check (:func:`~delta_control.trajectory.feasibility.plan`) on the control
grid, which still refuses it with which limit, where and by how much. "Time-optimal" therefore
means: time-optimal under the Cartesian box the iteration settled on, which is a little inside
the joint limits (not the true optimum under them; that is TOPP-RA's job for a fixed path).

The jerk bound is ``acceleration / jerk_time_s``: the acceleration (and with it the torque) takes
``jerk_time_s`` (default 20 ms, twenty control ticks, well above the controllers' time constants)
to build up, which is what keeps the drives' torque smooth; the robot files carry no jerk limit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import ruckig

from delta_control.trajectory.base import Trajectory, TrajectorySamples, sample_trajectory
from delta_control.trajectory.feasibility import FeasibilityReport, inverse_dynamics_batch, plan
from delta_description import Robot
from delta_description.errors import InputError, LimitError, ParameterError
from delta_description.validation import FloatArray, as_times, as_vector3, check_finite, check_positive

if TYPE_CHECKING:
    from delta_kinematics import DeltaKinematics


@dataclass(frozen=True, eq=False)
class CartesianState:
    """Tool position (m), velocity (m/s) and acceleration (m/s^2), base frame, each (3,)."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "acceleration"):
            v = as_vector3(getattr(self, name), f"state {name}")  # refuses NaN / inf, naming them
            object.__setattr__(self, name, v)

    @classmethod
    def at_rest(cls, position: Any) -> CartesianState:
        return cls(as_vector3(position, "position"), np.zeros(3), np.zeros(3))

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.velocity))


@dataclass(frozen=True)
class CartesianLimits:
    """Per-axis bounds of a ruckig trajectory: |v_i| <= velocity_m_s, |a_i| <= acceleration_m_s2,
    |j_i| <= jerk_m_s3 for each axis i of the base frame."""

    velocity_m_s: float
    acceleration_m_s2: float
    jerk_m_s3: float

    def __post_init__(self) -> None:
        for name in ("velocity_m_s", "acceleration_m_s2", "jerk_m_s3"):
            object.__setattr__(self, name, check_positive(f"CartesianLimits.{name}", getattr(self, name)))

    def scaled(self, velocity: float = 1.0, acceleration: float = 1.0) -> CartesianLimits:
        """Velocity bound times ``velocity``; acceleration and jerk bounds times ``acceleration``
        (the jerk time a / j stays the same)."""
        return CartesianLimits(self.velocity_m_s * velocity, self.acceleration_m_s2 * acceleration,
                               self.jerk_m_s3 * acceleration)


@dataclass(frozen=True)
class OnlineSettings:
    """Settings of :class:`OnlinePlanner`.

    Attributes:
        jerk_time_s: jerk bound = acceleration bound / this (time for the acceleration to build up), s.
        coarse_dt_s: sample spacing of the limit-lowering iterations, s (the final check is on the
            control grid).
        max_iterations: most limit-lowering rounds before the feasibility check decides.
        max_duration_s: longest online trajectory, s.
        limit_fraction: the iteration aims at this fraction of each limit, so that the result
            sampled on any grid phase (a pick is sampled again inside a longer chain, offset by
            a fraction of a tick) still passes the check at the full limit.
    """

    jerk_time_s: float = 0.02
    coarse_dt_s: float = 0.004
    max_iterations: int = 12
    max_duration_s: float = 60.0
    limit_fraction: float = 0.99

    def __post_init__(self) -> None:
        if not 0.5 <= check_finite("OnlineSettings.limit_fraction", self.limit_fraction) <= 1.0:
            raise ParameterError(f"OnlineSettings.limit_fraction must be in [0.5, 1], got {self.limit_fraction!r}")
        for name in ("jerk_time_s", "coarse_dt_s", "max_duration_s"):
            object.__setattr__(self, name, check_positive(f"OnlineSettings.{name}", getattr(self, name)))
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) \
                or self.max_iterations < 1:
            raise ParameterError(f"OnlineSettings.max_iterations must be an integer >= 1, got {self.max_iterations!r}")


class RuckigTrajectory(Trajectory):
    """The time-optimal jerk-limited Cartesian trajectory from ``start`` to ``target`` (ruckig).

    Args:
        start: the state at t = 0 (any velocity and acceleration).
        target: position and velocity to reach (its acceleration must be zero); with
            ``stop=True`` only the velocity (zero) counts: the fastest stop, wherever it ends.
        limits: per-axis bounds.
        minimum_duration_s: take at least this long (ruckig stretches the profile), s.

    After its duration the trajectory moves on with the target velocity (constant velocity, zero
    acceleration: the continuation ruckig itself gives); before t = 0 it holds the start position.

    Raises:
        LimitError: ruckig finds no trajectory (e.g. a target velocity above the velocity bound).
    """

    space = "cartesian"

    def __init__(self, start: CartesianState, target: CartesianState, limits: CartesianLimits, *,
                 minimum_duration_s: float | None = None, stop: bool = False) -> None:
        if np.any(target.acceleration != 0.0):
            raise InputError(f"target acceleration must be zero, got {target.acceleration.tolist()} m/s^2")
        vmax = limits.velocity_m_s
        if not stop and np.any(np.abs(target.velocity) > vmax):
            raise LimitError(f"target velocity {np.round(target.velocity, 6).tolist()} m/s exceeds the per-axis "
                             f"velocity bound {vmax:.4g} m/s")
        inp = ruckig.InputParameter(3)
        inp.current_position = start.position.tolist()
        inp.current_velocity = start.velocity.tolist()
        inp.current_acceleration = start.acceleration.tolist()
        inp.target_position = (start.position if stop else target.position).tolist()
        inp.target_velocity = target.velocity.tolist()
        inp.target_acceleration = [0.0, 0.0, 0.0]
        inp.max_velocity = [vmax] * 3
        inp.max_acceleration = [limits.acceleration_m_s2] * 3
        inp.max_jerk = [limits.jerk_m_s3] * 3
        if stop:
            inp.control_interface = ruckig.ControlInterface.Velocity
        else:
            inp.synchronization = ruckig.Synchronization.Phase  # a straight line when it can (rest to rest)
        if minimum_duration_s is not None:
            inp.minimum_duration = check_positive("minimum_duration_s", minimum_duration_s)
        traj = ruckig.Trajectory(3)
        try:
            result = ruckig.Ruckig(3).calculate(inp, traj)
        except RuntimeError as exc:  # ruckig.RuckigError: invalid input it cannot plan
            raise LimitError(f"no jerk-limited trajectory from {np.round(start.position, 5).tolist()} m at "
                             f"{np.round(start.velocity, 4).tolist()} m/s under {limits}: {exc}") from exc
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise LimitError(f"no jerk-limited trajectory from {np.round(start.position, 5).tolist()} m at "
                             f"{np.round(start.velocity, 4).tolist()} m/s under {limits}: ruckig says {result}")
        self._traj = traj
        self._t = float(traj.duration)
        self.start, self.limits = start, limits
        end_p, end_v, _ = traj.at_time(self._t)
        self.end = CartesianState(np.asarray(end_p, dtype=np.float64), np.asarray(end_v, dtype=np.float64),
                                  np.zeros(3))

    @property
    def duration(self) -> float:
        return self._t

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        n = times.size
        pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        at = self._traj.at_time
        T = self._t
        for i, ti in enumerate(times.tolist()):
            if ti <= 0.0:
                pos[i], vel[i], acc[i] = self.start.position, self.start.velocity, self.start.acceleration
                if ti < 0.0:
                    vel[i] = acc[i] = 0.0
            elif ti >= T:
                pos[i] = self.end.position + self.end.velocity * (ti - T)
                vel[i], acc[i] = self.end.velocity, 0.0
            else:
                p, v, a = at(ti)
                pos[i], vel[i], acc[i] = p, v, a
        return pos, vel, acc


class ChainedTrajectory(Trajectory):
    """Trajectories of one space played back to back: piece k runs on ``[t_k, t_k + T_k]`` with
    ``t_0 = 0`` and ``t_{k+1} = t_k + T_k``, evaluated at its own local time. The pieces must meet
    in position, velocity and acceleration (each starts where the previous one ends); after the
    last piece the trajectory continues as the last piece does."""

    def __init__(self, pieces: list[Trajectory]) -> None:
        if not pieces:
            raise InputError("a chained trajectory needs at least one piece")
        spaces = {p.space for p in pieces}
        if len(spaces) != 1:
            raise InputError(f"chained pieces must share one space, got {sorted(spaces)}")
        self.pieces = list(pieces)
        self.starts = np.concatenate([[0.0], np.cumsum([p.duration for p in pieces])[:-1]])
        self._t = float(self.starts[-1] + pieces[-1].duration)
        self.space = pieces[0].space  # type: ignore[misc]  # instance attribute shadows the ClassVar

    @property
    def duration(self) -> float:
        return self._t

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        idx = np.clip(np.searchsorted(self.starts, times, side="right") - 1, 0, len(self.pieces) - 1)
        pos, vel, acc = np.empty((times.size, 3)), np.empty((times.size, 3)), np.empty((times.size, 3))
        for k in np.unique(idx).tolist():
            sel = idx == k
            p, v, a = self.pieces[k].evaluate(times[sel] - self.starts[k])
            pos[sel], vel[sel], acc[sel] = p, v, a
        return pos, vel, acc


@dataclass(frozen=True, eq=False)
class OnlinePlan:
    """An accepted online trajectory: the trajectory, its control-grid samples and feasibility
    report, the Cartesian box it was planned with and how many rounds that took."""

    trajectory: RuckigTrajectory
    samples: TrajectorySamples
    report: FeasibilityReport
    limits: CartesianLimits
    iterations: int


class OnlinePlanner:
    """Jerk-limited online trajectories within the robot's joint limits (see the module docstring).

    Args:
        robot: the limits. kinematics: the robot's kinematics. dt: control period, s.
        dynamics: the nominal robot's inverse dynamics for the torque limit (``None``: unchecked).
        settings: jerk time, iteration grid and count.
    """

    def __init__(self, robot: Robot, kinematics: DeltaKinematics, dt: float, dynamics: Any | None = None,
                 settings: OnlineSettings | None = None) -> None:
        self.robot, self.kin, self.dynamics = robot, kinematics, dynamics
        self.dt = check_positive("dt", dt)
        self.settings = OnlineSettings() if settings is None else settings

    # ----- the first box ------------------------------------------------------------------------
    def initial_limits(self, points: Any) -> CartesianLimits:
        """The per-axis box the joint limits allow at ``points`` ((N, 3), m) when the joint-space
        velocity-product terms are neglected: with ``theta_dot = J^-1 v``, an axis bound ``V`` keeps
        joint i within ``V * ||row_i(J^-1)||_1``, so ``V = w_max / max_i ||row_i(J^-1)||_1`` (the
        same for the acceleration); ``V`` at most the Cartesian speed limit (a move along one axis
        may use all of it; the iteration lowers the box where a diagonal move exceeds it)."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        theta = np.asarray(self.kin.inverse(pts, strict=False), dtype=np.float64).reshape(-1, 3)
        ok = np.isfinite(theta).all(axis=1)
        if not ok.any():
            raise InputError(f"no reachable point among {np.round(pts, 5).tolist()} m")
        jinv = np.linalg.inv(np.asarray(self.kin.jacobian(theta[ok]), dtype=np.float64).reshape(-1, 3, 3))
        gain = 1.0 / float(np.max(np.sum(np.abs(jinv), axis=2)))  # m/rad
        lim = self.robot.limits
        v = min(lim.joint_speed_max_rad_s * gain, lim.cartesian_speed_max_m_s)
        a = lim.joint_acceleration_max_rad_s2 * gain
        return CartesianLimits(v, a, a / self.settings.jerk_time_s)

    def _ratios(self, samples: TrajectorySamples) -> tuple[float, float]:
        """How far the samples exceed (> 1) ``limit_fraction`` of the speed limits and of the
        acceleration/torque limits."""
        lim = self.robot.limits
        f = self.settings.limit_fraction
        r_speed = max(float(np.max(np.abs(samples.joint_velocity))) / (f * lim.joint_speed_max_rad_s),
                      float(np.max(np.linalg.norm(samples.cartesian_velocity, axis=1)))
                      / (f * lim.cartesian_speed_max_m_s))
        r_acc = float(np.max(np.abs(samples.joint_acceleration))) / (f * lim.joint_acceleration_max_rad_s2)
        if self.dynamics is not None:
            th = samples.joint_position
            tau = np.abs(inverse_dynamics_batch(self.dynamics, th, samples.joint_velocity, samples.joint_acceleration))
            tau_max = f * lim.torque_limit_nm
            over = tau > tau_max
            if over.any():
                zeros = np.zeros_like(th)
                g = np.abs(inverse_dynamics_batch(self.dynamics, th, zeros, zeros))
                room = np.maximum(tau_max - g[over], 1e-3 * tau_max)
                r_acc = max(r_acc, float(np.max((tau[over] - g[over]) / room)))
        return r_speed, r_acc

    # ----- planning ------------------------------------------------------------------------------
    def fit(self, start: CartesianState, goal: Any = None, goal_velocity: Any = (0.0, 0.0, 0.0), *,
            minimum_duration_s: float | None = None, stop: bool = False, limits: CartesianLimits | None = None,
            fine: bool = False) -> tuple[RuckigTrajectory, CartesianLimits, int]:
        """The ruckig trajectory and the box it settled on (and the rounds it took), checked on the
        coarse grid only (``fine``: on the control grid too); no final feasibility check -- for a
        piece of a longer trajectory that is checked as a whole (:meth:`plan` checks it alone)."""
        if stop:
            target = CartesianState(start.position, np.zeros(3), np.zeros(3))
            probe = np.stack([start.position, start.position + start.velocity * 0.1])
        else:
            if goal is None:
                raise InputError("a goal is needed unless stop=True")
            target = CartesianState(as_vector3(goal, "goal"), as_vector3(goal_velocity, "goal velocity"), np.zeros(3))
            probe = np.linspace(start.position, target.position, 5)
        if minimum_duration_s is not None:
            check_finite("minimum_duration_s", minimum_duration_s)
        box = self.initial_limits(probe) if limits is None else limits
        s = self.settings
        traj = RuckigTrajectory(start, target, box, minimum_duration_s=minimum_duration_s, stop=stop)
        rounds = 0
        on_grid = False  # coarse grid first; then, with ``fine``, the control grid (peaks between coarse samples)
        while rounds < s.max_iterations:
            rounds += 1
            if traj.duration > s.max_duration_s:
                raise LimitError(f"the online trajectory would take {traj.duration:.3g} s, longer than the longest "
                                 f"move, {s.max_duration_s:g} s")
            step = self.dt if on_grid else s.coarse_dt_s
            t = np.append(np.arange(0.0, traj.duration, step), traj.duration)
            r_speed, r_acc = self._ratios(sample_trajectory(traj, self.kin, t))
            if r_speed <= 1.0 and r_acc <= 1.0:
                if on_grid or not fine:
                    break
                on_grid = True
                continue
            box = box.scaled(velocity=0.97 / r_speed if r_speed > 1.0 else 1.0,
                             acceleration=0.97 / r_acc if r_acc > 1.0 else 1.0)
            traj = RuckigTrajectory(start, target, box, minimum_duration_s=minimum_duration_s, stop=stop)
        return traj, box, rounds

    def plan(self, start: CartesianState, goal: Any = None, goal_velocity: Any = (0.0, 0.0, 0.0), *,
             minimum_duration_s: float | None = None, stop: bool = False,
             limits: CartesianLimits | None = None) -> OnlinePlan:
        """The fastest jerk-limited trajectory from ``start`` to ``goal`` (m) at ``goal_velocity``
        (m/s), or with ``stop=True`` to rest wherever that is, within every limit: :meth:`fit` on
        the coarse grid, then the feasibility check on the control grid; if that finds a peak
        between the coarse samples, the box is fitted on the control grid and checked again.

        Raises:
            InputError: a non-finite goal or velocity. UnreachableError / LimitError /
                SingularityError: from the feasibility check of the result, naming the limit.
        """
        kw: dict[str, Any] = {"minimum_duration_s": minimum_duration_s, "stop": stop}
        traj, box, rounds = self.fit(start, goal, goal_velocity, limits=limits, **kw)
        try:
            samples, report = plan(traj, self.robot, self.kin, self.dt, self.dynamics)
        except LimitError:
            traj, box, more = self.fit(start, goal, goal_velocity, limits=box, fine=True, **kw)
            rounds += more
            samples, report = plan(traj, self.robot, self.kin, self.dt, self.dynamics)  # raises the binding limit
        return OnlinePlan(traj, samples, report, box, rounds)

    def with_settings(self, **changes: Any) -> OnlinePlanner:
        """The same planner with some settings changed."""
        return OnlinePlanner(self.robot, self.kin, self.dt, self.dynamics, replace(self.settings, **changes))


__all__ = ["CartesianLimits", "CartesianState", "ChainedTrajectory", "OnlinePlan", "OnlinePlanner",
           "OnlineSettings", "RuckigTrajectory"]
