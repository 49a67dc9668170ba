"""The controller node: joint set-points and measured joint states in, joint commands out.

Subscribes ``/delta/joint_setpoint`` (``trajectory_msgs/JointTrajectory``, sample + preview) and
``/delta/joint_states``; publishes ``/delta/joint_command`` (torques, N m) or, for the motor-mode
plant, ``/delta/motor_command`` (armature volts), as ``sensor_msgs/JointState`` effort, stamped
with the time of the joint state it answers. The control law is chosen by the ``controller``
parameter (``pid``, ``pdg``, ``ctc``, ``mpc``; built exactly as ``delta run`` builds it,
:func:`delta_control.scenarios.make_controller`).

Time: in ``lockstep`` the command for the joint state of tick ``k`` is computed only once the
set-point stamped ``t_k`` is there (the trajectory node sends it a tick ahead); a repeated joint
state (the plant re-sends while it waits) is answered with the same, cached command. In
``realtime`` every joint state is answered at once with the set-point for its stamp (the
trajectory node sends them ``lead_s`` ahead; :class:`delta_control.reference.SetpointBuffer`).
``delta sim --mode realtime`` and ``delta hw`` close the loop inside the plant node instead
(:mod:`delta_control.loop`); this node is then not started unless ``--controller-node``.

Safety: until the first set-point arrives, and whenever set-points stop for longer than
``setpoint_timeout_s``, the controller holds the last set-point position (zero velocity); it
says so in the log and on ``/diagnostics``. A malformed message is counted and dropped.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from numpy.typing import NDArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from delta_control.loop import build_controller, preview_steps_needed
from delta_control.reference import ReferenceSample, SetpointBuffer
from delta_description.errors import DeltaError, InputError
from delta_description.ros import interfaces as ifc
from delta_description.ros.cdr import decode_joint_setpoint, decode_joint_state, encode_joint_state
from delta_description.ros.convert import diagnostic_array
from delta_description.ros.params import ParamSpec, declare_parameters, load_defaults
from delta_description.ros.run import apply_realtime_priority, run_node
from delta_sim.backend import JointSample

NODE_NAME = "controller_node"
_PI = 3.141592653589793

PARAMS = [
    ParamSpec("robot", str, "the controller's robot description (its model): YAML path or packaged name"),
    ParamSpec("model_error", float, "scale every mass of the controller's model by 1 + this", min=-0.9, max=10.0),
    ParamSpec("controller", str, "control law", choices=("pid", "pdg", "ctc", "mpc")),
    ParamSpec("actuation", str, "'torque' (N m on /delta/joint_command) or 'motor' (V on /delta/motor_command)",
              choices=("torque", "motor")),
    ParamSpec("time_mode", str, "'lockstep' (answer each joint state once its set-point is there) or 'realtime'",
              choices=("lockstep", "realtime")),
    ParamSpec("rate_hz", float, "control rate, Hz (must equal the plant's)", min=10.0, max=10000.0),
    ParamSpec("initial_position_rad", list, "joint angles held until the first set-point, rad",
              min=-_PI, max=_PI, length=3),
    ParamSpec("scenario", str, "build the controller for this delta_control scenario ('' = generic)"),
    ParamSpec("scenario_short", bool, "the scenario's shortened version"),
    ParamSpec("pid_preset", str, "PID gains (thesis tables)",
              choices=("thesis_table_5_3", "thesis_table_5_5", "thesis_table_5_6")),
    ParamSpec("gains_file", str, "a gain file (written by delta tune) whose gains replace the controller's defaults "
              "('' = none; it must name this node's controller)"),
    ParamSpec("setpoint_timeout_s", float, "wall time without a set-point before the controller holds, s",
              min=0.01, max=600.0),
    ParamSpec("state_timeout_s", float, "wall time without a joint state (after the first) before the plant "
              "is reported silent, s", min=0.01, max=600.0),
    ParamSpec("spin_poll_s", float, "lockstep: after a message, poll this long for the next one (the plant's next "
              "state) before sleeping, s; skips a thread wake-up per message on the critical path; 0 = sleep at once "
              "(and always under realtime_priority: a SCHED_FIFO task's yield lets no normal task run)",
              min=0.0, max=0.01),
    ParamSpec("realtime_priority", int, "run this node (every thread, the DDS ones too) under SCHED_FIFO at this "
              "priority when the OS allows (delta sim, lockstep: the plant and the controller take turns on "
              "the critical path of every tick); 0 = normal scheduling", min=0, max=99),
]


class ControllerNode(Node):
    """One controller behind ROS topics (see the module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        p = declare_parameters(self, PARAMS, load_defaults("delta_control", NODE_NAME))
        self.params = p
        self.dt_ns = round(1e9 / p["rate_hz"])
        self.controller, setup = build_controller(p, self.dt_ns * 1e-9)
        self.controller.reset()
        self.preview_steps = preview_steps_needed(self.controller)
        self.lockstep = p["time_mode"] == "lockstep"
        #: read by the LeanSpinner that spins this node (lockstep: the next state is due within a tick);
        #: not under SCHED_FIFO (see the plant node: a real-time task's sched_yield lets no normal task run)
        self.spin_poll_s = p["spin_poll_s"] if self.lockstep and not p["realtime_priority"] else 0.0
        q0 = np.asarray(setup.initial_theta, dtype=np.float64)
        self.hold_ref = ReferenceSample.hold(q0)
        self.setpoints = SetpointBuffer()
        self.pending: tuple[int, JointSample] | None = None
        self.pending_since = 0.0
        self.last_answer: tuple[int, bytes] | None = None
        self.last_setpoint_wall = time.monotonic()
        self.holding_reported = False
        self.waiting_reported = False
        self.last_state_wall: float | None = None
        self.plant_silent = False
        self.rejected = 0
        self.fallbacks = 0
        self.pub = self.create_publisher(
            JointState, ifc.command_topic(p["actuation"]), ifc.CONTROL_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, 10)
        self.create_subscription(JointTrajectory, ifc.JOINT_SETPOINT, self._on_setpoint, ifc.CONTROL_QOS, raw=True)
        # lockstep: every state must be answered; realtime: answer the newest, drop a backlog.
        # raw: states in and commands out as CDR bytes, the per-tick fast path (delta_description.ros.cdr)
        self.create_subscription(JointState, ifc.JOINT_STATES, self._on_state,
                                 ifc.CONTROL_QOS if self.lockstep else ifc.LATEST_QOS, raw=True)
        self.create_timer(0.02, self._watchdog)
        apply_realtime_priority(self, p["realtime_priority"], whole_process=True)
        self.get_logger().info(f"controller up: {p['controller']} ({p['actuation']}), {p['time_mode']}, "
                               f"{p['rate_hz']:g} Hz")

    # ----- inputs ----------------------------------------------------------------------------
    def _drop(self, what: str, exc: Exception) -> None:
        self.rejected += 1
        self.get_logger().warn(f"dropped {what} #{self.rejected}: {exc}", throttle_duration_sec=1.0)

    def _on_setpoint(self, data: bytes) -> None:
        try:
            t_ns, offsets, q, qd, qdd = decode_joint_setpoint(data)
        except InputError as exc:
            self._drop("set-point", exc)
            return
        self.setpoints.add_segment(t_ns, offsets, q, qd, qdd, self.preview_steps)
        self.last_setpoint_wall = time.monotonic()
        if self.holding_reported:
            self.holding_reported = False
            self.get_logger().info("set-points are back")
        self._try_answer()

    def _on_state(self, data: bytes) -> None:
        try:
            t_ns, q, qd, effort = decode_joint_state(data, need="p")
        except InputError as exc:
            self._drop("joint state", exc)
            return
        self.last_state_wall = time.monotonic()
        if self.plant_silent:
            self.plant_silent = False
            self.get_logger().info("joint states are back")
            self._diagnose(DiagnosticStatus.OK, "running")
        if self.last_answer is not None and self.last_answer[0] == t_ns:
            self.pub.publish(self.last_answer[1])  # the plant re-sent: our answer was lost
            return
        q.setflags(write=False)  # decoded with need='p': present and finite, nothing to replace
        sample = JointSample(t_ns * 1e-9, q, _zero_nan(qd), _zero_nan(effort))
        if not self.lockstep:  # the set-point for this state's stamp (sent ahead by the trajectory node)
            ref = self.setpoints.at(t_ns)
            self.setpoints.prune_before(t_ns)
            self._answer(t_ns, sample, ref or self.hold_ref)
            return
        self.pending = (t_ns, sample)
        self.pending_since = time.monotonic()
        self._try_answer()

    # ----- control ---------------------------------------------------------------------------
    def _try_answer(self) -> None:
        if self.pending is None:
            return
        t_ns, sample = self.pending
        ref = self.setpoints.exact(t_ns)
        if ref is None:
            return
        self.pending = None
        self.setpoints.prune_before(t_ns)
        self._answer(t_ns, sample, ref)

    def _answer(self, t_ns: int, sample: JointSample, ref: ReferenceSample) -> None:
        try:
            cmd = self.controller.step(t_ns * 1e-9, sample, ref)
        except DeltaError as exc:
            self._drop("control step", exc)
            return
        if cmd.fallback:
            self.fallbacks += 1
            self.get_logger().warn(f"controller fallback at t = {t_ns * 1e-9:.3f} s: {cmd.note}",
                                   throttle_duration_sec=1.0)
        out = encode_joint_state(t_ns, effort=cmd.value)
        self.pub.publish(out)
        self.last_answer = (t_ns, out)
        # while the plant steps (lockstep) or the next state is on its way: the next step's
        # measurement-free part (the computed-torque model terms), off the state-to-command path
        self.controller.prepare()

    def _watchdog(self) -> None:
        now = time.monotonic()
        if (self.last_state_wall is not None and not self.plant_silent
                and now - self.last_state_wall > self.params["state_timeout_s"]):
            self.plant_silent = True
            self.get_logger().error(f"no joint state for {now - self.last_state_wall:.2f} s: plant (or hardware "
                                    "bridge) silent; no commands are sent until it is back")
            self._diagnose(DiagnosticStatus.ERROR, "plant silent: no joint states")
        if self.setpoints.newest is None and not self.holding_reported and self.lockstep:
            # Lockstep start-up: nothing moves until the first set-point arrives (the other nodes
            # may still be starting); answering with a hold here would make the run depend on
            # process start-up times.
            if now - self.last_setpoint_wall > self.params["setpoint_timeout_s"] and not self.waiting_reported:
                self.waiting_reported = True
                self.get_logger().info("waiting for the first set-point (is the trajectory node up?)")
            return
        silent = now - self.last_setpoint_wall > self.params["setpoint_timeout_s"]
        if silent and not self.holding_reported:
            self.holding_reported = True
            newest = self.setpoints.newest
            hold = newest.position if newest is not None else self.hold_ref.position
            self.hold_ref = ReferenceSample.hold(hold)
            self.get_logger().warn(f"no set-point for {self.params['setpoint_timeout_s']:g} s: holding "
                                   f"{np.round(hold, 4).tolist()} rad")
            self._diagnose(DiagnosticStatus.WARN, "set-points silent: holding")
        if self.lockstep and self.pending is not None and silent:
            t_ns, sample = self.pending
            self.pending = None
            self._answer(t_ns, sample, ReferenceSample.hold(self.hold_ref.position, t_ns * 1e-9))
        if not self.lockstep and silent:
            self.setpoints = SetpointBuffer()  # realtime: answer with the hold reference

    def _diagnose(self, level: int, message: str) -> None:
        self.pub_diag.publish(diagnostic_array(
            self.get_clock().now().to_msg(), "delta: controller", "delta_control", level, message,
            [("dropped", self.rejected), ("fallbacks", self.fallbacks)]))


def _zero_nan(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a`` with NaN (an absent JointState field) as 0; ``a`` itself, read-only, when it has none: the
    per-tick path, where ``np.nan_to_num`` and the copy ``JointSample`` then makes cost ~15 us."""
    if not np.isfinite(a).all():
        a = np.nan_to_num(a)
    a.setflags(write=False)
    return a


def main(argv: list[str] | None = None) -> int:
    """Console script ``delta_controller_node``."""
    return run_node(NODE_NAME, ControllerNode, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
