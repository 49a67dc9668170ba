"""A joint controller closed inside a backend's own loop (no DDS hop between measurement and command).

Over DDS, a controller in its own process answers a joint state 5-10 ms after it was measured on
the project's 2-core machines (two hops between Python processes, p99 ~25 ms), and misses some
states altogether; at 250 Hz that delay is most of the phase margin of a stiff loop. Like
``ros2_control``'s controller manager, :class:`ControlLoop` instead runs the control law in the
process that owns the joints -- the plant node, or the hardware bridge on the serial drivers --
stepping it once per joint sample the moment that sample exists; only the set-points travel over
DDS, and they are sent ahead of time and looked up by stamp (:class:`SetpointBuffer`), so their
delay does not matter.

The plant node finds :func:`make_control_loop` through the ``delta.control_loops`` entry point
(the ``pluginlib`` pattern: ``delta_sim`` does not depend on ``delta_control``).

ROS-free: set-points come in as arrays (the node converts the message).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from delta_control.controllers.base import Command, Controller
from delta_control.reference import ReferenceSample, SetpointBuffer, segment_samples
from delta_description import load_robot
from delta_description.errors import ParameterError


def build_controller(p: dict[str, Any], dt: float) -> tuple[Controller, Any]:
    """The controller (and its scenario setup) for controller-node parameters ``p``, exactly as
    ``delta run`` builds it (:func:`delta_control.scenarios.make_controller`).

    ``p`` needs ``robot``, ``model_error``, ``controller``, ``actuation``, ``scenario``,
    ``scenario_short``, ``initial_position_rad`` and ``pid_preset``, optionally ``gains_file`` (see the
    controller node).
    """
    from delta_control.scenarios import SCENARIOS, ScenarioSetup, make_controller
    from delta_control.trajectory import StepJointReference
    from delta_kinematics import DeltaKinematics

    robot = load_robot(p["robot"])
    model_robot = robot.with_mass_error(p["model_error"]) if p["model_error"] else robot
    if p["scenario"]:
        if p["scenario"] not in SCENARIOS:
            raise ParameterError(f"parameter 'scenario' = {p['scenario']!r} is not one of {sorted(SCENARIOS)}")
        setup = SCENARIOS[p["scenario"]].build(robot, DeltaKinematics.from_robot(robot), p["scenario_short"])
    else:
        q0 = np.asarray(p["initial_position_rad"], dtype=np.float64)
        setup = ScenarioSetup(StepJointReference(q0, q0, 0.0, 1.0), q0, (0.0, 0.0), mode=p["actuation"],
                              pid_preset=p["pid_preset"])
    options = None
    if p.get("gains_file"):
        from delta_control.controllers.gain_file import load_gain_file

        gf = load_gain_file(p["gains_file"])
        if gf.controller != p["controller"]:
            raise ParameterError(f"parameter 'gains_file' = {p['gains_file']!r} holds {gf.controller} gains, but the "
                                 f"controller is {p['controller']}")
        options = dict(gf.gains)
    return make_controller(p["controller"], model_robot, dt, p["actuation"], setup, options), setup


def preview_steps_needed(controller: Controller) -> int:
    """How many future samples the controller wants with each reference (the MPC's horizon; 0 else)."""
    from delta_control.controllers.mpc import MPCController

    inner = getattr(controller, "inner", controller)
    return int(inner.preview_steps_needed) if isinstance(inner, MPCController) else 0


@dataclass(frozen=True)
class LoopStatus:
    """What :meth:`ControlLoop.command` did: the command, and why it held (if it did)."""

    command: Command
    #: "" or why the hold started ("no set-point yet", "set-points silent for 0.50 s").
    reason: str

    @property
    def holding(self) -> bool:
        return bool(self.reason)


class ControlLoop:
    """A controller + its set-point stream, stepped once per joint sample (see the module docstring).

    Args:
        controller: the control law (stepped with a fixed ``dt``: call :meth:`command` once per
            sample of a fixed-rate stream, as the drivers' status frames are).
        initial_position_rad: (3,) joint angles held until the first set-point, rad.
        setpoint_timeout_s: wall time without a new set-point after which the loop holds the last
            set-point's position (zero velocity), s.
        gap_reset_s: a gap between two samples longer than this (a stalled machine, a lost
            status stream) resets the controller before the next step, s (default: 10 periods,
            at least 20 ms). Its filters and observer assume evenly spaced samples; after a gap
            their state is stale (an observer fed "commands" the drivers never applied winds up).
    """

    def __init__(self, controller: Controller, initial_position_rad: Any, setpoint_timeout_s: float,
                 gap_reset_s: float | None = None) -> None:
        if not setpoint_timeout_s > 0.0:
            raise ParameterError(f"setpoint_timeout_s must be > 0 s, got {setpoint_timeout_s!r}")
        self.controller = controller
        self.controller.reset()
        self.preview_steps = preview_steps_needed(controller)
        self.buffer = SetpointBuffer()
        self.setpoint_timeout_s = float(setpoint_timeout_s)
        self.hold_ref = ReferenceSample.hold(initial_position_rad)
        self.last_setpoint_wall_s: float | None = None
        self.gap_reset_s = max(0.02, 10.0 * controller.dt) if gap_reset_s is None else float(gap_reset_s)
        self._prev: tuple[float, np.ndarray] | None = None  # (device time s, angles) of the last step
        self._next = 0.0  # device time the next control period is due, s
        self.steps = 0
        self.resets = 0

    def add_setpoint(self, t_ns: int, offsets_ns: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                     wall_s: float) -> None:
        """One streamed set-point message: stamp (ns), point offsets (ns, first 0) and (P, 3) samples
        (:func:`~delta_control.reference.segment_samples`)."""
        self.insert_setpoint(self.prepare_setpoint(t_ns, offsets_ns, q, qd, qdd), wall_s)

    def prepare_setpoint(self, t_ns: int, offsets_ns: np.ndarray, q: np.ndarray, qd: np.ndarray,
                         qdd: np.ndarray) -> list[tuple[int, ReferenceSample]]:
        """The samples of one set-point message (pure: may run while another thread steps the loop)."""
        return segment_samples(t_ns, offsets_ns, q, qd, qdd, self.preview_steps)

    def insert_setpoint(self, samples: list[tuple[int, ReferenceSample]], wall_s: float) -> None:
        """Keep prepared samples (:meth:`prepare_setpoint`); cheap, for under the loop's lock."""
        self.buffer.add_samples(samples)
        self.last_setpoint_wall_s = wall_s

    def step(self, t_ns: int, sample: Any, wall_s: float, lookahead_s: float = 0.0) -> tuple[np.ndarray, str] | None:
        """:meth:`command` as arrays: ``(command (3,), hold reason or "")``, ``None`` if no period ended."""
        out = self.command(t_ns, sample, wall_s, lookahead_s)
        if out is None:
            return None
        return np.asarray(out.command.value, dtype=np.float64), out.reason

    def prepare(self) -> None:
        """The controller's :meth:`~delta_control.controllers.base.Controller.prepare`: what its next
        step can compute before the reading (call it after sending a command)."""
        self.controller.prepare()

    @property
    def hold_position_rad(self) -> np.ndarray:
        """(3,) joint angles the loop holds when set-points are missing, rad."""
        return np.asarray(self.hold_ref.position, dtype=np.float64)

    def setpoint_lead_s(self, t_ns: int) -> float | None:
        """How far the newest set-point is ahead of time ``t_ns``, s (``None`` before the first)."""
        newest = self.buffer.newest
        return None if newest is None else newest.t - t_ns * 1e-9

    def reference(self, t_ns: int, wall_s: float) -> tuple[ReferenceSample, str]:
        """The reference for a sample stamped ``t_ns`` and why it is a hold ("" if it is not)."""
        if self.last_setpoint_wall_s is None:
            return self.hold_ref, "no set-point yet"
        silent_s = wall_s - self.last_setpoint_wall_s
        if silent_s > self.setpoint_timeout_s:
            newest = self.buffer.newest
            if newest is not None:
                self.hold_ref = ReferenceSample.hold(newest.position)
                self.buffer = SetpointBuffer()
            return self.hold_ref, f"set-points silent for {silent_s:.2f} s"
        ref = self.buffer.at(t_ns)
        if ref is None:  # the buffer was emptied when the set-points went silent; none came since
            return self.hold_ref, f"set-points silent for {silent_s:.2f} s"
        self.buffer.prune_before(t_ns)
        return ref, ""

    def command(self, t_ns: int, sample: Any, wall_s: float, lookahead_s: float = 0.0) -> LoopStatus | None:
        """Step the controller for a joint sample; ``None`` if the sample came too early for a step.

        ``sample`` is a ``delta_sim.JointSample`` whose ``time_s`` is the time the reading was
        taken on the device's clock (the drivers' timestamp, the plant's integrated time);
        ``t_ns`` is its ROS stamp (ns) and ``wall_s`` the wall time now (s). The controllers are
        discretized for a fixed period ``dt``; a real-time stream is close to it but not exact:

        * periods are due every ``dt`` of device time; the first reading no earlier than half a
          period before the next due time is stepped at once, at its own time and with its own
          angles (freshness first: resampling onto the exact grid instead delays the reading by
          up to a period, which measured 3x worse on the emulated drivers than the jitter it
          removes); earlier readings (a stream faster than the control rate) are not stepped;
        * periods whose reading was lost are stepped first, with angles interpolated between the
          two readings around them, so the controller's filters see the time that passed -- except
          for a controller that :attr:`~delta_control.controllers.base.Controller.spans_intervals`
          (computed torque, MPC: their observer takes the real interval), stepped once on the
          reading: a loop that fell behind (readings superseded in a burst) would otherwise pay one
          step per lost period for each answer and fall further behind (measured: 6.3 ms of compute
          per reading at 1 kHz on the emulated drivers);
        * a gap longer than ``gap_reset_s`` resets the controller (its state is stale);
        * ``lookahead_s`` (s, >= 0): the command will take effect that long after the reading was
          taken (a real-time loop's delay). A controller that predicts
          (:attr:`~delta_control.controllers.base.Controller.predicts`) acts on its estimate
          carried forward by that much, with the reference for that instant (stamp + look-ahead);
          for the others it is ignored (reference at the stamp).

        Raises:
            DeltaError: the controller refused the step (e.g. a NaN measurement); the caller holds.
        """
        t_dev = float(sample.time_s)
        q = np.asarray(sample.position_rad, dtype=np.float64)
        dt = self.controller.dt
        steps: list[tuple[float, np.ndarray, int]] = []  # (device time, angles, ROS stamp)
        if self._prev is None or t_dev - self._prev[0] > self.gap_reset_s or t_dev < self._prev[0]:
            if self._prev is not None:
                self.controller.reset()
                self.resets += 1
            self._next = t_dev
        elif t_dev < self._next - 0.5 * dt:
            return None  # too early for the next period (a stream faster than the control rate)
        elif self.controller.spans_intervals:  # one step spans the time since the last one
            while self._next + 0.5 * dt <= t_dev:
                self._next += dt
        else:
            t_last, q_last = self._prev
            while self._next + 0.5 * dt <= t_dev:  # periods whose reading was lost: interpolate
                w = (self._next - t_last) / (t_dev - t_last)
                steps.append((self._next, q_last + w * (q - q_last), t_ns - round((t_dev - self._next) * 1e9)))
                self._next += dt
        steps.append((t_dev, q, t_ns))
        # the next period is due one period after this one (within half a period of the grid)
        self._next = self._next + dt if abs(self._next - t_dev) <= 0.5 * dt else t_dev + dt
        ahead_ns = 0
        if self.controller.predicts:
            self.controller.lookahead_s = max(0.0, float(lookahead_s)) if math.isfinite(lookahead_s) else 0.0
            ahead_ns = round(self.controller.lookahead_s * 1e9)
        out: LoopStatus | None = None
        for tk, qk, stamp in steps:
            ref, reason = self.reference(stamp + ahead_ns, wall_s)
            reading = sample if qk is q else replace(sample, time_s=tk, position_rad=qk)
            out = LoopStatus(self.controller.step(tk, reading, ref), reason)
            self.steps += 1
        self._prev = (t_dev, q)
        return out


def make_control_loop(p: dict[str, Any]) -> ControlLoop:
    """The ``delta.control_loops`` entry point: a :class:`ControlLoop` for plant-node parameters.

    ``p`` holds ``robot``, ``controller``, ``model_error``, ``actuation``, ``rate_hz``,
    ``initial_position_rad`` and ``setpoint_timeout_s``; the rest comes from the controller
    node's shipped defaults.
    """
    from delta_description.ros.params import load_defaults

    full = {**load_defaults("delta_control", "controller_node"), "scenario": "", "scenario_short": False, **p}
    dt = round(1e9 / float(full["rate_hz"])) * 1e-9
    controller, _ = build_controller(full, dt)
    return ControlLoop(controller, full["initial_position_rad"], float(full["setpoint_timeout_s"]))


__all__ = ["ControlLoop", "LoopStatus", "build_controller", "make_control_loop", "preview_steps_needed"]
