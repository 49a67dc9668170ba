"""The trajectory family: time functions in joint or Cartesian space, and their samples.

A :class:`Trajectory` is a pure function of time in its own space (``space == "joint"``:
shoulder angles in rad; ``space == "cartesian"``: tool centre point in the base frame, m).
:func:`sample_trajectory` evaluates it at many times at once and maps it into the other
space through ``delta_kinematics`` (forward kinematics and the Jacobians for joint
trajectories; inverse kinematics, ``J^-1 v`` and ``J^-1 (a - Jdot theta_dot)`` for Cartesian
ones), so every trajectory yields position, velocity and acceleration in both spaces.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np

from delta_description.errors import InputError, UnreachableError
from delta_description.validation import FloatArray, as_times

if TYPE_CHECKING:
    from delta_kinematics import DeltaKinematics

Space = Literal["joint", "cartesian"]


class Trajectory(ABC):
    """A trajectory of the three shoulder joints or of the tool centre point.

    Subclasses set :attr:`space` and implement :meth:`evaluate`. ``is_setpoint`` marks
    references that jump (steps, pulse trains): they are set points for a regulator, not
    motions to track, so the speed/acceleration/torque checks of the feasibility test do
    not apply to them (positions are still checked).
    """

    space: ClassVar[Space]
    is_setpoint: ClassVar[bool] = False

    @property
    @abstractmethod
    def duration(self) -> float:
        """End time, s (the trajectory holds its final value afterwards)."""

    @abstractmethod
    def evaluate(self, t: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration at times ``t`` (scalar or (N,), s); each (N, 3).

        Units: rad, rad/s, rad/s^2 for joint trajectories; m, m/s, m/s^2 for Cartesian ones.
        """


@dataclass(frozen=True, eq=False)
class TrajectorySamples:
    """A trajectory evaluated at N times, in both spaces. All arrays (N, 3) except ``t`` (N,).

    Attributes:
        t: sample times, s.
        joint_position, joint_velocity, joint_acceleration: rad, rad/s, rad/s^2.
        cartesian_position, cartesian_velocity, cartesian_acceleration: tool centre point
            in the base frame, m, m/s, m/s^2.
    """

    t: FloatArray
    joint_position: FloatArray
    joint_velocity: FloatArray
    joint_acceleration: FloatArray
    cartesian_position: FloatArray
    cartesian_velocity: FloatArray
    cartesian_acceleration: FloatArray

    def __len__(self) -> int:
        return int(self.t.shape[0])


def sample_trajectory(trajectory: Trajectory, kinematics: DeltaKinematics, t: Any) -> TrajectorySamples:
    """Evaluate ``trajectory`` at times ``t`` (s) in joint and Cartesian space (vectorized).

    Raises:
        UnreachableError: a Cartesian sample has no inverse kinematics solution; the message
            names the time and the point.
    """
    times = as_times(t)
    pos, vel, acc = trajectory.evaluate(times)
    if trajectory.space == "joint":
        theta, theta_dot, theta_ddot = pos, vel, acc
        p = np.asarray(kinematics.forward(theta, strict=False), dtype=np.float64).reshape(-1, 3)
        bad = ~np.all(np.isfinite(p), axis=1)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise UnreachableError(
                f"joint trajectory sample at t = {times[k]:.4f} s, theta = {theta[k].tolist()} rad has "
                "no forward kinematics solution (forearms cannot close the loop)")
        if trajectory.is_setpoint:
            v = np.zeros_like(p)
            a = np.zeros_like(p)
        else:
            v = np.asarray(kinematics.cartesian_velocity(theta, theta_dot), dtype=np.float64).reshape(-1, 3)
            a = np.asarray(kinematics.cartesian_acceleration(theta, theta_dot, theta_ddot),
                           dtype=np.float64).reshape(-1, 3)
    elif trajectory.space == "cartesian":
        p, v, a = pos, vel, acc
        theta = np.asarray(kinematics.inverse(p, strict=False), dtype=np.float64).reshape(-1, 3)
        bad = ~np.all(np.isfinite(theta), axis=1)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise UnreachableError(
                f"workspace limit: Cartesian trajectory sample at t = {times[k]:.4f} s, p = "
                f"{np.round(p[k], 6).tolist()} m is outside the reachable workspace "
                f"({int(np.sum(bad))} of {bad.size} samples unreachable)")
        theta_dot = np.asarray(kinematics.joint_velocity(theta, v), dtype=np.float64).reshape(-1, 3)
        theta_ddot = np.asarray(kinematics.joint_acceleration(theta, theta_dot, a),
                                dtype=np.float64).reshape(-1, 3)
    else:  # pragma: no cover - guarded by the ABC
        raise InputError(f"unknown trajectory space {trajectory.space!r}")
    return TrajectorySamples(times, theta, theta_dot, theta_ddot, p, v, a)


__all__ = ["Space", "Trajectory", "TrajectorySamples", "sample_trajectory"]
