"""Time-optimal time parameterization ("fastest") of any trajectory's path, with TOPP-RA.

A :class:`~delta_control.trajectory.base.Trajectory` is a path traced in time. Its *geometry* is
kept and its *timing* replaced by the fastest one the robot allows:

1. **Rests are kept.** Where the trajectory stands still (its speed is exactly zero: a dwell of
   the pick-and-place cycle, a hold at the end) it still does, for as long; the moving pieces
   between rests are re-timed, each from rest to rest.
2. **Each moving piece becomes a geometric path** ``x(s)``, ``s`` its arc length (m in
   Cartesian space, rad in joint space): the piece is sampled densely, knots are put every
   ``knot_spacing`` of arc length, and a cubic spline through the exact points (end tangents
   clamped to the path's) is the path from then on: it has exact derivatives ``x_s, x_ss``
   (the spline deviates from the original curve by well under a micrometre at 0.5 mm knots).
   A Cartesian path maps into joint space exactly through the kinematics:
   ``q = IK(x)``, ``q_s = J^-1 x_s``, ``q_ss = J^-1 (x_ss - Jdot(q, q_s) q_s)``.
3. **TOPP-RA** (the ``toppra`` package: reachability analysis, Pham & Pham 2018) finds the
   largest path speed ``sd(s)`` on a grid of ``s`` under, at every grid point and with the
   *interpolation* discretization (each constraint also holds at the far end of each grid
   interval, which keeps the torque between grid points close to the bound):

   * joint speed ``|q_s sd| <= joint_speed_max``, tool speed ``|x_s| sd <= cartesian_speed_max``;
   * joint acceleration ``|q_s sdd + q_ss sd^2| <= joint_acceleration_max``;
   * joint torque through the rigid inverse dynamics (the ``dynamics`` given: by default
     ``delta_sim.DeltaDynamics`` of the nominal robot, the model the feasibility check uses;
     pass the one of the robot with its payload when the plan should know the load):
     ``tau = M q_s sdd + (M q_ss + c(q, q_s)) sd^2 + G(q)``,
     ``|tau| <= torque_margin * torque_limit - f_max``, with ``f_max`` the most the joint
     friction of ``robot.friction`` can take at the speed limit (viscous + Coulomb).

4. **The profile** between grid points has constant ``sdd`` (``sd^2`` linear in ``s``), which
   is what the interpolation discretization assumes, so ``s(t)`` is piecewise quadratic and
   evaluated exactly at any time; then it is smoothed by a moving average over ``smoothing_s``
   (:class:`PathProfile`: continuous acceleration, ``smoothing_s`` longer per piece).
5. **Checked on the result.** The re-timed trajectory is sampled on the check grid (period
   ``check_dt``, 0.25 ms, a quarter of the control period) and every limit evaluated there:
   speed, acceleration, tool speed and ``|tau| + f_max <= torque_margin * torque_limit``.
   TOPP-RA only sees the grid points (between them the path's curvature, and so the torque,
   keeps changing), and the smoothing mixes neighbouring arcs: where a limit is exceeded, its
   bound is lowered at the grid points within reach of the offending samples by the ratio of
   the excess (the bounds are per grid point) and the path solved again, at most
   ``max_resolves`` times. The tests check the result independently on a 0.1 ms grid.

A path that no time scaling makes feasible is refused before any of this with the existing
errors, naming the limit, the point and by how much: a point outside the workspace
(:class:`~delta_description.errors.UnreachableError`), beyond a joint limit
(:class:`~delta_description.errors.LimitError`), too close to a singularity
(:class:`~delta_description.errors.SingularityError`), or where standing still already needs
more than the planning torque (:class:`~delta_description.errors.LimitError`).

The default torque margin, 0.85 of the limit, leaves the feedback its authority: on the
fastest pick-and-place of ``thesis_delta`` the computed-torque and MPC loops add at most ~0.2 N m
(4 % of the 5 N m) to the plan's torque on the robot as modelled, and ~0.8 N m (16 %) with the
controller's masses 20 % heavy and an unmodelled 0.5 kg payload (the plan knowing the payload);
0.85 leaves 0.75 N m. Measured by ``delta report`` (docs/thesis_reproduction.md, section 5, the
fastest cycle, with the margin sweep under model error).

The profile is smoothed (``smoothing_s``, 10 ms) because the closed loop samples it at 1 kHz:
TOPP-RA's acceleration steps, and its chattering along the velocity limit curve, left
0.023-0.032 mm at the dwell starts with computed torque (0.006-0.016 mm smoothed); it costs
10 ms per moving piece.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from delta_control.trajectory.base import Space, Trajectory, TrajectorySamples, sample_trajectory
from delta_control.trajectory.feasibility import check_trajectory, inverse_dynamics_batch
from delta_description import JOINT_NAMES, Robot
from delta_description.errors import InputError, LimitError, ParameterError, SingularityError, UnreachableError
from delta_description.validation import FloatArray, as_times

if TYPE_CHECKING:
    from delta_kinematics import DeltaKinematics

#: The word that asks for the time-optimal duration wherever a duration is accepted.
FASTEST = "fastest"
#: How far inside each target the first solve starts (fraction of the target), see ``_Bounds``.
GRID_ALLOWANCE = {"torque": 0.006, "speed": 0.001, "tool_speed": 0.001, "accel": 0.012}
#: A bound lowered after the check is lowered by the excess and this much more (fraction): the
#: check samples every ``check_dt``, and between them the excess can be a little larger.
LOWER_EXTRA = 0.004
#: Default fraction of the torque limit a time-optimal plan may use (see the module docstring).
DEFAULT_TORQUE_MARGIN = 0.85


def is_fastest(duration: Any) -> bool:
    """Whether ``duration`` is the word ``"fastest"`` (case and surrounding blanks ignored)."""
    return isinstance(duration, str) and duration.strip().lower() == FASTEST


@dataclass(frozen=True)
class TimeOptimalSettings:
    """How the fastest timing is found and checked.

    Attributes:
        torque_margin: fraction of ``limits.torque_limit_nm`` the plan may use, in (0, 1].
        speed_margin: fraction of the joint and tool speed limits the plan may use, in (0, 1].
        acceleration_margin: fraction of the joint acceleration limit, in (0, 1].
        knot_spacing_m: spline knots along a Cartesian path, m.
        knot_spacing_rad: spline knots along a joint-space path, rad.
        grid_spacing_m, grid_spacing_rad: TOPP-RA grid spacing along the path (Cartesian, joint).
        min_grid_points, max_grid_points: bounds on the TOPP-RA grid of each moving piece.
        check_dt: period of the check of the result, s.
        max_resolves: how often a piece is solved again with a lowered bound after the check.
        smoothing_s: width of the moving average that turns TOPP-RA's bang-bang path acceleration
            into ramps (:class:`PathProfile`), s; each moving piece takes that much longer. 0 =
            the raw profile.
    """

    torque_margin: float = DEFAULT_TORQUE_MARGIN
    speed_margin: float = 1.0
    acceleration_margin: float = 1.0
    knot_spacing_m: float = 0.5e-3
    knot_spacing_rad: float = 1e-3
    grid_spacing_m: float = 0.5e-3
    grid_spacing_rad: float = 1e-3
    min_grid_points: int = 100
    max_grid_points: int = 4000
    check_dt: float = 2.5e-4
    max_resolves: int = 4
    smoothing_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("torque_margin", "speed_margin", "acceleration_margin"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and 0.0 < v <= 1.0):
                raise ParameterError(f"{name} must be a fraction of the limit in (0, 1], got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("knot_spacing_m", "knot_spacing_rad", "grid_spacing_m", "grid_spacing_rad", "check_dt"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0.0):
                raise ParameterError(f"{name} must be a positive number, got {v!r}")
            object.__setattr__(self, name, float(v))
        sm = self.smoothing_s
        if isinstance(sm, bool) or not isinstance(sm, int | float) or not (math.isfinite(sm) and 0.0 <= sm <= 1.0):
            raise ParameterError(f"smoothing_s must be in [0, 1] s, got {sm!r}")
        object.__setattr__(self, "smoothing_s", float(sm))
        for name, lo in (("min_grid_points", 3), ("max_grid_points", 3), ("max_resolves", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ParameterError(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.max_grid_points < self.min_grid_points:
            raise ParameterError(f"max_grid_points = {self.max_grid_points} is below min_grid_points = "
                                 f"{self.min_grid_points}")


# ----- geometric paths ---------------------------------------------------------------------
class SplinePath:
    """A curve ``x(s)``, ``s`` in ``[0, length]`` its (spline-approximated) arc length.

    Built by :meth:`from_trajectory` from a moving piece of a trajectory, in the trajectory's
    space (``"cartesian"``: m; ``"joint"``: rad).
    """

    def __init__(self, knots_s: FloatArray, points: FloatArray, tangent_0: FloatArray, tangent_1: FloatArray,
                 space: Space) -> None:
        from scipy.interpolate import CubicSpline

        self.space: Space = space
        self.length = float(knots_s[-1])
        self._spline = CubicSpline(knots_s, points, axis=0, bc_type=((1, tangent_0), (1, tangent_1)))

    @classmethod
    def from_trajectory(cls, trajectory: Trajectory, t0: float, t1: float, knot_spacing: float) -> SplinePath:
        """The path ``trajectory`` traces over ``[t0, t1]`` (moving in between, at rest at both ends)."""
        n_dense = 4001
        t = np.linspace(t0, t1, n_dense)
        v = trajectory.evaluate(t)[1]
        speed = np.linalg.norm(v, axis=1)
        arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
        length = float(arc[-1])
        if not length > 0.0:
            raise InputError(f"the trajectory does not move between t = {t0:.4f} s and {t1:.4f} s")
        n_knots = max(8, math.ceil(length / knot_spacing)) + 1
        s_k = np.linspace(0.0, length, n_knots)
        t_k = np.interp(s_k, arc, t)
        t_k[0], t_k[-1] = t0, t1
        points = np.asarray(trajectory.evaluate(t_k)[0], dtype=np.float64)

        def tangent(at: float, towards: float) -> FloatArray:
            # direction of the chord over a tiny arc length from the end: the end tangent
            s_near = min(1e-6 * max(1.0, length), 1e-3 * length)
            tn = float(np.interp(s_near if towards > at else length - s_near, arc, t))
            d = np.asarray(trajectory.evaluate(tn)[0][0] - trajectory.evaluate(at)[0][0], dtype=np.float64)
            n = float(np.linalg.norm(d))
            return d / n if n > 0.0 else (points[1] - points[0]) / np.linalg.norm(points[1] - points[0])

        u0 = tangent(t0, t1)
        u1 = -tangent(t1, t0)
        return cls(s_k, points, u0, u1, trajectory.space)

    def evaluate(self, s: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``x, x_s, x_ss`` at path positions ``s`` (clipped into ``[0, length]``), each (N, 3)."""
        ss = np.clip(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0.0, self.length)
        sp = self._spline
        return (np.asarray(sp(ss), dtype=np.float64), np.asarray(sp(ss, 1), dtype=np.float64),
                np.asarray(sp(ss, 2), dtype=np.float64))


@dataclass(frozen=True, eq=False)
class JointPath:
    """A path in both spaces at grid points: joint ``q, q_s, q_ss`` and Cartesian ``x, x_s``."""

    s: FloatArray
    q: FloatArray
    q_s: FloatArray
    q_ss: FloatArray
    x: FloatArray
    x_s: FloatArray


def joint_path(path: SplinePath, kinematics: DeltaKinematics, s: FloatArray) -> JointPath:
    """``path`` at ``s`` mapped into joint (and Cartesian) space, exactly through the kinematics."""
    x, x_s, x_ss = path.evaluate(s)
    if path.space == "cartesian":
        q = np.asarray(kinematics.inverse(x), dtype=np.float64).reshape(-1, 3)
        q_s = np.asarray(kinematics.joint_velocity(q, x_s), dtype=np.float64).reshape(-1, 3)
        q_ss = np.asarray(kinematics.joint_acceleration(q, q_s, x_ss), dtype=np.float64).reshape(-1, 3)
        return JointPath(s, q, q_s, q_ss, x, x_s)
    p = np.asarray(kinematics.forward(x), dtype=np.float64).reshape(-1, 3)
    p_s = np.asarray(kinematics.cartesian_velocity(x, x_s), dtype=np.float64).reshape(-1, 3)
    return JointPath(s, x, x_s, x_ss, p, p_s)


# ----- the time profile ----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PathProfile:
    """``s(t)`` with constant ``sdd`` between grid points (``s_i``, ``sd_i``, times ``t_i``), optionally
    smoothed by a moving average of width ``smoothing_s``.

    The raw profile is TOPP-RA's: bang-bang, its acceleration jumping between bounds (and
    chattering along the velocity limit curve, grid interval by grid interval). Smoothed, the
    path position is the box average ``s_w(t) = (1/w) int_{t-w}^{t} s``, so ``sd_w`` and ``sdd_w``
    are the same averages of ``sd`` and ``sdd`` (exact, from the piecewise-polynomial ``s``):
    ``sdd_w`` is continuous with a jerk of at most ``|jump of sdd| / w``, and the piece takes
    ``w`` longer (it starts ``w / 2`` earlier and ends ``w / 2`` later, in the raw time).
    """

    s: FloatArray
    sd: FloatArray
    t: FloatArray
    sdd: FloatArray
    smoothing_s: float = 0.0

    @classmethod
    def from_grid(cls, s: FloatArray, sd: FloatArray, smoothing_s: float = 0.0) -> PathProfile:
        ds = np.diff(s)
        sd = np.maximum(np.asarray(sd, dtype=np.float64), 0.0)
        mean = sd[1:] + sd[:-1]
        if np.any(mean <= 0.0):
            k = int(np.argmax(mean <= 0.0))
            raise LimitError(f"time-optimal profile stands still at path position s = {s[k]:.6g} (no feasible speed)")
        dt = 2.0 * ds / mean
        sdd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)
        return cls(np.asarray(s, dtype=np.float64), sd, np.concatenate([[0.0], np.cumsum(dt)]), sdd,
                   float(smoothing_s))

    @property
    def raw_duration(self) -> float:
        """TOPP-RA's time for the piece, s."""
        return float(self.t[-1])

    @property
    def duration(self) -> float:
        return self.raw_duration + self.smoothing_s

    def _raw(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``int_0^t s``, ``s``, ``sd``, ``sdd`` of the raw profile at any ``t`` (at rest outside it)."""
        T, L = self.raw_duration, float(self.s[-1])
        tc = np.clip(t, 0.0, T)
        i = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.s.size - 2)
        tau = tc - self.t[i]
        a = self.sdd[i]
        s0, v0 = self.s[i], self.sd[i]
        sd = np.maximum(v0 + a * tau, 0.0)
        pos = np.minimum(s0 + v0 * tau + 0.5 * a * tau**2, L)
        if self._integral is None:  # pragma: no cover - set in __post_init__
            raise InputError("profile integral missing")
        integ = self._integral[i] + s0 * tau + 0.5 * v0 * tau**2 + a * tau**3 / 6.0
        before, after = t < 0.0, t > T
        integ = np.where(before, 0.0, np.where(after, self._integral[-1] + L * (t - T), integ))
        pos = np.where(before, 0.0, np.where(after, L, pos))
        sd = np.where(before | after, 0.0, sd)
        a = np.where(before | after, 0.0, a)
        return integ, pos, sd, a

    def __post_init__(self) -> None:
        dt = np.diff(self.t)
        s0, v0, a = self.s[:-1], self.sd[:-1], self.sdd
        pieces = s0 * dt + 0.5 * v0 * dt**2 + a * dt**3 / 6.0
        object.__setattr__(self, "_integral", np.concatenate([[0.0], np.cumsum(pieces)]))

    _integral: FloatArray | None = field(default=None, init=False, repr=False)

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``s, sd, sdd`` at times ``t`` from the piece's start (held outside ``[0, duration]``)."""
        tt = np.asarray(t, dtype=np.float64)
        w = self.smoothing_s
        if w <= 0.0:
            _, pos, sd, a = self._raw(tt)
            return pos, sd, a
        i1, p1, v1, _ = self._raw(tt)
        i0, p0, v0, _ = self._raw(tt - w)
        pos = np.minimum((i1 - i0) / w, float(self.s[-1]))
        return np.maximum(pos, 0.0), np.maximum((p1 - p0) / w, 0.0), (v1 - v0) / w


@dataclass(frozen=True, eq=False)
class _Piece:
    """A moving piece (``path`` and ``profile``) or a rest (``position`` for ``duration``) from ``start``."""

    start: float
    duration: float
    position: FloatArray
    path: SplinePath | None = None
    profile: PathProfile | None = None


class TimeOptimalTrajectory(Trajectory):
    """A trajectory's path at the fastest timing (see the module docstring); built by :func:`time_optimal`.

    Attributes:
        source_duration_s: the original trajectory's duration, s.
        motion_s: time spent moving, s (the TOPP-RA times plus the smoothing of each piece).
        topp_s: the sum of the raw TOPP-RA times of the moving pieces, s.
        rest_s: time at rest (the original's rests, kept), s.
        torque_margin: the fraction of the torque limit the plan used as its bound.
        resolves: how many re-solves the check of the result needed.
        grid_points: TOPP-RA grid points over all moving pieces.
    """

    def __init__(self, pieces: list[_Piece], space: Space, *, source_duration_s: float, torque_margin: float,
                 resolves: int, grid_points: int) -> None:
        self._pieces = pieces
        self._space = space
        self._t = pieces[-1].start + pieces[-1].duration
        last = pieces[-1]
        #: where the trajectory ends (and holds afterwards)
        self.end_position = (last.position if last.path is None
                             else np.asarray(last.path.evaluate(last.path.length)[0][0], dtype=np.float64))
        self.source_duration_s = source_duration_s
        self.motion_s = float(sum(p.duration for p in pieces if p.path is not None))
        #: the raw TOPP-RA time of each moving piece, s
        self.topp_moves = [p.profile.raw_duration for p in pieces if p.profile is not None]
        self.topp_s = float(sum(self.topp_moves))
        self.rest_s = float(sum(p.duration for p in pieces if p.path is None))
        self.torque_margin = torque_margin
        self.resolves = resolves
        self.grid_points = grid_points

    @property
    def space(self) -> Space:  # type: ignore[override]
        return self._space

    @property
    def duration(self) -> float:
        return self._t

    @property
    def moves(self) -> list[tuple[float, float]]:
        """``(start, end)`` times of the moving pieces, s."""
        return [(p.start, p.start + p.duration) for p in self._pieces if p.path is not None]

    @property
    def rests(self) -> list[tuple[float, float, FloatArray]]:
        """``(start, end, position)`` of the rests, s, s, m or rad."""
        return [(p.start, p.start + p.duration, p.position) for p in self._pieces if p.path is None]

    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = as_times(t)
        pos = np.tile(self.end_position, (times.size, 1))
        vel = np.zeros((times.size, 3))
        acc = np.zeros((times.size, 3))
        before = times < 0.0
        pos[before] = self._pieces[0].position
        for i, p in enumerate(self._pieces):
            last = i == len(self._pieces) - 1
            inside = (times >= p.start) & ((times <= p.start + p.duration) if last else (times < p.start + p.duration))
            if not np.any(inside):
                continue
            if p.path is None or p.profile is None:
                pos[inside] = p.position
                continue
            s, sd, sdd = p.profile.evaluate(times[inside] - p.start)
            x, x_s, x_ss = p.path.evaluate(s)
            pos[inside] = x
            vel[inside] = x_s * sd[:, None]
            acc[inside] = x_ss * (sd**2)[:, None] + x_s * sdd[:, None]
        return pos, vel, acc


# ----- splitting a trajectory at its rests --------------------------------------------------
def motion_intervals(trajectory: Trajectory, resolution_s: float = 1e-3) -> list[tuple[float, float]]:
    """The ``(start, end)`` times of the trajectory's moving pieces, rest to rest.

    Between pieces the trajectory stands still: where its speed is exactly zero (boundaries
    found by bisection to ~1e-12 s), and at the instants where it stops and goes on at once
    (an interior minimum of the speed below 1e-6 of its peak on samples ``resolution_s``
    apart: a reversal such as a pick-and-place cycle without dwell must stop there).
    """
    T = trajectory.duration
    n = max(3, math.ceil(T / resolution_s) + 1)
    t = np.linspace(0.0, T, n)

    def speed_at(times: FloatArray) -> FloatArray:
        out: FloatArray = np.linalg.norm(trajectory.evaluate(times)[1], axis=1)
        return out

    def boundary(t_rest: float, t_move: float) -> float:
        a, b = t_rest, t_move
        for _ in range(48):
            m = 0.5 * (a + b)
            if speed_at(np.array([m]))[0] > 0.0:
                b = m
            else:
                a = m
        return a

    speed = speed_at(t)
    peak = float(np.max(speed))
    if peak == 0.0:
        return []
    moving = speed > 0.0
    stop = np.zeros(n, dtype=bool)
    stop[1:-1] = (speed[1:-1] <= speed[:-2]) & (speed[1:-1] <= speed[2:]) & (speed[1:-1] < 1e-6 * peak)
    out: list[tuple[float, float]] = []
    k = 0
    while k < n:
        if not moving[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and moving[j + 1]:
            j += 1
        start = boundary(float(t[k - 1]), float(t[k])) if k > 0 else 0.0
        end = boundary(float(t[j + 1]), float(t[j])) if j + 1 < n else T
        cuts = [float(t[m]) for m in range(k + 1, j) if stop[m]]
        edges = [start, *cuts, end]
        out.extend((a, b) for a, b in itertools.pairwise(edges) if b > a)
        k = j + 1
    return out


# ----- TOPP-RA -------------------------------------------------------------------------------
class _Bounds:
    """The bounds a piece is solved for, per grid point (lowered locally by the check of the result)."""

    def __init__(self, robot: Robot, settings: TimeOptimalSettings, grid: FloatArray) -> None:
        self.grid = grid
        lim, fr = robot.limits, robot.friction
        self.friction_max_nm = fr.viscous_nm_s_per_rad * lim.joint_speed_max_rad_s + fr.coulomb_nm
        self.torque_target_nm = settings.torque_margin * lim.torque_limit_nm - self.friction_max_nm
        if self.torque_target_nm <= 0.0:
            raise LimitError(f"torque margin {settings.torque_margin:g} x limits.torque_limit_nm = "
                             f"{lim.torque_limit_nm:g} N m leaves nothing after the friction "
                             f"({self.friction_max_nm:.3g} N m)")
        self.speed_target = settings.speed_margin * lim.joint_speed_max_rad_s
        self.tool_speed_target = settings.speed_margin * lim.cartesian_speed_max_m_s
        self.accel_target = settings.acceleration_margin * lim.joint_acceleration_max_rad_s2
        # TOPP-RA bounds the grid points only: start a little inside the targets, so that the
        # check of the result usually passes at once (measured overshoots between 0.5 mm grid
        # points on the pick-and-place leg: torque 0.4 %, acceleration 0.9 %)
        n = grid.size
        self.torque = np.full(n, self.torque_target_nm * (1.0 - GRID_ALLOWANCE["torque"]))
        self.speed = np.full(n, self.speed_target * (1.0 - GRID_ALLOWANCE["speed"]))
        self.tool_speed = np.full(n, self.tool_speed_target * (1.0 - GRID_ALLOWANCE["tool_speed"]))
        self.accel = np.full(n, self.accel_target * (1.0 - GRID_ALLOWANCE["accel"]))

    def lower(self, over: dict[str, tuple[FloatArray, FloatArray]], reach: float) -> None:
        """Lower the bounds where the result exceeded them: ``over`` maps a limit to the path
        positions of the offending check samples and their peak / target ratios; every grid point
        within ``reach`` (path length) of such a sample gets its bound divided by the ratio (and
        ``LOWER_EXTRA`` more)."""
        for name, (where, ratio) in over.items():
            bound = getattr(self, name)
            lo = np.searchsorted(self.grid, where - reach, side="left")
            hi = np.searchsorted(self.grid, where + reach, side="right")
            factor = np.ones_like(bound)
            for a, b, r in zip(lo, hi, ratio, strict=True):
                factor[a:b] = np.minimum(factor[a:b], (1.0 - LOWER_EXTRA) / r)
            setattr(self, name, bound * factor)


def _constraint(jp: JointPath, dynamics: Any, bounds: _Bounds) -> Any:
    """One canonical linear constraint: rows joint acceleration (3) and torque (3), ``sd^2`` box."""
    import toppra.constraint as tc

    # tau = M (q_s sdd + q_ss sd^2) + c(q, q_s) sd^2 + G(q), and c + G = -M qdd(tau = 0): one mass
    # matrix and two forward-dynamics calls per grid point
    m = np.asarray(dynamics.mass_matrix(jp.q), dtype=np.float64).reshape(-1, 3, 3)
    zero = np.zeros_like(jp.q)
    free_moving = np.asarray(dynamics.forward(jp.q, jp.q_s, zero), dtype=np.float64).reshape(-1, 3)
    free_still = np.asarray(dynamics.forward(jp.q, zero, zero), dtype=np.float64).reshape(-1, 3)
    grav = -np.einsum("nij,nj->ni", m, free_still)
    a_tau = np.einsum("nij,nj->ni", m, jp.q_s)
    b_tau = np.einsum("nij,nj->ni", m, jp.q_ss - free_moving + free_still)
    a = np.hstack([jp.q_s, a_tau])
    b = np.hstack([jp.q_ss, b_tau])
    c = np.hstack([np.zeros_like(grav), grav])
    eye = np.eye(6)
    f = np.tile(np.vstack([eye, -eye]), (jp.s.size, 1, 1))
    half = np.hstack([np.repeat(bounds.accel[:, None], 3, axis=1), np.repeat(bounds.torque[:, None], 3, axis=1)])
    g = np.hstack([half, half])
    with np.errstate(divide="ignore"):
        sd_joint = np.min(bounds.speed[:, None] / np.abs(jp.q_s), axis=1)
        sd_tool = bounds.tool_speed / np.linalg.norm(jp.x_s, axis=1)
    x_max = np.minimum(sd_joint, sd_tool) ** 2
    xbound = np.stack([np.zeros_like(x_max), np.minimum(x_max, 1e12)], axis=1)

    class _Constraint(tc.LinearConstraint):
        def __init__(self) -> None:
            super().__init__()
            self.identical = False
            self.n_extra_vars = 0
            self.set_discretization_type(tc.DiscretizationType.Interpolation)

        def compute_constraint_params(self, path: Any, gridpoints: Any, *args: Any, **kwargs: Any) -> Any:
            return tc.canlinear_colloc_to_interpolate(a, b, c, f, g, None, xbound, gridpoints, identical=False)

    return _Constraint()


class _ToppraPath:
    """The path as toppra sees it (only its interval and dof are used: our constraint is precomputed)."""

    def __init__(self, length: float) -> None:
        self.path_interval = np.array([0.0, length])
        self.dof = 3

    def __call__(self, s: Any, order: int = 0) -> FloatArray:  # pragma: no cover - not called
        raise NotImplementedError


def _static_check(jp: JointPath, dynamics: Any, bounds: _Bounds, robot: Robot) -> None:
    """Standing still anywhere on the path must be possible within the planning torque."""
    grav = np.asarray(dynamics.gravity_torque(jp.q), dtype=np.float64).reshape(-1, 3)
    peak = np.abs(grav)
    bound = bounds.torque_target_nm
    if np.max(peak) > bound:
        k, j = (int(v) for v in np.unravel_index(int(np.argmax(peak)), peak.shape))
        raise LimitError(
            f"torque limit (limits.torque_limit_nm): holding the path still at p = "
            f"{np.round(jp.x[k], 5).tolist()} m needs {JOINT_NAMES[j]} torque {grav[k, j]:.4g} N m, more than the "
            f"planning bound {bound:.4g} N m (torque margin x {robot.limits.torque_limit_nm:g} N m - friction) "
            f"by {peak[k, j] - bound:.3g} N m: no time scaling makes this path feasible")


def path_grid(path: SplinePath, settings: TimeOptimalSettings) -> FloatArray:
    """The TOPP-RA grid along ``path``: uniform at the grid spacing (within the grid point bounds).

    Uniform, because the torque changes fastest where the tool accelerates hardest, which is on
    the straight stretches as much as in the corners: on the pick-and-place leg a grid dense only
    where the path bends (0.25 mm there, 1-2 mm elsewhere) overshot the torque between grid
    points by 0.3-0.7 %, a uniform 0.5 mm grid by 0.3 %, both at a similar cost per point.
    """
    h = settings.grid_spacing_m if path.space == "cartesian" else settings.grid_spacing_rad
    n = int(min(settings.max_grid_points, max(settings.min_grid_points, math.ceil(path.length / h) + 1)))
    return np.linspace(0.0, path.length, n)


def _solve(path: SplinePath, kinematics: DeltaKinematics, dynamics: Any, bounds: _Bounds, s: FloatArray,
           smoothing_s: float) -> PathProfile:
    import toppra.algorithm as ta

    jp = joint_path(path, kinematics, s)
    _static_check(jp, dynamics, bounds, dynamics.robot)
    algo = ta.TOPPRA([_constraint(jp, dynamics, bounds)], _ToppraPath(path.length), gridpoints=s,
                     parametrizer="ParametrizeConstAccel")
    _, sd, _ = algo.compute_parameterization(0.0, 0.0)
    if sd is None:
        raise LimitError(f"no time scaling of the path from {np.round(jp.x[0], 5).tolist()} to "
                         f"{np.round(jp.x[-1], 5).tolist()} satisfies the limits (TOPP-RA: "
                         f"{algo.problem_data.return_code})")
    return PathProfile.from_grid(s, np.asarray(sd, dtype=np.float64), smoothing_s)


def _utilization(samples: TrajectorySamples, dynamics: Any, bounds: _Bounds) -> dict[str, FloatArray]:
    """Each limit on ``samples`` relative to its target, per sample (1 = on the target)."""
    tau = inverse_dynamics_batch(dynamics, samples.joint_position, samples.joint_velocity,
                                 samples.joint_acceleration)
    return {
        "torque": np.max(np.abs(tau), axis=1) / bounds.torque_target_nm,
        "speed": np.max(np.abs(samples.joint_velocity), axis=1) / bounds.speed_target,
        "tool_speed": np.linalg.norm(samples.cartesian_velocity, axis=1) / bounds.tool_speed_target,
        "accel": np.max(np.abs(samples.joint_acceleration), axis=1) / bounds.accel_target,
    }


def time_optimal(trajectory: Trajectory, robot: Robot, kinematics: DeltaKinematics, dynamics: Any | None = None,
                 settings: TimeOptimalSettings | None = None) -> TimeOptimalTrajectory:
    """The path of ``trajectory`` at the fastest timing within the robot's limits (module docstring).

    Args:
        trajectory: any motion trajectory (not a set point); only its path and rests are used.
        robot: limits and friction; ``dynamics`` defaults to its ``delta_sim.DeltaDynamics``
            (pass the one of the robot with the payload the plan should know about).
        settings: margins, grids and the check.

    Raises:
        InputError: a set-point reference (steps cannot be re-timed) or a trajectory that never moves.
        UnreachableError, LimitError, SingularityError: the path itself is infeasible (module docstring).
    """
    if trajectory.is_setpoint:
        raise InputError("a set-point reference (step, pulse train) jumps: it has no path to re-time")
    cfg = TimeOptimalSettings() if settings is None else settings
    if dynamics is None:
        from delta_sim.dynamics import DeltaDynamics

        dynamics = DeltaDynamics(robot)
    space = trajectory.space
    # the geometry first: workspace, joint limits, singularity margin (no timing helps there)
    t_geo = np.linspace(0.0, trajectory.duration, max(2, math.ceil(trajectory.duration / 1e-3) + 1))
    try:
        check_trajectory(sample_trajectory(trajectory, kinematics, t_geo), robot, kinematics, is_setpoint=True)
    except (UnreachableError, LimitError, SingularityError) as exc:
        raise type(exc)(f"no time scaling makes this path feasible: {exc} (t: along the path as timed before "
                        "the re-timing)") from exc
    intervals = motion_intervals(trajectory)
    if not intervals:
        raise InputError("the trajectory never moves: nothing to re-time")
    knot = cfg.knot_spacing_m if space == "cartesian" else cfg.knot_spacing_rad
    pieces: list[_Piece] = []
    t_new = 0.0
    t_old = 0.0
    resolves = 0
    grid_points = 0
    for start, end in intervals:
        if start > t_old:  # a rest of the original, kept
            p_rest = np.asarray(trajectory.evaluate(start)[0][0], dtype=np.float64)
            pieces.append(_Piece(t_new, start - t_old, p_rest))
            t_new += start - t_old
        path = SplinePath.from_trajectory(trajectory, start, end, knot)
        s_grid = path_grid(path, cfg)
        h = cfg.grid_spacing_m if space == "cartesian" else cfg.grid_spacing_rad
        if float(s_grid[1] - s_grid[0]) > 4.0 * h:
            unit = "m" if space == "cartesian" else "rad"
            raise InputError(f"the moving piece from t = {start:.3f} s to {end:.3f} s is {path.length:.4g} {unit} "
                             f"long: too long to re-time at once (max_grid_points = {cfg.max_grid_points} at no more "
                             f"than 4 x {h:g} {unit} apart cover {4.0 * h * (cfg.max_grid_points - 1):.4g} {unit})")
        bounds = _Bounds(robot, cfg, s_grid)
        for attempt in range(cfg.max_resolves + 1):
            profile = _solve(path, kinematics, dynamics, bounds, s_grid, cfg.smoothing_s)
            piece = _Piece(0.0, profile.duration, path.evaluate(0.0)[0][0], path, profile)
            one = TimeOptimalTrajectory([piece], space, source_duration_s=0.0, torque_margin=cfg.torque_margin,
                                        resolves=0, grid_points=0)
            t_chk = np.linspace(0.0, one.duration, max(3, math.ceil(one.duration / cfg.check_dt) + 1))
            use = _utilization(sample_trajectory(one, kinematics, t_chk), dynamics, bounds)
            if all(float(np.max(u)) <= 1.0 + 1e-9 for u in use.values()):
                break
            if attempt == cfg.max_resolves:
                raise LimitError(f"the time-optimal plan still exceeds its bounds between grid points after "
                                 f"{cfg.max_resolves} re-solves: " + ", ".join(
                                     f"{k} at {100 * float(np.max(u)):.4g} % of its bound"
                                     for k, u in use.items() if float(np.max(u)) > 1.0 + 1e-9))
            resolves += 1
            s_chk, sd_chk, _ = profile.evaluate(t_chk)
            # the smoothing mixes what happens within ``smoothing_s``: lower the bounds that far around
            reach = float(np.max(sd_chk)) * cfg.smoothing_s + 2.0 * float(s_grid[1] - s_grid[0])
            bounds.lower({k: (s_chk[u > 1.0 + 1e-9], u[u > 1.0 + 1e-9]) for k, u in use.items()
                          if float(np.max(u)) > 1.0 + 1e-9}, reach)
        grid_points += s_grid.size
        pieces.append(_Piece(t_new, profile.duration, path.evaluate(0.0)[0][0], path, profile))
        t_new += profile.duration
        t_old = end
    if trajectory.duration > t_old:  # the final hold
        pieces.append(_Piece(t_new, trajectory.duration - t_old,
                             np.asarray(trajectory.evaluate(trajectory.duration)[0][0], dtype=np.float64)))
    return TimeOptimalTrajectory(pieces, space, source_duration_s=trajectory.duration,
                                 torque_margin=cfg.torque_margin, resolves=resolves, grid_points=grid_points)


__all__ = ["DEFAULT_TORQUE_MARGIN", "FASTEST", "JointPath", "PathProfile", "SplinePath", "TimeOptimalSettings",
           "TimeOptimalTrajectory", "is_fastest", "joint_path", "motion_intervals", "time_optimal"]
