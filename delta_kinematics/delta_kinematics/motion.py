"""Cartesian motion (position, velocity, acceleration) to joint motion, and back.

The one place that maps a tool path sample into joint space, used by the trajectory sampler of
``delta_control`` and by the inverse kinematics node, so the in-process runner and the node
suite compute bit-for-bit the same joint set-points::

    theta      = IK(p)
    theta_dot  = J(theta)^-1 v
    theta_ddot = J(theta)^-1 (a - Jdot(theta, theta_dot) theta_dot)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from delta_description.validation import FloatArray
from delta_kinematics.kinematics import DeltaKinematics


def inverse_motion(kinematics: DeltaKinematics, position: Any, velocity: Any, acceleration: Any,
                   strict: bool = True) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Joint angles, rates and accelerations of a tool motion; ``(3,)`` or ``(N, 3)`` each.

    Args:
        position, velocity, acceleration: tool centre point in the base frame, m, m/s, m/s^2.
        strict: raise :class:`~delta_description.errors.UnreachableError` for unreachable
            points (else their rows are NaN).
    """
    theta = kinematics.inverse(position, strict=strict)
    if not strict and not np.isfinite(theta).all():
        nan = np.full_like(theta, np.nan)
        ok = np.isfinite(theta).all(axis=-1)
        if theta.ndim == 1:
            return theta, nan.copy(), nan.copy()
        v = np.asarray(velocity, dtype=np.float64)
        a = np.asarray(acceleration, dtype=np.float64)
        td, tdd = nan.copy(), nan.copy()
        if ok.any():
            td[ok] = kinematics.joint_velocity(theta[ok], v[ok])
            tdd[ok] = kinematics.joint_acceleration(theta[ok], td[ok], a[ok])
        return theta, td, tdd
    theta_dot = kinematics.joint_velocity(theta, velocity)
    theta_ddot = kinematics.joint_acceleration(theta, theta_dot, acceleration)
    return theta, theta_dot, theta_ddot


def forward_motion(kinematics: DeltaKinematics, theta: Any, theta_dot: Any, theta_ddot: Any,
                   strict: bool = True) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Tool position, velocity and acceleration of a joint motion; ``(3,)`` or ``(N, 3)`` each."""
    p = kinematics.forward(theta, strict=strict)
    v = kinematics.cartesian_velocity(theta, theta_dot)
    a = kinematics.cartesian_acceleration(theta, theta_dot, theta_ddot)
    return p, v, a


__all__ = ["forward_motion", "inverse_motion"]
