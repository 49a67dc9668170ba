"""The controller's own model of the robot (built from its own copy of the parameters).

A model-based controller never reads the plant's model: it gets a :class:`ControllerModel`
built from a :class:`~delta_description.Robot` that may differ from the simulated one
(``robot.with_mass_error(0.2)``, no payload, ...), which is how model error is studied.

``tau = M(theta) theta_ddot + h(theta, omega) + f(omega)`` with ``M`` and
``h = c + G`` from :class:`delta_sim.DeltaDynamics` (Pinocchio, closed chain) and the joint
friction ``f(omega) = b omega + c tanh(omega / w_s)`` of ``robot.friction``. The controller
evaluates ``f`` at an *estimated* velocity, so its Coulomb term uses a smoothing speed of at
least ``min_coulomb_smoothing_rad_s`` (0.05 rad/s): with the tiny plant value (0.01 rad/s) the
velocity estimate's noise at standstill would make the compensation chatter by +/- c.
"""

from __future__ import annotations

import numpy as np

from delta_description import Robot
from delta_description.validation import FloatArray


class ControllerModel:
    """M, h and friction of the controller's copy of the robot.

    Args:
        robot: the controller's robot (its belief, not necessarily the plant).
        include_actuator_inertia: add the reflected motor/gear inertia to M (must match what
            the plant simulates; the torque-mode plant of ``delta_sim`` says which).
        compensate_friction: add ``f(omega)`` to the bias.
        forearm_model: ``"rigid"`` or ``"lumped"`` (``delta_sim.DeltaDynamics``).
    """

    def __init__(self, robot: Robot, include_actuator_inertia: bool = False, compensate_friction: bool = True,
                 forearm_model: str = "rigid", min_coulomb_smoothing_rad_s: float = 0.05) -> None:
        from delta_sim.dynamics import DeltaDynamics

        self.robot = robot
        self.include_actuator_inertia = include_actuator_inertia
        self.dynamics = DeltaDynamics(robot, forearm_model=forearm_model,
                                      include_actuator_inertia=include_actuator_inertia)
        fr = robot.friction
        self.compensate_friction = compensate_friction
        self._b = fr.viscous_nm_s_per_rad
        self._c = fr.coulomb_nm
        self._ws = max(fr.coulomb_smoothing_rad_s, min_coulomb_smoothing_rad_s)
        self._zero = np.zeros(3)

    def friction(self, omega: FloatArray) -> FloatArray:
        """Friction torque the model expects at joint speeds ``omega`` (3,), N m."""
        if not self.compensate_friction:
            return np.zeros(3)
        out: FloatArray = self._b * omega + self._c * np.tanh(omega / self._ws)
        return out

    def mass_and_bias(self, theta: FloatArray, omega: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``M(theta)`` (3, 3) kg m^2 and ``h(theta, omega) + f(omega)`` (3,) N m."""
        m, h = self.rigid_mass_and_bias(theta, omega)
        bias: FloatArray = h + self.friction(omega)
        return m, bias

    def rigid_mass_and_bias(self, theta: FloatArray, omega: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``M(theta)`` (3, 3) kg m^2 and ``h(theta, omega)`` (3,) N m of the mechanism, without friction
        (the Pinocchio part: ~30 us, where the friction is ~3 us)."""
        m, h = self.dynamics.mass_and_bias(theta, omega)
        return m, h

    def gravity(self, theta: FloatArray) -> FloatArray:
        """``G(theta)``, N m: the torque that holds the robot still."""
        return np.asarray(self.dynamics.gravity_torque(theta), dtype=np.float64)

    def inverse(self, theta: FloatArray, omega: FloatArray, theta_ddot: FloatArray) -> FloatArray:
        """Torque (3,) N m for ``theta_ddot`` at ``(theta, omega)`` including friction."""
        m, h = self.mass_and_bias(theta, omega)
        out: FloatArray = m @ theta_ddot + h
        return out


__all__ = ["ControllerModel"]
