"""Linear MPC on the feedback-linearized Delta, solved with OSQP (thesis section 3.7).

Formulation (and why)
---------------------
The thesis applies linear MPC "to the input-output linearized system" (section 3.7). We do
exactly that: with the computed-torque transformation ``tau = M_hat(theta) v + h_hat`` the
joints become three double integrators ``theta_ddot = v + d`` (``d``: what the model gets
wrong, estimated by the :class:`~delta_control.controllers.observer.ExtendedStateObserver`).
The prediction model is therefore *linear, time-invariant and exact for the nominal model*,
and the torque box ``|tau| <= tau_max`` maps into the state-dependent linear constraints
``-tau_max - h_hat <= M_hat v <= tau_max - h_hat`` on the virtual input. Compared with
re-linearizing ``(A, B)`` of the nonlinear dynamics every step, this keeps the QP's Hessian
constant (only the constraint matrix changes, by the 9 entries of ``M_hat``), costs one mass
matrix and one bias evaluation per step instead of a finite-difference Jacobian, has no
linearization error in the prediction, and is offset-free through ``d_hat``.

QP (condensed, decision variables ``v_k`` for ``k = 0..N-1``, 3 joints -> 3N variables)::

    min  sum_k  q_p (theta_k - r_k)^2 + q_v (omega_k - r'_k)^2 + r_u (v_k - (a_ref_k - d_hat))^2
         + terminal cost x_N' P x_N  (P: discrete LQR Riccati solution of the same weights)
    s.t. -tau_max - h_hat <= M_hat v_k <= tau_max - h_hat           (k = 0..N-1)
         |M_hat v_0 + h_hat - tau_prev| <= rate_max dt              (optional rate limit)
         |M_hat (v_k - v_{k-1})| <= rate_max h                       (k >= 1)

The prediction grid is uniform, ``h = stride * dt`` (default 5 ms), so 20 intervals see
0.1 s ahead at 1 kHz; the first input is the one applied, re-optimized every ``dt``. (A
short first interval of length ``dt`` looks more faithful but is worse: an input acting for
1 ms barely changes the predicted cost, so the optimizer leaves it weak, and the loop gain
collapses.) The references ``r_k`` come from the trajectory's preview when the reference
sample carries one (else the current reference is held). ``M_hat, h_hat`` are frozen at the current estimate
over the horizon (exact for the applied first input).

Solver: OSQP, warm-started from the shifted previous solution, with deterministic settings
(fixed ``adaptive_rho_interval``: OSQP's automatic interval is derived from measured setup
time, which would make runs depend on the machine's speed; no wall-clock ``time_limit``
unless asked for). If OSQP returns anything but *solved* (or exceeds ``max_iter`` /
``time_limit_s``), the controller falls back to the computed-torque PD law, saturated and
rate-limited, marks the command ``fallback=True`` with the solver status in ``note``, and
never emits NaN. The applied torque is finally clipped to the box, so the limit holds even
at the solver's tolerance.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp

from delta_control.controllers.base import Command, CommandKind, Controller, JointMeasurement, measured_position
from delta_control.controllers.model import ControllerModel
from delta_control.controllers.observer import ExtendedStateObserver
from delta_control.reference import ReferenceSample
from delta_description.errors import ParameterError
from delta_description.validation import FloatArray, non_negative, per_joint, positive

_SOLVED = osqp.SolverStatus.OSQP_SOLVED


class MPCController(Controller):
    """Constrained linear MPC on the feedback-linearized joints (see module docstring).

    Args:
        model: the controller's own model.
        dt: control period, s.
        horizon: number of prediction intervals N (>= 2).
        stride: prediction interval after the first, in control periods.
        weight_position: q_p, 1/rad^2. weight_velocity: q_v, s^2/rad^2. weight_input: r_u, s^4/rad^2.
        torque_limit_nm: box (scalar or (3,)); default the model robot's limit.
        torque_rate_limit_nm_s: optional ``|d tau / dt|`` bound, N m/s (None: no rate rows).
        observer_bandwidth_rad_s: ESO bandwidth.
        fallback_kp, fallback_kd: PD gains of the safe fallback law, 1/s^2 and 1/s.
        max_iter: OSQP iteration budget (the deterministic "time" budget).
        time_limit_s: optional OSQP wall-clock limit (0 = none; non-deterministic if set).
        eps: OSQP absolute/relative tolerance.
    """

    kind: CommandKind = "torque"
    spans_intervals = True  # its observer takes the step times
    _solver: Any

    def __init__(self, model: ControllerModel, dt: float, horizon: int = 20, stride: int = 5,
                 weight_position: float = 2.56e6, weight_velocity: float = 3.2e3, weight_input: float = 1.0,
                 torque_limit_nm: Any = None, torque_rate_limit_nm_s: float | None = None,
                 observer_bandwidth_rad_s: float = 200.0, fallback_kp: float = 1600.0, fallback_kd: float = 80.0,
                 max_iter: int = 200, time_limit_s: float = 0.0, eps: float = 1e-6) -> None:
        self.model = model
        self.dt = positive(dt, "dt")
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 2:
            raise ParameterError(f"horizon must be an integer >= 2, got {horizon!r}")
        if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
            raise ParameterError(f"stride must be a positive integer, got {stride!r}")
        self.horizon, self.stride = horizon, stride
        lim = model.robot.limits.torque_limit_nm if torque_limit_nm is None else torque_limit_nm
        self.output_limit = per_joint(lim, "torque_limit_nm", positive=True)
        self.rate_limit = None if torque_rate_limit_nm_s is None else positive(torque_rate_limit_nm_s,
                                                                              "torque_rate_limit_nm_s")
        self.qp_w = positive(weight_position, "weight_position")
        self.qv_w = non_negative(weight_velocity, "weight_velocity")
        self.ru_w = positive(weight_input, "weight_input")
        self.fallback_kp, self.fallback_kd = positive(fallback_kp, "fallback_kp"), positive(fallback_kd, "fallback_kd")
        self.observer = ExtendedStateObserver(self.dt, observer_bandwidth_rad_s)
        self.max_iter = int(max_iter)
        self.time_limit_s = non_negative(time_limit_s, "time_limit_s")
        self.eps = positive(eps, "eps")
        self._build()
        self.reset()

    # ----- offline construction ----------------------------------------------------------
    @property
    def intervals(self) -> FloatArray:
        """Lengths of the N prediction intervals, s."""
        return np.full(self.horizon, self.dt * self.stride)

    @property
    def preview_offsets(self) -> np.ndarray:
        """Control-step offsets (from now) of the N predicted states: s, 2s, ..., N s."""
        return self.stride * np.arange(1, self.horizon + 1)

    @property
    def preview_steps_needed(self) -> int:
        """Preview length (at stride 1) the reference should carry: the last predicted offset."""
        return int(self.preview_offsets[-1])

    def _build(self) -> None:
        n = self.horizon
        hs = self.intervals
        # Per-joint prediction x_k = Sx_k x0 + sum_i Su_{k,i} (v_i + d), x = [theta, omega].
        sx = np.zeros((2 * n, 2))
        su = np.zeros((2 * n, n))
        a_prod = np.eye(2)
        mats = [(np.array([[1.0, h], [0.0, 1.0]]), np.array([0.5 * h * h, h])) for h in hs]
        for k in range(n):
            a_k, b_k = mats[k]
            a_prod = a_k @ a_prod
            sx[2 * k:2 * k + 2] = a_prod
            if k > 0:
                su[2 * k:2 * k + 2, :k] = a_k @ su[2 * (k - 1):2 * k, :k]
            su[2 * k:2 * k + 2, k] = b_k
        # Terminal weight: discrete LQR for the interval h.
        a_h, b_h = mats[-1]
        q = np.diag([self.qp_w, self.qv_w])
        p_term = scipy.linalg.solve_discrete_are(a_h, b_h[:, None], q, np.array([[self.ru_w]]))
        qbar = np.kron(np.eye(n), q)
        qbar[-2:, -2:] = p_term
        self._sx, self._su, self._qbar = sx, su, qbar
        hess = 2.0 * (su.T @ qbar @ su + self.ru_w * np.eye(n))
        self._g = 2.0 * su.T @ qbar  # (n, 2n): linear term = g @ c - 2 r_u uref
        self._su_ones = su @ np.ones(n)
        p_full = sp.block_diag([sp.csc_matrix(np.triu(hess))] * 3, format="csc")
        # Constraint pattern: torque rows (3n), then rate rows (3n) if limited.
        rows, cols, tags = [], [], []
        entries: list[tuple[int, int, int, int, float]] = []  # (row, col, i, j, sign)
        for k in range(n):
            for i in range(3):
                for j in range(3):
                    entries.append((3 * k + i, j * n + k, i, j, 1.0))
        if self.rate_limit is not None:
            base = 3 * n
            for k in range(n):
                for i in range(3):
                    for j in range(3):
                        entries.append((base + 3 * k + i, j * n + k, i, j, 1.0))
                        if k > 0:
                            entries.append((base + 3 * k + i, j * n + k - 1, i, j, -1.0))
        for idx, (r, c, _, _, _) in enumerate(entries):
            rows.append(r)
            cols.append(c)
            tags.append(float(idx + 1))
        m_rows = 3 * n * (2 if self.rate_limit is not None else 1)
        tagged = sp.csc_matrix((tags, (rows, cols)), shape=(m_rows, 3 * n))
        order = tagged.data.astype(np.int64) - 1
        self._a_i = np.array([entries[o][2] for o in order])
        self._a_j = np.array([entries[o][3] for o in order])
        self._a_sign = np.array([entries[o][4] for o in order])
        self._a_indices, self._a_indptr = tagged.indices.copy(), tagged.indptr.copy()
        self._m_rows = m_rows
        self._p = p_full
        self._n_var = 3 * n

    def _a_matrix(self, m: FloatArray) -> sp.csc_matrix:
        data = self._a_sign * m[self._a_i, self._a_j]
        return sp.csc_matrix((data, self._a_indices, self._a_indptr), shape=(self._m_rows, self._n_var))

    def _new_solver(self, m: FloatArray, q: FloatArray, lo: FloatArray, hi: FloatArray) -> None:
        solver = osqp.OSQP()
        self._solver = solver
        solver.setup(P=self._p, q=q, A=self._a_matrix(m), l=lo, u=hi, verbose=False, warm_starting=True,
                           polishing=False, eps_abs=self.eps, eps_rel=self.eps, max_iter=self.max_iter,
                           adaptive_rho=True, adaptive_rho_interval=25, time_limit=self.time_limit_s or 1e10,
                           check_termination=5, scaling=10)

    # ----- online ---------------------------------------------------------------------------
    def reset(self) -> None:
        self.observer.reset()
        self._solver = None
        self._x_prev: FloatArray | None = None
        self._y_prev: FloatArray | None = None
        self._tau_prev: FloatArray | None = None
        self.fallback_count = 0
        self.solve_count = 0
        self.last_qp_time_s = 0.0
        self.last_step_time_s = 0.0
        self.last_state: tuple[FloatArray, FloatArray, FloatArray] = (np.zeros(3), np.zeros(3), np.zeros(3))

    def _references(self, reference: ReferenceSample) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(theta_ref (N,3), omega_ref (N,3), accel_ref (N,3)) at the predicted instants."""
        n = self.horizon
        offs = self.preview_offsets
        if reference.preview_length > 0 and abs(reference.preview_dt - self.dt) < 1e-12:
            idx = np.minimum(offs - 1, reference.preview_length - 1)
            rp, rv = reference.preview_position[idx], reference.preview_velocity[idx]
            acc_idx = np.minimum(offs[:-1], reference.preview_length) - 1
            ra = np.vstack([reference.acceleration, reference.preview_acceleration[acc_idx]])
        else:
            rp = np.tile(reference.position, (n, 1))
            rv = np.tile(reference.velocity, (n, 1))
            ra = np.tile(reference.acceleration, (n, 1))
        return rp, rv, ra

    def _fallback(self, theta: FloatArray, omega: FloatArray, d_hat: FloatArray, reference: ReferenceSample,
                  m: FloatArray, h: FloatArray, note: str, t0: float, iters: int | None) -> Command:
        v = (reference.acceleration + self.fallback_kd * (reference.velocity - omega)
             + self.fallback_kp * (reference.position - theta) - d_hat)
        self.fallback_count += 1
        self._x_prev = None
        self._y_prev = None
        return self._finish(v, m, h, t0, iters, fallback=True, note=note)

    def _finish(self, v: FloatArray, m: FloatArray, h: FloatArray, t0: float, iters: int | None,
                fallback: bool = False, note: str = "") -> Command:
        raw = m @ v + h
        if self.rate_limit is not None and self._tau_prev is not None:
            step = self.rate_limit * self.dt
            raw = np.clip(raw, self._tau_prev - step, self._tau_prev + step)
        tau, sat = self.saturate(raw)
        # Saturation flag: the solver put the torque on the box (within 1e-6 N m) or clipping did.
        sat = sat | (np.abs(tau) >= self.output_limit - 1e-6)
        a_model = np.linalg.solve(m, tau - h)
        self.observer.set_applied_acceleration(a_model)
        self._tau_prev = tau
        self.last_step_time_s = time.perf_counter() - t0
        return Command(tau, "torque", sat, fallback, note, self.last_qp_time_s, iters, self.last_step_time_s)

    def step(self, t: float, measurement: JointMeasurement, reference: ReferenceSample) -> Command:
        t0 = time.perf_counter()
        theta, omega, d_hat = self.observer.update(measured_position(measurement), t)
        self.last_state = (theta, omega, d_hat)
        m, h = self.model.mass_and_bias(theta, omega)
        n = self.horizon
        rp, rv, ra = self._references(reference)
        q = np.empty(3 * n)
        for j in range(3):
            xref = np.empty(2 * n)
            xref[0::2], xref[1::2] = rp[:, j], rv[:, j]
            c = self._sx @ np.array([theta[j], omega[j]]) + self._su_ones * d_hat[j] - xref
            q[j * n:(j + 1) * n] = self._g @ c - 2.0 * self.ru_w * (ra[:, j] - d_hat[j])
        lim = self.output_limit
        lo_t = np.tile(-lim - h, n)
        hi_t = np.tile(lim - h, n)
        if self.rate_limit is not None:
            prev = h + m @ np.zeros(3) if self._tau_prev is None else self._tau_prev
            r0 = self.rate_limit * self.dt
            rk = self.rate_limit * self.dt * self.stride
            lo_r = np.concatenate([prev - h - r0, np.full(3 * (n - 1), -rk)])
            hi_r = np.concatenate([prev - h + r0, np.full(3 * (n - 1), rk)])
            lo, hi = np.concatenate([lo_t, lo_r]), np.concatenate([hi_t, hi_r])
        else:
            lo, hi = lo_t, hi_t
        t_qp = time.perf_counter()
        if self._solver is None:
            self._new_solver(m, q, lo, hi)
        else:
            self._solver.update(q=q, l=lo, u=hi, Ax=self._a_sign * m[self._a_i, self._a_j])
            if self._x_prev is not None and self._y_prev is not None:
                self._solver.warm_start(x=self._x_prev, y=self._y_prev)
        try:
            res = self._solver.solve(raise_error=False)
            self.last_qp_time_s = time.perf_counter() - t_qp
        except Exception as exc:  # OSQP raises on internal errors: fall back, never crash the loop
            self._solver = None
            return self._fallback(theta, omega, d_hat, reference, m, h, f"mpc: OSQP error {exc}", t0, None)
        self.solve_count += 1
        iters = int(res.info.iter)
        x = res.x
        if res.info.status_val != _SOLVED or x is None or not np.all(np.isfinite(x)):
            return self._fallback(theta, omega, d_hat, reference, m, h,
                                  f"mpc: OSQP status '{res.info.status}' after {iters} iterations; "
                                  "fell back to the computed-torque PD law", t0, iters)
        v0 = np.array([x[0], x[n], x[2 * n]])
        # Warm start for the next step: shift each joint's plan by one interval.
        xs = x.reshape(3, n)
        self._x_prev = np.concatenate([xs[:, 1:], xs[:, -1:]], axis=1).reshape(-1)
        self._y_prev = np.asarray(res.y, dtype=np.float64).copy()
        return self._finish(v0, m, h, t0, iters)


__all__ = ["MPCController"]
