"""Joint-space trajectories of the three shoulder angles (rad, rad/s, rad/s^2).

Cubic polynomials (thesis section 4.2)
--------------------------------------
A cubic ``theta(t) = a0 + a1 t + a2 t^2 + a3 t^3`` on ``[0, T]`` with end positions
``theta_0, theta_f`` and end velocities ``w_0, w_f`` has (derived from the four conditions,
*not* copied from the thesis)::

    a0 = theta_0
    a1 = w_0
    a2 =  3 (theta_f - theta_0) / T^2 - (2 w_0 + w_f) / T
    a3 = -2 (theta_f - theta_0) / T^3 + (w_0 + w_f) / T^2

The thesis's eq. 4.5 gives ``a3 = +3 (theta_f - theta_0) / T^3`` and eq. 4.7
``a3 = 3 (...) / T^3 + (w_f - w_0) / T^2``; with those the end point is missed
(``theta(T) = theta_0 + 6 (theta_f - theta_0)`` for a rest-to-rest move). The tests check
that the cubic here reaches its end point with its end velocity.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from delta_control.trajectory.base import Trajectory
from delta_control.trajectory.timescaling import TrapezoidalTimeScaling
from delta_description.errors import InputError, ParameterError
from delta_description.validation import FloatArray, as_points, as_times, as_vector3, per_joint, positive


def cubic_coefficients(theta_0: Any, theta_f: Any, duration_s: float,
                       velocity_0: Any = 0.0, velocity_f: Any = 0.0) -> FloatArray:
    """Coefficients ``(a0, a1, a2, a3)`` of the cubic through the given ends, shape (4, ...).

    Arguments broadcast (scalars or per-joint arrays). See the module docstring.
    """
    T = positive(duration_s, "duration_s")
    q0 = np.asarray(theta_0, dtype=np.float64)
    qf = np.asarray(theta_f, dtype=np.float64)
    w0 = np.asarray(velocity_0, dtype=np.float64)
    wf = np.asarray(velocity_f, dtype=np.float64)
    d = qf - q0
    a0, a1, a2, a3 = np.broadcast_arrays(q0, w0, 3 * d / T**2 - (2 * w0 + wf) / T, -2 * d / T**3 + (w0 + wf) / T**2)
    return np.stack([a0, a1, a2, a3]).astype(np.float64)


def _check_times(times: Any, n: int) -> FloatArray:
    ts = as_times(times, "times")
    if ts.shape != (n,):
        raise InputError(f"times must have one entry per point ({n}), got shape {ts.shape}")
    if np.any(np.diff(ts) <= 0.0):
        raise InputError(f"times must be strictly increasing, got {ts.tolist()}")
    return ts


class CubicSplineJointTrajectory(Trajectory):
    """Piecewise-cubic joint trajectory through via points (thesis eq. 4.6-4.7, corrected).

    Args:
        points: (M, 3) joint angles, rad, M >= 2 (first = start, last = goal).
        times: (M,) strictly increasing times at the points, s.
        velocities: (M, 3) joint velocities at the points (rad/s), or a rule choosing them:
            ``"heuristic"`` (Craig: the mean of the adjacent segment slopes where they have
            the same sign, else 0), or ``"continuous"`` (the velocities that make the
            acceleration continuous at the via points: a clamped cubic spline). The first and
            last velocities are zero for both rules (start and end at rest).
    """

    space = "joint"

    def __init__(self, points: Any, times: Any,
                 velocities: Any | Literal["heuristic", "continuous"] = "heuristic") -> None:
        q = as_points(points, "points")
        if q.shape[0] < 2:
            raise InputError(f"need at least 2 points, got {q.shape[0]}")
        ts = _check_times(times, q.shape[0])
        if isinstance(velocities, str):
            if velocities == "heuristic":
                w = self._heuristic_velocities(q, ts)
            elif velocities == "continuous":
                w = self._continuous_velocities(q, ts)
            else:
                raise ParameterError(f"velocities rule must be 'heuristic' or 'continuous', got {velocities!r}")
        else:
            w = as_points(velocities, "velocities")
            if w.shape != q.shape:
                raise InputError(f"velocities must have shape {q.shape}, got {w.shape}")
        self.points, self.times, self.velocities = q, ts, w
        h = np.diff(ts)
        self._coef = np.stack([cubic_coefficients(q[k], q[k + 1], float(h[k]), w[k], w[k + 1])
                               for k in range(len(h))])  # (M-1, 4, 3)

    @staticmethod
    def _heuristic_velocities(q: FloatArray, ts: FloatArray) -> FloatArray:
        slopes = np.diff(q, axis=0) / np.diff(ts)[:, None]
        w = np.zeros_like(q)
        if q.shape[0] > 2:
            left, right = slopes[:-1], slopes[1:]
            same = np.sign(left) == np.sign(right)
            w[1:-1] = np.where(same & (left != 0.0), 0.5 * (left + right), 0.0)
        return w

    @staticmethod
    def _continuous_velocities(q: FloatArray, ts: FloatArray) -> FloatArray:
        m = q.shape[0]
        w = np.zeros_like(q)
        if m <= 2:
            return w
        h = np.diff(ts)
        # Acceleration continuity at interior point k (1..m-2):
        # h_k w_{k-1} + 2 (h_{k-1} + h_k) w_k + h_{k-1} w_{k+1}
        #   = 3 [h_k^2 (q_k - q_{k-1}) + h_{k-1}^2 (q_{k+1} - q_k)] / (h_{k-1} h_k)
        n = m - 2
        a = np.zeros((n, n))
        rhs = np.zeros((n, 3))
        for i in range(n):
            k = i + 1
            hp, hn = h[k - 1], h[k]
            a[i, i] = 2.0 * (hp + hn)
            if i > 0:
                a[i, i - 1] = hn
            if i < n - 1:
                a[i, i + 1] = hp
            rhs[i] = 3.0 * (hn**2 * (q[k] - q[k - 1]) + hp**2 * (q[k + 1] - q[k])) / (hp * hn)
        w[1:-1] = np.linalg.solve(a, rhs)
        return w

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        tc = np.clip(times, self.times[0], self.times[-1])
        k = np.clip(np.searchsorted(self.times, tc, side="right") - 1, 0, len(self.times) - 2)
        tau = (tc - self.times[k])[:, None]
        c = self._coef[k]  # (N, 4, 3)
        pos = c[:, 0] + tau * (c[:, 1] + tau * (c[:, 2] + tau * c[:, 3]))
        vel = c[:, 1] + tau * (2 * c[:, 2] + 3 * tau * c[:, 3])
        acc = 2 * c[:, 2] + 6 * tau * c[:, 3]
        outside = ((times < self.times[0]) | (times > self.times[-1]))[:, None]
        return pos, np.where(outside, 0.0, vel), np.where(outside, 0.0, acc)


class CubicJointTrajectory(CubicSplineJointTrajectory):
    """Rest-to-rest cubic from ``start`` to ``goal`` (rad) in ``duration_s`` (thesis eq. 4.1-4.5)."""

    def __init__(self, start: Any, goal: Any, duration_s: float, start_time_s: float = 0.0) -> None:
        q0, qf = as_vector3(start, "start"), as_vector3(goal, "goal")
        t0 = float(start_time_s)
        super().__init__(np.stack([q0, qf]), [t0, t0 + positive(duration_s, "duration_s")],
                         velocities=np.zeros((2, 3)))


class QuinticJointTrajectory(Trajectory):
    """Quintic from ``(start, v0, a0)`` to ``(goal, vf, af)`` in ``duration_s`` (per joint)."""

    space = "joint"

    def __init__(self, start: Any, goal: Any, duration_s: float,
                 start_velocity: Any = (0.0, 0.0, 0.0), goal_velocity: Any = (0.0, 0.0, 0.0),
                 start_acceleration: Any = (0.0, 0.0, 0.0), goal_acceleration: Any = (0.0, 0.0, 0.0)) -> None:
        T = positive(duration_s, "duration_s")
        q0, qf = as_vector3(start, "start"), as_vector3(goal, "goal")
        v0, vf = as_vector3(start_velocity, "start_velocity"), as_vector3(goal_velocity, "goal_velocity")
        a0 = as_vector3(start_acceleration, "start_acceleration")
        af = as_vector3(goal_acceleration, "goal_acceleration")
        m = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
        rhs = np.stack([qf - q0 - v0 * T - 0.5 * a0 * T**2, vf - v0 - a0 * T, af - a0])
        high = np.linalg.solve(m, rhs)  # (3, 3): a3, a4, a5 per joint
        self._c = np.vstack([q0, v0, 0.5 * a0, high])  # (6, 3)
        self._t = T

    @property
    def duration(self) -> float:
        return self._t

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        tc = np.clip(times, 0.0, self._t)[:, None]
        c = self._c
        pos = sum(c[i] * tc**i for i in range(6))
        vel = sum(i * c[i] * tc ** (i - 1) for i in range(1, 6))
        acc = sum(i * (i - 1) * c[i] * tc ** (i - 2) for i in range(2, 6))
        outside = ((times < 0.0) | (times > self._t))[:, None]
        return (np.asarray(pos, dtype=np.float64), np.where(outside, 0.0, vel), np.where(outside, 0.0, acc))


class TrapezoidalJointTrajectory(Trajectory):
    """Minimum-time synchronized straight line in joint space under speed/acceleration limits.

    All joints move on the line ``start + s (goal - start)``; ``s(t)`` is the trapezoidal
    profile with the tightest per-joint limit: ``rate_max = min_i v_i / |d_i|`` and
    ``acceleration_max = min_i a_i / |d_i|``. This is the time-optimal motion along that line.

    Args:
        start, goal: (3,) rad.
        velocity_max: rad/s, scalar or (3,). acceleration_max: rad/s^2, scalar or (3,).
    """

    space = "joint"

    def __init__(self, start: Any, goal: Any, velocity_max: Any, acceleration_max: Any) -> None:
        self.start, self.goal = as_vector3(start, "start"), as_vector3(goal, "goal")
        vmax = per_joint(velocity_max, "velocity_max", positive=True)
        amax = per_joint(acceleration_max, "acceleration_max", positive=True)
        d = np.abs(self.goal - self.start)
        if not np.any(d > 0.0):
            raise InputError("start and goal are equal: nothing to move")
        moving = d > 0.0
        self._scaling = TrapezoidalTimeScaling(float(np.min(vmax[moving] / d[moving])),
                                               float(np.min(amax[moving] / d[moving])))

    @property
    def duration(self) -> float:
        return self._scaling.duration

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        s, sd, sdd = self._scaling.evaluate(t)
        d = self.goal - self.start
        return self.start + s[:, None] * d, sd[:, None] * d, sdd[:, None] * d


class StepJointReference(Trajectory):
    """Set point: ``initial`` before ``step_time_s``, ``final`` from then on (rad), zero rates."""

    space = "joint"
    is_setpoint = True

    def __init__(self, initial: Any, final: Any, step_time_s: float, duration_s: float) -> None:
        self.initial, self.final = as_vector3(initial, "initial"), as_vector3(final, "final")
        self.step_time = float(step_time_s)
        self._t = positive(duration_s, "duration_s")
        if not 0.0 <= self.step_time <= self._t:
            raise ParameterError(f"step_time_s = {self.step_time} must lie in [0, duration_s = {self._t}]")

    @property
    def duration(self) -> float:
        return self._t

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        after = (times >= self.step_time)[:, None]
        pos = np.where(after, self.final, self.initial)
        return pos, np.zeros_like(pos), np.zeros_like(pos)


class PulseTrainJointReference(Trajectory):
    """Set point alternating between ``low`` and ``high`` (rad): high during the first
    ``duty`` fraction of each ``period_s``, starting at ``start_s``, for ``cycles`` periods."""

    space = "joint"
    is_setpoint = True

    def __init__(self, low: Any, high: Any, period_s: float, cycles: int, duty: float = 0.5,
                 start_s: float = 0.0, tail_s: float = 0.0) -> None:
        self.low, self.high = as_vector3(low, "low"), as_vector3(high, "high")
        self.period = positive(period_s, "period_s")
        if not 0.0 < duty < 1.0:
            raise ParameterError(f"duty must be in (0, 1), got {duty!r}")
        if cycles < 1:
            raise ParameterError(f"cycles must be >= 1, got {cycles!r}")
        self.duty, self.cycles, self.start = float(duty), int(cycles), float(start_s)
        self._t = self.start + self.cycles * self.period + float(tail_s)

    @property
    def duration(self) -> float:
        return self._t

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        rel = times - self.start
        phase = np.mod(rel, self.period) / self.period
        high = (rel >= 0.0) & (rel < self.cycles * self.period) & (phase < self.duty)
        pos = np.where(high[:, None], self.high, self.low)
        return pos, np.zeros_like(pos), np.zeros_like(pos)


__all__ = [
    "CubicJointTrajectory",
    "CubicSplineJointTrajectory",
    "PulseTrainJointReference",
    "QuinticJointTrajectory",
    "StepJointReference",
    "TrapezoidalJointTrajectory",
    "cubic_coefficients",
]
