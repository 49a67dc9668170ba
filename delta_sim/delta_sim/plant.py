"""The simulated Delta: closed-chain dynamics, DC motors, friction, encoders and hard stops.

Integration: classical RK4 in the actuated coordinates ``x = (theta, theta_dot[, i])``. Every
evaluation rebuilds the loop-consistent Pinocchio state from ``theta`` in closed form and asks
Pinocchio's constraint dynamics for ``theta_ddot`` (:class:`~delta_sim.DeltaDynamics`), so the
loops are closed exactly at every step by construction (no Baumgarte terms, no projection, no
drift beyond round-off). Each ``step(command, dt)`` is split into equal internal steps no
longer than the plant's ``max_internal_step_s``: 1 ms in torque mode (set by the hard stops'
frequency); in motor mode the electrical time constants set it (a fraction of a millisecond,
see :meth:`DCMotor.max_step_s`). The command is held constant over the step (zero-order hold).

Joint torque balance (joint side, per shoulder)::

    torque mode:  tau = sat(command, torque_limit)                    - tau_f + tau_stop
    motor mode:   tau = N K i - N^2 B theta_dot                       - tau_f + tau_stop,
                  L di/dt = sat(command, supply) - R i - K N theta_dot
    tau_f    = b theta_dot + c tanh(theta_dot / w_s)              (thesis eq. 2.58, smoothed)
    tau_stop = one-sided stiff spring-damper beyond the joint limits

Motor mode adds the reflected rotor and gear inertia to the mass matrix; torque mode is the
thesis's section 5.7 plant (an ideal torque source at the joint, no actuator inertia) unless
``actuator_inertia=True``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delta_description import Robot
from delta_description.errors import ParameterError, SingularityError, UnreachableError
from delta_description.validation import joint_array, positive_time
from delta_sim.backend import BACKEND_MODES, BackendHealth, BackendMode, JointBackend, JointSample
from delta_sim.dynamics import DeltaDynamics
from delta_sim.motor import DCMotor

#: Hard stops: natural frequency (rad/s) of the stop spring against the largest joint inertia,
#: and its damping ratio. 300 rad/s keeps RK4 at 1 ms well inside its stability region
#: (omega h = 0.3) while a 5 N m push penetrates only ~0.3 mrad on the thesis robot.
HARD_STOP_FREQUENCY_RAD_S = 300.0
HARD_STOP_DAMPING_RATIO = 1.0
#: Largest internal step in torque mode, s.
TORQUE_MODE_MAX_STEP_S = 1e-3


@dataclass(frozen=True)
class PlantState:
    """The simulator's true state (not what the sensors report).

    Attributes:
        time_s: simulated time, s.
        theta: joint angles (3,), rad.  theta_dot: joint rates (3,), rad/s.
        current_a: armature currents (3,), A, in motor mode; ``None`` in torque mode.
        platform_position: platform centre (3,), m, base frame.
    """

    time_s: float
    theta: NDArray[np.float64]
    theta_dot: NDArray[np.float64]
    current_a: NDArray[np.float64] | None
    platform_position: NDArray[np.float64]


class DeltaPlant(JointBackend):
    """The simulated robot behind the :class:`JointBackend` interface.

    Args:
        robot: the robot description.
        mode: ``"torque"`` (command = joint torques, N m) or ``"motor"`` (armature volts).
        forearm_model: ``"rigid"`` or ``"lumped"`` (see :class:`DeltaDynamics`).
        encoder_quantization: report angles quantized to the encoder's resolution
            (``2 pi / (counts_per_rev x gear_ratio)`` rad at the joint).
        noise_std_rad: standard deviation of Gaussian noise added to measured angles, rad.
        seed: seed of that noise (deterministic runs).
        friction: joint friction from ``robot.friction`` on (motor mode keeps the rotor's
            own damping regardless).
        hard_stops: spring-damper stops at ``robot.limits`` joint angles.
        substeps: internal steps per :meth:`step`; ``None`` = as many as
            ``max_internal_step_s`` requires.
        actuator_inertia: include the reflected rotor and gear inertia; ``None`` = only in
            motor mode.
        theta0: initial joint angles, rad (default zero: upper arms horizontal).

    Raises:
        ParameterError: unknown mode, negative noise, bad ``substeps``.
    """

    def __init__(self, robot: Robot, mode: str = "torque", forearm_model: str = "rigid",
                 encoder_quantization: bool = True, noise_std_rad: float = 0.0,
                 seed: int | None = None, friction: bool = True, hard_stops: bool = True,
                 substeps: int | None = None, actuator_inertia: bool | None = None,
                 theta0: ArrayLike | None = None) -> None:
        if mode not in BACKEND_MODES:
            raise ParameterError(f"mode must be one of {list(BACKEND_MODES)}, got {mode!r}")
        if not (isinstance(noise_std_rad, (int, float)) and math.isfinite(noise_std_rad)
                and noise_std_rad >= 0.0):
            raise ParameterError(f"noise_std_rad must be finite and >= 0, got {noise_std_rad!r}")
        if substeps is not None and (isinstance(substeps, bool) or not isinstance(substeps, int)
                                     or substeps < 1):
            raise ParameterError(f"substeps must be a positive integer or None, got {substeps!r}")
        self.robot = robot
        self._mode: BackendMode = "torque" if mode == "torque" else "motor"
        self.motor = DCMotor.from_actuator(robot.actuator)
        with_actuator = (mode == "motor") if actuator_inertia is None else bool(actuator_inertia)
        self.dynamics = DeltaDynamics(robot, forearm_model, include_actuator_inertia=with_actuator)
        self.encoder_quantization = bool(encoder_quantization)
        self.noise_std_rad = float(noise_std_rad)
        self._rng = np.random.default_rng(seed)
        self.friction_enabled = bool(friction)
        self.hard_stops_enabled = bool(hard_stops)
        self.substeps = substeps
        self.encoder_resolution_rad = 2.0 * math.pi / (robot.actuator.encoder_counts_per_rev
                                                       * robot.actuator.gear_ratio)
        fr, lim = robot.friction, robot.limits
        self._b = fr.viscous_nm_s_per_rad
        self._c = fr.coulomb_nm
        self._ws = fr.coulomb_smoothing_rad_s
        self._lo, self._hi = lim.joint_min_rad, lim.joint_max_rad
        self._tau_max = lim.torque_limit_nm
        self._v_max = self.motor.supply_voltage_v
        # Stop stiffness from the largest joint-side inertia at the home pose.
        m_home = self.dynamics.mass_matrix(np.zeros(3))
        j_ref = float(np.max(np.diag(m_home)))
        self.hard_stop_stiffness_nm_per_rad = j_ref * HARD_STOP_FREQUENCY_RAD_S**2
        self.hard_stop_damping_nm_s_per_rad = (2.0 * HARD_STOP_DAMPING_RATIO
                                               * HARD_STOP_FREQUENCY_RAD_S * j_ref)
        if self._mode == "motor":
            j_min = float(np.min(np.linalg.eigvalsh(m_home)))
            self.max_internal_step_s = min(TORQUE_MODE_MAX_STEP_S, self.motor.max_step_s(j_min))
        else:
            self.max_internal_step_s = TORQUE_MODE_MAX_STEP_S
        self.hard_stop_hits = 0
        self._losses_trivial = not (self.friction_enabled or self.hard_stops_enabled)
        self.reset(np.zeros(3) if theta0 is None else theta0)

    # ----- JointBackend ---------------------------------------------------------------------
    @property
    def mode(self) -> BackendMode:
        return self._mode

    def reset(self, theta: ArrayLike, theta_dot: ArrayLike | None = None,
              current_a: ArrayLike | None = None) -> JointSample:
        """Start at rest (or at ``theta_dot``), time 0; motor currents default to zero.

        Raises:
            InputError: bad shapes or values.
            UnreachableError / SingularityError: ``theta`` outside the reachable set.
        """
        th = joint_array(theta, "theta", batch=False)
        thd = np.zeros(3) if theta_dot is None else joint_array(theta_dot, "theta_dot",
                                                                 batch=False)
        cur = np.zeros(3) if current_a is None else joint_array(current_a, "current_a",
                                                                 batch=False)
        t, td = _t3(th), _t3(thd)
        self.dynamics.chain.full_state(t, td)  # raises if unreachable or singular
        self._t, self._td = t, td
        self._i = _t3(cur)
        self._charge = (0.0, 0.0, 0.0)
        self._time = 0.0
        self._applied = (0.0, 0.0, 0.0)
        self._voltage = (0.0, 0.0, 0.0)
        self._hit = False
        self._saturated = False
        self._meas = self._measure(t)
        self._meas_vel = td  # no history yet: the initial rate as given
        self._sample = self._make_sample()
        return self._sample

    def read(self) -> JointSample:
        return self._sample

    def step(self, command: ArrayLike, dt: float) -> JointSample:
        """Hold ``command`` for ``dt`` s (zero-order hold) and return the new reading.

        Raises:
            InputError: NaN/inf or wrongly shaped command, non-positive dt (state unchanged).
            UnreachableError / SingularityError: the motion left the reachable set; the
                message gives the last good state; the plant keeps it.
        """
        cmd = joint_array(command, "command", batch=False)
        h_total = positive_time(dt)
        n = self.substeps or max(1, math.ceil(h_total / self.max_internal_step_s - 1e-9))
        h = h_total / n
        c0, c1, c2 = cmd.tolist()
        lim = self._tau_max if self._mode == "torque" else self._v_max
        u = (max(-lim, min(lim, c0)), max(-lim, min(lim, c1)), max(-lim, min(lim, c2)))
        saturated = u != (c0, c1, c2)
        t, td, cur = self._t, self._td, self._i
        q0 = q1 = q2 = 0.0
        hit = self._beyond_limits(t)
        try:
            for _ in range(n):
                if self._mode == "torque":
                    t, td = self._rk4_torque(t, td, u, h)
                else:
                    t, td, cur, q = self._rk4_motor(t, td, cur, u, h)
                    q0, q1, q2 = q0 + q[0], q1 + q[1], q2 + q[2]
                hit = hit or self._beyond_limits(t)
            if not math.isfinite(sum(t) + sum(td) + sum(cur)):
                raise SingularityError("the integration produced non-finite values")
        except (UnreachableError, SingularityError) as exc:
            raise type(exc)(
                f"plant left the reachable set during the step from t = {self._time:.6f} s: "
                f"last good state theta = {list(self._t)} rad, theta_dot = {list(self._td)} "
                f"rad/s, command = {list(u)} ({exc})") from None
        prev_meas = self._meas
        self._t, self._td, self._i = t, td, cur
        self._charge = (q0, q1, q2)
        self._time += h_total
        self._applied = u if self._mode == "torque" else self._drive_torque(cur)
        self._voltage = u
        self._hit = hit
        self._saturated = saturated
        if hit:
            self.hard_stop_hits += 1
        self._meas = self._measure(t)
        if self.encoder_quantization or self.noise_std_rad > 0.0:
            m = self._meas
            self._meas_vel = ((m[0] - prev_meas[0]) / h_total, (m[1] - prev_meas[1]) / h_total,
                              (m[2] - prev_meas[2]) / h_total)
        else:
            self._meas_vel = td
        self._sample = self._make_sample()
        return self._sample

    def health(self) -> BackendHealth:
        """Always healthy (it can always be commanded); reports its hard-stop count."""
        return BackendHealth(values=(("hard_stop_hits", str(self.hard_stop_hits)),))

    def close(self) -> None:
        """Nothing to release (no threads, no devices)."""

    # ----- truth and energy -----------------------------------------------------------------
    @property
    def true_state(self) -> PlantState:
        """The exact simulated state (what the sensors measure before quantization)."""
        _, _, p, _ = self.dynamics.chain.full_state(self._t, self._td)
        return PlantState(time_s=self._time, theta=np.array(self._t), theta_dot=np.array(self._td),
                          current_a=np.array(self._i) if self._mode == "motor" else None,
                          platform_position=np.array(p))

    @property
    def true_joints(self) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                   tuple[float, float, float]]:
        """``(theta rad, theta_dot rad/s, armature current A)`` of the true state, three joints
        each, as plain tuples: the cheap part of :attr:`true_state` (no platform position, no
        arrays; the currents are zero in torque mode). For callers that read the truth several
        times per step, such as the driver-board firmware (:mod:`delta_sim.hardware.firmware`)."""
        return self._t, self._td, self._i

    @property
    def step_charge(self) -> tuple[float, float, float]:
        """The integral of each joint's armature current over the last :meth:`step`, A s (zero in
        torque mode and after :meth:`reset`): RK4's quadrature of the current over each internal
        step, the weights its state update gives the current's rate and the angle's, so the
        armature equation holds over the step to rounding, ``L (i1 - i0) = u dt - R q - N K
        (theta1 - theta0)``. A driver firmware's period-mean current is this over the period's
        length (an endpoint average misses the current's rise within a step: up to 0.028 V s over
        8 ms, ~0.6 rad/s of the back-EMF speed estimated from it)."""
        return self._charge

    def energy(self) -> tuple[float, float]:
        """Mechanical ``(kinetic, potential)`` energy of the true state, J."""
        return self.dynamics.energy(np.array(self._t), np.array(self._td))

    def loop_closure_error(self) -> float:
        """Loop-closure residual (m) of the current state, measured by Pinocchio."""
        return self.dynamics.loop_closure_error(np.array(self._t))

    # ----- internals --------------------------------------------------------------------
    def _beyond_limits(self, t: tuple[float, float, float]) -> bool:
        lo, hi = self._lo, self._hi
        return self.hard_stops_enabled and not (lo <= t[0] <= hi and lo <= t[1] <= hi
                                                and lo <= t[2] <= hi)

    def _joint_losses(self, t: tuple[float, float, float], td: tuple[float, float, float]
                      ) -> tuple[float, float, float]:
        """Friction and hard-stop torque on each joint, N m (added to the drive torque)."""
        w0, w1, w2 = td
        if self.friction_enabled:
            b, c, ws = self._b, self._c, self._ws
            tanh = math.tanh
            f0 = -(b * w0 + c * tanh(w0 / ws))
            f1 = -(b * w1 + c * tanh(w1 / ws))
            f2 = -(b * w2 + c * tanh(w2 / ws))
        else:
            f0 = f1 = f2 = 0.0
        if self.hard_stops_enabled:
            lo, hi = self._lo, self._hi
            x0, x1, x2 = t
            if x0 > hi or x0 < lo or x1 > hi or x1 < lo or x2 > hi or x2 < lo:
                f0 += self._stop(x0, w0)
                f1 += self._stop(x1, w1)
                f2 += self._stop(x2, w2)
        return f0, f1, f2

    def _stop(self, x: float, w: float) -> float:
        """One-sided spring-damper torque of the hard stops (never pulls), N m."""
        k, d = self.hard_stop_stiffness_nm_per_rad, self.hard_stop_damping_nm_s_per_rad
        if x > self._hi:
            return -max(0.0, k * (x - self._hi) + d * w)
        if x < self._lo:
            return max(0.0, k * (self._lo - x) - d * w)
        return 0.0

    def _drive_torque(self, cur: tuple[float, float, float]) -> tuple[float, float, float]:
        g = self.motor.joint_torque_per_amp
        return g * cur[0], g * cur[1], g * cur[2]

    def _accel_torque(self, t: tuple[float, float, float], td: tuple[float, float, float],
                      u: tuple[float, float, float]) -> tuple[float, float, float]:
        if self._losses_trivial:
            return self.dynamics._accel(t, td, u)
        f0, f1, f2 = self._joint_losses(t, td)
        return self.dynamics._accel(t, td, (u[0] + f0, u[1] + f1, u[2] + f2))

    def _rk4_torque(self, t: tuple[float, float, float], td: tuple[float, float, float],
                    u: tuple[float, float, float], h: float
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        acc = self._accel_torque
        hh = 0.5 * h
        t0, t1, t2 = t
        w0, w1, w2 = td
        a1 = acc(t, td, u)
        v2 = (w0 + hh * a1[0], w1 + hh * a1[1], w2 + hh * a1[2])
        a2 = acc((t0 + hh * w0, t1 + hh * w1, t2 + hh * w2), v2, u)
        v3 = (w0 + hh * a2[0], w1 + hh * a2[1], w2 + hh * a2[2])
        a3 = acc((t0 + hh * v2[0], t1 + hh * v2[1], t2 + hh * v2[2]), v3, u)
        v4 = (w0 + h * a3[0], w1 + h * a3[1], w2 + h * a3[2])
        a4 = acc((t0 + h * v3[0], t1 + h * v3[1], t2 + h * v3[2]), v4, u)
        s = h / 6.0
        return ((t0 + s * (w0 + 2.0 * (v2[0] + v3[0]) + v4[0]),
                 t1 + s * (w1 + 2.0 * (v2[1] + v3[1]) + v4[1]),
                 t2 + s * (w2 + 2.0 * (v2[2] + v3[2]) + v4[2])),
                (w0 + s * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
                 w1 + s * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
                 w2 + s * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2])))

    def _motor_deriv(self, t: tuple[float, float, float], td: tuple[float, float, float],
                     cur: tuple[float, float, float], u: tuple[float, float, float]
                     ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        m = self.motor
        n, k, r, lh = m.gear_ratio, m.torque_constant_nm_per_a, m.resistance_ohm, m.inductance_h
        bn = m.reflected_damping_nm_s_per_rad
        f = self._joint_losses(t, td)
        tau = tuple(n * k * cur[j] - bn * td[j] + f[j] for j in range(3))
        a = self.dynamics._accel(t, td, (tau[0], tau[1], tau[2]))
        di = tuple((u[j] - r * cur[j] - k * n * td[j]) / lh for j in range(3))
        return a, (di[0], di[1], di[2])

    def _rk4_motor(self, t: tuple[float, float, float], td: tuple[float, float, float],
                   cur: tuple[float, float, float], u: tuple[float, float, float], h: float
                   ) -> tuple[tuple[float, float, float], tuple[float, float, float],
                              tuple[float, float, float], tuple[float, float, float]]:
        """One RK4 step of ``h``: the new angles, rates and currents, and the current's integral
        over the step (the same quadrature, :attr:`step_charge`)."""
        hh = 0.5 * h

        def add(x: tuple[float, float, float], dx: tuple[float, float, float], s: float
                ) -> tuple[float, float, float]:
            return x[0] + s * dx[0], x[1] + s * dx[1], x[2] + s * dx[2]

        a1, d1 = self._motor_deriv(t, td, cur, u)
        t2, v2, i2 = add(t, td, hh), add(td, a1, hh), add(cur, d1, hh)
        a2, d2 = self._motor_deriv(t2, v2, i2, u)
        t3, v3, i3 = add(t, v2, hh), add(td, a2, hh), add(cur, d2, hh)
        a3, d3 = self._motor_deriv(t3, v3, i3, u)
        t4, v4, i4 = add(t, v3, h), add(td, a3, h), add(cur, d3, h)
        a4, d4 = self._motor_deriv(t4, v4, i4, u)
        s = h / 6.0
        tn = tuple(t[j] + s * (td[j] + 2.0 * v2[j] + 2.0 * v3[j] + v4[j]) for j in range(3))
        vn = tuple(td[j] + s * (a1[j] + 2.0 * a2[j] + 2.0 * a3[j] + a4[j]) for j in range(3))
        inew = tuple(cur[j] + s * (d1[j] + 2.0 * d2[j] + 2.0 * d3[j] + d4[j]) for j in range(3))
        q = tuple(s * (cur[j] + 2.0 * i2[j] + 2.0 * i3[j] + i4[j]) for j in range(3))
        return (tn[0], tn[1], tn[2]), (vn[0], vn[1], vn[2]), (inew[0], inew[1], inew[2]), (q[0], q[1], q[2])

    def _measure(self, t: tuple[float, float, float]) -> tuple[float, float, float]:
        x = list(t)
        if self.noise_std_rad > 0.0:
            noise = self._rng.normal(0.0, self.noise_std_rad, 3)
            x = [x[j] + float(noise[j]) for j in range(3)]
        if self.encoder_quantization:
            q = self.encoder_resolution_rad
            x = [round(v / q) * q for v in x]
        return x[0], x[1], x[2]

    def _make_sample(self) -> JointSample:
        motor = self._mode == "motor"
        return JointSample(
            time_s=self._time,
            position_rad=_frozen(self._meas),
            velocity_rad_s=_frozen(self._meas_vel),
            effort_nm=_frozen(self._applied),
            current_a=_frozen(self._i) if motor else None,
            voltage_v=_frozen(self._voltage) if motor else None,
            hit_limit=self._hit,
            saturated=self._saturated,
        )


def _frozen(x: tuple[float, float, float]) -> NDArray[np.float64]:
    arr = np.array(x)
    arr.setflags(write=False)
    return arr


def _t3(a: NDArray[np.float64]) -> tuple[float, float, float]:
    return float(a[0]), float(a[1]), float(a[2])


__all__ = ["DeltaPlant", "PlantState"]
