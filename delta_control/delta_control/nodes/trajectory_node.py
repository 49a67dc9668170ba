"""The trajectory node: Cartesian goals and named motions in, the desired tool path out.

Inputs:

* ``/delta/target`` (``geometry_msgs/Point``, m, base frame): a goal reached by a straight,
  automatically timed move;
* ``/delta/target_timed`` (``trajectory_msgs/MultiDOFJointTrajectory``): a goal with its
  duration (first point's translation and ``time_from_start``), as ``delta target --duration``
  sends it; ``joint_names`` carries options: ``["fastest"]`` asks for the time-optimal timing
  (``delta target --fastest``; ``time_from_start`` is then ignored);
* ``/delta/target_preempt`` (same layout as ``/delta/target_timed``; duration 0 = as fast as the
  limits allow): a goal that replaces the running motion and the queue at once, jerk-limited from
  the set-point's state (``delta target --now``);
* ``/delta/motion`` (``std_msgs/String``): ``home``, ``circle``, ``pick-place`` or ``stop`` (the
  fastest jerk-limited stop, then hold; queued motions dropped); ``home``, ``circle`` and
  ``pick-place`` followed by `` fastest`` (``pick-place fastest``) run at the time-optimal timing
  (TOPP-RA, the torque at ``fastest_torque_margin`` of the limit), approach included.

Conveyor: ``/delta/conveyor/belt`` (``geometry_msgs/Vector3Stamped``, latched) gives the belt's
velocity; every item on ``/delta/conveyor/items`` (``geometry_msgs/PointStamped``: its position at
the stamp's time, as a vision system reports it) is planned at once as a pick
(:meth:`~delta_control.sequencer.MotionSequencer.submit_pick`: intercept at the item's velocity,
dwell on it, place at ``conveyor_place_position``), queued behind the motions before it, or refused
(``rejected #n: item i: ...``) when it cannot be picked in time or lies outside the reachable zone.

Every request is planned and checked (:class:`delta_control.sequencer.MotionSequencer`): a
NaN/inf, unreachable or infeasible one is rejected, logged and reported on ``/delta/motion_status``;
the robot keeps holding or finishing what it does. Accepted motions are queued and run one after
the other.

Planning runs on a planning thread (normal scheduling, also when the node runs under SCHED_FIFO),
so the node keeps streaming set-points while a motion is planned (the circle's check on the 1 kHz
grid takes ~0.5 s, longer than the realtime lead; a ``fastest`` pick-and-place cycle about a
second): requests are planned one at a time, each from where the motions before it end, and
queued (or refused) in the order they came, from the tick after the last one sent when their plan
is ready. A conveyor pick meets a moving item, so it is planned for a start tick a margin after
its planning will be done (1.5 times the recent planning time), and planned again later if that
tick has passed. A ``stop`` or a preempting goal acts at once (from the set-point's state at the
next tick; jerk-limited online planning takes milliseconds) and drops the requests still waiting
for their plan (refused, with why).

Motions are refused while the control loop does not run (:class:`delta_control.loop_monitor.LoopMonitor`:
lockstep: ``/clock`` has not advanced for a second; realtime: the plant node's ``/diagnostics``
say it holds, is not active, or have stopped), with the reason; when the loop stops or starts
again the node says so on ``/delta/motion_status`` (``stalled: <why>``, ``resumed: ...``).

Output: ``/delta/cartesian_setpoint`` (``trajectory_msgs/MultiDOFJointTrajectory``): samples
on the control grid from ``header.stamp`` on, ``time_from_start = j dt``: in lockstep
``lockstep_chunk_steps`` samples per message (plus ``preview_steps`` further samples), kept two
chunks ahead of ``/clock``; in real time ``chunk_steps`` samples (plus the preview) per message.

Time: in ``lockstep`` the node follows ``/clock`` from the plant and keeps the set-points two
chunks ahead of it (so the controller never waits for one, and this node and the IK node work
once per chunk, off the plant-controller critical path); in
``realtime`` a wall timer publishes the set-point of the tick ``lead_s`` ahead of the wall clock,
stamped with the time it is for (the controller looks it up by its joint state's stamp, so the
DDS delay of the set-point chain does not lag the reference; a new goal starts ``lead_s`` later),
``chunk_steps`` ticks per message (points at ``time_from_start = j dt``; fewer messages is what
keeps a 2-core machine from saturating: rclpy costs ~0.1-0.3 ms per message and hop).

Scenario mode (``scenario`` parameter set): the node plays a named scenario of
:mod:`delta_control.scenarios` from t = 0 instead, sample for sample what ``delta run`` feeds
its controller, so a lockstep run over DDS reproduces the in-process run.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PointStamped, Vector3Stamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from delta_control.loop_monitor import PLANT_STATUS_NAME, LoopMonitor
from delta_control.sequencer import MOTIONS, MotionSequencer, MotionSettings, PlannedMotion
from delta_control.trajectory.time_optimal import FASTEST
from delta_description import load_robot
from delta_description.errors import DeltaError, InputError
from delta_description.ros import interfaces as ifc
from delta_description.ros.cdr import encode_cartesian_setpoint
from delta_description.ros.convert import (
    cartesian_setpoint_arrays,
    point_array,
    time_ns,
)
from delta_description.ros.params import ParamSpec, declare_parameters, load_defaults
from delta_description.ros.run import apply_realtime_priority, run_node
from delta_kinematics import DeltaKinematics

NODE_NAME = "trajectory_node"
#: a conveyor item's stamp may differ from the node's time by at most this much, s
ITEM_STAMP_MAX_AGE_S = 60.0
#: a conveyor pick is planned to start this many times its expected planning time after now (it
#: meets a moving item, so it is planned for one start), and planned again, later, if that passed
PICK_PLAN_MARGIN = 1.5
#: the planning time of the first pick, before one was measured, s of wall time (~0.15 s of CPU at 1 kHz;
#: in lockstep counted in ticks at the rate simulated time runs, up to ~2x real time)
PICK_PLAN_GUESS_S = 0.2
#: plans of one pick at most (then it is refused with the start it missed)
PICK_PLAN_ATTEMPTS = 3
_PI = math.pi

#: plans a request: ``prepare(start, start_k)`` from where the queued motions end, for tick start_k
Prepare = Callable[[Any, int], PlannedMotion]


@dataclass
class _Request:
    """A motion request waiting for its plan (the first one is being planned)."""

    what: str
    prepare: Prepare
    pick: bool = False
    attempts: int = 0
    started_k: int = 0
    started_s: float = 0.0
    future: Future[PlannedMotion] | None = None


def _seq(seq: MotionSequencer | None) -> MotionSequencer:
    if seq is None:  # pragma: no cover - requests are refused in scenario mode before planning
        raise InputError("the node is playing a scenario")
    return seq


def _normal_scheduling() -> None:
    """The planning thread's initializer: normal scheduling, not the SCHED_FIFO the node's thread
    may run under (``realtime_priority``): a second of planning under it would hold off every
    normal process, the recorder and the clients among them."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):  # not Linux, or refused: plan as the node's thread does
        pass


PARAMS = [
    ParamSpec("robot", str, "robot description: a YAML file path or a packaged robot name"),
    ParamSpec("time_mode", str, "'lockstep' (follow /clock) or 'realtime' (wall timer)",
              choices=("lockstep", "realtime")),
    ParamSpec("rate_hz", float, "set-point rate = control rate, Hz", min=10.0, max=10000.0),
    ParamSpec("preview_steps", int, "future samples sent with each set-point (for MPC)", min=0, max=1000),
    ParamSpec("initial_position_rad", list, "joint angles the robot starts at (held until the first motion), rad",
              min=-_PI, max=_PI, length=3),
    ParamSpec("home_position_rad", list, "joint angles of the 'home' motion, rad", min=-_PI, max=_PI, length=3),
    ParamSpec("circle_center", list, "centre of the 'circle' motion, m, base frame", min=-5.0, max=5.0, length=3),
    ParamSpec("circle_radius_m", float, "radius of the 'circle' motion, m", min=0.001, max=2.0),
    ParamSpec("circle_frequency_hz", float, "revolutions per second of the 'circle' motion", min=0.01, max=10.0),
    ParamSpec("circle_cycles", float, "turns at constant speed of the 'circle' motion", min=0.1, max=1000.0),
    ParamSpec("circle_ramp_s", float, "ramp in/out of the 'circle' motion, s", min=0.01, max=60.0),
    ParamSpec("pick_position", list, "pick point of the 'pick-place' motion, m", min=-5.0, max=5.0, length=3),
    ParamSpec("pick_cycles", int, "there-and-back cycles of the 'pick-place' motion", min=1, max=10000),
    ParamSpec("speed_fraction", float, "automatic goal timing: fraction of the Cartesian speed limit",
              min=0.01, max=1.0),
    ParamSpec("min_move_s", float, "shortest automatically timed move (goals, approaches), s", min=0.05, max=60.0),
    ParamSpec("fastest_torque_margin", float, "'fastest' motions: fraction of the torque limit the time-optimal plan "
              "may use (the rest is left to the feedback)", min=0.05, max=1.0),
    ParamSpec("check_torque", bool, "refuse motions whose inverse-dynamics torque exceeds the limit"),
    ParamSpec("lead_s", float, "realtime: send each set-point this long before its stamp, s (the controller "
              "looks it up by the joint state's stamp, so DDS delay does not lag the reference)", min=0.0, max=1.0),
    ParamSpec("chunk_steps", int, "realtime: control ticks per set-point message (each message carries that many "
              "samples, plus the preview); at most half of lead_s is used", min=1, max=1000),
    ParamSpec("lockstep_chunk_steps", int, "lockstep: ticks per set-point message; the node keeps two chunks ahead of "
              "/clock, so the set-point chain (this node, IK) works once per chunk instead of once per tick and is "
              "off the plant-controller critical path (1 = one message per tick, one tick ahead)", min=1, max=1000),
    ParamSpec("realtime_priority", int, "run this node under SCHED_FIFO at this priority when the OS allows "
              "(delta hw: the set-point chain must keep up with the robot); 0 = normal scheduling", min=0, max=99),
    ParamSpec("conveyor_place_position", list, "conveyor: where picked items are put down, m, base frame",
              min=-5.0, max=5.0, length=3),
    ParamSpec("conveyor_pick_dwell_s", float, "conveyor: time on the item, moving with it, s", min=0.01, max=10.0),
    ParamSpec("scenario", str, "play this delta_control scenario from t = 0 ('' = serve goals)"),
    ParamSpec("scenario_short", bool, "play the shortened version of the scenario"),
]


class TrajectoryNode(Node):
    """Goals to a streamed tool path (see the module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        p = declare_parameters(self, PARAMS, load_defaults("delta_control", NODE_NAME))
        self.params = p
        apply_realtime_priority(self, p["realtime_priority"])
        self.robot = load_robot(p["robot"])
        self.kin = DeltaKinematics.from_robot(self.robot)
        self.dt_ns = round(1e9 / p["rate_hz"])
        self.dt = self.dt_ns * 1e-9
        self.preview = p["preview_steps"]
        self.lockstep = p["time_mode"] == "lockstep"
        self.lead_steps = 0 if self.lockstep else math.ceil(p["lead_s"] / self.dt - 1e-9)
        # realtime: a chunk must span less than the lead, or the set-points run out before the next
        # timer (at most half the lead: 50 ticks = 50 ms at 1 kHz, 20 ticks at 200 Hz with lead 0.2 s)
        self.chunk = (p["lockstep_chunk_steps"] if self.lockstep
                      else max(1, min(p["chunk_steps"], self.lead_steps // 2)))
        #: lockstep: keep set-points this many ticks ahead of /clock (two chunks; one tick ahead at chunk 1)
        self.lockstep_ahead = 2 * self.chunk if self.chunk > 1 else 1
        self.requests = 0
        self.table: Any = None  # scenario mode: a ReferenceTable
        self.dynamics: Any = None
        self.picker: Any = None  # a ConveyorPicker once the belt's velocity is known
        self.items = 0
        if p["scenario"]:
            self._load_scenario(p["scenario"], p["scenario_short"])
            self.sequencer: MotionSequencer | None = None
        else:
            dynamics = None
            if p["check_torque"]:
                from delta_sim.dynamics import DeltaDynamics

                dynamics = DeltaDynamics(self.robot)  # preempting goals and stops, on this thread
                self.dynamics = DeltaDynamics(self.robot)  # the planning thread's (picks too)
            settings = MotionSettings(
                home_position=tuple(self.kin.forward(np.asarray(p["home_position_rad"]))),
                circle_center=tuple(p["circle_center"]), pick_position=tuple(p["pick_position"]),
                circle_radius_m=p["circle_radius_m"], circle_frequency_hz=p["circle_frequency_hz"],
                circle_cycles=p["circle_cycles"], circle_ramp_s=p["circle_ramp_s"], pick_cycles=p["pick_cycles"],
                speed_fraction=p["speed_fraction"], min_move_s=p["min_move_s"],
                fastest_torque_margin=p["fastest_torque_margin"])
            start = self.kin.forward(np.asarray(p["initial_position_rad"]))
            self.sequencer = MotionSequencer(self.robot, self.kin, self.dt, settings, start, dynamics, self.dynamics)
        self.last_published_k = -1
        self.last_clock_k = -1
        self.t0_wall_ns: int | None = None
        self.monitor = LoopMonitor(self.lockstep, self.dt)
        self.loop_running: bool | None = None  # as last reported (None: not running yet since start-up)
        self.stalled_since = 0.0
        self.pub = self.create_publisher(MultiDOFJointTrajectory, ifc.CARTESIAN_SETPOINT, ifc.CONTROL_QOS)
        self.pub_status = self.create_publisher(String, ifc.MOTION_STATUS, ifc.LATCHED_QOS)
        self.create_subscription(Point, ifc.TARGET, self._on_target, ifc.GOAL_QOS)
        self.create_subscription(MultiDOFJointTrajectory, ifc.TARGET_TIMED, self._on_target_timed, ifc.GOAL_QOS)
        self.create_subscription(MultiDOFJointTrajectory, ifc.TARGET_PREEMPT, self._on_target_preempt, ifc.GOAL_QOS)
        self.create_subscription(String, ifc.MOTION, self._on_motion, ifc.GOAL_QOS)
        self.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._on_diagnostics, 10)
        self.create_subscription(Vector3Stamped, ifc.CONVEYOR_BELT, self._on_belt, ifc.LATCHED_QOS)
        self.create_subscription(PointStamped, ifc.CONVEYOR_ITEMS, self._on_item, ifc.GOAL_QOS)
        if self.lockstep:
            self.create_subscription(Clock, ifc.CLOCK, self._on_clock, ifc.CONTROL_QOS)
        else:  # one message per chunk: the timer fires once per chunk (a late one catches up)
            self.create_timer(self.dt * self.chunk, self._on_timer)
        self.create_timer(0.1, self._report_idle)
        self.create_timer(0.1, self._watch_loop)
        # every motion is planned (feasibility check on the control grid, TOPP-RA for 'fastest': at
        # 1 kHz ~0.5-1 s of CPU for the circle) on a thread of its own, so this node keeps streaming
        # set-points meanwhile (realtime: the lead is 0.2 s; lockstep: a silent node would leave the
        # controller holding while simulated time runs on); requests wait behind it, in order
        self._planner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planning", initializer=_normal_scheduling)
        self._waiting: deque[_Request] = deque()
        #: how many ticks the set-points went on while a pick was planned (recent maximum, decaying)
        self._pick_plan_ticks = 0.0
        #: recent (tick, wall time) of /clock: how fast simulated time runs (lockstep runs at any rate)
        self._wake = self.create_guard_condition(self._planned)  # triggered by the planning thread
        self.was_idle = True
        self._status("idle")
        mode = f"scenario {p['scenario']}" if p["scenario"] else "serving goals"
        self.get_logger().info(f"trajectory node up: {mode}, {p['time_mode']}, {p['rate_hz']:g} Hz, "
                               f"preview {self.preview}")

    def _load_scenario(self, name: str, short: bool) -> None:
        from delta_control.reference import ReferenceTable
        from delta_control.scenarios import SCENARIOS
        from delta_control.trajectory import plan
        from delta_description.errors import ParameterError
        from delta_sim.dynamics import DeltaDynamics

        if name not in SCENARIOS:
            raise ParameterError(f"{NODE_NAME}: parameter 'scenario' = {name!r} is not one of {sorted(SCENARIOS)}")
        setup = SCENARIOS[name].build(self.robot, self.kin, short)
        samples, _ = plan(setup.trajectory, self.robot, self.kin, self.dt, dynamics=DeltaDynamics(self.robot))
        self.table = ReferenceTable(samples, self.dt)

    # ----- requests ------------------------------------------------------------------------
    def _status(self, text: str) -> None:
        self.pub_status.publish(String(data=text))

    def _request(self, what: str, prepare: Prepare, pick: bool = False) -> None:
        """A motion request: planned on the planning thread (``prepare(start, start_k)`` with the
        point where the queued motions end and the tick the motion would start at), queued on this
        thread in request order once it is planned (:meth:`_planned`)."""
        if not self._waiting:  # nothing ahead of it: refuse at once what cannot be planned now
            why = ("the node is playing a scenario" if self.sequencer is None else
                   self._loop_problem())
            if why is not None:
                self.requests += 1
                self._reject(self.requests, what, why)
                return
        self._waiting.append(_Request(what, prepare, pick))
        if len(self._waiting) == 1:
            self._plan_head()

    def _loop_problem(self) -> str | None:
        why = self.monitor.problem(time.monotonic())
        return None if why is None else f"the control loop is not running: {why}"

    def _plan_head(self) -> None:
        """Start planning the first waiting request from where the queue ends now (everything
        before it is queued or refused, so that is where it starts)."""
        seq = self.sequencer
        if not self._waiting or seq is None:
            return
        head = self._waiting[0]
        k_now = max(self.last_published_k, 0)
        k_start = seq.next_start(k_now)
        if head.pick:  # it meets a moving item: plan it for a start after its planning will be done
            first_guess = PICK_PLAN_GUESS_S * self._ticks_per_s()  # before one was measured
            k_start += math.ceil(PICK_PLAN_MARGIN * max(self._pick_plan_ticks, first_guess))
        head.started_k, head.started_s = k_now, time.monotonic()
        head.future = self._planner.submit(head.prepare, seq.tail_position, k_start)
        head.future.add_done_callback(lambda _: self._wake.trigger())

    def _planned(self) -> None:
        """Queue (or refuse) the waiting requests whose planning is done, in order."""
        seq = self.sequencer
        while self._waiting and seq is not None:
            head = self._waiting[0]
            future = head.future
            if future is None or not future.done():
                return
            self._waiting.popleft()
            try:
                planned = future.result()
            except DeltaError as exc:
                self._resolve(head.what, None, str(exc), time.monotonic() - head.started_s)
            else:
                k_now = max(self.last_published_k, 0)
                if head.pick:  # how far the set-points went on while it was planned, ticks
                    self._pick_plan_ticks = max(0.9 * self._pick_plan_ticks, float(k_now - head.started_k))
                if (planned.at_k is not None and planned.at_k < seq.next_start(k_now)
                        and head.attempts < PICK_PLAN_ATTEMPTS - 1):  # planning outlasted the margin: again
                    head.attempts += 1
                    self.get_logger().info(f"{head.what}: planned to start at t = {planned.at_k * self.dt:.3f} s, "
                                           f"ready at t = {k_now * self.dt:.3f} s: planning it again, later")
                    self._waiting.appendleft(head)
                else:
                    self._resolve(head.what, planned, "", time.monotonic() - head.started_s)
            self._plan_head()
        if self.lockstep and self.last_clock_k >= 0:
            self._stream_ahead()  # set-points held back for a pick go on (the plant waits for them)

    def _resolve(self, what: str, planned: PlannedMotion | None, why: str, took_s: float) -> None:
        """Queue a planned request (or refuse it, saying ``why``) under the next request number
        (``took_s``: its planning's wall time, for the log)."""
        self.requests += 1
        n = self.requests
        why = self._loop_problem() or why
        if planned is not None and not why and self.sequencer is not None:
            try:
                desc = self.sequencer.commit(planned, max(self.last_published_k, 0))
            except DeltaError as exc:
                why = str(exc)
            else:
                self.was_idle = False
                self.get_logger().info(f"accepted #{n}: {desc} (planned in {took_s:.2f} s)")
                self._status(f"accepted #{n}: {desc}")
                return
        self._reject(n, what, why)

    def _immediate(self, what: str, fn: Callable[[MotionSequencer, int], str], check_loop: bool = True) -> None:
        """A request that acts at the next tick from the set-point's state there (a preempting goal,
        ``stop``): done here at once (jerk-limited online planning, milliseconds), not queued."""
        self.requests += 1
        n = self.requests
        if self.sequencer is None:
            self._reject(n, what, "the node is playing a scenario")
            return
        why = self._loop_problem() if check_loop else None
        if why is not None:
            self._reject(n, what, why)
            return
        try:
            desc = fn(self.sequencer, max(self.last_published_k, 0))
        except DeltaError as exc:
            self._reject(n, what, str(exc))
            return
        self.was_idle = False
        self.get_logger().info(f"accepted #{n}: {desc}")
        self._status(f"accepted #{n}: {desc}")

    def _drop_waiting(self, why: str) -> None:
        while self._waiting:
            head = self._waiting.popleft()
            if head.future is not None:
                head.future.cancel()  # the one being planned finishes on its thread, unused
            self.requests += 1
            self._reject(self.requests, head.what, why)

    def _reject(self, n: int, what: str, why: str) -> None:
        self.get_logger().error(f"rejected #{n} ({what}): {why}; the robot keeps its course")
        self._status(f"rejected #{n}: {what}: {why}")

    def _on_target(self, msg: Point) -> None:
        goal = point_array(msg)
        seq = self.sequencer
        self._request(f"target {goal.tolist()}", lambda start, k: _seq(seq).prepare_goal(goal, start=start))

    def _on_target_timed(self, msg: MultiDOFJointTrajectory) -> None:
        try:
            _, offsets, p, _, _ = cartesian_setpoint_arrays(msg)
        except InputError as exc:
            self.requests += 1
            self._reject(self.requests, "timed target", str(exc))
            return
        goal, duration = p[0], offsets[0] * 1e-9
        # "end_effector" is the joint name of the Cartesian set-point layout this message shares: a
        # client that builds it like a set-point (no options) sends it; it is no option, not refused
        options = [name.strip().lower() for name in msg.joint_names]
        unknown = [o for o in options if o not in (FASTEST, ifc.EE_JOINT_NAME, "")]
        if unknown:
            self.requests += 1
            self._reject(self.requests, f"target {goal.tolist()}", f"unknown goal option(s) {unknown} in joint_names; "
                         f"known: ['{FASTEST}']")
            return
        seq = self.sequencer
        if FASTEST in options:
            self._request(f"target {goal.tolist()} fastest",
                          lambda start, k: _seq(seq).prepare_goal(goal, FASTEST, start=start))
            return
        self._request(f"target {goal.tolist()} in {duration:g} s",
                      lambda start, k: _seq(seq).prepare_goal(goal, duration if duration > 0 else None, start=start))

    def _on_target_preempt(self, msg: MultiDOFJointTrajectory) -> None:
        try:
            _, offsets, p, _, _ = cartesian_setpoint_arrays(msg)
        except InputError as exc:
            self.requests += 1
            self._reject(self.requests, "preempting target", str(exc))
            return
        goal, duration = p[0], offsets[0] * 1e-9
        self._drop_waiting("replaced by a preempting target before it was planned")
        timing = duration if duration > 0 else None
        self._immediate(f"target {goal.tolist()} now", lambda s, k: s.submit_goal(goal, k, timing, preempt=True))

    def _on_motion(self, msg: String) -> None:
        words = msg.data.split()
        name = words[0] if words else ""
        fastest = words[1:] == [FASTEST]
        if len(words) > 1 and (not fastest or name == "stop"):
            self.requests += 1
            self._reject(self.requests, f"motion {msg.data.strip()!r}",
                         f"a motion takes at most the option '{FASTEST}' ('pick-place {FASTEST}'), and 'stop' none")
            return
        if name == "stop":  # the fastest jerk-limited stop (even while the loop is stalled: it only slows)
            self._drop_waiting("stopped before it was planned")
            self._immediate("stop", lambda s, k: s.halt(k), check_loop=False)
            return
        if name not in MOTIONS:
            self.requests += 1
            self._reject(self.requests, f"motion {name!r}", f"unknown motion; known: {[*MOTIONS, 'stop']}")
            return
        seq = self.sequencer
        self._request(f"motion {name}{' ' + FASTEST if fastest else ''}",
                      lambda start, k: _seq(seq).prepare_motion(name, fastest, start=start))

    # ----- conveyor ------------------------------------------------------------------------------
    def _on_belt(self, msg: Vector3Stamped) -> None:
        from delta_control.conveyor import ConveyorPicker, PickSettings

        self.requests += 1
        n = self.requests
        v = np.array([msg.vector.x, msg.vector.y, msg.vector.z])
        p = self.params
        try:
            self.picker = ConveyorPicker(self.robot, self.kin, self.dt, v,
                                         PickSettings(tuple(p["conveyor_place_position"]),
                                                      dwell_s=p["conveyor_pick_dwell_s"]), self.dynamics)
        except DeltaError as exc:
            self.picker = None
            self._reject(n, f"belt velocity {v.tolist()} m/s", str(exc))
            return
        self._status(f"accepted #{n}: belt velocity {np.round(v, 4).tolist()} m/s")

    def _on_item(self, msg: PointStamped) -> None:
        from delta_control.conveyor import Item

        index = self.items
        self.items += 1
        p = np.array([msg.point.x, msg.point.y, msg.point.z])
        what = f"item {index}"
        stamp = time_ns(msg.header.stamp)
        if self.picker is None:
            self.requests += 1
            self._reject(self.requests, what, f"no belt velocity (on {ifc.CONVEYOR_BELT}) accepted yet")
            return
        if not self.lockstep and self.t0_wall_ns is None:
            self.requests += 1
            self._reject(self.requests, what, "the node is not streaming set-points yet")
            return
        t_s = (stamp - (0 if self.lockstep else (self.t0_wall_ns or 0))) * 1e-9
        t_now = max(self.last_published_k, 0) * self.dt
        if abs(t_s - t_now) > ITEM_STAMP_MAX_AGE_S:
            self.requests += 1
            self._reject(self.requests, what, f"its stamp, t = {t_s:.3f} s on this node's time line, is "
                         f"{t_s - t_now:+.3f} s from now (t = {t_now:.3f} s); the limit is +/- "
                         f"{ITEM_STAMP_MAX_AGE_S:g} s (a stamp from another clock?)")
            return
        try:
            item = Item(index, p, t_s)
        except DeltaError as exc:
            self.requests += 1
            self._reject(self.requests, what, str(exc))
            return
        picker, seq = self.picker, self.sequencer
        self._request(what, lambda start, k: _seq(seq).prepare_pick(picker, item, k, start=start), pick=True)

    def _report_idle(self) -> None:
        if self.sequencer is None or self.was_idle:
            return
        if self.sequencer.idle(max(self.last_published_k, 0)):
            self.was_idle = True
            self._status("idle")

    # ----- is the loop running? ----------------------------------------------------------------
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for st in msg.status:
            if st.name == PLANT_STATUS_NAME:
                level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
                self.monitor.plant_report(level, st.message, {kv.key: kv.value for kv in st.values}, now)

    def _watch_loop(self) -> None:
        """Say on ``/delta/motion_status`` when the loop stops (``stalled: <why>``) and runs again
        (``resumed: ...``); quiet until it first ran."""
        now = time.monotonic()
        why = self.monitor.problem(now)
        running = why is None
        if running == self.loop_running or (self.loop_running is None and not running):
            return
        if running:
            if self.loop_running is False:
                self.get_logger().info(f"the control loop runs again (stalled {now - self.stalled_since:.1f} s)")
                self._status(f"resumed: the control loop runs again after {now - self.stalled_since:.1f} s")
        else:
            self.stalled_since = now
            self.get_logger().warn(f"the control loop stopped: {why}")
            self._status(f"stalled: {why}")
        self.loop_running = running

    # ----- streaming -----------------------------------------------------------------------
    def _setpoints(self, k: int, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ticks ``k .. k + count - 1`` and the preview after them."""
        extra = count - 1 + self.preview
        if self.table is not None:
            n = len(self.table)
            idx = np.minimum(np.arange(k, k + extra + 1), n - 1)
            s = self.table.samples
            return s.cartesian_position[idx], s.cartesian_velocity[idx], s.cartesian_acceleration[idx]
        if self.sequencer is None:  # pragma: no cover - one of the two is always set
            raise InputError("trajectory node has neither a scenario nor a sequencer")
        return self.sequencer.setpoints(k, extra)

    def _publish(self, k: int, stamp_ns: int, count: int = 1) -> None:
        p, v, a = self._setpoints(k, count)
        self.pub.publish(encode_cartesian_setpoint(stamp_ns, self.dt_ns, p, v, a))  # CDR bytes: ms cheaper
        self.last_published_k = max(self.last_published_k, k + count - 1)

    def _ticks_per_s(self) -> float:
        """Ticks per wall second: the control rate in realtime; in lockstep as /clock ran over the last
        ~0.5 s (the control rate until it has), since a plan made in wall time costs that many ticks."""
        rate = self.monitor.ticks_per_s() if self.lockstep else None
        return 1.0 / self.dt if rate is None else rate

    def _on_clock(self, msg: Clock) -> None:
        k = time_ns(msg.clock) // self.dt_ns
        now = time.monotonic()
        self.monitor.clock(k, now)
        # Normally /clock moved on and set-points are kept ``lockstep_ahead`` ticks ahead of it. A
        # repeated clock means the plant is waiting (a sample was lost, e.g. before every
        # subscription matched): send the set-points from tick k on again.
        if k <= self.last_clock_k:  # everything from k on again (a re-sent stamp replaces what follows it)
            last = max(self.last_published_k, k + 1)
            for j in range(k, last + 1, self.chunk):
                self._publish(j, j * self.dt_ns, min(self.chunk, last - j + 1))
            self._stream_ahead()  # and on, if set-points were held back for a pick no longer planned
            return
        self.last_clock_k = k
        self.last_published_k = max(self.last_published_k, k - 1)  # start-up (or a jump): continue from k
        self._stream_ahead()

    def _planning_pick(self) -> bool:
        """A conveyor pick is being planned (lockstep: simulated time waits for it, see below)."""
        head = self._waiting[0] if self._waiting else None
        return head is not None and head.pick and head.future is not None and not head.future.done()

    def _stream_ahead(self) -> None:
        """Lockstep: keep the set-points ``lockstep_ahead`` ticks ahead of /clock -- except while a
        conveyor pick is planned: its item moves with simulated time, which runs at whatever rate
        this machine gives (up to ~2x real time), while the plan takes wall time; so the set-points
        already sent run out and the loop waits (the plant and the controller blocked, the planner
        has the cores) until the plan is queued (:meth:`_planned` streams on). A plan longer than the
        controller's ``setpoint_timeout_s`` makes it hold, and time runs on."""
        if self._planning_pick():
            return
        k = self.last_clock_k
        while self.last_published_k < k + self.lockstep_ahead:
            j = self.last_published_k + 1
            self._publish(j, j * self.dt_ns, self.chunk)

    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self.t0_wall_ns is None:
            self.t0_wall_ns = now
        k = (now - self.t0_wall_ns) // self.dt_ns + self.lead_steps
        while self.last_published_k < k:  # a late timer catches up
            j = self.last_published_k + 1
            self._publish(j, int(self.t0_wall_ns + j * self.dt_ns), self.chunk)


def main(argv: list[str] | None = None) -> int:
    """Console script ``delta_trajectory_node``."""
    # The planning thread holds the GIL while it plans; a 1 ms switch interval (default 5 ms) hands
    # it to the streaming thread sooner. Set by the process, so nodes composed elsewhere keep theirs.
    sys.setswitchinterval(0.001)
    return run_node(NODE_NAME, TrajectoryNode, argv)


if __name__ == "__main__":
    sys.exit(main())
