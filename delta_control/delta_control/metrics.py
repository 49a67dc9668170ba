"""Closed-loop metrics computed from a :class:`~delta_control.runner.RunLog` (true plant state).

Tracking (over the evaluated window ``[t0, t1]``): Cartesian error of the true tool position
against the reference, RMS and max of its norm, per axis; joint RMS/max error.

Step response (for set-point scenarios; per stepping joint, from the step time):

* ``overshoot_pct``: ``100 max(0, max((q - q_f) s)) / |q_f - q_0|`` with ``s`` the step sign;
* ``settling_time_s``: time after the step when ``|q - q_f|`` enters and stays within 2 %
  of ``|q_f - q_0|`` (``None`` if it never does within the run);
* ``rise_time_s``: 10 % to 90 % of the step;
* ``steady_state_error_rad``: ``|mean(q) - q_f|`` over the last 10 % of the segment (>= 20 ms).

Effort: ``peak_torque_nm`` (joint drive torque: the command in torque mode, the reported drive
torque in motor mode), ``peak_voltage_v`` in motor mode, ``saturated_fraction`` (share of
periods with any output on its limit). MPC: solve-time statistics and fallback count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from delta_control.runner import RunLog
from delta_description.validation import FloatArray


@dataclass(frozen=True)
class StepSpec:
    """A set-point step to evaluate: at ``t_step_s`` joints ``joints`` go from q0 to qf (rad).

    ``t_end_s``: end of the segment to evaluate (None: end of run).
    """

    t_step_s: float
    q0: FloatArray
    qf: FloatArray
    joints: tuple[int, ...]
    t_end_s: float | None = None


def step_response(t: FloatArray, q: FloatArray, t_step: float, q0: float, qf: float,
                  t_end: float | None = None) -> dict[str, float | None]:
    """Step metrics of one joint's true angle ``q(t)`` (see module docstring)."""
    sel = (t >= t_step - 1e-12) & (t <= (t[-1] if t_end is None else t_end) + 1e-12)
    tt, qq = t[sel] - t_step, q[sel]
    size = qf - q0
    amp = abs(size)
    sgn = 1.0 if size >= 0 else -1.0
    rel = (qq - q0) * sgn / amp  # 0 at start, 1 at the goal
    overshoot = max(0.0, float(np.max(rel)) - 1.0) * 100.0
    out_band = np.abs(qq - qf) > 0.02 * amp
    if not out_band.any():
        settling: float | None = 0.0
    elif out_band[-1]:
        settling = None
    else:
        last = int(np.nonzero(out_band)[0][-1])
        settling = float(tt[last + 1])
    i10 = np.nonzero(rel >= 0.1)[0]
    i90 = np.nonzero(rel >= 0.9)[0]
    rise = float(tt[i90[0]] - tt[i10[0]]) if i10.size and i90.size else None
    n_tail = max(int(0.1 * qq.size), min(20, qq.size))
    sse = abs(float(np.mean(qq[-n_tail:])) - qf)
    return {"overshoot_pct": overshoot, "settling_time_s": settling, "rise_time_s": rise,
            "steady_state_error_rad": sse}


def compute_metrics(log: RunLog, window: tuple[float, float] | None = None,
                    step: StepSpec | None = None) -> dict[str, Any]:
    """All metrics of a run as a JSON-ready dict (floats, lists, None)."""
    t = log.t
    t0, t1 = (float(t[0]), float(t[-1])) if window is None else window
    w = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    err = log.cartesian_true - log.reference.cartesian_position
    norm = np.linalg.norm(err, axis=1)[w]
    jerr = (log.theta_true - log.reference.joint_position)[w]
    m: dict[str, Any] = {
        "window_s": [t0, t1],
        "rms_error_m": float(np.sqrt(np.mean(norm**2))),
        "max_error_m": float(np.max(norm)),
        "rms_error_xyz_m": np.sqrt(np.mean(err[w] ** 2, axis=0)).tolist(),
        "max_error_xyz_m": np.max(np.abs(err[w]), axis=0).tolist(),
        "joint_rms_error_rad": np.sqrt(np.mean(jerr**2, axis=0)).tolist(),
        "joint_max_error_rad": np.max(np.abs(jerr), axis=0).tolist(),
    }
    torque = log.command if log.kind == "torque" else log.effort_nm
    m["peak_torque_nm"] = float(np.max(np.abs(torque)))
    m["peak_torque_per_joint_nm"] = np.max(np.abs(torque), axis=0).tolist()
    if log.kind == "voltage":
        m["peak_voltage_v"] = float(np.max(np.abs(log.command)))
    m["saturated_fraction"] = float(np.mean(np.any(log.saturated, axis=1)))
    m["overshoot_pct"] = m["settling_time_s"] = m["rise_time_s"] = m["steady_state_error_rad"] = None
    if step is not None:
        per: dict[str, list[float | None]] = {k: [] for k in ("overshoot_pct", "settling_time_s", "rise_time_s",
                                                                "steady_state_error_rad")}
        for j in step.joints:
            r = step_response(t, log.theta_true[:, j], step.t_step_s, float(step.q0[j]), float(step.qf[j]),
                              step.t_end_s)
            for k, v in r.items():
                per[k].append(v)
        m["step_joints"] = list(step.joints)
        m["per_joint"] = per
        m["overshoot_pct"] = max(v for v in per["overshoot_pct"] if v is not None)
        st = per["settling_time_s"]
        m["settling_time_s"] = None if any(v is None for v in st) else max(v for v in st if v is not None)
        rt = [v for v in per["rise_time_s"] if v is not None]
        m["rise_time_s"] = max(rt) if rt else None
        m["steady_state_error_rad"] = max(v for v in per["steady_state_error_rad"] if v is not None)
    st_all = log.solve_time_s[np.isfinite(log.solve_time_s)]
    if st_all.size:
        m["solve_time_ms"] = {
            "count": int(st_all.size),
            "mean": float(np.mean(st_all) * 1e3),
            "p50": float(np.percentile(st_all, 50) * 1e3),
            "p99": float(np.percentile(st_all, 99) * 1e3),
            "max": float(np.max(st_all) * 1e3),
        }
        it = log.iterations[log.iterations >= 0]
        m["solver_iterations"] = {"p50": float(np.percentile(it, 50)), "max": float(np.max(it))} if it.size else None
    m["fallback_steps"] = int(np.sum(log.fallback))
    return m


def torque_limited_step_bound(mass_matrix: FloatArray, bias_at_rest: FloatArray, torque_limit: FloatArray,
                              joint: int, distance_rad: float) -> dict[str, float]:
    """Lower bound on the time to move ``joint`` by ``distance_rad`` rest to rest under a torque box.

    With every torque in ``[-tau_max, tau_max]``, the joint's acceleration is at most
    ``a+ = sum_j |Minv_ij| tau_max_j - (Minv h)_i`` and its deceleration at most
    ``a- = sum_j |Minv_ij| tau_max_j + (Minv h)_i`` (``h``: gravity/bias at rest). The
    bang-bang motion under those bounds takes ``sqrt(2 d (1/a+ + 1/a-))``: no controller can
    do better (velocity terms are neglected; they are small at these speeds). Pass the mass
    matrix and bias that give the *largest* bounds along the path (see the scenario code).
    """
    minv = np.linalg.inv(mass_matrix)
    reach = float(np.abs(minv[joint]) @ torque_limit)
    g = float((minv @ bias_at_rest)[joint])
    sgn = 1.0 if distance_rad >= 0 else -1.0
    a_acc = reach - sgn * g
    a_dec = reach + sgn * g
    return bang_bang_times(distance_rad, a_acc, a_dec)


def bang_bang_times(distance_rad: float, acceleration_max: float, deceleration_max: float) -> dict[str, float]:
    """Minimum rest-to-rest time and minimum 2 % settling time for a move of ``distance_rad``
    with acceleration at most ``acceleration_max`` and deceleration at most ``deceleration_max``.

    Settling (2 %) needs reaching 0.98 d while still able to stop before 1.02 d: the best is
    the bang-bang profile that stops exactly at 1.02 d, entering the band at 0.98 d.
    """
    d, a_acc, a_dec = abs(distance_rad), acceleration_max, deceleration_max
    t_min = math.sqrt(2.0 * d * (1.0 / a_acc + 1.0 / a_dec))
    x_switch = 1.02 * d * a_dec / (a_acc + a_dec)
    entry = 0.98 * d
    if entry <= x_switch:
        t_settle = math.sqrt(2.0 * entry / a_acc)
    else:
        t_s = math.sqrt(2.0 * x_switch / a_acc)
        v_s = a_acc * t_s
        t_settle = t_s + (v_s - math.sqrt(max(0.0, v_s * v_s - 2.0 * a_dec * (entry - x_switch)))) / a_dec
    return {"acceleration_max_rad_s2": a_acc, "deceleration_max_rad_s2": a_dec, "min_time_s": t_min,
            "min_settling_time_2pct_s": t_settle}


__all__ = ["StepSpec", "bang_bang_times", "compute_metrics", "step_response", "torque_limited_step_bound"]
