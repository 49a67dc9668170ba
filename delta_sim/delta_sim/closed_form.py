"""Independent closed-form Delta dynamics: the thesis's virtual-work model, eqs. (2.42)-(2.55).

Written from the equations, not from the Pinocchio code, as a cross-check of
:class:`delta_sim.DeltaDynamics` with ``forearm_model="lumped"``. Assumptions (section 2.6.1):
forearm rod inertia neglected, half of each forearm's mass at each end. With ``m_b`` ONE rod's
mass, a parallelogram (two rods) puts ``m_b`` at the elbow and ``m_b`` at the platform, so

* upper arms: ``I_a = (I_s + m_b l_a^2) I`` (eq. 2.45 with ``I_s = m_a l_a^2 / 3`` for the
  thesis's uniform rod), gravity torque ``M_Ga = (m_a r_c + m_b l_a) g cos(theta)`` (eq. 2.43
  with ``r_c = l_a / 2``);
* platform: ``M_p = (m_platform + m_payload + 3 m_b) I`` (eq. 2.46),
  ``F_Gp = [0, 0, -M_p g]`` (eq. 2.44);
* ``M = I_a + J^T M_p J`` (2.53), ``V = J^T M_p J_dot`` (2.54), ``G = -M_Ga - J^T F_Gp``
  (2.55), ``tau = M theta_ddot + V theta_dot + G`` (2.41).

Signs are for this project's angle convention (theta > 0: elbow below the base plane), where
the thesis's eq. (2.43)/(2.55) hold as printed; see docs/dynamics.md.

The kinematics here are also self-contained: forward kinematics by eliminating x and y from
the three sphere equations (a quadratic in z), ``J = dp/dtheta`` and ``J_dot`` from
differentiating the loop-closure equations ``|p + E_i - B_i(theta_i)|^2 = l_b^2``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delta_description import Robot
from delta_description.errors import UnreachableError
from delta_description.validation import joint_array

FloatArray = NDArray[np.float64]


class ClosedFormDynamics:
    """Thesis lumped-mass virtual-work dynamics of a Delta (single state, ``(3,)`` arrays)."""

    def __init__(self, robot: Robot) -> None:
        g, m = robot.geometry, robot.inertia
        self.f, self.e = g.base_radius, g.platform_radius
        self.la, self.lb = g.upper_arm_length, g.forearm_length
        self.grav = robot.gravity_m_s2
        phi = np.deg2rad([0.0, 120.0, 240.0])
        self.c, self.s = np.cos(phi), np.sin(phi)
        mb = m.forearm_rod_mass
        self.i_a = robot.upper_arm_inertia_about_shoulder + mb * self.la**2
        self.arm_moment = m.upper_arm_mass * robot.upper_arm_com_distance + mb * self.la
        self.m_p = robot.moving_platform_mass + 3.0 * mb

    # ----- kinematics -----------------------------------------------------------------------
    def _elbow_terms(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Elbows B (3,3), dB/dtheta (3,3) and d2B/dtheta2 (3,3), one row per arm."""
        ct, st = np.cos(theta), np.sin(theta)
        radial = self.f + self.la * ct
        b = np.stack([radial * self.c, radial * self.s, -self.la * st], axis=1)
        db = np.stack([-self.la * st * self.c, -self.la * st * self.s, -self.la * ct], axis=1)
        ddb = np.stack([-self.la * ct * self.c, -self.la * ct * self.s, self.la * st], axis=1)
        return b, db, ddb

    def platform_position(self, theta: FloatArray) -> FloatArray:
        """Forward kinematics, lower solution (m)."""
        b, _, _ = self._elbow_terms(theta)
        centres = b - self.e * np.stack([self.c, self.s, np.zeros(3)], axis=1)
        # |p - S_i|^2 = l_b^2; subtracting equation 1 from 2 and 3 leaves two linear
        # equations; solve them for (x, y) as affine functions of z.
        s1 = centres[0]
        rows = 2.0 * (centres[1:] - s1)  # (2, 3)
        rhs = np.sum(centres[1:] ** 2, axis=1) - np.sum(s1**2)
        m2 = rows[:, :2]
        xy0 = np.linalg.solve(m2, rhs)
        xy1 = np.linalg.solve(m2, -rows[:, 2])
        # p = (xy0 + z xy1, z): |p - s1|^2 = l_b^2 is a quadratic in z
        d0 = xy0 - s1[:2]
        qa = xy1 @ xy1 + 1.0
        qb = 2.0 * (d0 @ xy1 - s1[2])
        qc = d0 @ d0 + s1[2] ** 2 - self.lb**2
        disc = qb * qb - 4.0 * qa * qc
        if disc < 0.0:
            raise UnreachableError(f"theta = {theta.tolist()} rad is outside the reachable set")
        z = (-qb - np.sqrt(disc)) / (2.0 * qa)
        return np.array([xy0[0] + z * xy1[0], xy0[1] + z * xy1[1], z])

    def jacobians(self, theta: FloatArray, theta_dot: FloatArray
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(p, J, J_dot)``: platform position, ``dp/dtheta`` and its time derivative."""
        p = self.platform_position(theta)
        b, db, ddb = self._elbow_terms(theta)
        joints = p + self.e * np.stack([self.c, self.s, np.zeros(3)], axis=1)
        w = joints - b  # rows w_i = C_i - B_i
        # d/dt |w_i|^2 = 0:  w_i . p_dot = (w_i . dB_i) theta_dot_i  ->  A p_dot = D theta_dot
        a = w
        dd = np.diag(np.sum(w * db, axis=1))
        jac = np.linalg.solve(a, dd)
        p_dot = jac @ theta_dot
        w_dot = p_dot - db * theta_dot[:, None]
        # A_dot p_dot + A p_ddot = D_dot theta_dot + D theta_ddot; D_ii depends on w and theta_i
        dd_dot = np.diag(np.sum(w_dot * db, axis=1) + np.sum(w * ddb, axis=1) * theta_dot)
        jac_dot = np.linalg.solve(a, dd_dot - w_dot @ jac)
        return p, jac, jac_dot

    # ----- the thesis's equations ------------------------------------------------------------
    def mass_matrix(self, theta: ArrayLike) -> FloatArray:
        """Eq. (2.53): ``M = I_a + J^T M_p J``."""
        th = joint_array(theta, "theta", batch=False)
        _, jac, _ = self.jacobians(th, np.zeros(3))
        return np.asarray(self.i_a * np.eye(3) + self.m_p * jac.T @ jac)

    def coriolis_matrix(self, theta: ArrayLike, theta_dot: ArrayLike) -> FloatArray:
        """Eq. (2.54): ``V = J^T M_p J_dot`` (multiplies ``theta_dot``)."""
        th = joint_array(theta, "theta", batch=False)
        thd = joint_array(theta_dot, "theta_dot", batch=False)
        _, jac, jac_dot = self.jacobians(th, thd)
        return np.asarray(self.m_p * jac.T @ jac_dot)

    def gravity_torque(self, theta: ArrayLike) -> FloatArray:
        """Eq. (2.55): ``G = -M_Ga - J^T F_Gp``."""
        th = joint_array(theta, "theta", batch=False)
        _, jac, _ = self.jacobians(th, np.zeros(3))
        m_ga = self.arm_moment * self.grav * np.cos(th)
        f_gp = np.array([0.0, 0.0, -self.m_p * self.grav])
        return np.asarray(-m_ga - jac.T @ f_gp)

    def inverse(self, theta: ArrayLike, theta_dot: ArrayLike, theta_ddot: ArrayLike) -> FloatArray:
        """Eq. (2.41): ``tau = M theta_ddot + V theta_dot + G``."""
        thd = joint_array(theta_dot, "theta_dot", batch=False)
        thdd = joint_array(theta_ddot, "theta_ddot", batch=False)
        return np.asarray(self.mass_matrix(theta) @ thdd
                          + self.coriolis_matrix(theta, thd) @ thd + self.gravity_torque(theta))

    def forward(self, theta: ArrayLike, theta_dot: ArrayLike, tau: ArrayLike) -> FloatArray:
        """``theta_ddot = M^-1 (tau - V theta_dot - G)`` (thesis eq. 2.56, no friction)."""
        thd = joint_array(theta_dot, "theta_dot", batch=False)
        ta = joint_array(tau, "tau", batch=False)
        rhs = ta - self.coriolis_matrix(theta, thd) @ thd - self.gravity_torque(theta)
        return np.asarray(np.linalg.solve(self.mass_matrix(theta), rhs))


__all__ = ["ClosedFormDynamics"]
