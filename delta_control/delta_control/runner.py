"""The deterministic in-process closed loop: reference -> controller -> plant, simulated time.

Per control period ``k`` (``t_k = k dt``):

1. the plant's reading at ``t_k`` (encoder-quantized angles; a ``delta_sim.JointSample``);
2. the reference at ``t_k`` from the :class:`~delta_control.reference.ReferenceTable`,
   with ``preview_steps`` future samples for predictive controllers;
3. ``command = controller.step(t_k, reading, reference)`` -- with a measurement delay of ``d``
   periods the controller is given the reading of ``t_{k-d}`` instead (the first reading
   before that: the plant rests at its start);
4. ``plant.step(command + disturbance(t_k), dt)`` (zero-order hold over the period).

No wall clock and no threads are involved, so a run is a pure function of its inputs:
the same scenario gives bit-identical logs (solver *timings* are recorded but never used).
The log keeps the plant's true state (for the metrics) next to what the controller saw.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from delta_control.controllers.base import Controller
from delta_control.reference import ReferenceTable
from delta_control.trajectory.base import TrajectorySamples
from delta_description.errors import ParameterError
from delta_description.validation import FloatArray

if TYPE_CHECKING:
    from delta_kinematics import DeltaKinematics
    from delta_sim import DeltaPlant, JointSample

Disturbance = Callable[[float], FloatArray]


@dataclass(eq=False)
class RunLog:
    """Everything a closed-loop run produced, one row per control period.

    Attributes:
        t: (K,) s. reference: the reference samples (K rows).
        theta_true, theta_dot_true: (K, 3) the plant's true state at ``t``.
        theta_measured: (K, 3) what the controller was given.
        cartesian_true: (K, 3) tool position of the true state, m (forward kinematics).
        command: (K, 3) the controller's output (N m or V). kind: its unit kind.
        effort_nm: (K, 3) joint drive torque the plant reported for the period ending at t.
        saturated: (K, 3) bool, command clipped. fallback: (K,) bool (MPC fallback).
        solve_time_s: (K,) MPC solve wall time (NaN where no solve happened).
        iterations: (K,) solver iterations (-1 where none).
        compute_time_s: (K,) whole controller step wall time where reported (NaN elsewhere).
        dt: control period, s.
        notes: fallback notes, ``(t, note)``.
    """

    t: FloatArray
    reference: TrajectorySamples
    theta_true: FloatArray
    theta_dot_true: FloatArray
    theta_measured: FloatArray
    cartesian_true: FloatArray
    command: FloatArray
    effort_nm: FloatArray
    saturated: FloatArray
    fallback: FloatArray
    solve_time_s: FloatArray
    iterations: FloatArray
    compute_time_s: FloatArray
    kind: str
    dt: float
    notes: list[tuple[float, str]] = field(default_factory=list)


def run_closed_loop(plant: DeltaPlant, controller: Controller, table: ReferenceTable,
                    kinematics: DeltaKinematics, *, initial_theta: FloatArray | None = None,
                    initial_theta_dot: FloatArray | None = None, preview_steps: int = 0,
                    preview_stride: int = 1, disturbance: Disturbance | None = None,
                    steps: int | None = None, measurement_delay_steps: int = 0) -> RunLog:
    """Run ``controller`` on ``plant`` along ``table`` for ``steps`` periods (default: all).

    The plant is reset to ``initial_theta`` (default: the reference's first joint sample) and
    ``initial_theta_dot`` (default 0), the controller is reset, then the loop runs.
    ``measurement_delay_steps``: the controller sees each reading that many periods late.
    """
    delay = measurement_delay_steps
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ParameterError(f"measurement_delay_steps must be an integer >= 0, got {delay!r}")
    dt = table.dt
    n = len(table) if steps is None else min(int(steps), len(table))
    th0 = table.samples.joint_position[0] if initial_theta is None else np.asarray(initial_theta, float)
    td0 = np.zeros(3) if initial_theta_dot is None else np.asarray(initial_theta_dot, float)
    sample = plant.reset(th0, td0)
    controller.reset()
    theta_true = np.empty((n, 3))
    theta_dot_true = np.empty((n, 3))
    theta_meas = np.empty((n, 3))
    command = np.empty((n, 3))
    effort = np.empty((n, 3))
    saturated = np.zeros((n, 3), dtype=bool)
    fallback = np.zeros(n, dtype=bool)
    solve_time = np.full(n, np.nan)
    iterations = np.full(n, -1.0)
    compute_time = np.full(n, np.nan)
    notes: list[tuple[float, str]] = []
    kind = controller.kind
    readings: deque[JointSample] = deque(maxlen=int(delay) + 1)
    for k in range(n):
        t = k * dt
        state = plant.true_state
        theta_true[k] = state.theta
        theta_dot_true[k] = state.theta_dot
        readings.append(sample)
        seen = readings[0]
        theta_meas[k] = seen.position_rad
        effort[k] = sample.effort_nm
        ref = table.sample(k, preview_steps, preview_stride)
        cmd = controller.step(t, seen, ref)
        command[k] = cmd.value
        saturated[k] = cmd.saturated
        if cmd.fallback:
            fallback[k] = True
            if len(notes) < 50:
                notes.append((t, cmd.note))
        if cmd.solve_time_s is not None:
            solve_time[k] = cmd.solve_time_s
        if cmd.iterations is not None:
            iterations[k] = cmd.iterations
        if cmd.compute_time_s is not None:
            compute_time[k] = cmd.compute_time_s
        u = cmd.value if disturbance is None else cmd.value + disturbance(t)
        sample = plant.step(u, dt)
    cart = np.asarray(kinematics.forward(theta_true, strict=False), dtype=np.float64).reshape(-1, 3)
    ref_s = table.samples
    ref_cut = TrajectorySamples(ref_s.t[:n], ref_s.joint_position[:n], ref_s.joint_velocity[:n],
                                ref_s.joint_acceleration[:n], ref_s.cartesian_position[:n],
                                ref_s.cartesian_velocity[:n], ref_s.cartesian_acceleration[:n])
    times = np.arange(n, dtype=np.float64) * dt
    return RunLog(times, ref_cut, theta_true, theta_dot_true, theta_meas, cart, command, effort,
                  saturated, fallback, solve_time, iterations, compute_time, kind, dt, notes)


__all__ = ["Disturbance", "RunLog", "run_closed_loop"]
