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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from delta_control.trajectory.base import Trajectory, TrajectorySamples, sample_trajectory
from delta_description import JOINT_NAMES, Robot
from delta_description.errors import LimitError, SingularityError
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


def _where(samples: TrajectorySamples, k: int) -> str:
    return f"t = {samples.t[k]:.4f} s (sample {k})"


def _check_peak(values: FloatArray, limit: float, samples: TrajectorySamples, what: str,
                limit_name: str, unit: str, per_joint: bool) -> float:
    """Raise LimitError if max |values| exceeds limit; return the peak."""
    mag = np.abs(values) if per_joint else values
    peak = float(np.max(mag)) if mag.size else 0.0
    if peak > limit * (1.0 + 1e-9):
        idx = np.unravel_index(int(np.argmax(mag)), mag.shape)
        k = int(idx[0])
        who = f"{JOINT_NAMES[int(idx[1])]} " if per_joint else ""
        raise LimitError(
            f"{limit_name} exceeded: {who}{what} = {peak:.6g} {unit} at {_where(samples, k)} > "
            f"limit {limit:.6g} {unit} by {peak - limit:.4g} {unit} ({100.0 * (peak / limit - 1.0):.3g} %)")
    return peak


def check_trajectory(samples: TrajectorySamples, robot: Robot, kinematics: DeltaKinematics,
                     dynamics: Any | None = None, *, is_setpoint: bool = False) -> FeasibilityReport:
    """Check ``samples`` against ``robot.limits``; raise the first violation (see module doc).

    Args:
        samples: the trajectory sampled in both spaces.
        robot: supplies the limits.
        kinematics: for the singularity margin.
        dynamics: a ``delta_sim.DeltaDynamics`` of the *nominal* robot for the torque check
            (``None``: torques not checked).
        is_setpoint: only positions are checked (workspace, joint limits, singularity).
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
        tau = inverse_dynamics_batch(dynamics, th, samples.joint_velocity, samples.joint_acceleration)
        peak_tau = _check_peak(tau, lim.torque_limit_nm, samples, "torque (inverse dynamics)",
                               "torque limit (limits.torque_limit_nm)", "N m", True)
    return FeasibilityReport(w, a, v, min_margin, peak_tau, lim.torque_limit_nm)


def control_grid(duration_s: float, dt: float) -> FloatArray:
    """Times ``k dt`` for ``k = 0..ceil(duration / dt)``, s."""
    n = math.ceil(positive(duration_s, "duration_s") / positive(dt, "dt") - 1e-9) + 1
    return np.arange(n, dtype=np.float64) * float(dt)


def plan(trajectory: Trajectory, robot: Robot, kinematics: DeltaKinematics, dt: float,
         dynamics: Any | None = None, duration_s: float | None = None) -> tuple[TrajectorySamples, FeasibilityReport]:
    """Sample ``trajectory`` on the control grid (period ``dt``) and check it.

    Returns the samples and the feasibility report; raises on the first violated limit.
    """
    t = control_grid(trajectory.duration if duration_s is None else duration_s, dt)
    samples = sample_trajectory(trajectory, kinematics, t)
    report = check_trajectory(samples, robot, kinematics, dynamics, is_setpoint=trajectory.is_setpoint)
    return samples, report


__all__ = ["FeasibilityReport", "check_trajectory", "control_grid", "inverse_dynamics_batch", "plan"]
