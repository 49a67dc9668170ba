"""PD plus gravity compensation (thesis eq. 3.19): ``tau = Kp e + Kd e_dot + G_hat(theta)``.

The PD part is the thesis-form PID (``Ki = 0``) with its filtered derivative
``Kd N s / (s + N)`` acting on the error of the measured positions (so the velocity comes
from the measurements); ``G_hat`` is the gravity torque of the controller's own model at
the measured angles. Converges to the set point for constant references without an
integrator (the gravity term removes the steady-state error a plain PD has).
"""

from __future__ import annotations

from typing import Any

from delta_control.controllers.base import Command, CommandKind, Controller, JointMeasurement, measured_position
from delta_control.controllers.model import ControllerModel
from delta_control.controllers.pid import PIDController, PIDGains
from delta_control.reference import ReferenceSample
from delta_description.validation import per_joint, positive


class PDGravityController(Controller):
    """PD + gravity (see module docstring).

    Args:
        model: the controller's model (for ``G_hat``).
        dt: control period, s.
        kp: N m/rad, kd: N m s/rad, n: derivative filter, rad/s (default: table 5.3 gains).
        torque_limit_nm: saturation; default the model robot's limit.
    """

    kind: CommandKind = "torque"

    def __init__(self, model: ControllerModel, dt: float, kp: Any = 50.0, kd: Any = 3.0, n: Any = 1000.0,
                 torque_limit_nm: Any = None) -> None:
        self.model = model
        self.dt = positive(dt, "dt")
        lim = model.robot.limits.torque_limit_nm if torque_limit_nm is None else torque_limit_nm
        self.output_limit = per_joint(lim, "torque_limit_nm", positive=True)
        self.pd = PIDController(PIDGains(kp=kp, ki=0.0, kd=kd, n=n), self.dt, self.output_limit, "torque",
                                anti_windup="none")

    def reset(self) -> None:
        self.pd.reset()

    def step(self, t: float, measurement: JointMeasurement, reference: ReferenceSample) -> Command:
        q = measured_position(measurement)
        return self.pd.compute(reference.position - q, q, feedforward=self.model.gravity(q))


__all__ = ["PDGravityController"]
