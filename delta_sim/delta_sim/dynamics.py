"""Closed-chain Delta dynamics in actuated coordinates, computed by Pinocchio.

The equation of motion in the three shoulder angles ``theta`` (rad) is::

    tau = M(theta) theta_ddot + c(theta, theta_dot) + G(theta)

with ``tau`` the shoulder torques (N m, positive about the shoulder axis, i.e. pushing the elbow
down), ``M`` the 3x3 mass matrix, ``c`` the Coriolis/centrifugal torque vector and ``G`` the
gravity torque: the torque that holds the robot still (negative where the motor lifts).

How it is computed: for a given ``(theta, theta_dot)`` every other coordinate of the Pinocchio
tree (platform translation, universal-joint angles) and its rate follow in closed form
(:mod:`delta_sim._chain`), so the state is loop-consistent to round-off. Then

* forward dynamics: ``pin.constraintDynamics`` (the KKT system of the tree and the three loop
  closures, mu = 0) gives all 12 accelerations; the shoulder ones are ``theta_ddot``;
* mass matrix and gravity: ``M = S^T M_tree S`` and ``G = S^T g_tree`` with ``S = dq/dtheta``
  the loop-consistent velocity basis (12 x 3), because the constraint forces do no work on
  motions ``S dtheta`` (virtual work);
* bias ``h = c + G = -M theta_ddot(tau = 0)`` and ``inverse = M theta_ddot + h``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from delta_description import Robot
from delta_description.validation import joint_array
from delta_sim._chain import ChainGeometry
from delta_sim.pinocchio_model import build_pinocchio_model

FloatArray = NDArray[np.float64]

#: Finite-difference steps of :meth:`DeltaDynamics.linearize` (central differences).
LINEARIZE_STEP_RAD = 1e-6
LINEARIZE_STEP_RAD_S = 1e-5


def reflected_actuator_inertia(robot: Robot) -> float:
    """Actuator inertia seen at each shoulder, kg m^2: ``N^2 J_rotor + J_gear``.

    The gear inertia of the description is about the output (joint) shaft (see
    docs/dynamics.md for why), so it is added as is; the rotor turns ``N`` times faster.
    """
    a = robot.actuator
    return a.gear_ratio**2 * a.rotor_inertia_kg_m2 + a.gear_inertia_kg_m2


class DeltaDynamics:
    """Rigid-body dynamics of the closed-chain Delta (mechanism only: no friction, no motors).

    Args:
        robot: the robot (payload included through ``robot.moving_platform_mass``).
        forearm_model: ``"rigid"`` (default: each parallelogram's rods as slender rigid rods)
            or ``"lumped"`` (thesis section 2.6.1: half of each forearm's mass at each end).
        include_actuator_inertia: add the reflected rotor and gear inertia
            (:func:`reflected_actuator_inertia`) to each shoulder, as the motor-mode plant does.

    All methods take ``(3,)`` arrays (or ``(N, 3)`` batches, computed row by row) in rad, rad/s,
    rad/s^2 and N m. Not thread-safe (one Pinocchio ``Data`` per instance).

    Raises (every method):
        InputError: wrong shape or non-finite input.
        UnreachableError: ``theta`` outside the reachable set.
        SingularityError: ``theta`` at a direct-kinematic singularity.
    """

    def __init__(self, robot: Robot, forearm_model: str = "rigid",
                 include_actuator_inertia: bool = False) -> None:
        self.robot = robot
        self.forearm_model = forearm_model
        self.actuator_inertia_kg_m2 = (reflected_actuator_inertia(robot)
                                       if include_actuator_inertia else 0.0)
        self.pinocchio = build_pinocchio_model(robot, forearm_model, self.actuator_inertia_kg_m2)
        self.chain = ChainGeometry(robot)
        pm = self.pinocchio
        self._model = pm.model
        self._data = pm.data
        self._data2 = pm.model.createData()  # for crba / gravity / energy (never shared with cd)
        self._cms = pm.constraint_models
        self._cds = pm.constraint_datas
        self._prox = pm.prox

    # ----- fast paths (floats in, floats out; no validation) -----------------------------
    def _accel(self, t: tuple[float, float, float], td: tuple[float, float, float],
               tau: tuple[float, float, float]) -> tuple[float, float, float]:
        """theta_ddot for floats (the plant's inner loop); shoulders at q[3], q[6], q[9]."""
        q, v, _, _ = self.chain.full_state(t, td)
        qvt = np.array(q + v + [0.0, 0.0, 0.0, tau[0], 0.0, 0.0, tau[1], 0.0, 0.0, tau[2], 0.0, 0.0])
        a = pin.constraintDynamics(self._model, self._data, qvt[:12], qvt[12:24], qvt[24:],
                                   self._cms, self._cds, self._prox).tolist()
        return a[3], a[6], a[9]

    def _basis(self, t: tuple[float, float, float]) -> tuple[FloatArray, FloatArray]:
        """Loop-consistent configuration q (12,) and velocity basis S = dq/dtheta (12, 3)."""
        q, cols = self.chain.basis(t)
        return np.array(q), np.array(cols).T

    def _mass(self, t: tuple[float, float, float]) -> FloatArray:
        qa, s = self._basis(t)
        m_tree = pin.crba(self._model, self._data2, qa)
        return np.asarray(s.T @ m_tree @ s)

    def _mass_bias(self, t: tuple[float, float, float], td: tuple[float, float, float]
                   ) -> tuple[FloatArray, FloatArray]:
        """``M`` and ``h`` for floats: the chain solved once for the basis and the velocity."""
        chain = self.chain
        pos = chain.positions(t)
        s = np.array([chain.velocities(pos, e)[0] for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]).T
        q = np.array(pos[0])
        v = np.array(chain.velocities(pos, td)[0])
        m = s.T @ pin.crba(self._model, self._data2, q) @ s
        a = pin.constraintDynamics(self._model, self._data, q, v, np.zeros(12), self._cms, self._cds, self._prox)
        return m, -(m @ np.array((a[3], a[6], a[9])))

    # ----- public API ---------------------------------------------------------------------
    @staticmethod
    def _rows(fn: Callable[..., FloatArray], *arrays: FloatArray) -> FloatArray:
        if arrays[0].ndim == 1:
            return fn(*(a.tolist() for a in arrays))
        n = {a.shape[0] for a in arrays}
        if len(n) != 1:
            from delta_description.errors import InputError
            raise InputError(f"batched inputs must have the same number of rows, got "
                             f"{[a.shape for a in arrays]}")
        return np.array([fn(*(row.tolist() for row in rows))
                         for rows in zip(*arrays, strict=True)])

    def _check(self, **arrays: ArrayLike) -> list[FloatArray]:
        out = [joint_array(v, k) for k, v in arrays.items()]
        if len(out) > 1 and any(a.ndim != out[0].ndim for a in out):
            from delta_description.errors import InputError
            raise InputError(f"inputs must all be (3,) or all (N, 3), got "
                             f"{ {k: a.shape for k, a in zip(arrays, out, strict=True)} }")
        return out

    def forward(self, theta: ArrayLike, theta_dot: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Joint accelerations (rad/s^2) under shoulder torques ``tau`` (N m)."""
        th, thd, ta = self._check(theta=theta, theta_dot=theta_dot, tau=tau)
        return self._rows(lambda a, b, c: np.array(self._accel(a, b, c)), th, thd, ta)

    def inverse(self, theta: ArrayLike, theta_dot: ArrayLike, theta_ddot: ArrayLike) -> FloatArray:
        """Shoulder torques (N m) that produce ``theta_ddot`` at state ``(theta, theta_dot)``."""
        th, thd, thdd = self._check(theta=theta, theta_dot=theta_dot, theta_ddot=theta_ddot)

        def one(t: tuple[float, float, float], td: tuple[float, float, float],
                tdd: tuple[float, float, float]) -> FloatArray:
            m, h = self._mass_bias(t, td)
            return np.asarray(m @ np.array(tdd) + h)

        return self._rows(one, th, thd, thdd)

    def mass_matrix(self, theta: ArrayLike) -> FloatArray:
        """Joint-space mass matrix ``M(theta)``, kg m^2, ``(3, 3)`` (or ``(N, 3, 3)``)."""
        (th,) = self._check(theta=theta)
        return self._rows(self._mass, th)

    def mass_and_bias(self, theta: ArrayLike, theta_dot: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(M(theta), h(theta, theta_dot))`` of one state in one pass (the computed-torque and MPC
        controllers' every step): the closed-chain configuration is solved once for both, where
        :meth:`mass_matrix` and :meth:`bias_torque` solve it once each. ``(3,)`` inputs only.

        Returns:
            ``M`` (3, 3) kg m^2 and ``h = c + G`` (3,) N m.
        """
        th = joint_array(theta, "theta", batch=False)
        thd = joint_array(theta_dot, "theta_dot", batch=False)
        a, b, c = th.tolist()
        ad, bd, cd = thd.tolist()
        return self._mass_bias((a, b, c), (ad, bd, cd))

    def gravity_torque(self, theta: ArrayLike) -> FloatArray:
        """``G(theta)``, N m: the torque that holds the robot still (negative where it lifts)."""
        (th,) = self._check(theta=theta)

        def one(t: tuple[float, float, float]) -> FloatArray:
            qa, s = self._basis(t)
            return np.asarray(s.T @ pin.computeGeneralizedGravity(self._model, self._data2, qa))

        return self._rows(one, th)

    def bias_torque(self, theta: ArrayLike, theta_dot: ArrayLike) -> FloatArray:
        """``h = c(theta, theta_dot) + G(theta)``, N m: the torque for zero acceleration."""
        th, thd = self._check(theta=theta, theta_dot=theta_dot)

        def one(t: tuple[float, float, float], td: tuple[float, float, float]) -> FloatArray:
            a0 = np.array(self._accel(t, td, (0.0, 0.0, 0.0)))
            return np.asarray(-(self._mass(t) @ a0))

        return self._rows(one, th, thd)

    def coriolis(self, theta: ArrayLike, theta_dot: ArrayLike) -> FloatArray:
        """Coriolis and centrifugal torque vector ``c(theta, theta_dot) = V theta_dot``, N m.

        Quadratic in ``theta_dot``; zero at rest.
        """
        th, thd = self._check(theta=theta, theta_dot=theta_dot)

        def one(t: tuple[float, float, float], td: tuple[float, float, float]) -> FloatArray:
            qa, s = self._basis(t)
            m = s.T @ pin.crba(self._model, self._data2, qa) @ s
            gravity = s.T @ pin.computeGeneralizedGravity(self._model, self._data2, qa)
            a0 = np.array(self._accel(t, td, (0.0, 0.0, 0.0)))
            return np.asarray(-(m @ a0) - gravity)

        return self._rows(one, th, thd)

    def linearize(self, theta: ArrayLike, theta_dot: ArrayLike, tau: ArrayLike
                  ) -> tuple[FloatArray, FloatArray]:
        """Continuous-time linearization ``d(dx)/dt = A dx + B dtau`` about a state and torque.

        State ``x = [theta, theta_dot]`` (6,), input ``tau`` (3,). ``A = [[0, I], [da/dtheta,
        da/dtheta_dot]]`` by central differences of :meth:`forward` (steps
        ``LINEARIZE_STEP_RAD``, ``LINEARIZE_STEP_RAD_S``); ``B = [[0], [M^-1]]`` exactly
        (the acceleration is affine in ``tau``).

        Returns:
            ``(A, B)``, shapes ``(6, 6)`` and ``(6, 3)``.
        """
        th = joint_array(theta, "theta", batch=False)
        thd = joint_array(theta_dot, "theta_dot", batch=False)
        ta = joint_array(tau, "tau", batch=False)
        a_mat = np.zeros((6, 6))
        a_mat[0:3, 3:6] = np.eye(3)
        tau_t = (float(ta[0]), float(ta[1]), float(ta[2]))
        for k in range(3):
            for block, base, h in ((0, th, LINEARIZE_STEP_RAD), (3, thd, LINEARIZE_STEP_RAD_S)):
                plus, minus = base.copy(), base.copy()
                plus[k] += h
                minus[k] -= h
                if block == 0:
                    fp = self._accel(_t3(plus), _t3(thd), tau_t)
                    fm = self._accel(_t3(minus), _t3(thd), tau_t)
                else:
                    fp = self._accel(_t3(th), _t3(plus), tau_t)
                    fm = self._accel(_t3(th), _t3(minus), tau_t)
                a_mat[3:6, block + k] = (np.array(fp) - np.array(fm)) / (2.0 * h)
        b_mat = np.zeros((6, 3))
        b_mat[3:6, :] = np.linalg.inv(self._mass(_t3(th)))
        return a_mat, b_mat

    def energy(self, theta: ArrayLike, theta_dot: ArrayLike) -> tuple[float, float]:
        """``(kinetic, potential)`` energy, J. Potential is zero with every body at z = 0.

        Kinetic energy includes the actuator inertia if the model has it.
        """
        th = joint_array(theta, "theta", batch=False)
        thd = joint_array(theta_dot, "theta_dot", batch=False)
        q, v, _, _ = self.chain.full_state(_t3(th), _t3(thd))
        qa, va = np.array(q), np.array(v)
        m_tree = pin.crba(self._model, self._data2, qa)
        kinetic = 0.5 * float(va @ m_tree @ va)
        potential = float(pin.computePotentialEnergy(self._model, self._data2, qa))
        return kinetic, potential

    def platform_state(self, theta: ArrayLike, theta_dot: ArrayLike
                       ) -> tuple[FloatArray, FloatArray]:
        """Platform centre position (m) and velocity (m/s), base frame."""
        th = joint_array(theta, "theta", batch=False)
        thd = joint_array(theta_dot, "theta_dot", batch=False)
        _, _, p, pd = self.chain.full_state(_t3(th), _t3(thd))
        return np.array(p), np.array(pd)

    def configuration(self, theta: ArrayLike, theta_dot: ArrayLike | None = None
                      ) -> tuple[FloatArray, FloatArray]:
        """The loop-consistent Pinocchio ``q`` and ``v`` (12,) for actuated angles and rates."""
        th = joint_array(theta, "theta", batch=False)
        thd = np.zeros(3) if theta_dot is None else joint_array(theta_dot, "theta_dot",
                                                                 batch=False)
        q, v, _, _ = self.chain.full_state(_t3(th), _t3(thd))
        return np.array(q), np.array(v)

    def loop_closure_error(self, theta: ArrayLike) -> float:
        """Largest loop-closure residual (m) of Pinocchio's constraints at ``theta``.

        Pinocchio's own kinematics place each forearm end and platform joint; the distance
        between them is the loop error of the closed-form reconstruction.
        """
        qa, _ = self.configuration(theta)
        pin.forwardKinematics(self._model, self._data2, qa)
        worst = 0.0
        for cm, cd in zip(self._cms, self._cds, strict=True):
            cm.calc(self._model, self._data2, cd)
            worst = max(worst, float(np.linalg.norm(cd.c1Mc2.translation)))
        return worst


def _t3(a: FloatArray) -> tuple[float, float, float]:
    return float(a[0]), float(a[1]), float(a[2])


__all__ = ["DeltaDynamics", "reflected_actuator_inertia"]
