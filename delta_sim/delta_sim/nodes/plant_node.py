"""The plant node: :class:`delta_sim.DeltaPlant` behind ROS topics.

Subscribes the joint command (``/delta/joint_command`` torques, or ``/delta/motor_command``
volts in motor mode), publishes ``/delta/joint_states`` (measured), ``/delta/ee_position``
(forward kinematics of the measured angles), ``/diagnostics`` and, in lockstep mode, ``/clock``.

Time modes (parameter ``time_mode``):

* ``lockstep`` -- the plant owns simulated time ``t_k = k dt`` (integer nanoseconds). It
  publishes ``/clock`` and the joint state for ``t_k`` and advances to ``t_{k+1}`` only when the
  command stamped ``t_k`` has arrived; commands with any other stamp are counted and ignored.
  While it waits it re-sends state ``k`` every ``resend_period_s`` (a sample sent before a
  subscriber matched is lost with volatile QoS) and, past ``command_timeout_s``, reports the
  controller silent on ``/diagnostics``; simulated time stays frozen, so the robot holds.
* ``realtime`` -- a wall-clock timer steps the plant by the measured elapsed time with the
  latest command, as hardware would. A command older than ``command_timeout_s`` (or none) makes
  the plant hold: :class:`delta_sim.hold.HoldLaw` about the position where commands stopped.

A command that is malformed (wrong names, NaN) is rejected and counted; the plant never applies it.

In-loop control (parameter ``controller``, realtime only; what ``delta sim --mode realtime`` and
``delta hw`` do): the node closes the loop itself with a :mod:`delta_control.loop` controller
(found through the ``delta.control_loops`` entry point), stepped on every joint sample the moment
it exists, with the set-points of ``/delta/joint_setpoint`` looked up by the sample's stamp; it
publishes the command it applies on the command topic (for recorders) instead of subscribing it.
No DDS hop lies between measurement and command. When set-points stop for
``setpoint_timeout_s`` it holds the last set-point's position (reported on ``/diagnostics``).

Backends (parameter ``backend``): ``sim`` is :class:`delta_sim.DeltaPlant`; ``serial`` is the
hardware bridge, :class:`delta_sim.hardware.bridge.SerialDriverBackend`, with the same topics:
realtime and motor actuation only (the drivers take volts / PWM duty). Before it publishes
anything it homes the joints and moves them to ``initial_position_rad`` (the controller cannot
run on unreferenced joints); then it is event-driven: each STATUS frame from the drivers is
published as a joint state, each command is sent to the drivers as it arrives, and while the
controller is silent the hold law's voltages are sent instead. Link and driver faults go to
``/diagnostics`` and the log the moment they happen (see docs/serial_protocol.md).
"""

from __future__ import annotations

import math
import re
import sys
import threading
import time
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from delta_description import load_robot
from delta_description.errors import DeltaError, InputError
from delta_description.ros import interfaces as ifc
from delta_description.ros.convert import (
    diagnostic_array,
    joint_setpoint_arrays,
    joint_state_arrays,
    joint_state_msg,
    point_stamped_msg,
    time_msg,
)
from delta_description.ros.params import ParamSpec, declare_parameters, load_defaults
from delta_description.ros.run import apply_realtime_priority, run_node
from delta_kinematics import DeltaKinematics
from delta_sim.backend import JointBackend, JointSample
from delta_sim.hold import HoldLaw
from delta_sim.plant import DeltaPlant

NODE_NAME = "plant_node"

PARAMS = [
    ParamSpec("robot", str, "robot description: a YAML file path or a packaged robot name"),
    ParamSpec("payload_kg", float, "point mass carried at the tool centre point, kg", min=0.0, max=50.0),
    ParamSpec("actuation", str, "what a command is: 'torque' (N m on /delta/joint_command) or 'motor' "
              "(armature V on /delta/motor_command)", choices=("torque", "motor")),
    ParamSpec("time_mode", str, "'lockstep' (plant owns /clock, steps when the command arrives) or "
              "'realtime' (steps against the wall clock)", choices=("lockstep", "realtime")),
    ParamSpec("rate_hz", float, "plant step rate, Hz (lockstep: dt = 1/rate_hz of simulated time)",
              min=10.0, max=10000.0),
    ParamSpec("initial_position_rad", list, "joint angles at start, rad", min=-math.pi, max=math.pi, length=3),
    ParamSpec("forearm_model", str, "forearm inertia model", choices=("rigid", "lumped")),
    ParamSpec("encoder_quantization", bool, "report encoder-quantized joint angles"),
    ParamSpec("noise_std_rad", float, "std of Gaussian noise on measured angles, rad", min=0.0, max=0.1),
    ParamSpec("seed", int, "seed of the measurement noise", min=0, max=2**31 - 1),
    ParamSpec("command_timeout_s", float, "wall time without a command before the controller is reported "
              "silent (and, in realtime mode, the plant holds), s", min=0.01, max=600.0),
    ParamSpec("resend_period_s", float, "lockstep: wall time between re-sends of the state while waiting, s",
              min=0.001, max=10.0),
    ParamSpec("hold_stiffness_nm_per_rad", float, "hold law stiffness, N m/rad", min=0.0, max=1e5),
    ParamSpec("hold_damping_nm_s_per_rad", float, "hold law damping, N m s/rad", min=0.0, max=1e4),
    ParamSpec("max_steps", int, "stop after this many steps (0 = run until shut down)", min=0, max=2**62),
    ParamSpec("diagnostics_period_s", float, "period of the /diagnostics summary, s", min=0.01, max=60.0),
    ParamSpec("start_paused", bool, "publish the initial state but do not step until /delta/plant/start is "
              "called (lets recorders and test probes match every topic first)"),
    ParamSpec("controller", str, "realtime: close the loop inside this node with this control law, stepped on "
              "every joint sample (set-points in on /delta/joint_setpoint; the commands applied are published on "
              "the command topic); '' = commands come from the controller node",
              choices=("", "pid", "pdg", "ctc", "mpc")),
    ParamSpec("controller_model_error", float, "in-loop controller: scale every mass of its model by 1 + this",
              min=-0.9, max=10.0),
    ParamSpec("setpoint_timeout_s", float, "in-loop controller: wall time without a set-point before it holds the "
              "last set-point's position, s", min=0.01, max=600.0),
    ParamSpec("realtime_priority", int, "realtime: run this node's loop (executor and serial reader threads) "
              "under SCHED_FIFO at this priority when the OS allows; 0 = normal scheduling", min=0, max=99),
    ParamSpec("backend", str, "'sim' (the simulated plant) or 'serial' (the motor drivers on serial_port; "
              "realtime only)", choices=("sim", "serial")),
    ParamSpec("serial_port", str, "serial: device of the driver boards (e.g. /dev/ttyUSB0)"),
    ParamSpec("serial_baud", int, "serial: baud rate (8N1)", min=9600, max=12_000_000),
    ParamSpec("encoder_counts_per_rev", list, "serial: encoder counts per motor revolution (after x4 "
              "decoding), per joint", min=1.0, max=1e7, length=3),
    ParamSpec("gear_ratio", list, "serial: motor revolutions per joint revolution, per joint", min=0.01, max=1e4,
              length=3),
    ParamSpec("joint_direction", list, "serial: +1 or -1 per joint: sign between the drivers' counts/duty/current "
              "and the joint angle", min=-1.0, max=1.0, length=3),
    ParamSpec("joint_offset_rad", list, "serial: joint angle at zero encoder counts, rad (used when homing = "
              "'none'; homing measures it)", min=-10.0, max=10.0, length=3),
    ParamSpec("homing", str, "serial: 'switch' (home each joint on its home switch at start) or 'none' (the robot "
              "was powered up in the pose joint_offset_rad)", choices=("switch", "none")),
    ParamSpec("home_switch_rad", list, "serial: joint angle at which each home switch trips, rad", min=-3.2,
              max=3.2, length=3),
    ParamSpec("homing_speed_rad_s", float, "serial: joint speed while homing and moving to the start pose, rad/s",
              min=0.01, max=4.0),
    ParamSpec("homing_timeout_s", float, "serial: give up connecting + homing after this long, s", min=1.0,
              max=600.0),
    ParamSpec("status_timeout_s", float, "serial: driver status older than this = drivers silent: stop "
              "commanding, s", min=0.005, max=5.0),
    ParamSpec("driver_watchdog_s", float, "serial: the drivers' timeout without a command, s", min=0.005, max=5.0),
    ParamSpec("driver_watchdog_action", str, "serial: what the drivers do when commands stop",
              choices=("hold", "brake", "coast")),
    ParamSpec("velocity_filter_s", float, "serial: time constant of the velocity low-pass, s (0 = raw backward "
              "difference)", min=0.0, max=1.0),
    ParamSpec("current_limit_a", float, "serial: the drivers' over-current trip, A", min=0.1, max=65.0),
    ParamSpec("encoder_mismatch_rad_s", float, "serial: filtered difference between the back-EMF speed and the "
              "encoder speed that counts as an encoder failure, rad/s", min=0.01, max=100.0),
    ParamSpec("command_max_age_s", float, "serial: a command answering a joint state older than this is dropped "
              "(counted as stale), s", min=0.001, max=10.0),
    ParamSpec("reconnect_period_s", float, "serial: how often a lost serial device is reopened, s", min=0.01,
              max=60.0),
]


def make_backend(node: Node, p: dict[str, Any], robot: Any) -> JointBackend:
    """The joint backend the parameters ask for (refuses inconsistent combinations)."""
    from delta_description.errors import ParameterError

    if p["backend"] == "sim":
        return DeltaPlant(robot, mode=p["actuation"], forearm_model=p["forearm_model"],
                          encoder_quantization=p["encoder_quantization"], noise_std_rad=p["noise_std_rad"],
                          seed=p["seed"])
    from delta_sim.hardware.bridge import SerialConfig, SerialDriverBackend

    if p["time_mode"] != "realtime":
        raise ParameterError(f"{NODE_NAME}: backend 'serial' runs in real time only: time_mode must be 'realtime', "
                             f"got {p['time_mode']!r}")
    if p["start_paused"]:
        raise ParameterError(f"{NODE_NAME}: backend 'serial' cannot start paused (the robot is real)")
    cfg = SerialConfig(
        port=p["serial_port"], baud=p["serial_baud"], rate_hz=p["rate_hz"],
        counts_per_rev=tuple(p["encoder_counts_per_rev"]), gear_ratio=tuple(p["gear_ratio"]),
        direction=tuple(p["joint_direction"]), offset_rad=tuple(p["joint_offset_rad"]), homing=p["homing"],
        home_switch_rad=tuple(p["home_switch_rad"]), homing_speed_rad_s=p["homing_speed_rad_s"],
        homing_timeout_s=p["homing_timeout_s"], status_timeout_s=p["status_timeout_s"],
        driver_watchdog_s=p["driver_watchdog_s"], watchdog_action=p["driver_watchdog_action"],
        velocity_filter_s=p["velocity_filter_s"], current_limit_a=p["current_limit_a"],
        encoder_mismatch_rad_s=p["encoder_mismatch_rad_s"], reconnect_period_s=p["reconnect_period_s"])
    logger = node.get_logger()

    def log(level: str, text: str) -> None:  # one call site per severity (rclpy insists)
        if level == "error":
            logger.error(text)
        elif level == "warn":
            logger.warning(text)
        else:
            logger.info(text)

    return SerialDriverBackend(robot, cfg, log=log, mode=p["actuation"])


def load_control_loop(p: dict[str, Any]) -> Any:
    """The in-loop controller for ``p['controller']``, from the ``delta.control_loops`` entry point
    (``delta_control.loop.make_control_loop``: delta_sim does not depend on delta_control)."""
    from importlib.metadata import entry_points

    from delta_description.errors import ParameterError

    if p["time_mode"] != "realtime":
        raise ParameterError(f"{NODE_NAME}: parameter 'controller' = {p['controller']!r} closes the loop in the "
                             "plant, which is for time_mode 'realtime'; lockstep runs the controller node")
    found = [e for e in entry_points(group="delta.control_loops") if e.name == "default"]
    if not found:
        raise ParameterError(f"{NODE_NAME}: parameter 'controller' = {p['controller']!r} needs the delta_control "
                             "package (entry point group 'delta.control_loops'), which is not installed")
    factory = found[0].load()
    return factory({"robot": p["robot"], "controller": p["controller"], "model_error": p["controller_model_error"],
                    "actuation": p["actuation"], "rate_hz": p["rate_hz"],
                    "initial_position_rad": list(p["initial_position_rad"]),
                    "setpoint_timeout_s": p["setpoint_timeout_s"]})


_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE)


def _level(level: bytes | int) -> int:
    """A DiagnosticStatus level (a one-byte ``bytes`` in rclpy) as an int."""
    return level[0] if isinstance(level, bytes) else int(level)


class PlantNode(Node):
    """ROS wrapper of :class:`DeltaPlant` (see the module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        p = declare_parameters(self, PARAMS, load_defaults("delta_sim", NODE_NAME))
        self.params = p
        robot = load_robot(p["robot"]).with_payload(p["payload_kg"])
        self.kin = DeltaKinematics.from_robot(robot)
        self.serial = p["backend"] == "serial"
        self.loop: Any = load_control_loop(p) if p["controller"] else None
        if p["time_mode"] == "realtime":  # before the backend starts its threads: they inherit it
            apply_realtime_priority(self, p["realtime_priority"])
        self.plant: Any = make_backend(self, p, robot)
        try:
            self.sample: JointSample = self.plant.reset(np.asarray(p["initial_position_rad"]))
        except BaseException:
            self.plant.close()
            raise
        self.hold = HoldLaw(p["hold_stiffness_nm_per_rad"], p["hold_damping_nm_s_per_rad"])
        self.lockstep = p["time_mode"] == "lockstep"
        self.dt_ns = round(1e9 / p["rate_hz"])
        self.k = 0
        self.max_steps = p["max_steps"]
        self.rejected_commands = 0
        self.rejected_setpoints = 0
        self.stale_commands = 0
        self.fault: str | None = None
        self.holding = False
        self.silent_reported = False
        self.theta_hold = np.array(self.sample.position_rad)
        self.last_command: np.ndarray | None = None
        self.last_command_wall = time.monotonic()
        self.last_publish_wall = time.monotonic()
        self.last_step_wall: float | None = None
        self.paused = bool(p["start_paused"])
        self.sample_stamp_ns = 0
        self.loop_command: np.ndarray | None = None
        self.loop_lock = threading.Lock()
        #: serial + in-loop: (stamp, sample, command, hold reason, error) per STATUS, for the executor
        self.loop_out: deque[tuple[int, JointSample, np.ndarray | None, str | None, str]] = deque(maxlen=1000)
        self.loop_hold_reason = ""

        self.pub_state = self.create_publisher(JointState, ifc.JOINT_STATES, ifc.CONTROL_QOS)
        self.pub_ee = self.create_publisher(PointStamped, ifc.EE_POSITION, ifc.CONTROL_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, 10)
        self.pub_clock = self.create_publisher(Clock, ifc.CLOCK, ifc.CONTROL_QOS) if self.lockstep else None
        topic = ifc.command_topic(p["actuation"])
        if self.loop is None:
            self.create_subscription(JointState, topic, self._on_command,
                                     ifc.CONTROL_QOS if self.lockstep else ifc.LATEST_QOS)
            self.pub_cmd = None
        else:  # the loop is closed here: set-points in, the applied commands out (for recorders)
            self.create_subscription(JointTrajectory, ifc.JOINT_SETPOINT, self._on_setpoint, ifc.CONTROL_QOS)
            self.pub_cmd = self.create_publisher(JointState, topic, ifc.CONTROL_QOS)
        self._health_key: tuple[int, str] = (0, "running")
        if self.lockstep:
            self.create_timer(min(p["resend_period_s"], 0.05), self._lockstep_watchdog)
        elif self.serial:
            sys.setswitchinterval(0.0005)  # the serial reader thread hands the GIL back quickly
            self._wake = self.create_guard_condition(self._serial_tick)
            bridge: Any = self.plant
            bridge.on_sample = self._serial_control if self.loop is not None else self._wake.trigger
            self.create_timer(0.05, self._serial_watch)
        else:
            self.create_timer(1.0 / p["rate_hz"], self._realtime_tick)
        self.create_timer(p["diagnostics_period_s"], self._publish_diagnostics)
        self.create_service(Trigger, ifc.PLANT_START, self._on_start)
        where = f"serial drivers on {p['serial_port']}" if self.serial else "simulated plant"
        how = (f"controller {p['controller']} in the loop, set-points on {ifc.JOINT_SETPOINT}" if self.loop is not None
               else f"command topic {topic}")
        self.get_logger().info(
            f"plant up: robot {robot.name}, {where}, {p['actuation']} mode, {p['time_mode']}, "
            f"{p['rate_hz']:g} Hz, {how}")
        self._publish_state()

    # ----- time and state --------------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        return self.k * self.dt_ns

    def _stamp_ns(self) -> int:
        return self.t_ns if self.lockstep else self.get_clock().now().nanoseconds

    def _publish_state(self, t_ns: int | None = None) -> None:
        t_ns = self._stamp_ns() if t_ns is None else t_ns
        s = self.sample
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=time_msg(t_ns)))
        self.pub_state.publish(joint_state_msg(t_ns, s.position_rad, s.velocity_rad_s, s.effort_nm))
        self.sample_stamp_ns = t_ns
        ee = self.kin.forward(s.position_rad, strict=False)
        if np.isfinite(ee).all():
            self.pub_ee.publish(point_stamped_msg(t_ns, ee, ifc.BASE_FRAME))
        self.last_publish_wall = time.monotonic()

    def _step(self, command: np.ndarray, dt_s: float) -> bool:
        try:
            self.sample = self.plant.step(command, dt_s)
        except DeltaError as exc:
            self.fault = str(exc)
            self.get_logger().error(f"plant fault, holding still: {exc}")
            self._publish_diagnostics()
            return False
        return True

    def _parse_command(self, msg: JointState) -> tuple[int, np.ndarray] | None:
        try:
            t_ns, _, _, effort = joint_state_arrays(msg, need="e")
        except InputError as exc:
            self.rejected_commands += 1
            self.get_logger().warn(f"rejected command #{self.rejected_commands}: {exc}",
                                   throttle_duration_sec=1.0)
            return None
        return t_ns, effort

    # ----- the in-loop controller ------------------------------------------------------------
    def _on_setpoint(self, msg: JointTrajectory) -> None:
        try:
            t_ns, offsets, q, qd, qdd = joint_setpoint_arrays(msg)
        except InputError as exc:
            self.rejected_setpoints += 1
            self.get_logger().warn(f"rejected set-point #{self.rejected_setpoints}: {exc}", throttle_duration_sec=1.0)
            return
        with self.loop_lock:
            self.loop.add_setpoint(t_ns, offsets, q, qd, qdd, time.monotonic())

    def _loop_compute(self, t_ns: int, sample: JointSample, now: float) -> tuple[np.ndarray | None, str | None, str]:
        """Step the in-loop controller for the sample stamped ``t_ns`` (any thread: no ROS calls).

        Returns (command, hold reason or ``None`` if no control period ended with this sample,
        error text or ""); the command is the previous one when no period ended, ``None`` if the
        controller refused (the plant then holds with its hold law).
        """
        with self.loop_lock:
            try:
                out = self.loop.command(t_ns, sample, now)
            except DeltaError as exc:
                self.loop_command = None
                return None, None, str(exc)
            if out is None:
                return self.loop_command, None, ""
            cmd = np.asarray(out.command.value, dtype=np.float64)
            self.loop_command, self.last_command, self.last_command_wall = cmd, cmd, now
            return cmd, out.reason, ""

    def _loop_report(self, t_ns: int, cmd: np.ndarray | None, reason: str | None, error: str) -> None:
        """Executor side of a loop step: log changes, publish the applied command."""
        if error:
            if self.fault is None and not self.holding:
                self.get_logger().error(f"in-loop controller refused the sample at t = {t_ns * 1e-9:.3f} s: {error}")
            return
        if reason is None or cmd is None:
            return
        if reason != self.loop_hold_reason:
            if reason.startswith("set-points"):
                self.get_logger().warn(f"{reason}: holding {np.round(self.loop.hold_ref.position, 4).tolist()} rad")
            elif not reason and self.loop_hold_reason:
                self.get_logger().info("set-points are streaming")
            self.loop_hold_reason = reason
            self._publish_diagnostics()
        self.holding = False
        if self.pub_cmd is not None:
            self.pub_cmd.publish(joint_state_msg(t_ns, effort=cmd))

    def _loop_step(self, t_ns: int, sample: JointSample, now: float) -> np.ndarray | None:
        """Compute and report in the executor thread (the simulated plant's realtime tick)."""
        cmd, reason, error = self._loop_compute(t_ns, sample, now)
        self._loop_report(t_ns, cmd, reason, error)
        return cmd

    def _serial_control(self) -> None:
        """Serial reader thread, right after each STATUS: with the in-loop controller, compute and
        send the command at once (no executor hop between reading and command), then wake the
        executor, which publishes the sample and the command."""
        s = self.plant.read()
        now = time.monotonic()
        stamp = self.get_clock().now().nanoseconds
        try:
            cmd, reason, error = self._loop_compute(stamp, s, now)
            if cmd is not None and self.fault is None:
                try:
                    self.plant.step(cmd, self.dt_ns * 1e-9)
                except DeltaError as exc:
                    error = error or f"command not sent: {exc}"
        except Exception as exc:  # the reader thread must survive: the executor reports it and holds
            self.loop_command = None
            cmd, reason, error = None, None, f"{type(exc).__name__}: {exc}"
        self.loop_out.append((stamp, s, cmd, reason, error))
        self._wake.trigger()

    def _loop_values(self) -> list[tuple[str, object]]:
        if self.loop is None or self.loop.buffer.newest is None:
            return []
        lead_ms = (self.loop.buffer.newest.t - self.sample_stamp_ns * 1e-9) * 1e3
        return [("setpoint_lead_ms", f"{lead_ms:.1f}"), ("setpoint_hold", self.loop_hold_reason or "no"),
                ("controller_resets", self.loop.resets)]

    # ----- callbacks -------------------------------------------------------------------------
    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.paused
        self.paused = False
        self.last_command_wall = time.monotonic()
        response.success = True
        response.message = "started" if was else "already running"
        if was:
            self.get_logger().info("started")
            self._publish_state()  # the controller answers state 0 again (from its cache)
        return response

    def _on_command(self, msg: JointState) -> None:
        parsed = self._parse_command(msg)
        if parsed is None or self.fault is not None or self.paused:
            return
        t_ns, command = parsed
        now = time.monotonic()
        if self.silent_reported:
            self.get_logger().info("controller is back")
            self.silent_reported = False
        if self.serial and (self.get_clock().now().nanoseconds - t_ns) * 1e-9 > self.params["command_max_age_s"]:
            self.stale_commands += 1  # it answers a state too old to act on (the controller lags)
            return
        if not self.lockstep:
            self.last_command, self.last_command_wall = command, now
            if self.holding:
                self.holding = False
            if self.serial:  # hardware: the command goes out the moment it arrives
                self._serial_step(command, now)
            return
        if t_ns != self.t_ns:
            self.stale_commands += 1  # a duplicate or a late re-send: already applied or not ours
            return
        self.last_command_wall = now
        if self.max_steps and self.k >= self.max_steps:
            return
        if self._step(command, self.dt_ns * 1e-9):
            self.k += 1
            self._publish_state()
            if self.max_steps and self.k >= self.max_steps:
                self.get_logger().info(f"reached max_steps = {self.max_steps}")

    def _lockstep_watchdog(self) -> None:
        now = time.monotonic()
        if self.max_steps and self.k >= self.max_steps:
            return
        if self.paused:
            self.last_command_wall = now
            if now - self.last_publish_wall >= self.params["resend_period_s"]:
                self._publish_state()
            return
        if now - self.last_publish_wall >= self.params["resend_period_s"]:
            self._publish_state()  # re-send state k: a controller that missed it can answer now
        silent_for = now - self.last_command_wall
        if silent_for > self.params["command_timeout_s"] and not self.silent_reported:
            self.silent_reported = True
            self.get_logger().warn(
                f"no command for step {self.k} (t = {self.t_ns * 1e-9:.3f} s) in {silent_for:.2f} s: "
                "controller silent; simulated time is frozen, the robot holds")
            self._publish_diagnostics()

    def _realtime_tick(self) -> None:
        now = time.monotonic()
        if self.last_step_wall is None:
            self.last_step_wall = now
            return
        dt = now - self.last_step_wall
        self.last_step_wall = now
        if self.paused:
            self.last_command_wall = now
            self._publish_state()
            return
        if self.fault is not None or dt <= 0.0:
            return
        s = self.sample
        if self.loop is not None:  # the command computed for the last published sample, held since
            if self.loop_command is None:
                self._loop_step(self.sample_stamp_ns, s, now)
            fresh = self.loop_command is not None
        else:
            fresh = self.last_command is not None and now - self.last_command_wall <= self.params["command_timeout_s"]
        if fresh and self.last_command is not None:
            command = self.last_command
        else:
            self._enter_hold(s.position_rad, now)
            command = self._hold_command()
        # A stalled VM can delay a tick by ~0.1 s: integrate the real elapsed time, capped at 0.2 s.
        if self._step(command, min(dt, 0.2)):
            self.k += 1
            self._publish_state()
            if self.loop is not None:  # answer the new sample at once: held until the next tick
                self._loop_step(self.sample_stamp_ns, self.sample, time.monotonic())

    # ----- serial backend ------------------------------------------------------------------------
    def _serial_step(self, command: np.ndarray, now: float) -> None:
        dt = max(1e-6, now - (self.last_step_wall or now))
        self.last_step_wall = now
        self._step(command, dt)

    def _hold_command(self) -> np.ndarray:
        s = self.sample
        if self.plant.mode == "torque":
            return np.asarray(self.hold.torque(self.plant.dynamics, self.theta_hold, s.position_rad,
                                               s.velocity_rad_s))
        return np.asarray(self.hold.voltage(self.plant.dynamics, self.plant.motor, self.theta_hold, s.position_rad,
                                            s.velocity_rad_s))

    def _serial_tick(self) -> None:
        """A new STATUS from the drivers: publish it; hold if the controller is silent."""
        if self.loop is not None:  # the reader thread already answered each sample
            published = False
            while self.loop_out:
                stamp, s, cmd, reason, error = self.loop_out.popleft()
                self.sample = s
                self.k += 1
                self._publish_state(stamp)
                self._loop_report(stamp, cmd, reason, error)
                published = True
            if published and self.loop_command is None and self.fault is None:
                now = time.monotonic()
                self._enter_hold(self.sample.position_rad, now)
                self._serial_step(self._hold_command(), now)
            return
        samples = self.plant.drain()
        if not samples:
            return
        now = time.monotonic()
        ros_now = self.get_clock().now().nanoseconds
        for t_recv, s in samples:  # every sample, so a fixed-rate controller sees them evenly spaced
            self.sample = s
            self.k += 1
            self._publish_state(ros_now - round((now - t_recv) * 1e9))  # stamped when it arrived
        s = samples[-1][1]
        fresh = self.last_command is not None and now - self.last_command_wall <= self.params["command_timeout_s"]
        if fresh:
            return
        self._enter_hold(s.position_rad, now)
        self._serial_step(self._hold_command(), now)

    def _serial_watch(self) -> None:
        """Report backend faults (and their end) the moment they change; wake a stalled loop."""
        h = self.plant.health()
        key = (h.level, re.sub(r"[0-9.]+", "#", h.message))  # numbers change; the condition is what counts
        if key != self._health_key:
            self._health_key = key
            if h.level >= 2:
                self.get_logger().error(f"hardware: {h.message}")
            elif h.level == 1:
                self.get_logger().warn(f"hardware: {h.message}")
            else:
                self.get_logger().info(f"hardware: {h.message}")
            self._publish_diagnostics()
        if not self.holding and self.last_command is not None and (
                time.monotonic() - self.last_command_wall > self.params["command_timeout_s"]):
            self._serial_tick()

    def destroy_node(self) -> None:
        self.plant.close()
        super().destroy_node()

    def _enter_hold(self, position_rad: np.ndarray, now: float) -> None:
        """Commands stopped: hold where the joints are now (once), and say so if they had come."""
        if self.holding:
            return
        self.holding = True
        self.theta_hold = np.array(position_rad)
        if self.last_command is not None:
            self.silent_reported = True
            self.get_logger().warn(
                f"no command for {now - self.last_command_wall:.2f} s: controller silent, holding at "
                f"{np.round(self.theta_hold, 4).tolist()} rad")
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        port = self.params["serial_port"] if self.serial else "delta_sim"
        if self.fault is not None:
            level, message = DiagnosticStatus.ERROR, f"fault: {self.fault}"
        elif self.silent_reported:
            level, message = DiagnosticStatus.WARN, "controller silent: holding"
        elif self.loop_hold_reason.startswith("set-points"):
            level, message = DiagnosticStatus.WARN, f"{self.loop_hold_reason}: holding"
        elif self.sample.hit_limit:
            level, message = DiagnosticStatus.WARN, "joint in a hard stop"
        else:
            level, message = DiagnosticStatus.OK, "running"
        health = self.plant.health()
        if health.level > _level(level):
            level, message = _LEVELS[health.level], health.message
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), "delta: plant", port, level, message, (
            ("step", self.k), ("sim_time_s", f"{self.t_ns * 1e-9:.6f}"), ("holding", self.holding),
            ("saturated", self.sample.saturated), ("hard_stop_hits", getattr(self.plant, "hard_stop_hits", 0)),
            ("rejected_commands", self.rejected_commands), ("stale_commands", self.stale_commands),
            ("controller", self.params["controller"] or "controller node"),
            *self._loop_values(),
            ("rejected_setpoints", self.rejected_setpoints),
            *health.values)))


def main(argv: list[str] | None = None) -> int:
    """Console script ``delta_plant_node`` (ROS arguments after ``--ros-args``)."""
    return run_node(NODE_NAME, PlantNode, argv)


if __name__ == "__main__":
    sys.exit(main())
