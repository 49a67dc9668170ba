"""Cartesian trajectories of the tool centre point (base frame; m, m/s, m/s^2).

* :class:`BlendedMoves` -- a start point plus straight displacements, each with its own
  smooth time scaling and start time; the displacements add, so overlapping them in time
  rounds the corners between them with a continuous velocity and acceleration.
* :class:`LinearMove` -- one straight line, rest to rest (quintic scaling by default).
* :class:`PickPlaceCycle` -- the standard cycle (25 mm up, 305 mm across, 25 mm down, and
  back) as overlapping blended moves.
* :class:`CircleTrajectory` -- the thesis circle (section 5.10: radius 100 mm, 0.5 Hz, in a
  horizontal plane about ``(0, 0, z0)``), entered and left through a smooth ramp of the
  angular rate, so it starts and ends at rest with no velocity or acceleration jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from delta_control.trajectory.base import Trajectory
from delta_control.trajectory.timescaling import QuinticTimeScaling, TimeScaling
from delta_description.errors import InputError, ParameterError
from delta_description.validation import FloatArray, as_times, as_vector3, non_negative, positive


@dataclass(frozen=True, eq=False)
class Move:
    """One straight displacement: ``displacement`` (3,) m, scaled by ``scaling`` from ``start_s``."""

    displacement: FloatArray
    scaling: TimeScaling
    start_s: float


class BlendedMoves(Trajectory):
    """``p(t) = start + sum_k d_k s_k(t - t_k)``: straight moves that may overlap in time."""

    space = "cartesian"

    def __init__(self, start: Any, moves: list[Move], end_hold_s: float = 0.0) -> None:
        self.start = as_vector3(start, "start")
        if not moves:
            raise InputError("need at least one move")
        self.moves = [Move(as_vector3(m.displacement, "move displacement"), m.scaling, float(m.start_s))
                      for m in moves]
        self._t = max(m.start_s + m.scaling.duration for m in self.moves) + non_negative(end_hold_s, "end_hold_s")

    @property
    def duration(self) -> float:
        return self._t

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        pos = np.tile(self.start, (times.size, 1))
        vel = np.zeros((times.size, 3))
        acc = np.zeros((times.size, 3))
        for m in self.moves:
            s, sd, sdd = m.scaling.evaluate(times - m.start_s)
            pos += s[:, None] * m.displacement
            vel += sd[:, None] * m.displacement
            acc += sdd[:, None] * m.displacement
        return pos, vel, acc


class LinearMove(BlendedMoves):
    """Straight line from ``start`` to ``goal`` (m), rest to rest.

    Args:
        scaling: the time scaling; default a quintic of ``duration_s``.
    """

    def __init__(self, start: Any, goal: Any, duration_s: float | None = None,
                 scaling: TimeScaling | None = None, start_time_s: float = 0.0) -> None:
        if scaling is None:
            if duration_s is None:
                raise ParameterError("LinearMove needs duration_s or a scaling")
            scaling = QuinticTimeScaling(duration_s)
        p0 = as_vector3(start, "start")
        super().__init__(p0, [Move(as_vector3(goal, "goal") - p0, scaling, start_time_s)])


class PickPlaceCycle(BlendedMoves):
    """Pick-and-place cycles: up, across, down, dwell, then back the same way.

    The horizontal move starts ``blend_s`` before the lift ends and the descent starts
    ``blend_s`` before the horizontal move ends: the corners are rounded (the path
    leaves the vertical smoothly), and velocity and acceleration stay continuous.

    Args:
        pick: (3,) start point, m (the cycle returns to it).
        direction: (3,) horizontal direction of the across move (normalized here).
        height_m: lift height (25 mm). distance_m: across distance (305 mm).
        lift_s, move_s: durations of the vertical and horizontal quintic moves.
        blend_s: overlap at each corner, 0 <= blend_s < lift_s.
        dwell_s: rest at the place point and at the end of each cycle.
        cycles: number of there-and-back cycles.
    """

    def __init__(self, pick: Any, direction: Any = (1.0, 0.0, 0.0), height_m: float = 0.025,
                 distance_m: float = 0.305, lift_s: float = 0.2, move_s: float = 0.7,
                 blend_s: float = 0.1, dwell_s: float = 0.1, cycles: int = 1) -> None:
        d = as_vector3(direction, "direction")
        d[2] = 0.0
        n = float(np.linalg.norm(d))
        if n == 0.0:
            raise ParameterError("direction must have a horizontal component")
        d /= n
        h, L = positive(height_m, "height_m"), positive(distance_m, "distance_m")
        tz, tx = positive(lift_s, "lift_s"), positive(move_s, "move_s")
        b = non_negative(blend_s, "blend_s")
        if b >= tz or b >= tx:
            raise ParameterError(f"blend_s = {b} must be shorter than lift_s = {tz} and move_s = {tx}")
        dwell = non_negative(dwell_s, "dwell_s")
        if cycles < 1:
            raise ParameterError(f"cycles must be >= 1, got {cycles!r}")
        up = np.array([0.0, 0.0, h])
        moves: list[Move] = []
        t = 0.0
        self.leg_s = 2 * tz + tx - 2 * b
        for _ in range(int(cycles)):
            for sign in (1.0, -1.0):
                moves.append(Move(up, QuinticTimeScaling(tz), t))
                moves.append(Move(sign * L * d, QuinticTimeScaling(tx), t + tz - b))
                moves.append(Move(-up, QuinticTimeScaling(tz), t + tz + tx - 2 * b))
                t += self.leg_s + dwell
        super().__init__(pick, moves)
        self.pick = as_vector3(pick, "pick")
        self.place = self.pick + L * d


class CircleTrajectory(Trajectory):
    """Horizontal circle about ``center`` with a smooth ramp in and out of the angular rate.

    The tool starts at rest at ``center + (radius, 0, 0)``. The angular rate rises from 0 to
    ``2 pi frequency`` as ``omega sigma(t / ramp_s)`` with the quintic smoothstep ``sigma``
    (so the angular acceleration starts at zero too), stays constant for ``cycles`` full
    turns, and falls back to 0 the same way. Steady tracking is evaluated over
    ``[ramp_s, ramp_s + cycles / frequency]`` (:attr:`steady_window`).

    Args:
        center: (3,) m. radius_m: 0.1 (thesis). frequency_hz: 0.5 (thesis).
        cycles: full turns at constant speed (may be fractional). ramp_s: ramp duration, s.
    """

    space = "cartesian"

    def __init__(self, center: Any, radius_m: float = 0.1, frequency_hz: float = 0.5,
                 cycles: float = 2.0, ramp_s: float = 1.0) -> None:
        self.center = as_vector3(center, "center")
        self.radius = positive(radius_m, "radius_m")
        self.frequency = positive(frequency_hz, "frequency_hz")
        self.cycles = positive(cycles, "cycles")
        self.ramp = positive(ramp_s, "ramp_s")
        self.omega = 2.0 * math.pi * self.frequency
        self.cruise_s = self.cycles / self.frequency

    @property
    def duration(self) -> float:
        return 2.0 * self.ramp + self.cruise_s

    @property
    def steady_window(self) -> tuple[float, float]:
        """Times (s) of constant angular rate: after the ramp-in, before the ramp-out."""
        return self.ramp, self.ramp + self.cruise_s

    def phase(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Angle (rad), rate (rad/s) and angular acceleration (rad/s^2) at ``t``, each (N,)."""
        times = np.clip(as_times(t), 0.0, self.duration)
        w, tr = self.omega, self.ramp
        t_out = tr + self.cruise_s

        def big_sigma(u: FloatArray) -> FloatArray:  # integral of the smoothstep, Sigma(1) = 1/2
            return u**4 * (2.5 - 3.0 * u + u**2)

        def sigma(u: FloatArray) -> FloatArray:
            return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)

        def dsigma(u: FloatArray) -> FloatArray:
            return 30.0 * u**2 * (1.0 - u) ** 2

        u_in = np.clip(times / tr, 0.0, 1.0)
        u_out = np.clip((times - t_out) / tr, 0.0, 1.0)
        ramp_in = times < tr
        ramp_out = times > t_out
        phi_cruise = w * tr * 0.5 + w * (times - tr)
        phi_end = w * tr * 0.5 + w * self.cruise_s
        phi = np.where(ramp_in, w * tr * big_sigma(u_in),
                       np.where(ramp_out, phi_end + w * tr * (u_out - big_sigma(u_out)), phi_cruise))
        rate = np.where(ramp_in, w * sigma(u_in), np.where(ramp_out, w * (1.0 - sigma(u_out)), w))
        accel = np.where(ramp_in, w * dsigma(u_in) / tr, np.where(ramp_out, -w * dsigma(u_out) / tr, 0.0))
        return phi, rate, accel

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        phi, rate, accel = self.phase(t)
        c, s = np.cos(phi), np.sin(phi)
        r = self.radius
        zeros = np.zeros_like(phi)
        pos = self.center + r * np.stack([c, s, zeros], axis=1)
        tangent = np.stack([-s, c, zeros], axis=1)
        radial = np.stack([c, s, zeros], axis=1)
        vel = r * rate[:, None] * tangent
        acc = r * accel[:, None] * tangent - r * (rate**2)[:, None] * radial
        return pos, vel, acc


__all__ = ["BlendedMoves", "CircleTrajectory", "LinearMove", "Move", "PickPlaceCycle"]
