"""Motor mode: turn any torque controller into one that outputs armature voltages.

The DC-motor plant (``delta_sim.DeltaPlant(mode="motor")``) is driven by volts. Per joint,
with the controller's own copy of the motor constants (``delta_sim.DCMotor`` from its
robot's actuator datasheet): gear ratio ``N``, torque constant ``K``, resistance ``R``,
inductance ``L``, reflected rotor damping ``b_N``::

    joint torque   tau = N K i - b_N omega          ->  i* = (tau* + b_N omega) / (N K)
    armature       L di/dt = v - R i - K N omega    (back-EMF K N omega)

The electrical time constant ``L / R`` (~2.7 ms on the thesis motor) is not small against a
1 ms period, so the voltage is the exact one-step (deadbeat) inverse of the ZOH-discretized
armature circuit when the plant reports the current, and the static inverse otherwise::

    v = K N omega_mid + R (i* - a i_measured) / (1 - a),   a = exp(-R dt / L)
    v = K N omega_mid + R i*                                  (no current measurement)

(back-EMF feed-forward in both), saturated at the supply voltage. The deadbeat law assumes the
voltage applies from the instant the current was measured; in a real-time loop whose command lands
:attr:`~delta_control.controllers.base.Controller.lookahead_s` later it goes unstable once that
delay nears a period (measured on the emulated drivers' firmware with scripted time: stable at
0.8 ms of delay at 1 kHz, oscillating at 1.5 ms; fine at 1.5 ms at 250 Hz). So while the running
mean of the look-ahead exceeds :data:`DEADBEAT_MAX_LOOKAHEAD` periods (back below
:data:`DEADBEAT_RESUME_LOOKAHEAD`), the static inverse is used even with a current measurement. The joint speed changes
within a period (up to ~0.05 rad/s at full torque, i.e. 0.25 N m of rotor damping and 0.3 V
of back-EMF on the thesis motor), so ``i*`` uses the predicted speed at the end of the period
and the back-EMF the speed at its middle (``omega_hat`` plus the acceleration estimated from
successive ``omega_hat``); without that, the delivered torque falls short while accelerating
and braking, the MPC's disturbance estimate flips sign at the switch and the step overshoots. ``omega_hat`` is the inner
controller's velocity estimate when it has an observer, else that of a small observer here.
"""

from __future__ import annotations

import math

import numpy as np

from delta_control.controllers.base import Command, CommandKind, Controller, JointMeasurement, measured_position
from delta_control.controllers.observer import ExtendedStateObserver, step_interval
from delta_control.reference import ReferenceSample
from delta_description import Robot
from delta_description.validation import FloatArray

#: Above this running mean of the look-ahead, in control periods, the deadbeat current law is off.
DEADBEAT_MAX_LOOKAHEAD = 0.6
#: ... and back on below this (hysteresis: a jittery look-ahead does not toggle the law).
DEADBEAT_RESUME_LOOKAHEAD = 0.45
#: Weight of each step's look-ahead in the running mean.
LOOKAHEAD_SMOOTHING = 0.05


class TorqueToVoltage(Controller):
    """Wrap a torque controller for the DC-motor plant (see module docstring).

    Args:
        inner: a controller with ``kind == "torque"``.
        robot: the controller's robot (for its actuator constants).
        use_current_feedback: use the sample's ``current_a`` when present (deadbeat law).
    """

    kind: CommandKind = "voltage"

    def __init__(self, inner: Controller, robot: Robot, use_current_feedback: bool = True) -> None:
        from delta_sim.motor import DCMotor

        self.inner = inner
        self.dt = inner.dt
        self.predicts = inner.predicts
        self.spans_intervals = inner.spans_intervals
        self.motor = DCMotor.from_actuator(robot.actuator)
        m = self.motor
        self.output_limit = np.full(3, m.supply_voltage_v)
        self._nk = m.gear_ratio * m.torque_constant_nm_per_a
        self._bn = m.reflected_damping_nm_s_per_rad
        self._emf = m.torque_constant_nm_per_a * m.gear_ratio
        self._r = m.resistance_ohm
        self._a = math.exp(-m.resistance_ohm * self.dt / m.inductance_h)
        self.use_current_feedback = use_current_feedback
        self._observer = ExtendedStateObserver(self.dt, 150.0)
        self.reset()

    @property
    def lookahead_s(self) -> float:  # the inner controller predicts (or not)
        return self.inner.lookahead_s

    @lookahead_s.setter
    def lookahead_s(self, seconds: float) -> None:
        self.inner.lookahead_s = seconds

    def reset(self) -> None:
        self.inner.reset()
        self._observer.reset()
        self._omega_prev: FloatArray | None = None
        self._t_prev: float | None = None
        self._lookahead_mean = 0.0
        #: the deadbeat current law is on (off while the look-ahead is too long for it)
        self.deadbeat = True

    def prepare(self) -> None:
        self.inner.prepare()

    def _omega(self, measurement: JointMeasurement) -> FloatArray:
        state = getattr(self.inner, "last_state", None)
        obs = getattr(self.inner, "observer", None)
        if obs is not None and isinstance(obs, ExtendedStateObserver) and obs.initialized and state is not None:
            return np.asarray(state[1], dtype=np.float64)
        _, w, _ = self._observer.update(measured_position(measurement))
        return w

    def step(self, t: float, measurement: JointMeasurement, reference: ReferenceSample) -> Command:
        cmd = self.inner.step(t, measurement, reference)
        omega = self._omega(measurement)
        # The speed changes within the period: damping is taken at its end (where the deadbeat
        # current lands), the back-EMF at its middle (it acts over the whole period).
        h = step_interval(t, self._t_prev, self.dt)  # the real interval (longer after lost readings)
        accel = np.zeros(3) if self._omega_prev is None else (omega - self._omega_prev) / h
        self._omega_prev, self._t_prev = omega, t
        i_star = (cmd.value + self._bn * (omega + accel * self.dt)) / self._nk
        emf = self._emf * (omega + 0.5 * accel * self.dt)
        current = getattr(measurement, "current_a", None)
        self._lookahead_mean += LOOKAHEAD_SMOOTHING * (self.lookahead_s - self._lookahead_mean)
        periods = self._lookahead_mean / self.dt
        if self.deadbeat and periods > DEADBEAT_MAX_LOOKAHEAD:
            self.deadbeat = False
        elif not self.deadbeat and periods < DEADBEAT_RESUME_LOOKAHEAD:
            self.deadbeat = True
        if self.use_current_feedback and current is not None and self.deadbeat:
            i_meas = np.asarray(current, dtype=np.float64)
            raw = emf + self._r * (i_star - self._a * i_meas) / (1.0 - self._a)
        else:
            raw = emf + self._r * i_star
        volts, sat = self.saturate(raw)
        return Command(volts, "voltage", sat | cmd.saturated, cmd.fallback, cmd.note, cmd.solve_time_s,
                       cmd.iterations, cmd.compute_time_s)


__all__ = ["DEADBEAT_MAX_LOOKAHEAD", "DEADBEAT_RESUME_LOOKAHEAD", "LOOKAHEAD_SMOOTHING", "TorqueToVoltage"]
