"""Computed-torque control with a PD/PID outer loop (thesis eq. 3.13-3.17, 3.22).

With the tracking error ``e = theta_d - theta`` (thesis eq. 3.7) the law is::

    v   = theta_ddot_d + Kd e_dot + Kp e + Ki integral(e) - d_hat
    tau = M_hat(theta) v + h_hat(theta, omega) + f_hat(omega)

so that with a perfect model ``e_ddot + Kd e_dot + Kp e + Ki integral(e) = 0`` (eq. 3.18,
with the thesis's sign slip fixed: its eq. 3.13 writes ``D (theta_ddot_d - u)`` with
``u = -Kv e_dot - Kp e``, which is the same thing). The model ``M_hat, h_hat, f_hat`` is the
controller's own :class:`~delta_control.controllers.model.ControllerModel`. ``theta`` and
``omega`` come from the :class:`~delta_control.controllers.observer.ExtendedStateObserver`
fed with the measured (quantized) positions; its disturbance estimate ``d_hat`` (rad/s^2)
is the integral action against model error. The torque is saturated at the limit; the
observer is told the acceleration the model expects from the *saturated* torque, so the
disturbance estimate does not wind up while saturated.

With :attr:`~delta_control.controllers.base.Controller.lookahead_s` > 0 (a real-time loop whose
command takes effect that long after the measurement) the law runs on the observer's estimate
carried forward by the look-ahead with the acceleration still applied
(:meth:`~delta_control.controllers.observer.ExtendedStateObserver.predict`), against the
reference for that instant, which the caller looks up.

The model terms ``M_hat`` and ``h_hat`` (the Pinocchio part of a step, ~30 us of ~100) are
evaluated at the observer's one-period prediction of the state the law will run at, which does
not need the new measurement: :meth:`ComputedTorqueController.prepare` computes them while the
loop waits for it (a lockstep plant is stepping meanwhile). The new measurement moves the estimate
by the observer's correction only; when that exceeds :attr:`~ComputedTorqueController.prediction_tolerance_rad`
or :attr:`~ComputedTorqueController.prediction_tolerance_rad_s` (a hard stop, a push, the first steps), the
terms are evaluated at the estimate itself. Friction ``f_hat`` is always evaluated at the estimate.

Default gains: critically damped outer loop at 40 rad/s (``Kp = 1600 1/s^2``,
``Kd = 80 1/s``) and an observer at 200 rad/s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from delta_control.controllers.base import Command, CommandKind, Controller, JointMeasurement, measured_position
from delta_control.controllers.model import ControllerModel
from delta_control.controllers.observer import ExtendedStateObserver
from delta_control.reference import ReferenceSample
from delta_description.errors import DeltaError
from delta_description.validation import FloatArray, non_negative, per_joint, positive


class ComputedTorqueController(Controller):
    """Computed torque + PD/PID outer loop + disturbance observer (see module docstring).

    Args:
        model: the controller's model.
        dt: control period, s.
        torque_limit_nm: saturation (scalar or (3,)); default the model robot's limit.
        kp: 1/s^2, kd: 1/s, ki: 1/s^3 (outer-loop gains, per joint or scalar).
        observer_bandwidth_rad_s: ESO bandwidth.
        disturbance_estimation: use ``d_hat`` (else a plain velocity observer, ``d_hat = 0``).
    """

    kind: CommandKind = "torque"
    #: The model terms prepared at the prediction are used while the measurement moves the estimate
    #: by at most this much (rad, rad/s; see the module docstring and docs/controllers.md for the
    #: torque error this bounds); beyond, they are evaluated at the estimate.
    prediction_tolerance_rad: float = 1e-3
    prediction_tolerance_rad_s: float = 0.05

    def __init__(self, model: ControllerModel, dt: float, torque_limit_nm: Any = None,
                 kp: Any = 1600.0, kd: Any = 80.0, ki: Any = 0.0, observer_bandwidth_rad_s: float = 200.0,
                 disturbance_estimation: bool = True) -> None:
        self.model = model
        self.dt = positive(dt, "dt")
        lim = model.robot.limits.torque_limit_nm if torque_limit_nm is None else torque_limit_nm
        self.output_limit = per_joint(lim, "torque_limit_nm", positive=True)
        self.kp = per_joint(kp, "kp", non_negative=True)
        self.kd = per_joint(kd, "kd", non_negative=True)
        self.ki = per_joint(ki, "ki", non_negative=True)
        self.observer = ExtendedStateObserver(self.dt, non_negative(observer_bandwidth_rad_s, "bandwidth"),
                                              estimate_disturbance=disturbance_estimation)
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self._integral = np.zeros(3)
        self.last_state: tuple[FloatArray, FloatArray, FloatArray] = (np.zeros(3), np.zeros(3), np.zeros(3))
        #: (theta, omega) predicted for the next step and M, h (no friction) there; see :meth:`prepare`
        self._prepared: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        #: steps whose model terms were evaluated at the estimate (no prediction, or beyond the tolerance)
        self.unprepared_steps = 0

    def estimate(self, measurement: JointMeasurement, t: float | None = None
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Observer update with the measurement taken at ``t`` (s): (theta_hat, omega_hat, d_hat)."""
        state = self.observer.update(measured_position(measurement), t)
        self.last_state = state
        return state

    def apply(self, theta: FloatArray, omega: FloatArray, v: FloatArray,
              m: FloatArray | None = None, h: FloatArray | None = None) -> Command:
        """Torque for virtual acceleration ``v`` at the estimated state; saturates, informs the observer."""
        if m is None or h is None:
            m, h = self.model.mass_and_bias(theta, omega)
        raw = m @ v + h
        tau, sat = self.saturate(raw)
        a_model = v + np.linalg.solve(m, tau - raw) if np.any(sat) else v
        self.observer.set_applied_acceleration(a_model)
        return Command(tau, "torque", sat)

    predicts = True
    spans_intervals = True

    def prepare(self) -> None:
        """``M_hat`` and ``h_hat`` at the observer's prediction for the next step (one period plus the
        look-ahead ahead of the last estimate, with the applied acceleration): the measurement-free
        part of the next :meth:`step` (see the module docstring)."""
        if self._prepared is not None or not self.observer.initialized:
            return
        theta, omega = self.observer.predict(self.dt + self.lookahead_s)
        try:
            m, h = self.model.rigid_mass_and_bias(theta, omega)
        except DeltaError:  # a prediction outside the workspace: the step evaluates at the estimate
            return          # (and refuses there, to its caller, if that is outside too)
        self._prepared = (theta, omega, m, h)

    def _model_terms(self, theta: FloatArray, omega: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``M_hat`` and ``h_hat + f_hat`` for the law at ``(theta, omega)``: the prepared terms when the
        prediction is within the tolerance, else evaluated here."""
        pre, self._prepared = self._prepared, None
        if pre is not None:
            tp, wp, m, h = pre
            if (float(np.max(np.abs(theta - tp))) <= self.prediction_tolerance_rad
                    and float(np.max(np.abs(omega - wp))) <= self.prediction_tolerance_rad_s):
                return m, h + self.model.friction(omega)
        self.unprepared_steps += 1
        return self.model.mass_and_bias(theta, omega)

    def step(self, t: float, measurement: JointMeasurement, reference: ReferenceSample) -> Command:
        self.prepare()  # a no-op when the loop already called it: the same terms either way
        theta, omega, d_hat = self.estimate(measurement, t)
        if self.lookahead_s > 0.0:  # act for the instant the command takes effect (the reference is for it)
            theta, omega = self.observer.predict(self.lookahead_s)
            self.last_state = (theta, omega, d_hat)
        e = reference.position - theta
        e_dot = reference.velocity - omega
        v = reference.acceleration + self.kd * e_dot + self.kp * e + self.ki * self._integral - d_hat
        m, h = self._model_terms(theta, omega)
        cmd = self.apply(theta, omega, v, m, h)
        if np.any(self.ki > 0.0):
            pushing = cmd.saturated & (np.sign(e) == np.sign(v))
            span = self.observer.last_interval_s  # the time this step spans (longer after lost readings)
            self._integral = np.where(pushing, self._integral, self._integral + span * e)
        return cmd


__all__ = ["ComputedTorqueController"]
