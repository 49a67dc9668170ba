"""One sweep point: one deterministic in-process closed-loop run, its status, metrics and costs.

:func:`run_point` is what a Dask worker executes. It never raises for a bad run: a run that
fails is a row of the table with its reason:

* ``ok``: the run finished;
* ``diverged``: the run produced non-finite values, or ended fighting the torque limit (more
  than half of the last 10 % of the periods saturated: a stable loop holding its reference
  within the limit is not saturated there -- holding the thesis robot against gravity takes
  2.9 of its 5 N m);
* ``infeasible``: the scenario's motion was refused by the planner (unreachable, a joint,
  speed, acceleration or torque limit, a singularity) for this point's settings;
* ``failed``: any other exception (its type and message).

The result is a plain dict; everything in it except ``timing`` is a pure function of the
point, so the table does not depend on which worker ran which point.
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback
from dataclasses import replace
from typing import Any

import numpy as np

from delta_control.sweep.variables import SweepPoint
from delta_description.errors import LimitError, SingularityError, UnreachableError

#: Metrics measured on the wall clock: kept out of the table (they differ run to run).
WALL_CLOCK_METRICS = ("solve_time_ms",)


def delay_steps(delay_s: float, rate_hz: float) -> int:
    """A measurement delay in whole control periods (rounded)."""
    return round(delay_s * rate_hz)


def _diverged(log: Any) -> str | None:
    for name in ("theta_true", "theta_dot_true", "command"):
        arr = getattr(log, name)
        if not np.all(np.isfinite(arr)):
            return f"non-finite {name}"
    n = len(log.t)
    tail = log.saturated[n - max(1, n // 10):]
    frac = float(np.mean(np.any(tail, axis=1)))
    if frac > 0.5:
        return (f"saturated in {frac:.0%} of the last 10 % of the run: the loop ends fighting the torque "
                f"limit (unstable or unable to hold)")
    return None


def run_point(point: SweepPoint) -> dict[str, Any]:
    """Run ``point``; ``{"index", "status", "reason", "config", "metrics", "costs", "timing"}``."""
    from delta_control.scenarios import run_scenario
    from delta_control.sweep.costs import all_costs

    t0 = time.perf_counter()
    s = point.settings
    rate = float(s.get("rate_hz", 1000.0))
    steps = delay_steps(float(s.get("delay_s", 0.0)), rate)
    config: dict[str, Any] = {"delay_steps": steps}
    out: dict[str, Any] = {"index": point.index, "status": "ok", "reason": "", "config": config,
                           "metrics": {}, "costs": {}}
    try:
        robot = point.robot
        if "encoder_counts" in s:
            robot = replace(robot, actuator=replace(robot.actuator, encoder_counts_per_rev=int(s["encoder_counts"])))
        config["robot"] = robot.name
        res = run_scenario(point.scenario, point.controller, robot, payload_kg=float(s.get("payload_kg", 0.0)),
                           model_error=float(s.get("model_error", 0.0)), rate_hz=rate, short=point.short,
                           controller_options=dict(point.gains),
                           friction_scale=float(s.get("friction_scale", 1.0)), measurement_delay_steps=steps)
        metrics = dict(res.metrics)
        wall = {k: metrics.pop(k) for k in WALL_CLOCK_METRICS if k in metrics}
        out["metrics"] = metrics
        out["costs"] = all_costs(res.log, res.setup, res.metrics)
        out["timing"] = wall
        why = _diverged(res.log)
        if why is not None:
            out["status"], out["reason"] = "diverged", why
    except (UnreachableError, LimitError, SingularityError) as exc:
        out["status"], out["reason"] = "infeasible", f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a point's failure is a row of the table, not the sweep's end
        out["status"] = "failed"
        out["reason"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc(limit=8)  # diagnostics, not part of the table
    timing = out.setdefault("timing", {})
    timing["wall_s"] = time.perf_counter() - t0
    timing["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return out


def finite_or_none(v: Any) -> Any:
    """``v`` with non-finite floats as None (JSON has no NaN)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: finite_or_none(x) for k, x in v.items()}
    if isinstance(v, list):
        return [finite_or_none(x) for x in v]
    return v


__all__ = ["WALL_CLOCK_METRICS", "delay_steps", "finite_or_none", "run_point"]
