"""The plant node: the joints (simulated plant or serial motor drivers) behind ROS topics.

A managed (lifecycle) node, as ROS 2 hardware nodes are (``~/change_state``, ``~/get_state``):

* **configure**: read and validate the parameters (:class:`~delta_sim.nodes.plant_config.PlantNodeConfig`,
  :class:`~delta_sim.hardware.config.SerialConfig`), build the backend; serial: open the port,
  check the drivers' answer (protocol version, configuration, boot id), home the joints and move
  them to ``initial_position_rad``, then the drivers hold there. A failure logs why, releases
  the port and leaves the node *unconfigured*.
* **activate**: start stepping (the stepper of the time mode) and publishing; serial: release the
  drivers' hold, the controller commands.
* **deactivate**: stop stepping; serial: the drivers hold (or brake, ``serial.deactivate_action``).
* **cleanup** / **shutdown**: release the backend (serial: drivers disabled, port closed).

With ``autostart`` (the default for a node started on its own) it configures and activates
itself and refuses to start (exit code 2, the reason on stderr) if either fails; ``delta sim`` and
``delta hw`` start it with ``autostart: false`` and drive the transitions, printing each.

Topics: subscribes the command (``/delta/joint_command`` torques, or ``/delta/motor_command``
volts in motor mode) or, with an in-loop ``controller``, the set-points (``/delta/joint_setpoint``);
publishes ``/delta/joint_states`` (measured), ``/delta/ee_position`` (forward kinematics),
``/diagnostics``, in lockstep ``/clock``, and with an in-loop controller the command it applies.

The time logic is ROS-free, one stepper per way of advancing time (:mod:`delta_sim.stepping`):
lockstep, realtime (simulated plant against the wall clock) and serial-event (the drivers' STATUS
stream sets the pace). This module converts messages to arrays, calls the stepper with the time,
and publishes what it returns.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from lifecycle_msgs.srv import ChangeState
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from delta_description import Robot, load_robot
from delta_description.errors import DeltaError, InputError, ParameterError
from delta_description.ros import interfaces as ifc
from delta_description.ros.cdr import (
    decode_joint_setpoint,
    decode_joint_state,
    encode_joint_state,
    encode_point_stamped,
)
from delta_description.ros.convert import (
    diagnostic_array,
    time_msg,
)
from delta_description.ros.params import declare_parameters, load_defaults, specs_from_settings
from delta_description.ros.run import apply_realtime_priority, run_node
from delta_description.settings import from_params
from delta_kinematics import DeltaKinematics
from delta_sim.backend import JointBackend, JointSample, StreamingBackend
from delta_sim.hardware.config import SerialConfig
from delta_sim.nodes.plant_config import NODE_NAME, SERIAL_PREFIX, PlantNodeConfig
from delta_sim.stepping import InLoopController, LockstepStepper, Outcome, RealtimeStepper, SerialEventStepper
from delta_sim.stepping.base import FloatArray, HoldFunction

#: Real-time mode: the process's other threads (DDS) run this much below the loop's SCHED_FIFO priority
#: (``delta hw``: loop 40, DDS 35, the trajectory and IK nodes 30).
DDS_PRIORITY_BELOW = 5

PARAMS = [*specs_from_settings(PlantNodeConfig), *specs_from_settings(SerialConfig, SERIAL_PREFIX)]

_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE)
Stepper = LockstepStepper | RealtimeStepper | SerialEventStepper


def load_control_loop(cfg: PlantNodeConfig) -> InLoopController:
    """The in-loop controller for ``cfg.controller``, from the ``delta.control_loops`` entry point
    (``delta_control.loop.make_control_loop``: delta_sim does not depend on delta_control)."""
    from importlib.metadata import entry_points

    found = [e for e in entry_points(group="delta.control_loops") if e.name == "default"]
    if not found:
        raise ParameterError(f"{NODE_NAME}: parameter 'controller' = {cfg.controller!r} needs the delta_control "
                             "package (entry point group 'delta.control_loops'), which is not installed")
    factory = found[0].load()
    loop: InLoopController = factory({
        "robot": cfg.robot, "controller": cfg.controller, "model_error": cfg.controller_model_error,
        "actuation": cfg.actuation, "rate_hz": cfg.rate_hz, "initial_position_rad": list(cfg.initial_position_rad),
        "setpoint_timeout_s": cfg.setpoint_timeout_s})
    return loop


def make_hold(robot: Robot, cfg: PlantNodeConfig) -> HoldFunction:
    """The simulated plant's hold law (:class:`delta_sim.hold.HoldLaw`) in the plant's units."""
    from delta_sim.dynamics import DeltaDynamics
    from delta_sim.hold import HoldLaw
    from delta_sim.motor import DCMotor

    law = HoldLaw(cfg.hold_stiffness_nm_per_rad, cfg.hold_damping_nm_s_per_rad)
    dyn = DeltaDynamics(robot, cfg.forearm_model)
    if cfg.actuation == "torque":
        return lambda theta_hold, s: law.torque(dyn, theta_hold, s.position_rad, s.velocity_rad_s)
    motor = DCMotor.from_actuator(robot.actuator)
    return lambda theta_hold, s: law.voltage(dyn, motor, theta_hold, s.position_rad, s.velocity_rad_s)


class PlantNode(LifecycleNode):
    """The plant node (see the module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self._guard_change_state()
        # Types and ranges are checked here (a bad override refuses the node at once); the
        # combinations are checked by configure.
        self.values = declare_parameters(self, PARAMS, load_defaults("delta_sim", NODE_NAME))
        self.cfg: PlantNodeConfig | None = None
        self.serial_cfg: SerialConfig | None = None
        self.backend: JointBackend | None = None
        self.stepper: Stepper | None = None
        self.loop: InLoopController | None = None
        self.kin: DeltaKinematics | None = None
        self.configure_error: DeltaError | None = None
        self.loop_lock = threading.Lock()
        self.rejected_commands = 0
        self.rejected_setpoints = 0
        self._timers: list[Timer] = []
        self._hold: HoldFunction | None = None
        self._wake: Any = None  # a guard condition, for the serial backend only (EventsExecutor has none)
        p = self.values
        self.lockstep_mode = p["time_mode"] == "lockstep"
        #: read by the LeanSpinner that spins this node (lockstep: the command is due within a tick).
        #: Not under SCHED_FIFO: a real-time task's sched_yield lets no normal task run, so its poll
        #: would hold a core from the trajectory node and the clients.
        self.spin_poll_s = p["spin_poll_s"] if self.lockstep_mode and not p["realtime_priority"] else 0.0
        actuation = p["actuation"]
        self.command_topic = ifc.command_topic(actuation)
        self.pub_state = self.create_publisher(JointState, ifc.JOINT_STATES, ifc.CONTROL_QOS)
        self.pub_ee = self.create_publisher(PointStamped, ifc.EE_POSITION, ifc.CONTROL_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, 10)
        self.pub_clock = self.create_publisher(Clock, ifc.CLOCK, ifc.CONTROL_QOS) if self.lockstep_mode else None
        self.pub_cmd: Publisher | None = None
        if p["controller"]:  # the loop is closed here: set-points in, the applied commands out (for recorders)
            self.create_subscription(JointTrajectory, ifc.JOINT_SETPOINT, self._on_setpoint, ifc.CONTROL_QOS,
                                     raw=True)
            self.pub_cmd = self.create_publisher(JointState, self.command_topic, ifc.CONTROL_QOS)
        else:
            # raw: the command's CDR bytes, decoded on the fast path (delta_description.ros.cdr)
            self.create_subscription(JointState, self.command_topic, self._on_command,
                                     ifc.CONTROL_QOS if self.lockstep_mode else ifc.LATEST_QOS, raw=True)
        self.create_service(Trigger, ifc.PLANT_START, self._on_start)
        if p["autostart"]:
            for step in (self.trigger_configure, self.trigger_activate):
                if step() != TransitionCallbackReturn.SUCCESS:
                    err = self.configure_error
                    self.destroy_node()
                    raise err if err is not None else DeltaError(f"{NODE_NAME}: activation failed")

    # ----- lifecycle ---------------------------------------------------------------------------
    def _guard_change_state(self) -> None:
        """rclpy 7.1.6 raises out of the executor (the node dies) when ``~/change_state`` asks for a
        transition the current state does not have: refuse it with the reason instead."""
        service = self._service_change_state
        inner = service.callback

        def guarded(req: ChangeState.Request, resp: ChangeState.Response) -> ChangeState.Response:
            state = self._state_machine.current_state[1]
            allowed = {t[1]: t[0] for t in self._state_machine.available_transitions}
            label = req.transition.label or next((k for k, v in allowed.items() if v == req.transition.id), "")
            if label not in allowed:
                self.get_logger().error(
                    f"transition {req.transition.label or req.transition.id!r} refused: the node is {state!r}, "
                    f"which allows {sorted(allowed)}")
                resp.success = False
                return resp
            result: ChangeState.Response = inner(req, resp)
            return result

        service.callback = guarded

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.configure_error = None
        t0 = time.monotonic()
        try:
            cfg = from_params(PlantNodeConfig, self.values)
            serial = from_params(SerialConfig, self.values, SERIAL_PREFIX, rate_hz=cfg.rate_hz) \
                if cfg.backend == "serial" else None
            robot = load_robot(cfg.robot).with_payload(cfg.payload_kg)
            self.kin = DeltaKinematics.from_robot(robot)
            self.loop = load_control_loop(cfg) if cfg.controller else None
            if cfg.time_mode == "realtime":  # before the backend starts its threads: they inherit it
                # the DDS threads just below the loop: above the planners and clients (at normal
                # scheduling the 1 kHz loop stalled 0.3 s under load, most likely on a lock a starved
                # DDS thread held), never ahead of the loop
                apply_realtime_priority(self, cfg.realtime_priority, whole_process=True,
                                        others_priority=max(1, cfg.realtime_priority - DDS_PRIORITY_BELOW))
            else:  # lockstep: every thread, the DDS ones that deliver the commands too
                apply_realtime_priority(self, cfg.realtime_priority, whole_process=True)
            self.cfg, self.serial_cfg = cfg, serial
            self.backend = self._make_backend(robot, cfg, serial)
            self._hold = make_hold(robot, cfg) if serial is None else None
        except DeltaError as exc:
            self.configure_error = exc
            self.get_logger().error(f"configure failed: {exc}")
            self._release()
            return TransitionCallbackReturn.FAILURE
        where = f"serial drivers on {serial.port}" if serial is not None else "simulated plant"
        how = (f"controller {cfg.controller} in the loop, set-points on {ifc.JOINT_SETPOINT}" if cfg.controller
               else f"command topic {self.command_topic}")
        self.get_logger().info(
            f"configured in {time.monotonic() - t0:.2f} s: robot {robot.name}, {where}, {cfg.actuation} mode, "
            f"{cfg.time_mode}, {cfg.rate_hz:g} Hz, {how}")
        return TransitionCallbackReturn.SUCCESS

    def _make_backend(self, robot: Robot, cfg: PlantNodeConfig, serial: SerialConfig | None) -> JointBackend:
        theta0 = np.asarray(cfg.initial_position_rad)
        if serial is None:
            from delta_sim.plant import DeltaPlant

            plant = DeltaPlant(robot, mode=cfg.actuation, forearm_model=cfg.forearm_model,
                               encoder_quantization=cfg.encoder_quantization, noise_std_rad=cfg.noise_std_rad,
                               seed=cfg.seed)
            plant.reset(theta0)
            return plant
        from delta_sim.hardware.bridge import SerialDriverBackend

        logger = self.get_logger()

        def log(level: str, text: str) -> None:  # one call site per severity (rclpy insists)
            if level == "error":
                logger.error(text)
            elif level == "warn":
                logger.warning(text)
            else:
                logger.info(text)

        bridge = SerialDriverBackend(robot, serial, log=log, mode=cfg.actuation)
        self.backend = bridge  # released by _release if what follows fails
        bridge.connect()
        bridge.reference(theta0)
        return bridge

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        cfg, backend = self.cfg, self.backend
        if cfg is None or backend is None:  # pragma: no cover - the state machine forbids it
            return TransitionCallbackReturn.FAILURE
        now = time.monotonic()
        sc = self.serial_cfg
        if isinstance(backend, StreamingBackend) and sc is not None:
            stepper: Stepper = SerialEventStepper(backend, cfg.command_timeout_s, sc.command_max_age_s, self.loop,
                                                  self.loop_lock, sc.delay_compensation and sc.reading_stamp == "taken",
                                                  max_age_s=sc.status_period_s)
            if self._wake is None:
                self._wake = self.create_guard_condition(self._on_wake)
            backend.release()
            backend.set_listener(self._on_link_sample)
            self._timers.append(self.create_timer(0.05, self._serial_watch))
        elif cfg.lockstep:
            stepper = LockstepStepper(backend, cfg.dt_ns, cfg.command_timeout_s, cfg.resend_period_s,
                                      cfg.max_steps, cfg.start_paused, now, cfg.clock_every_steps)
            self._timers.append(self.create_timer(min(cfg.resend_period_s, 0.05), self._lockstep_watchdog))
        elif self._hold is not None:
            stepper = RealtimeStepper(backend, self._hold, cfg.command_timeout_s, self.loop, cfg.start_paused,
                                      period_s=cfg.dt_ns * 1e-9)
            self._timers.append(self.create_timer(1.0 / cfg.rate_hz, self._realtime_tick))
        else:  # pragma: no cover - configure builds a hold law for every simulated backend
            return TransitionCallbackReturn.FAILURE
        self.stepper = stepper
        self._timers.append(self.create_timer(cfg.diagnostics_period_s, self._publish_diagnostics))
        self.get_logger().info("active")
        if isinstance(stepper, LockstepStepper):
            self._apply(stepper.state(now))
        else:
            self._publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_stepping()
        backend = self.backend
        if isinstance(backend, StreamingBackend) and self.serial_cfg is not None:
            if self.serial_cfg.deactivate_action == "brake":
                backend.disable()
                self.get_logger().info("inactive: drivers disabled (braked)")
            else:
                backend.hold()
                self.get_logger().info("inactive: the drivers hold the joints")
        else:
            self.get_logger().info("inactive: the plant is not stepped")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info("cleaned up: backend released")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error(f"error while {state.label}: backend released, back to unconfigured")
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _stop_stepping(self) -> None:
        if isinstance(self.backend, StreamingBackend):
            self.backend.set_listener(None)
        for t in self._timers:
            self.destroy_timer(t)
        self._timers.clear()
        self.stepper = None

    def _release(self) -> None:
        """Stop stepping and release the backend (the serial port): nothing is held afterwards."""
        self._stop_stepping()
        backend, self.backend = self.backend, None
        if backend is not None:
            backend.close()
        self.cfg = self.serial_cfg = None

    def destroy_node(self) -> None:
        self._release()
        super().destroy_node()

    # ----- publishing ---------------------------------------------------------------------------
    def _apply(self, out: Outcome) -> None:
        """Publish what a stepper returned and log its notices."""
        kin = self.kin
        for pub in out.publications:
            s = pub.sample
            # the state first: the controller's tick starts with it (the rest overlaps its compute)
            self.pub_state.publish(encode_joint_state(pub.stamp_ns, s.position_rad, s.velocity_rad_s, s.effort_nm))
            if pub.clock and self.pub_clock is not None:
                self.pub_clock.publish(Clock(clock=time_msg(pub.stamp_ns)))
            if kin is not None:
                ee = kin.forward(s.position_rad, strict=False)
                if np.isfinite(ee).all():
                    self.pub_ee.publish(encode_point_stamped(pub.stamp_ns, ee, ifc.BASE_FRAME))
            if pub.command is not None and self.pub_cmd is not None:
                self.pub_cmd.publish(encode_joint_state(pub.stamp_ns, effort=pub.command))
        log = self.get_logger()
        for n in out.notices:
            if n.level == "error":
                log.error(n.text)
            elif n.level == "warn":
                log.warning(n.text)
            else:
                log.info(n.text)
        if out.diagnostics:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        stepper, backend = self.stepper, self.backend
        port = self.serial_cfg.port if self.serial_cfg is not None else "delta_sim"
        state = self._state_machine.current_state[1]
        values: tuple[tuple[str, object], ...] = ()
        if stepper is None:
            level, message = (1 if state == "inactive" else 0), f"lifecycle state {state}"
        else:
            c = stepper.condition()
            level, message, values = c.level, c.message, c.values
        health_values: tuple[tuple[str, str], ...] = ()
        if backend is not None:
            h = backend.health()
            health_values = h.values
            if h.level > level:
                level, message = h.level, h.message
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), "delta: plant", port, _LEVELS[level],
                                               message, (
            ("lifecycle_state", state), *values,
            ("rejected_commands", self.rejected_commands), ("rejected_setpoints", self.rejected_setpoints),
            ("controller", self.values["controller"] or "controller node"), *health_values)))

    # ----- callbacks -------------------------------------------------------------------------------
    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        stepper = self.stepper
        if stepper is None:
            response.success, response.message = False, f"not active (lifecycle state " \
                f"{self._state_machine.current_state[1]!r}): activate it first"
            return response
        was = isinstance(stepper, LockstepStepper | RealtimeStepper) and stepper.paused
        response.success = True
        response.message = "started" if was else "already running"
        if isinstance(stepper, LockstepStepper) and was:
            self.get_logger().info("started")
            self._apply(stepper.start(time.monotonic()))  # the controller answers state 0 again
        elif isinstance(stepper, RealtimeStepper) and was:
            self.get_logger().info("started")
            self._apply(stepper.start())
        return response

    def _parse_command(self, data: bytes) -> tuple[int, FloatArray] | None:
        try:
            t_ns, _, _, effort = decode_joint_state(data, need="e")
        except InputError as exc:
            self.rejected_commands += 1
            self.get_logger().warn(f"rejected command #{self.rejected_commands}: {exc}", throttle_duration_sec=1.0)
            return None
        return t_ns, effort

    def _on_command(self, data: bytes) -> None:
        stepper = self.stepper
        if stepper is None:
            return
        parsed = self._parse_command(data)
        if parsed is None:
            return
        t_ns, command = parsed
        now = time.monotonic()
        if isinstance(stepper, LockstepStepper):
            self._apply(stepper.on_command(t_ns, command, now))
        elif isinstance(stepper, RealtimeStepper):
            self._apply(stepper.on_command(command, now))
        else:
            self._apply(stepper.on_command(t_ns, command, now, self.get_clock().now().nanoseconds))

    def _on_setpoint(self, data: bytes) -> None:
        loop = self.loop
        if loop is None:
            return
        try:
            t_ns, offsets, q, qd, qdd = decode_joint_setpoint(data)
        except InputError as exc:
            self.rejected_setpoints += 1
            self.get_logger().warn(f"rejected set-point #{self.rejected_setpoints}: {exc}", throttle_duration_sec=1.0)
            return
        samples = loop.prepare_setpoint(t_ns, offsets, q, qd, qdd)  # outside the lock the I/O thread waits on
        with self.loop_lock:
            loop.insert_setpoint(samples, time.monotonic())

    def _lockstep_watchdog(self) -> None:
        if isinstance(self.stepper, LockstepStepper):
            self._apply(self.stepper.watchdog(time.monotonic()))

    def _realtime_tick(self) -> None:
        if isinstance(self.stepper, RealtimeStepper):
            self._apply(self.stepper.tick(time.monotonic(), self.get_clock().now().nanoseconds))

    def _on_link_sample(self, sample: JointSample, taken_s: float) -> None:
        """The bridge's I/O thread, after each reading: the in-loop controller answers it at once;
        the executor is woken to publish."""
        stepper = self.stepper
        if isinstance(stepper, SerialEventStepper):
            stepper.on_sample(sample, taken_s, time.monotonic(), self.get_clock().now().nanoseconds)
        self._wake.trigger()

    def _on_wake(self) -> None:
        if isinstance(self.stepper, SerialEventStepper):
            self._apply(self.stepper.collect(time.monotonic(), self.get_clock().now().nanoseconds))

    def _serial_watch(self) -> None:
        if isinstance(self.stepper, SerialEventStepper):
            self._apply(self.stepper.watch(time.monotonic()))


def main(argv: list[str] | None = None) -> int:
    """Console script ``delta_plant_node`` (ROS arguments after ``--ros-args``)."""
    # This process runs one plant node: with the serial bridge's I/O thread next to the executor,
    # a short GIL switch interval hands the GIL back to the I/O thread within 0.5 ms (the default
    # 5 ms delays commands by up to a status period). Set by the process, not by the node class,
    # so nodes composed into another process do not change it.
    sys.setswitchinterval(0.0005)
    return run_node(NODE_NAME, PlantNode, argv)


if __name__ == "__main__":
    sys.exit(main())
