"""The thesis's experiments (and two more) as named, deterministic closed-loop scenarios.

=====================  =====================================================================
``thesis-step20``      all joints from 0 (upper arms horizontal) to 20 deg below horizontal
                       at t = 0 (thesis section 5.7, fig. 5.9-5.11; PD of table 5.3).
``thesis-motor-pulse`` DC-motor plant driven by volts; all joints follow a pulse train
                       20 deg <-> 30 deg (a z motion of the platform; section 5.9, fig. 5.16;
                       PID of table 5.5 in V/rad).
``thesis-circle``      tool on the 100 mm, 0.5 Hz horizontal circle about (0, 0, z0), z0 the
                       height of the 20 deg pose, ramped in and out (sections 5.10-5.11);
                       errors evaluated over the constant-speed turns.
``thesis-step10``      from the 20 deg pose, q1 steps by +10 deg at t = 0.05 s (section 5.13,
                       fig. 5.29, table 5.7: PID of table 5.6 against MPC).
``pick-place``         the standard 25/305/25 mm cycle with rounded corners, there and back.
``hold``               hold the 20 deg pose against gravity; a +1 N m torque pulse on joint 1
                       for 0.1 s at t = 0.2 s.
``conveyor``           items on a straight belt (0.2 m/s by default, seeded lateral positions
                       and arrival jitter) picked while moving with them and placed at a fixed
                       point (:mod:`delta_control.conveyor`); metrics: picks/min, missed items,
                       tool-to-item error during the pick dwells.
=====================  =====================================================================

Which gains ``--controller pid`` uses: table 5.3 for thesis-step20, table 5.5 (volts) on the
motor plant, table 5.6 otherwise. With an integrator (tables 5.5, 5.6) the PID starts
bumpless at the initial equilibrium: its integrator is preloaded with the holding torque
(voltage) of the controller's model, which is what the thesis's linearized Simulink model
(inputs as deviations about the 2.128 N m trim, section 5.5.1) amounts to. Table 5.3 has no
integrator, so that PD carries a gravity offset (reported, not hidden).

Set-point scenarios give the controllers no preview of the step (a set point change is not
known in advance); trajectory scenarios give the MPC the trajectory's future samples.

The disturbance of ``hold`` enters at the drive input (torque mode): the plant's torque
saturation applies to command + disturbance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from delta_control.controllers.base import Controller
from delta_control.controllers.ctc import ComputedTorqueController
from delta_control.controllers.model import ControllerModel
from delta_control.controllers.motor import TorqueToVoltage
from delta_control.controllers.mpc import MPCController
from delta_control.controllers.pdg import PDGravityController
from delta_control.controllers.pid import PIDController
from delta_control.controllers.presets import PID_PRESETS
from delta_control.cycle import CYCLE_TAIL_S, cycle_metrics, fastest_controller_options, fastest_setup
from delta_control.metrics import StepSpec, bang_bang_times, compute_metrics, torque_limited_step_bound
from delta_control.reference import ReferenceTable
from delta_control.runner import Disturbance, RunLog, run_closed_loop
from delta_control.trajectory.base import Trajectory
from delta_control.trajectory.cartesian import CircleTrajectory, PickPlaceCycle
from delta_control.trajectory.feasibility import FeasibilityReport, plan
from delta_control.trajectory.joint import PulseTrainJointReference, StepJointReference
from delta_control.trajectory.time_optimal import DEFAULT_TORQUE_MARGIN
from delta_description import Robot
from delta_description.errors import ParameterError
from delta_description.validation import FloatArray

ControllerName = Literal["pid", "pdg", "ctc", "mpc"]
CONTROLLERS: tuple[str, ...] = ("pid", "pdg", "ctc", "mpc")
PlantMode = Literal["torque", "motor"]

#: The pose the thesis steps to and around: every upper arm 20 deg below horizontal.
HOME_RAD = math.radians(20.0)


@dataclass(frozen=True, eq=False)
class ScenarioSetup:
    """What a scenario runs: reference, start, evaluation window, plant mode, extras."""

    trajectory: Trajectory
    initial_theta: FloatArray
    window: tuple[float, float]
    mode: PlantMode = "torque"
    step: StepSpec | None = None
    preview: bool = True
    disturbance: Disturbance | None = None
    pid_preset: str = "thesis_table_5_6"
    notes: str = ""
    #: more metrics of the run: called with the true tool positions (K, 3) at the log's times (K,)
    extra_metrics: Callable[[FloatArray, FloatArray], dict[str, Any]] | None = None


@dataclass(frozen=True)
class Scenario:
    """A named scenario: ``build(robot, kinematics, short, **options)`` makes its setup."""

    name: str
    description: str
    build: Callable[..., ScenarioSetup]


def _home(kin: Any) -> tuple[FloatArray, FloatArray]:
    th = np.full(3, HOME_RAD)
    return th, np.asarray(kin.forward(th), dtype=np.float64)


def _step20(robot: Robot, kin: Any, short: bool) -> ScenarioSetup:
    q0, qf = np.zeros(3), np.full(3, HOME_RAD)
    dur = 0.6 if short else 1.5
    traj = StepJointReference(q0, qf, 0.0, dur)
    return ScenarioSetup(traj, q0, (0.0, dur), step=StepSpec(0.0, q0, qf, (0, 1, 2)), preview=False,
                         pid_preset="thesis_table_5_3")


def _motor_pulse(robot: Robot, kin: Any, short: bool) -> ScenarioSetup:
    low = np.full(3, HOME_RAD)
    high = np.full(3, HOME_RAD + math.radians(10.0))
    period = 1.0
    traj = PulseTrainJointReference(low, high, period, cycles=1 if short else 2, start_s=0.1, tail_s=0.0)
    return ScenarioSetup(traj, low, (0.0, traj.duration), mode="motor",
                         step=StepSpec(0.1, low, high, (0, 1, 2), t_end_s=0.1 + 0.5 * period), preview=False,
                         pid_preset="thesis_table_5_5")


def _circle(robot: Robot, kin: Any, short: bool) -> ScenarioSetup:
    _, p_home = _home(kin)
    traj = CircleTrajectory((0.0, 0.0, float(p_home[2])), radius_m=0.1, frequency_hz=0.5,
                            cycles=1.0 if short else 2.0, ramp_s=0.5 if short else 1.0)
    th0 = np.asarray(kin.inverse(traj.evaluate(0.0)[0][0]), dtype=np.float64)
    return ScenarioSetup(traj, th0, traj.steady_window)


def _step10(robot: Robot, kin: Any, short: bool) -> ScenarioSetup:
    q0, _ = _home(kin)
    qf = q0 + np.array([math.radians(10.0), 0.0, 0.0])
    dur = 0.45 if short else 0.8
    traj = StepJointReference(q0, qf, 0.05, dur)
    return ScenarioSetup(traj, q0, (0.0, dur), step=StepSpec(0.05, q0, qf, (0,)), preview=False)


def _pick_place(robot: Robot, kin: Any, short: bool) -> ScenarioSetup:
    _, p_home = _home(kin)
    pick = p_home + np.array([-0.1525, 0.0, 0.0])
    traj = PickPlaceCycle(pick, cycles=1 if short else 2)
    th0 = np.asarray(kin.inverse(pick), dtype=np.float64)
    return ScenarioSetup(traj, th0, (0.0, traj.duration))


def _hold(robot: Robot, kin: Any, short: bool) -> ScenarioSetup:
    q0, _ = _home(kin)
    dur = 0.6 if short else 1.0
    traj = StepJointReference(q0, q0, 0.0, dur)

    def pulse(t: float) -> FloatArray:
        return np.array([1.0, 0.0, 0.0]) if 0.2 <= t < 0.3 else np.zeros(3)

    return ScenarioSetup(traj, q0, (0.0, dur), preview=False, disturbance=pulse,
                         notes="+1 N m on shoulder_1 during [0.2, 0.3) s")


def _conveyor(robot: Robot, kin: Any, short: bool, speed_m_s: float = 0.2, items: int | None = None,
              seed: int = 0, period_s: float = 1.5, jitter_s: float = 0.3, dwell_s: float = 0.1) -> ScenarioSetup:
    """Belt along +x, ``hover`` above it below the 20 deg pose, items from its upstream end;
    the place point beside the belt."""
    from delta_control.conveyor import (
        Belt,
        ConveyorPicker,
        PickSettings,
        conveyor_metrics,
        schedule_picks,
        seeded_items,
    )
    from delta_sim.dynamics import DeltaDynamics

    _, p_home = _home(kin)
    size = (robot.geometry.upper_arm_length + robot.geometry.forearm_length) / 1.018  # 1 on the thesis robot
    z = float(p_home[2]) - 0.05 * size
    belt = Belt(origin=(float(p_home[0]) - 0.35 * size, float(p_home[1]) - 0.08 * size, z), direction=(1.0, 0.0, 0.0),
                speed_m_s=speed_m_s, width_m=0.1 * size)
    place = (float(p_home[0]) - 0.15 * size, float(p_home[1]) + 0.1 * size, z + 0.03)
    picker = ConveyorPicker(robot, kin, 1e-3, belt.velocity(robot), PickSettings(place, dwell_s=dwell_s),
                            DeltaDynamics(robot))
    n = items if items is not None else (3 if short else 8)
    schedule = schedule_picks(picker, seeded_items(belt, n, period_s, seed, jitter_s=jitter_s))
    th0 = np.asarray(kin.inverse(np.asarray(place)), dtype=np.float64)

    def metrics(t: FloatArray, tool: FloatArray) -> dict[str, Any]:
        return {"conveyor": conveyor_metrics(schedule, t, tool)}

    return ScenarioSetup(schedule.trajectory, th0, (0.0, schedule.trajectory.duration), extra_metrics=metrics,
                         notes=f"belt {speed_m_s:g} m/s along +x at z = {z:.4f} m, {n} items every {period_s:g} s "
                               f"(+ up to {jitter_s:g} s, seed {seed}), place {np.round(place, 4).tolist()} m")


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("thesis-step20", "all joints 0 -> 20 deg below horizontal (sec. 5.7, table 5.3 PD)", _step20),
    Scenario("thesis-motor-pulse", "DC-motor plant, pulse train 20 <-> 30 deg, volts (sec. 5.9, table 5.5)",
             _motor_pulse),
    Scenario("thesis-circle", "100 mm, 0.5 Hz circle about (0, 0, z0) (sec. 5.10-5.11)", _circle),
    Scenario("thesis-step10", "q1 +10 deg from the 20 deg pose (sec. 5.13, tables 5.6/5.7)", _step10),
    Scenario("pick-place", "25 mm up, 305 mm across, 25 mm down and back, rounded corners", _pick_place),
    Scenario("hold", "hold the 20 deg pose; 1 N m, 0.1 s torque pulse on joint 1", _hold),
    Scenario("conveyor", "pick items from a moving belt (0.2 m/s), place them beside it", _conveyor),
)}


def make_controller(name: str, model_robot: Robot, dt: float, mode: PlantMode, setup: ScenarioSetup,
                    options: dict[str, Any] | None = None) -> Controller:
    """The controller ``name`` for a scenario, built on the controller's own robot ``model_robot``.

    ``options`` are passed to the controller's constructor (e.g. ``{"horizon": 30}`` for MPC);
    for ``pid``, ``kp``, ``ki``, ``kd`` and ``n`` among them replace the preset's gains.
    """
    opts = dict(options or {})
    model = ControllerModel(model_robot, include_actuator_inertia=(mode == "motor"))
    if name == "pid":
        preset = "thesis_table_5_5" if mode == "motor" else setup.pid_preset
        overrides = {k: opts.pop(k) for k in ("kp", "ki", "kd", "n") if k in opts}
        gains = replace(PID_PRESETS[preset], **overrides) if overrides else PID_PRESETS[preset]
        integrating = any(k > 0 for k in gains.ki)
        hold = model.gravity(setup.initial_theta)  # the torque that holds the start pose
        if mode == "motor":
            from delta_sim.motor import DCMotor

            mot = DCMotor.from_actuator(model_robot.actuator)
            volts = mot.resistance_ohm * hold / (mot.gear_ratio * mot.torque_constant_nm_per_a)
            return PIDController(gains, dt, mot.supply_voltage_v, "voltage",
                                 integrator_initial=volts if integrating else 0.0, **opts)
        return PIDController(gains, dt, model_robot.limits.torque_limit_nm, "torque",
                             integrator_initial=hold if integrating else 0.0, **opts)
    inner: Controller
    if name == "pdg":
        inner = PDGravityController(model, dt, **opts)
    elif name == "ctc":
        inner = ComputedTorqueController(model, dt, **opts)
    elif name == "mpc":
        inner = MPCController(model, dt, **opts)
    else:
        raise ParameterError(f"unknown controller {name!r}; choose one of {list(CONTROLLERS)}")
    if mode == "motor":
        return TorqueToVoltage(inner, model_robot)
    return inner


@dataclass(eq=False)
class ScenarioResult:
    """A scenario run: the setup, the feasibility report, the log and the metrics."""

    scenario: str
    controller: str
    robot: str
    setup: ScenarioSetup
    feasibility: FeasibilityReport
    log: RunLog
    metrics: dict[str, Any]
    config: dict[str, Any] = field(default_factory=dict)


def step_bound(robot: Robot, setup: ScenarioSetup) -> dict[str, float] | None:
    """Torque-limited lower bound on the step's settling time (joint 0 of the step), or None.

    Evaluated with the nominal robot's mass matrix and gravity at the start and the goal; the
    larger acceleration bounds of the two are used (a bound that holds along the path).
    """
    if setup.step is None or setup.mode != "torque":
        return None
    from delta_sim.dynamics import DeltaDynamics

    dyn = DeltaDynamics(robot)
    j = setup.step.joints[0]
    d = float(setup.step.qf[j] - setup.step.q0[j])
    lim = np.full(3, robot.limits.torque_limit_nm)
    a_acc = a_dec = 0.0
    for th in np.linspace(setup.step.q0, setup.step.qf, 5):
        b = torque_limited_step_bound(np.asarray(dyn.mass_matrix(th)), np.asarray(dyn.gravity_torque(th)),
                                      lim, j, d)
        a_acc = max(a_acc, b["acceleration_max_rad_s2"])
        a_dec = max(a_dec, b["deceleration_max_rad_s2"])
    return bang_bang_times(d, a_acc, a_dec)


def run_scenario(name: str, controller: str = "ctc", robot: Robot | None = None, *, payload_kg: float = 0.0,
                 model_error: float = 0.0, rate_hz: float = 1000.0, mode: PlantMode | None = None,
                 short: bool = False, encoder_quantization: bool = True,
                 controller_options: dict[str, Any] | None = None, friction_scale: float = 1.0,
                 measurement_delay_steps: int = 0, scenario_options: dict[str, Any] | None = None,
                 fastest: bool = False, torque_margin: float = DEFAULT_TORQUE_MARGIN,
                 plan_knows_payload: bool = True) -> ScenarioResult:
    """Run scenario ``name`` with ``controller`` on ``robot`` (default: the thesis robot).

    Args:
        payload_kg: unmodelled payload added to the *plant* (the controller does not know it).
        model_error: the controller's model has every mass scaled by ``1 + model_error``.
        rate_hz: control rate. mode: override the scenario's plant mode.
        short: the shortened version (fewer turns/cycles) used by the tests.
        friction_scale: the *plant's* joint friction (viscous and Coulomb) is ``robot.friction``
            times this; the controller's model keeps ``robot.friction`` (unmodelled friction).
        measurement_delay_steps: the controller sees each reading this many periods late.
        scenario_options: keyword arguments of the scenario's builder (``conveyor``: ``speed_m_s``,
            ``items``, ``seed``, ``period_s``, ``jitter_s``, ``dwell_s``).
        fastest: the scenario's path at its time-optimal timing (TOPP-RA through the dynamics of the
            robot with ``payload_kg``: the plan knows the load, the controller's model does not; with
            ``plan_knows_payload=False`` the plan is made for the nominal robot too; the torque at
            ``torque_margin`` of the limit; :mod:`delta_control.cycle`),
            evaluated over the whole motion. Cycle scenarios (``pick-place``, any ``fastest`` run)
            run ``CYCLE_TAIL_S`` past their end and report ``metrics["cycle"]``.
    """
    from delta_description import load_robot
    from delta_kinematics import DeltaKinematics
    from delta_sim import DeltaPlant
    from delta_sim.dynamics import DeltaDynamics

    if name not in SCENARIOS:
        raise ParameterError(f"unknown scenario {name!r}; available: {sorted(SCENARIOS)}")
    if controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {controller!r}; choose one of {list(CONTROLLERS)}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ParameterError(f"rate must be > 0 Hz, got {rate_hz!r}")
    robot = load_robot() if robot is None else robot
    kin = DeltaKinematics.from_robot(robot)
    setup = SCENARIOS[name].build(robot, kin, short, **(scenario_options or {}))
    if fastest:
        # the plan knows the payload (as a robot is given its load data); the controller's model does not
        known = payload_kg if plan_knows_payload else 0.0
        loaded = DeltaDynamics(robot.with_payload(robot.inertia.payload_mass + known))
        setup = fastest_setup(setup, robot, kin, loaded, torque_margin)
        controller_options = fastest_controller_options(controller, controller_options)
    is_cycle = fastest or name == "pick-place"
    plant_mode: PlantMode = setup.mode if mode is None else mode
    dt = 1.0 / rate_hz
    samples, feas = plan(setup.trajectory, robot, kin, dt, dynamics=DeltaDynamics(robot),
                         duration_s=setup.trajectory.duration + (CYCLE_TAIL_S if is_cycle else 0.0))
    if not (math.isfinite(friction_scale) and friction_scale >= 0):
        raise ParameterError(f"friction scale must be finite and >= 0, got {friction_scale!r}")
    plant_robot = robot.with_payload(robot.inertia.payload_mass + payload_kg)
    if friction_scale != 1.0:
        fr = robot.friction
        plant_robot = replace(plant_robot, friction=replace(
            fr, viscous_nm_s_per_rad=fr.viscous_nm_s_per_rad * friction_scale,
            coulomb_nm=fr.coulomb_nm * friction_scale))
    plant = DeltaPlant(plant_robot, mode=plant_mode, encoder_quantization=encoder_quantization)
    model_robot = robot.with_mass_error(model_error) if model_error else robot
    ctrl = make_controller(controller, model_robot, dt, plant_mode, setup, controller_options)
    preview = 0
    inner = getattr(ctrl, "inner", ctrl)
    if setup.preview and isinstance(inner, MPCController):
        preview = inner.preview_steps_needed
    log = run_closed_loop(plant, ctrl, ReferenceTable(samples, dt), kin, initial_theta=setup.initial_theta,
                          preview_steps=preview, disturbance=setup.disturbance,
                          measurement_delay_steps=measurement_delay_steps)
    metrics = compute_metrics(log, setup.window, setup.step)
    if log.kind == "torque":
        excess = np.max(np.abs(log.command)) - robot.limits.torque_limit_nm
        metrics["torque_limit_violation_nm"] = float(max(0.0, excess))
    if setup.extra_metrics is not None:
        metrics.update(setup.extra_metrics(log.t, log.cartesian_true))
    if is_cycle:
        metrics["cycle"] = cycle_metrics(log, setup.trajectory)
    bound = step_bound(robot, setup)
    if bound is not None:
        metrics["torque_limited_bound"] = bound
    metrics["feasibility"] = {
        "peak_joint_speed_rad_s": feas.peak_joint_speed_rad_s,
        "peak_cartesian_speed_m_s": feas.peak_cartesian_speed_m_s,
        "min_singularity_margin": feas.min_singularity_margin,
        "peak_feedforward_torque_nm": feas.peak_torque_nm,
    }
    config = {"scenario": name, "controller": controller, "robot": robot.name, "payload_kg": payload_kg,
              "model_error": model_error, "rate_hz": rate_hz, "mode": plant_mode, "short": short,
              "encoder_quantization": encoder_quantization, "friction_scale": friction_scale,
              "measurement_delay_steps": measurement_delay_steps,
              "controller_options": dict(controller_options or {}), "pid_preset": (
                  ("thesis_table_5_5" if plant_mode == "motor" else setup.pid_preset) if controller == "pid" else None),
              "scenario_options": dict(scenario_options or {}), "fastest": fastest,
              "torque_margin": torque_margin if fastest else None,
              "plan_knows_payload": plan_knows_payload if fastest else None, "notes": setup.notes}
    return ScenarioResult(name, controller, robot.name, setup, feas, log, metrics, config)


__all__ = ["CONTROLLERS", "HOME_RAD", "SCENARIOS", "Scenario", "ScenarioResult", "ScenarioSetup",
           "make_controller", "run_scenario", "step_bound"]
