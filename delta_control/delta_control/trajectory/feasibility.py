"""Acceptance test of a sampled trajectory against the robot's limits.

:func:`check_trajectory` checks, in this order, and raises on the first violated limit with
a message naming the limit, where (time, sample index, joint or axis) and by how much:

1. workspace -- every sample has an inverse/forward kinematics solution
   (:class:`~delta_description.errors.UnreachableError`, raised while sampling);
2. joint limits ``[joint_min_rad, joint_max_rad]`` (:class:`LimitError`);
3. singularity margin ``>= min_inverse_condition`` (:class:`SingularityError`);
4. joint speed ``<= joint_speed_max_rad_s``, joint acceleration
   ``<= joint_acceleration_max_rad_s2``, tool speed ``<= cartesian_speed_max_m_s``
   (:class:`LimitError`);
5. through inverse dynamics of the nominal robot, ``|tau| <= torque_limit_nm``
   (:class:`LimitError`).

Set points (steps, pulse trains) only go through 1-3: their jumps are not motions.

The torque check finds the exact peak ``max |tau|`` over every sample without running the
inverse dynamics (~50 us a row in Python) on all of them (:func:`peak_torque`): ``tau = M(theta)
theta_ddot + h(theta, theta_dot)``, and ``M`` and ``h`` are smooth along a motion while
``theta_ddot`` may jump (trapezoids, pick-place corners, TOPP-RA's bang-bang). So ``M`` and ``h``
are computed on every ``stride``-th sample only (~5 ms apart; the first two and last two always),
interpolated linearly in between and multiplied with the *exact* ``theta_ddot`` of every sample;
each sample gets a bound of that interpolation's error from the second differences of ``M`` and
``h`` (see :data:`TORQUE_BOUND_FACTOR`), and the inverse dynamics runs on every sample whose
estimate plus bound reaches the largest torque computed exactly so far. The peak, its sample and
joint, hence the verdict and the refusal message, are those of the check on every sample
(``torque_stride=1``; the tests compare the two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from delta_control.trajectory.base import Trajectory, TrajectorySamples, sample_trajectory
from delta_description import JOINT_NAMES, Robot
from delta_description.errors import InputError, LimitError, SingularityError
from delta_description.validation import FloatArray, positive

if TYPE_CHECKING:
    from delta_kinematics import DeltaKinematics


@dataclass(frozen=True)
class FeasibilityReport:
    """Peak values of an accepted trajectory and the limits they were checked against."""

    peak_joint_speed_rad_s: float
    peak_joint_acceleration_rad_s2: float
    peak_cartesian_speed_m_s: float
    min_singularity_margin: float
    peak_torque_nm: float | None
    torque_limit_nm: float

    @property
    def torque_utilization(self) -> float | None:
        """peak torque / torque limit (None when torques were not checked)."""
        return None if self.peak_torque_nm is None else self.peak_torque_nm / self.torque_limit_nm


def inverse_dynamics_batch(dynamics: Any, theta: FloatArray, theta_dot: FloatArray,
                           theta_ddot: FloatArray) -> FloatArray:
    """``dynamics.inverse`` over (N, 3) rows (vectorized if the model supports it)."""
    try:
        tau = np.asarray(dynamics.inverse(theta, theta_dot, theta_ddot), dtype=np.float64)
        if tau.shape == theta.shape:
            return tau
    except (ValueError, TypeError):
        pass
    return np.stack([np.asarray(dynamics.inverse(theta[k], theta_dot[k], theta_ddot[k]), dtype=np.float64)
                     for k in range(theta.shape[0])])


#: Spacing of the samples ``M`` and ``h`` are computed on by the torque check, s (at 1 kHz the
#: check then costs about a fifth of the inverse dynamics on every sample).
TORQUE_COARSE_SPACING_S = 0.005

#: Safety factor on the interpolation error bound ``w (1 - w) H^2 / 2 max|f''|`` (``H`` the coarse
#: spacing, ``w`` the position in it, ``f`` an element of ``M`` or ``h``), ``max|f''|`` taken as
#: the largest second difference of ``f`` at the interval's two nodes and their outer neighbours.
#: A smooth ``f`` needs a factor near 1 (``f''`` changes little over 3 H: lines, circles,
#: pick-place cycles, splines and TOPP-RA's smoothed profiles needed 1.0-1.4). Where
#: ``theta_ddot`` jumps, ``h`` has a kink (its slope jumps by ``J``) inside an interval: the error
#: there is up to ``J H w (1 - w)`` while the neighbouring second differences may be only
#: ``J / (2 H)``, which needs a factor 4; random trapezoids within the speed and acceleration
#: limits needed up to 5.0 (both robots, 0.5-2 ms periods), TOPP-RA unsmoothed 4.1. 16 keeps
#: three times that; it costs little (a smooth peak's candidates grow as its square root).
TORQUE_BOUND_FACTOR = 16.0


def torque_stride_for(samples: TrajectorySamples) -> int:
    """The stride :func:`check_trajectory` computes ``M`` and ``h`` with by default: samples
    :data:`TORQUE_COARSE_SPACING_S` apart at the samples' mean period (1, every sample, from a
    7.5 ms period on, or for fewer than two samples)."""
    t = samples.t
    if t.shape[0] < 2 or not t[-1] > t[0]:
        return 1
    dt = float(t[-1] - t[0]) / (t.shape[0] - 1)
    return max(1, round(TORQUE_COARSE_SPACING_S / dt))


def _exact_peak(tau: FloatArray) -> tuple[float, int, int]:
    """``(max |tau|, row, joint)``, the first in row-major order of the maxima (as np.argmax)."""
    if tau.size == 0:
        return 0.0, 0, 0
    mag = np.abs(tau)
    k, j = (int(v) for v in np.unravel_index(int(np.argmax(mag)), mag.shape))
    return float(mag[k, j]), k, j


def _interval_curvature(f: FloatArray, tc: FloatArray) -> FloatArray:
    """Per coarse interval ``[tc_i, tc_i+1]``, the largest ``|f''|`` estimated by the second
    differences of ``f`` (``(m, ...)`` at the ``m >= 3`` times ``tc``) at nodes ``i - 1 .. i + 2``."""
    h1 = (tc[1:-1] - tc[:-2]).reshape((-1,) + (1,) * (f.ndim - 1))
    h2 = (tc[2:] - tc[1:-1]).reshape(h1.shape)
    d2 = np.abs(2.0 * ((f[2:] - f[1:-1]) / h2 - (f[1:-1] - f[:-2]) / h1) / (h1 + h2))  # nodes 1 .. m-2
    nodes = np.concatenate([d2[:1], d2[:1], d2, d2[-1:], d2[-1:]])  # nodes -1 .. m (edge values)
    m = f.shape[0]
    return np.asarray(np.maximum.reduce([nodes[0:m - 1], nodes[1:m], nodes[2:m + 1], nodes[3:m + 2]]))


def coarse_nodes(n: int, stride: int) -> NDArray[np.intp]:
    """The samples :func:`peak_torque` computes ``M`` and ``h`` on: every ``stride``-th of ``n``,
    the last, and the second and last but one (an interval's curvature is estimated from the second
    differences at its ends, which the first and last sample do not have: with those two, an
    acceleration jump in the first or last ``stride`` samples still shows in one)."""
    return np.unique(np.concatenate([np.arange(0, n, stride), [1, n - 2, n - 1]])).astype(np.intp)


def peak_torque(dynamics: Any, samples: TrajectorySamples, stride: int = 1) -> tuple[float, int, int]:
    """The inverse dynamics' peak ``max |tau|`` over every sample, N m, with its sample and joint
    (``(peak, k, j)``, the first of equal maxima in (sample, joint) order).

    ``stride == 1`` (or a ``dynamics`` without ``mass_and_bias(theta, theta_dot) -> (M, h)``
    with ``inverse = M theta_ddot + h``, or too few samples): the inverse dynamics of every
    sample. Otherwise the same result from ``M`` and ``h`` on every ``stride``-th sample and the
    inverse dynamics of the samples that may hold the peak (module doc).
    """
    th, thd, thdd, t = samples.joint_position, samples.joint_velocity, samples.joint_acceleration, samples.t
    n = th.shape[0]
    mass_and_bias = getattr(dynamics, "mass_and_bias", None)
    if stride <= 1 or n <= 2 * stride or not callable(mass_and_bias):
        return _exact_peak(inverse_dynamics_batch(dynamics, th, thd, thdd))
    c = coarse_nodes(n, stride)
    m = c.shape[0]
    mm, hh = np.empty((m, 3, 3)), np.empty((m, 3))
    for i, k in enumerate(c.tolist()):
        mk, hk = mass_and_bias(th[k], thd[k])
        mm[i], hh[i] = mk, hk
    tau_c = np.einsum("nij,nj->ni", mm, thdd[c]) + hh
    tau0 = np.asarray(dynamics.inverse(th[0], thd[0], thdd[0]), dtype=np.float64)
    if not np.allclose(tau0, tau_c[0], rtol=1e-9, atol=1e-12):  # not inverse = M theta_ddot + h
        return _exact_peak(inverse_dynamics_batch(dynamics, th, thd, thdd))
    tc = t[c]
    seg = np.minimum(np.searchsorted(c, np.arange(n), side="right") - 1, m - 2)  # interval of each sample
    span = np.diff(tc)
    w = (t - tc[seg]) / span[seg]
    m_hat = mm[seg] + w[:, None, None] * (mm[seg + 1] - mm[seg])
    h_hat = hh[seg] + w[:, None] * (hh[seg + 1] - hh[seg])
    tau_hat = np.einsum("nij,nj->ni", m_hat, thdd) + h_hat
    scale = (TORQUE_BOUND_FACTOR * 0.5 * w * (1.0 - w) * span[seg] ** 2)[:, None]
    bound = scale * (np.einsum("nij,nj->ni", _interval_curvature(mm, tc)[seg], np.abs(thdd))
                     + _interval_curvature(hh, tc)[seg])
    best = float(np.max(np.abs(tau_c)))
    upper = np.max(np.abs(tau_hat) + bound, axis=1) + 1e-9 * max(best, 1e-3)  # + rounding
    upper[c] = -np.inf  # exact already
    order = np.argsort(-upper, kind="stable")
    rows, taus = [c], [tau_c]
    pos, batch = 0, 16
    while pos < n and upper[order[pos]] >= best:
        idx = order[pos:pos + batch]
        idx = idx[upper[idx] >= best]
        tau_b = inverse_dynamics_batch(dynamics, th[idx], thd[idx], thdd[idx])
        rows.append(idx)
        taus.append(tau_b)
        best = max(best, float(np.max(np.abs(tau_b))))
        pos += batch
    all_rows = np.concatenate(rows)
    keep = np.argsort(all_rows, kind="stable")
    _, r, j = _exact_peak(np.concatenate(taus)[keep])
    k = int(all_rows[keep][r])
    tau_k = np.asarray(dynamics.inverse(th[k], thd[k], thdd[k]), dtype=np.float64)  # as the full check has it
    return float(abs(tau_k[j])), k, j


def _where(samples: TrajectorySamples, k: int) -> str:
    return f"t = {samples.t[k]:.4f} s (sample {k})"


def _check_peak(values: FloatArray, limit: float, samples: TrajectorySamples, what: str,
                limit_name: str, unit: str, per_joint: bool) -> float:
    """Raise LimitError if max |values| exceeds limit; return the peak."""
    mag = np.abs(values) if per_joint else values
    peak = float(np.max(mag)) if mag.size else 0.0
    if peak > limit * (1.0 + 1e-9):
        idx = np.unravel_index(int(np.argmax(mag)), mag.shape)
        _refuse(peak, limit, samples, int(idx[0]), int(idx[1]) if per_joint else None, what, limit_name, unit)
    return peak


def _refuse(peak: float, limit: float, samples: TrajectorySamples, k: int, joint: int | None, what: str,
            limit_name: str, unit: str) -> NoReturn:
    who = "" if joint is None else f"{JOINT_NAMES[joint]} "
    raise LimitError(
        f"{limit_name} exceeded: {who}{what} = {peak:.6g} {unit} at {_where(samples, k)} > "
        f"limit {limit:.6g} {unit} by {peak - limit:.4g} {unit} ({100.0 * (peak / limit - 1.0):.3g} %)")


def check_trajectory(samples: TrajectorySamples, robot: Robot, kinematics: DeltaKinematics,
                     dynamics: Any | None = None, *, is_setpoint: bool = False,
                     torque_stride: int | None = None) -> FeasibilityReport:
    """Check ``samples`` against ``robot.limits``; raise the first violation (see module doc).

    Args:
        samples: the trajectory sampled in both spaces.
        robot: supplies the limits.
        kinematics: for the singularity margin.
        dynamics: a ``delta_sim.DeltaDynamics`` of the *nominal* robot for the torque check
            (``None``: torques not checked).
        is_setpoint: only positions are checked (workspace, joint limits, singularity).
        torque_stride: the torque check computes ``M`` and ``h`` on every ``torque_stride``-th
            sample (:func:`peak_torque`; the same verdict and peak); 1: the inverse dynamics of
            every sample; ``None``: :func:`torque_stride_for` the samples.
    """
    lim = robot.limits
    th = samples.joint_position
    lo, hi = lim.joint_min_rad, lim.joint_max_rad
    below, above = lo - th, th - hi
    excess = np.maximum(below, above)
    if np.any(excess > 0.0):
        k, j = (int(v) for v in np.unravel_index(int(np.argmax(excess)), excess.shape))
        v = float(th[k, j])
        name, bound = ("joint_min_rad", lo) if v < lo else ("joint_max_rad", hi)
        raise LimitError(
            f"joint limit exceeded: {JOINT_NAMES[j]} = {v:.6g} rad ({math.degrees(v):.4g} deg) at "
            f"{_where(samples, k)}, p = {np.round(samples.cartesian_position[k], 5).tolist()} m, is outside "
            f"limits.{name} = {bound:.6g} rad by {abs(v - bound):.4g} rad ({math.degrees(abs(v - bound)):.3g} deg)")
    margin = np.asarray(kinematics.singularity_margin(th), dtype=np.float64).reshape(-1)
    k = int(np.argmin(margin))
    if margin[k] < lim.min_inverse_condition:
        raise SingularityError(
            f"singularity margin too small: {float(margin[k]):.4g} at {_where(samples, k)}, "
            f"p = {np.round(samples.cartesian_position[k], 5).tolist()} m, theta = "
            f"{np.round(th[k], 5).tolist()} rad is below limits.min_inverse_condition = "
            f"{lim.min_inverse_condition:.4g} by {lim.min_inverse_condition - float(margin[k]):.3g}")
    min_margin = float(margin[k])
    if is_setpoint:
        return FeasibilityReport(0.0, 0.0, 0.0, min_margin, None, lim.torque_limit_nm)
    w = _check_peak(samples.joint_velocity, lim.joint_speed_max_rad_s, samples, "speed",
                    "joint speed limit (limits.joint_speed_max_rad_s)", "rad/s", True)
    a = _check_peak(samples.joint_acceleration, lim.joint_acceleration_max_rad_s2, samples, "acceleration",
                    "joint acceleration limit (limits.joint_acceleration_max_rad_s2)", "rad/s^2", True)
    v = _check_peak(np.linalg.norm(samples.cartesian_velocity, axis=1), lim.cartesian_speed_max_m_s, samples,
                    "tool speed", "Cartesian speed limit (limits.cartesian_speed_max_m_s)", "m/s", False)
    peak_tau = None
    if dynamics is not None:
        if torque_stride is None:
            torque_stride = torque_stride_for(samples)
        elif isinstance(torque_stride, bool) or not (isinstance(torque_stride, int) and torque_stride >= 1):
            raise InputError(f"torque_stride must be an integer >= 1 (1: every sample), got {torque_stride!r}")
        peak_tau, k, j = peak_torque(dynamics, samples, torque_stride)
        if peak_tau > lim.torque_limit_nm * (1.0 + 1e-9):
            _refuse(peak_tau, lim.torque_limit_nm, samples, k, j, "torque (inverse dynamics)",
                    "torque limit (limits.torque_limit_nm)", "N m")
    return FeasibilityReport(w, a, v, min_margin, peak_tau, lim.torque_limit_nm)


def control_grid(duration_s: float, dt: float) -> FloatArray:
    """Times ``k dt`` for ``k = 0..ceil(duration / dt)``, s."""
    n = math.ceil(positive(duration_s, "duration_s") / positive(dt, "dt") - 1e-9) + 1
    return np.arange(n, dtype=np.float64) * float(dt)


def plan(trajectory: Trajectory, robot: Robot, kinematics: DeltaKinematics, dt: float,
         dynamics: Any | None = None, duration_s: float | None = None,
         torque_stride: int | None = None) -> tuple[TrajectorySamples, FeasibilityReport]:
    """Sample ``trajectory`` on the control grid (period ``dt``) and check it
    (``torque_stride``: as :func:`check_trajectory`'s).

    Returns the samples and the feasibility report; raises on the first violated limit.
    """
    t = control_grid(trajectory.duration if duration_s is None else duration_s, dt)
    samples = sample_trajectory(trajectory, kinematics, t)
    report = check_trajectory(samples, robot, kinematics, dynamics, is_setpoint=trajectory.is_setpoint,
                              torque_stride=torque_stride)
    return samples, report


__all__ = ["TORQUE_BOUND_FACTOR", "TORQUE_COARSE_SPACING_S", "FeasibilityReport", "check_trajectory", "control_grid",
           "inverse_dynamics_batch", "peak_torque", "plan", "torque_stride_for"]
