"""What a sweep varies: the variables, their ranges (``NAME=START:STOP:COUNT``), the points.

Variables (one name everywhere: ``--vary``, ``--set``, the table's columns):

==================  ==========  ================================================================
``payload_kg``      kg          unmodelled payload on the simulated robot (the plant)
``model_error``     fraction    the controller's model has every mass x (1 + value)
``friction_scale``  factor      the plant's joint friction x value (the model keeps the nominal)
``encoder_counts``  counts/rev  the plant's encoder resolution per motor revolution (integer)
``rate_hz``         Hz          control rate
``delay_s``         s           measurement delay, rounded to whole control periods
``robot``           name/file   the robot (a packaged name or a YAML file); list form only
gains               (per ctrl)  the controller's gains, :data:`~delta_control.controllers.gain_file.GAINS`
==================  ==========  ================================================================

A range is ``START:STOP:COUNT`` (COUNT values from START to STOP, ends included; ``:log`` at
the end spaces them geometrically) or a list ``V1,V2,...``. With ``samples`` (``--seeds N``)
the sweep draws N seeded random points instead of the grid: each range is then
``START:STOP`` (uniform, or log-uniform with ``:log``) and each list is drawn from; sample
``i`` uses the generator ``numpy.random.default_rng([seed, i])``, so a sample does not depend
on how many are drawn. Everything is checked here, before any run starts.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from delta_control.controllers.gain_file import GAINS, check_gains
from delta_control.scenarios import CONTROLLERS, SCENARIOS
from delta_description import Robot
from delta_description.errors import ParameterError


@dataclass(frozen=True)
class Variable:
    """A sweepable quantity: unit, type, lower bound, meaning."""

    unit: str
    integer: bool = False
    minimum: float = 0.0
    minimum_exclusive: bool = False
    description: str = ""

    def check(self, name: str, value: float) -> float | int:
        if not math.isfinite(value):
            raise ParameterError(f"{name}: value {value!r} is not finite")
        ok = value > self.minimum if self.minimum_exclusive else value >= self.minimum
        if not ok:
            op = ">" if self.minimum_exclusive else ">="
            raise ParameterError(f"{name}: value {value!r} is out of range; {name} must be {op} {self.minimum:g}"
                                 f" ({self.unit})")
        return round(value) if self.integer else float(value)


#: The plant/loop variables (gains come from the controller's table).
VARIABLES: dict[str, Variable] = {
    "payload_kg": Variable("kg", description="unmodelled payload on the plant"),
    "model_error": Variable("fraction", minimum=-1.0, minimum_exclusive=True,
                            description="controller model masses x (1 + value)"),
    "friction_scale": Variable("factor", description="plant joint friction x value (model: nominal)"),
    "encoder_counts": Variable("counts/rev", integer=True, minimum=1.0, description="plant encoder resolution"),
    "rate_hz": Variable("Hz", minimum_exclusive=True, description="control rate"),
    "delay_s": Variable("s", description="measurement delay (whole control periods)"),
}
ROBOT = "robot"


def variables_for(controller: str) -> list[str]:
    """Every variable name a sweep of ``controller`` accepts."""
    return [*VARIABLES, ROBOT, *GAINS.get(controller, {})]


def check_variable(controller: str, name: str, value: Any) -> Any:
    """``value`` checked and typed as variable ``name`` (a gain of ``controller``, or a plant one)."""
    if name == ROBOT:
        if not isinstance(value, str) or not value:
            raise ParameterError(f"robot: expected a packaged name or a YAML file, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name}: expected a number, got {value!r}")
    if name in VARIABLES:
        return VARIABLES[name].check(name, float(value))
    if name in GAINS.get(controller, {}):
        return check_gains(controller, {name: value})[name]
    raise ParameterError(f"unknown variable {name!r} for controller {controller}; "
                         f"known: {', '.join(variables_for(controller))}")


def _number(name: str, text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParameterError(f"{name}: {what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name}: {what} {text!r} is not finite (NaN or inf bounds are refused)")
    return v


@dataclass(frozen=True)
class Axis:
    """One varied variable: a grid of ``values``, or (random mode) bounds or a list to draw from."""

    name: str
    text: str
    values: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None
    log: bool = False

    @property
    def is_list(self) -> bool:
        return self.low is None

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "text": self.text, "values": list(self.values), "low": self.low,
                "high": self.high, "log": self.log}


def parse_axis(controller: str, spec: str, random: bool) -> Axis:
    """``NAME=START:STOP:COUNT[:log]`` or ``NAME=V1,V2,...`` (``NAME=START:STOP[:log]`` when ``random``)."""
    name, sep, rng_text = spec.partition("=")
    name = name.strip()
    if not sep or not name or not rng_text.strip():
        raise ParameterError(f"--vary {spec!r}: expected NAME=START:STOP:COUNT or NAME=V1,V2,...")
    if name not in variables_for(controller):
        raise ParameterError(f"unknown variable {name!r} for controller {controller}; "
                             f"known: {', '.join(variables_for(controller))}")
    text = rng_text.strip()
    if ":" not in text:
        items = [t.strip() for t in text.split(",")]
        if any(not t for t in items):
            raise ParameterError(f"{name}: empty entry in the list {text!r}")
        if name == ROBOT:
            values: list[Any] = items
        else:
            values = [check_variable(controller, name, _number(name, t, "value")) for t in items]
        if len(set(values)) != len(values):
            raise ParameterError(f"{name}: the list {text!r} repeats a value")
        return Axis(name, text, tuple(values))
    if name == ROBOT:
        raise ParameterError(f"robot: give a list of robots (NAME,FILE,...), not a range {text!r}")
    parts = [t.strip() for t in text.split(":")]
    log = bool(parts) and parts[-1].lower() == "log"
    if log:
        parts = parts[:-1]
    want = 2 if random else 3
    if len(parts) != want:
        form = "START:STOP[:log] (with --seeds the count is the number of samples)" if random \
            else "START:STOP:COUNT[:log]"
        raise ParameterError(f"{name}: range {text!r} must be {form}")
    start = _number(name, parts[0], "START")
    stop = _number(name, parts[1], "STOP")
    if stop < start:
        raise ParameterError(f"{name}: reversed range {text!r}: STOP {stop:g} is below START {start:g}")
    check_variable(controller, name, start)
    check_variable(controller, name, stop)
    if log and start <= 0:
        raise ParameterError(f"{name}: a log range needs START > 0, got {start:g}")
    if random:
        if stop == start:
            raise ParameterError(f"{name}: empty range {text!r}: START equals STOP")
        return Axis(name, text, (), start, stop, log)
    try:
        count = int(parts[2])
    except ValueError:
        raise ParameterError(f"{name}: COUNT {parts[2]!r} is not an integer") from None
    if count < 1:
        raise ParameterError(f"{name}: empty range {text!r}: COUNT {count} < 1")
    if count == 1 and stop != start:
        raise ParameterError(f"{name}: COUNT 1 with START {start:g} != STOP {stop:g}; use COUNT >= 2 or a list")
    if count > 1 and stop == start:
        raise ParameterError(f"{name}: empty range {text!r}: START equals STOP with COUNT {count}")
    raw = np.geomspace(start, stop, count) if log else np.linspace(start, stop, count)
    grid = [check_variable(controller, name, float(v)) for v in raw]
    if len(set(grid)) != len(grid):
        raise ParameterError(f"{name}: range {text!r} gives repeated values {grid} ({name} is an integer)")
    return Axis(name, text, tuple(grid))


@dataclass(frozen=True)
class SweepSpec:
    """A whole sweep, checked: what runs, what varies, what is fixed, grid or random samples."""

    scenario: str
    controller: str
    axes: tuple[Axis, ...]
    fixed: tuple[tuple[str, Any], ...] = ()
    short: bool = False
    samples: int | None = None
    seed: int = 0
    gains: tuple[tuple[str, float | int], ...] = ()

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ParameterError(f"unknown scenario {self.scenario!r}; available: {sorted(SCENARIOS)}")
        if self.controller not in CONTROLLERS:
            raise ParameterError(f"unknown controller {self.controller!r}; choose one of {list(CONTROLLERS)}")
        if not self.axes:
            raise ParameterError("a sweep needs at least one --vary NAME=RANGE")
        names = [a.name for a in self.axes] + [n for n, _ in self.fixed]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ParameterError(f"variable(s) {dup} given more than once (--vary / --set)")
        if self.samples is not None and (isinstance(self.samples, bool) or self.samples < 1):
            raise ParameterError(f"--seeds must be >= 1, got {self.samples!r}")
        object.__setattr__(self, "fixed", tuple((n, check_variable(self.controller, n, v)) for n, v in self.fixed))
        object.__setattr__(self, "gains", tuple(check_gains(self.controller, dict(self.gains)).items()))

    @property
    def names(self) -> list[str]:
        return [a.name for a in self.axes]

    def point_values(self) -> list[dict[str, Any]]:
        """The varied values of every point, in order (grid: the first axis varies slowest)."""
        if self.samples is None:
            return [dict(zip(self.names, combo, strict=True))
                    for combo in itertools.product(*(a.values for a in self.axes))]
        out = []
        for i in range(self.samples):
            rng = np.random.default_rng([self.seed, i])
            vals: dict[str, Any] = {}
            for a in self.axes:
                if a.low is None or a.high is None:
                    vals[a.name] = a.values[int(rng.integers(len(a.values)))]
                else:
                    u = float(rng.random())
                    v = (math.exp(math.log(a.low) + u * (math.log(a.high) - math.log(a.low))) if a.log
                         else a.low + u * (a.high - a.low))
                    vals[a.name] = check_variable(self.controller, a.name, v)
            out.append(vals)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "controller": self.controller, "short": self.short,
                "axes": [a.to_dict() for a in self.axes], "fixed": dict(self.fixed), "samples": self.samples,
                "seed": self.seed, "gains": dict(self.gains)}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> SweepSpec:
        axes = tuple(Axis(a["name"], a["text"], tuple(a["values"]), a["low"], a["high"], bool(a["log"]))
                     for a in d["axes"])
        return SweepSpec(d["scenario"], d["controller"], axes, tuple(d["fixed"].items()), bool(d["short"]),
                         d["samples"], int(d["seed"]), tuple(d["gains"].items()))


def parse_fixed(controller: str, items: list[str]) -> tuple[tuple[str, Any], ...]:
    """``--set NAME=VALUE`` entries, checked."""
    out = []
    for item in items:
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
        if name not in variables_for(controller):
            raise ParameterError(f"unknown variable {name!r} for controller {controller}; "
                                 f"known: {', '.join(variables_for(controller))}")
        value: Any = text if name == ROBOT else _number(name, text, "value")
        out.append((name, check_variable(controller, name, value)))
    return tuple(out)


def build_spec(scenario: str, controller: str, vary: list[str], fixed: list[str] | None = None,
               short: bool = False, samples: int | None = None, seed: int = 0,
               gains: dict[str, float | int] | None = None) -> SweepSpec:
    """Parse and check a sweep's command-line form (raises ParameterError naming the bad value)."""
    if controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {controller!r}; choose one of {list(CONTROLLERS)}")
    if samples is not None and (isinstance(samples, bool) or samples < 1):
        raise ParameterError(f"--seeds must be >= 1, got {samples!r}")
    axes = tuple(parse_axis(controller, v, samples is not None) for v in vary)
    return SweepSpec(scenario, controller, axes, parse_fixed(controller, fixed or []), short, samples, seed,
                     tuple((gains or {}).items()))


@dataclass(frozen=True, eq=False)
class SweepPoint:
    """One run of a sweep: everything the worker needs (the robot already loaded)."""

    index: int
    scenario: str
    controller: str
    short: bool
    values: dict[str, Any]
    robot: Robot
    settings: dict[str, Any] = field(default_factory=dict)
    gains: dict[str, Any] = field(default_factory=dict)


def make_points(spec: SweepSpec, robots: dict[str, Robot]) -> list[SweepPoint]:
    """The points of ``spec``; ``robots`` maps every robot label used to its loaded robot
    (``""``: the default robot)."""
    fixed = dict(spec.fixed)
    gain_names = set(GAINS[spec.controller])
    points = []
    for i, vals in enumerate(spec.point_values()):
        merged = {**fixed, **vals}
        robot = robots[str(merged.get(ROBOT, ""))]
        settings = {k: v for k, v in merged.items() if k in VARIABLES}
        gains = {**dict(spec.gains), **{k: v for k, v in merged.items() if k in gain_names}}
        points.append(SweepPoint(i, spec.scenario, spec.controller, spec.short, vals, robot, settings, gains))
    return points


def robot_labels(spec: SweepSpec) -> list[str]:
    """Every robot label the points use (``""`` for the default robot)."""
    for a in spec.axes:
        if a.name == ROBOT:
            return [str(v) for v in a.values]
    fixed = dict(spec.fixed)
    return [str(fixed.get(ROBOT, ""))]


__all__ = ["Axis", "ROBOT", "SweepPoint", "SweepSpec", "VARIABLES", "Variable", "build_spec", "check_variable",
           "make_points", "parse_axis", "parse_fixed", "robot_labels", "variables_for"]
