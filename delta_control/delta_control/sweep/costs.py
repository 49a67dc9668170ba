"""Scalar costs of a closed-loop run, for ``delta tune`` (and a sweep's table).

* ``rms``: the RMS of the tool's Cartesian error over the scenario's window, m
  (``metrics["rms_error_m"]``);
* ``max``: its maximum, m;
* ``itae``: ``sum (t - t_s) |e(t)| dt`` over the window, ``e`` the Cartesian error norm and
  ``t_s`` the step time (set-point scenarios) or the window's start, m s^2;
* ``settling``: the 2 % settling time of the step, s; a run that does not settle costs the
  window's length plus its remaining error in step sizes (so any settled run is cheaper, and of
  two unsettled ones the closer is). Only set-point scenarios have it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from delta_control.runner import RunLog
from delta_control.scenarios import ScenarioSetup

COSTS: dict[str, str] = {
    "rms": "RMS Cartesian error over the window, m",
    "max": "max Cartesian error over the window, m",
    "itae": "integral of time x |Cartesian error| over the window, m s^2",
    "settling": "2 % settling time of the step, s (set-point scenarios)",
}


def itae(log: RunLog, setup: ScenarioSetup) -> float:
    """ITAE of the Cartesian error norm (see module docstring)."""
    t0, t1 = setup.window
    ts = setup.step.t_step_s if setup.step is not None else t0
    w = (log.t >= max(t0, ts) - 1e-12) & (log.t <= t1 + 1e-12)
    err = np.linalg.norm(log.cartesian_true - log.reference.cartesian_position, axis=1)
    return float(np.sum((log.t[w] - ts) * err[w]) * log.dt)


def settling_cost(metrics: dict[str, Any], setup: ScenarioSetup) -> float | None:
    """Settling time, or the unsettled penalty; None without a step."""
    step = setup.step
    if step is None:
        return None
    st = metrics.get("settling_time_s")
    if st is not None:
        return float(st)
    t_end = step.t_end_s if step.t_end_s is not None else setup.window[1]
    size = float(np.max(np.abs(np.asarray(step.qf) - np.asarray(step.q0))[list(step.joints)]))
    return float(t_end - step.t_step_s) + float(metrics.get("steady_state_error_rad") or 0.0) / size


def all_costs(log: RunLog, setup: ScenarioSetup, metrics: dict[str, Any]) -> dict[str, float | None]:
    """Every cost of :data:`COSTS` for one run."""
    return {"rms": float(metrics["rms_error_m"]), "max": float(metrics["max_error_m"]),
            "itae": itae(log, setup), "settling": settling_cost(metrics, setup)}


__all__ = ["COSTS", "all_costs", "itae", "settling_cost"]
