"""Trajectory generators (joint and Cartesian), time scalings, time-optimal re-timing and the feasibility check."""

from delta_control.trajectory.base import Trajectory, TrajectorySamples, sample_trajectory
from delta_control.trajectory.cartesian import BlendedMoves, CircleTrajectory, LinearMove, Move, PickPlaceCycle
from delta_control.trajectory.feasibility import FeasibilityReport, check_trajectory, control_grid, plan
from delta_control.trajectory.joint import (
    CubicJointTrajectory,
    CubicSplineJointTrajectory,
    PulseTrainJointReference,
    QuinticJointTrajectory,
    StepJointReference,
    TrapezoidalJointTrajectory,
    cubic_coefficients,
)

# (the function time_optimal is not re-exported: it would shadow its module's name here)
from delta_control.trajectory.time_optimal import FASTEST, TimeOptimalSettings, TimeOptimalTrajectory, is_fastest
from delta_control.trajectory.timescaling import (
    CubicTimeScaling,
    QuinticTimeScaling,
    TimeScaling,
    TrapezoidalTimeScaling,
)

__all__ = [
    "BlendedMoves",
    "CircleTrajectory",
    "CubicJointTrajectory",
    "CubicSplineJointTrajectory",
    "CubicTimeScaling",
    "FASTEST",
    "FeasibilityReport",
    "LinearMove",
    "Move",
    "PickPlaceCycle",
    "PulseTrainJointReference",
    "QuinticJointTrajectory",
    "QuinticTimeScaling",
    "StepJointReference",
    "TimeOptimalSettings",
    "TimeOptimalTrajectory",
    "TimeScaling",
    "Trajectory",
    "TrajectorySamples",
    "TrapezoidalJointTrajectory",
    "TrapezoidalTimeScaling",
    "check_trajectory",
    "control_grid",
    "cubic_coefficients",
    "is_fastest",
    "plan",
    "sample_trajectory",
]
