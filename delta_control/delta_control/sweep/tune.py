"""Gain tuning: a bounded, seeded global search over a controller's gains, each evaluation a run.

Optimizer: ``scipy.optimize.differential_evolution`` (scipy is already a dependency; optuna
is not installed, and its sequential TPE sampler would give up the batch parallelism). Why DE:
the cost of a closed-loop run is a non-smooth function of the gains (saturation, the 2 %
band, quantization) with no gradient, so a derivative-free method is needed; DE evaluates
a whole population per generation, which is exactly a batch of independent runs for the
cluster (``workers=`` a map over Dask, ``updating="deferred"``); it takes bounds natively;
and with a fixed seed it is deterministic, so the result does not depend on how many
workers ran it (results come back in the population's order).

The search runs in the unit cube, each gain mapped to its bounds linearly or (for gains that
span decades) geometrically. Generation 0 is the starting gains plus a seeded Latin hypercube
(``scipy.stats.qmc``); with a budget of at least two generations DE continues from there
(``init=`` that population), otherwise generation 0 is the whole search. The evaluations
never exceed the budget (``population x generations <= budget``).

Bounds that keep the torque limit: the limit itself is not a tuning variable -- every
controller clips its output at ``robot.limits.torque_limit_nm`` and an evaluation whose
command exceeded it (``torque_limit_violation_nm > 0``) costs :data:`PENALTY`, as does any
run not ``ok`` (diverged, infeasible, failed). The derivative gain of the PID-type laws is
bounded so that one encoder count (``q = 2 pi / (counts x gear)``) through the filtered
derivative (gain ``Kd N``) cannot by itself command the limit: ``Kd <= tau_max / (N q)``.
The observer bandwidth is at most ``0.5 / dt`` (its discretization needs ``w dt < 1``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from delta_control.controllers.gain_file import GAINS, GainFile, check_gains
from delta_control.controllers.presets import PID_PRESETS
from delta_control.scenarios import SCENARIOS, ScenarioSetup
from delta_control.sweep.costs import COSTS
from delta_control.sweep.engine import Engine
from delta_control.sweep.point import run_point
from delta_control.sweep.variables import VARIABLES, SweepPoint, check_variable
from delta_description import Robot
from delta_description.errors import ParameterError

#: Half-width (in the unit cube) of generation 0's local half around the starting gains: a factor
#: of 100**0.15 ~ 2 either way for a gain searched over a decade each side.
LOCAL_SPAN = 0.15

#: Cost of an evaluation that did not end ``ok`` or broke the torque limit (any real run is cheaper).
PENALTY = 1e9


@dataclass(frozen=True)
class GainRange:
    """One searched gain: bounds and whether to search its logarithm."""

    name: str
    low: float
    high: float
    log: bool

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.high > self.low):
            raise ParameterError(f"gain {self.name}: bounds [{self.low!r}, {self.high!r}] are empty or not finite")
        if self.log and self.low <= 0:
            raise ParameterError(f"gain {self.name}: a log range needs a lower bound > 0, got {self.low!r}")

    def value(self, u: float) -> float:
        u = min(1.0, max(0.0, float(u)))
        if self.log:
            return math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        return self.low + u * (self.high - self.low)

    def unit(self, value: float) -> float:
        v = min(self.high, max(self.low, float(value)))
        if self.log:
            return (math.log(v) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (v - self.low) / (self.high - self.low)


def starting_gains(controller: str, setup: ScenarioSetup) -> dict[str, float]:
    """The gains a scenario runs with by default (pid: the scenario's thesis table)."""
    if controller == "pid":
        g = PID_PRESETS["thesis_table_5_5" if setup.mode == "motor" else setup.pid_preset]
        return {"kp": g.kp[0], "ki": g.ki[0], "kd": g.kd[0], "n": g.n[0]}
    if controller == "pdg":
        return {"kp": 50.0, "kd": 3.0, "n": 1000.0}
    if controller == "ctc":
        return {"kp": 1600.0, "kd": 80.0, "observer_bandwidth_rad_s": 200.0}
    if controller == "mpc":
        return {"weight_position": 2.56e6, "weight_velocity": 3.2e3}
    raise ParameterError(f"unknown controller {controller!r}; choose one of {sorted(GAINS)}")


def search_space(controller: str, start: dict[str, float], robot: Robot, rate_hz: float,
                 mode: str = "torque") -> list[GainRange]:
    """The searched gains and their bounds around ``start`` (see the module docstring)."""
    q = 2.0 * math.pi / (robot.actuator.encoder_counts_per_rev * robot.actuator.gear_ratio)
    limit = robot.actuator.supply_voltage_v if mode == "motor" else robot.limits.torque_limit_nm
    dt = 1.0 / rate_hz
    if controller in ("pid", "pdg"):
        kp, kd, n = start["kp"], start["kd"], start["n"]
        kd_max = limit / (n * q)
        out = [GainRange("kp", kp / 10.0, kp * 10.0, True)]
        if controller == "pid":
            out.append(GainRange("ki", 0.0, 10.0 * max(start["ki"], kp), False))
        out.append(GainRange("kd", min(kd / 10.0, 0.5 * kd_max), min(kd * 10.0, kd_max), True))
        return out
    if controller == "ctc":
        bw_max = 0.5 / dt
        bw = start["observer_bandwidth_rad_s"]
        return [GainRange("kp", start["kp"] / 10.0, start["kp"] * 10.0, True),
                GainRange("kd", start["kd"] / 10.0, min(start["kd"] * 10.0, 1.0 / dt), True),
                GainRange("observer_bandwidth_rad_s", min(bw / 10.0, 0.5 * bw_max), min(bw * 10.0, bw_max), True)]
    if controller == "mpc":
        return [GainRange("weight_position", start["weight_position"] / 10.0, start["weight_position"] * 10.0, True),
                GainRange("weight_velocity", start["weight_velocity"] / 10.0, start["weight_velocity"] * 10.0, True)]
    raise ParameterError(f"unknown controller {controller!r}; choose one of {sorted(GAINS)}")


@dataclass(frozen=True)
class Evaluation:
    """One evaluated gain set: its number, gains, cost, status (and reason if not ok)."""

    number: int
    gains: dict[str, float]
    cost: float
    status: str
    reason: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TuneResult:
    """A finished search."""

    scenario: str
    controller: str
    cost_name: str
    settings: dict[str, Any]
    start: Evaluation
    best: Evaluation
    history: list[Evaluation]
    population: int
    generations: int
    space: list[GainRange]

    def gain_file(self) -> GainFile:
        return GainFile(self.controller, {k: float(f"{v:.6g}") for k, v in self.best.gains.items()}, {
            "scenario": self.scenario, "cost": self.cost_name, "value": self.best.cost,
            "start_value": self.start.cost, "evaluations": len(self.history),
            "settings": dict(self.settings)})


@dataclass(frozen=True)
class TuneSpec:
    """What to tune, checked before anything runs."""

    scenario: str
    controller: str
    cost: str
    budget: int
    short: bool = False
    settings: tuple[tuple[str, Any], ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ParameterError(f"unknown scenario {self.scenario!r}; available: {sorted(SCENARIOS)}")
        if self.controller not in GAINS:
            raise ParameterError(f"unknown controller {self.controller!r}; choose one of {sorted(GAINS)}")
        if self.cost not in COSTS:
            raise ParameterError(f"unknown cost {self.cost!r}; choose one of {sorted(COSTS)}")
        if isinstance(self.budget, bool) or not isinstance(self.budget, int) or self.budget < 1:
            raise ParameterError(f"--budget must be an integer >= 1 (evaluations), got {self.budget!r}")
        if self.cost == "settling" and self.scenario not in ("thesis-step20", "thesis-step10", "thesis-motor-pulse"):
            raise ParameterError(f"cost settling needs a set-point scenario (thesis-step20, thesis-step10, "
                                 f"thesis-motor-pulse); {self.scenario} has no step")
        gains = set(GAINS[self.controller])
        for name, value in self.settings:
            if name in gains:
                raise ParameterError(f"--set {name}: the gains are what delta tune searches; give a plant or loop "
                                     f"variable ({', '.join(VARIABLES)})")
            if name not in VARIABLES:
                raise ParameterError(f"unknown variable {name!r}; delta tune takes {', '.join(VARIABLES)}")
            check_variable(self.controller, name, value)


def population_plan(budget: int, dims: int) -> tuple[int, int]:
    """(population, generations) with ``population x generations <= budget``.

    Below 10 runs one generation of ``budget``; else at least two generations of 5 to
    ``5 x dims`` members (DE needs 5).
    """
    if budget < 10:
        return budget, 1
    pop = max(5, min(5 * dims, budget // 2))
    return pop, budget // pop


Progress = Callable[[Evaluation, Evaluation], None]


def tune(spec: TuneSpec, robot: Robot, engine: Engine, progress: Progress | None = None) -> TuneResult:
    """Search the gains of ``spec.controller`` on ``spec.scenario`` (see module docstring)."""
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    settings = dict(spec.settings)
    rate = float(settings.get("rate_hz", 1000.0))
    setup = SCENARIOS[spec.scenario].build(robot, _kin(robot), spec.short)
    mode = setup.mode
    start_gains = starting_gains(spec.controller, setup)
    space = search_space(spec.controller, start_gains, robot, rate, mode)
    fixed = {k: v for k, v in start_gains.items() if k not in {g.name for g in space}}
    dims = len(space)
    pop, gens = population_plan(spec.budget, dims)
    history: list[Evaluation] = []
    best: list[Evaluation] = []

    u0 = np.array([r.unit(start_gains[r.name]) for r in space])

    def gains_of(u: Iterable[float]) -> dict[str, float]:
        uu = np.asarray(list(u), dtype=float)
        if np.allclose(uu, u0, rtol=0.0, atol=1e-12):  # the starting gains exactly, not their round trip
            return dict(start_gains)
        g = {r.name: r.value(x) for r, x in zip(space, uu, strict=True)}
        merged = {**fixed, **check_gains(spec.controller, g)}
        return {k: merged[k] for k in GAINS[spec.controller] if k in merged}

    def evaluate(batch: list[np.ndarray]) -> list[float]:
        points = [SweepPoint(len(history) + i, spec.scenario, spec.controller, spec.short, {}, robot, settings,
                             gains_of(u)) for i, u in enumerate(batch)]
        costs = []
        for point, (res, err) in zip(points, engine.map(run_point, points), strict=True):
            if err is not None or res is None:
                ev = Evaluation(point.index, point.gains, PENALTY, "failed",
                                f"the cluster could not run it: {type(err).__name__}: {err}")
            else:
                m = res.get("metrics", {})
                c = res.get("costs", {}).get(spec.cost)
                status, reason = res["status"], res["reason"]
                if status == "ok" and float(m.get("torque_limit_violation_nm", 0.0)) > 0.0:
                    status, reason = "torque limit", f"exceeded by {m['torque_limit_violation_nm']:.3g} N m"
                cost = float(c) if status == "ok" and c is not None and math.isfinite(float(c)) else PENALTY
                ev = Evaluation(point.index, point.gains, cost, status, reason, m)
            history.append(ev)
            if not best or ev.cost < best[0].cost:
                best[:] = [ev]
            if progress is not None:
                progress(ev, best[0])
            costs.append(ev.cost)
        return costs

    # Generation 0: the starting gains, half the rest a Latin hypercube in a box of +/- LOCAL_SPAN
    # (unit cube) around them, the other half one over the whole box (local improvement is likely
    # even for a tiny budget; the global half keeps DE from being trapped near the start).
    n_local = (pop - 1) // 2
    sampler = qmc.LatinHypercube(d=dims, rng=np.random.default_rng(spec.seed))
    local = np.clip(u0 + (2.0 * sampler.random(n_local) - 1.0) * LOCAL_SPAN, 0.0, 1.0) if n_local \
        else np.empty((0, dims))
    wide = sampler.random(pop - 1 - n_local) if pop - 1 - n_local > 0 else np.empty((0, dims))
    init = np.vstack([u0[None, :], local, wide])
    if gens < 2 or pop < 5:
        evaluate(list(init))
        gens = 1
    else:
        def mapper(func: Any, xs: Iterable[np.ndarray]) -> list[float]:
            # The same objective as ``func`` (the cost of a run at these gains), evaluated as one
            # batch on the cluster so each evaluation's metrics are kept too.
            return evaluate([np.asarray(x, dtype=float) for x in xs])

        differential_evolution(lambda u: 0.0, [(0.0, 1.0)] * dims, maxiter=gens - 1, popsize=1, init=init,
                               polish=False, updating="deferred", workers=mapper, tol=0.0, atol=0.0,
                               rng=np.random.default_rng(spec.seed + 1))
    return TuneResult(spec.scenario, spec.controller, spec.cost, settings, history[0], best[0], history, pop,
                      gens, space)


def _kin(robot: Robot) -> Any:
    from delta_kinematics import DeltaKinematics

    return DeltaKinematics.from_robot(robot)


__all__ = ["Evaluation", "GainRange", "PENALTY", "TuneResult", "TuneSpec", "population_plan", "search_space",
           "starting_gains", "tune"]
