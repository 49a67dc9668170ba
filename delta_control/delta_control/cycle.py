"""Motion cycles in closed loop: the fastest version of a scenario, and what a cycle achieved.

* :func:`fastest_setup` -- a scenario's trajectory replaced by its time-optimal re-timing
  (:func:`~delta_control.trajectory.time_optimal.time_optimal`), evaluated over the whole motion;
  ``delta run SCENARIO --fastest``.
* :func:`cycle_metrics` -- per rest of the reference (the dwell at the place point, the final
  arrival), the tool's error when the rest starts, and when the tool has settled at the last
  point: the *executed* cycle time, next to the planned one (for the re-timed trajectory, the
  TOPP-RA time).
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from delta_control.trajectory.base import Trajectory
from delta_control.trajectory.time_optimal import (
    DEFAULT_TORQUE_MARGIN,
    TimeOptimalSettings,
    TimeOptimalTrajectory,
    motion_intervals,
    time_optimal,
)
from delta_description import Robot
from delta_description.errors import ParameterError

if TYPE_CHECKING:
    from delta_control.runner import RunLog
    from delta_control.scenarios import ScenarioSetup
    from delta_kinematics import DeltaKinematics

#: The tool counts as arrived (settled) within this distance of the rest position, m.
ARRIVAL_TOLERANCE_M = 0.02e-3
#: Extra time the closed loop runs after a cycle's reference ends, to see it settle, s.
CYCLE_TAIL_S = 0.2
#: The MPC's prediction interval for a time-optimal reference, control periods. Such a reference
#: changes its acceleration within a few milliseconds (it switches between bounds, ramped over
#: the 10 ms smoothing); the MPC holds each predicted input for ``stride`` periods, and at its
#: default 5 (5 ms) that misses it. The fastest short pick-and-place on thesis_delta tracked at
#: 0.16 mm RMS, 0.05 mm at the dwell start with stride 5; 0.082 / 0.03 mm with 3; 0.045 / 0.023 mm
#: with 2; 0.015 / 0.0075 mm with 1 (horizon 20 -> 20 ms ahead; no solver fallback).
FASTEST_MPC_STRIDE = 1


def fastest_setup(setup: ScenarioSetup, robot: Robot, kinematics: DeltaKinematics, dynamics: Any,
                  torque_margin: float = DEFAULT_TORQUE_MARGIN) -> ScenarioSetup:
    """``setup`` with its trajectory at the time-optimal timing, evaluated over all of it.

    Raises:
        ParameterError: a set-point scenario (a step has no path to re-time).
        UnreachableError, LimitError, SingularityError: the path itself is infeasible.
    """
    if setup.trajectory.is_setpoint or setup.step is not None:
        raise ParameterError("--fastest re-times a path: it applies to the trajectory scenarios (pick-place, "
                             "thesis-circle), not to set-point steps")
    fast = time_optimal(setup.trajectory, robot, kinematics, dynamics, TimeOptimalSettings(torque_margin=torque_margin))
    return replace(setup, trajectory=fast, window=(0.0, fast.duration))


def fastest_controller_options(controller: str, options: dict[str, Any] | None) -> dict[str, Any]:
    """Controller options for a time-optimal reference: the MPC's ``stride`` defaults to
    :data:`FASTEST_MPC_STRIDE` (given options win)."""
    out = dict(options or {})
    if controller == "mpc":
        out.setdefault("stride", FASTEST_MPC_STRIDE)
    return out


def rests(trajectory: Trajectory, run_s: float) -> list[tuple[float, float]]:
    """``(start, end)`` of the trajectory's rests after its first motion, the last one until ``run_s``."""
    moves = trajectory.moves if isinstance(trajectory, TimeOptimalTrajectory) else motion_intervals(trajectory)
    out = [(a[1], b[0]) for a, b in itertools.pairwise(moves)]
    if moves:
        out.append((moves[-1][1], max(run_s, moves[-1][1])))
    return out


def cycle_metrics(log: RunLog, trajectory: Trajectory, tolerance_m: float = ARRIVAL_TOLERANCE_M) -> dict[str, Any]:
    """What a cycle achieved (JSON-ready):

    * ``planned_cycle_s``: when the reference's last motion ends (its moves and the dwells
      between them); for a re-timed trajectory also ``topp_cycle_s``, the same with the raw
      TOPP-RA time of each move (before the smoothing), and ``topp_motion_s``, the moves alone;
    * ``dwell_start_error_m``: the tool's distance from the reference at the first control tick
      of each rest (the place point's dwell, ..., the final arrival);
    * ``arrival_s``: the first tick from the end of the last motion on with the tool within
      ``tolerance_m`` of the end point (``None``: not within the run): the executed cycle time;
      ``cycle_time_ratio`` = arrival / the TOPP-RA cycle (the planned one for a fixed timing);
    * ``settled_s``: from when on the tool *stays* within ``tolerance_m`` of the end point
      (``None``: not by the end of the run). 0.02 mm is below one encoder count at the tool on
      ``thesis_delta`` (~0.03 mm): a tool resting within a count of the goal moves in and out
      of that band as the loop's integral action slowly acts on what it cannot see.
    """
    t = log.t
    err = np.linalg.norm(log.cartesian_true - log.reference.cartesian_position, axis=1)
    run_s = float(t[-1])
    intervals = rests(trajectory, run_s)
    dwell_errors: list[float] = []
    for start, _ in intervals:
        k = int(np.searchsorted(t, start - 1e-9))
        if k < t.size:
            dwell_errors.append(float(err[k]))
    planned = intervals[-1][0] if intervals else float(trajectory.duration)
    out: dict[str, Any] = {"planned_cycle_s": planned}
    reference_cycle = planned
    if isinstance(trajectory, TimeOptimalTrajectory):
        rest_between = sum(b - a for a, b in intervals[:-1])
        reference_cycle = trajectory.topp_s + rest_between
        out["topp_cycle_s"] = reference_cycle
        out["topp_motion_s"] = trajectory.topp_s
    out["dwell_start_error_m"] = dwell_errors
    out["max_dwell_start_error_m"] = max(dwell_errors) if dwell_errors else None
    final = np.asarray(log.reference.cartesian_position[-1])
    off = np.linalg.norm(log.cartesian_true - final, axis=1) > tolerance_m
    k_end = int(np.searchsorted(t, planned - 1e-9))
    inside = np.flatnonzero(~off[k_end:])
    arrival = float(t[k_end + inside[0]]) if inside.size else None
    out["arrival_s"] = arrival
    out["cycle_time_ratio"] = None if arrival is None or reference_cycle <= 0.0 else arrival / reference_cycle
    if off[-1]:
        settled: float | None = None
    else:
        last_off = np.flatnonzero(off)
        settled = float(t[last_off[-1] + 1]) if last_off.size else float(t[0])
    out["settled_s"] = settled
    return out


__all__ = ["ARRIVAL_TOLERANCE_M", "CYCLE_TAIL_S", "FASTEST_MPC_STRIDE", "cycle_metrics", "fastest_controller_options",
           "fastest_setup", "rests"]
