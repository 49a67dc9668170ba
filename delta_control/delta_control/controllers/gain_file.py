"""Gain files: a controller's tunable gains as a YAML preset, written by ``delta tune``.

A gain file names its controller and gives some of that controller's gains; every gain not
in the file keeps its default (for ``pid``: the scenario's thesis table)::

    controller: pid
    gains: {kp: 23.1, ki: 140.0, kd: 0.62}
    tuned: {scenario: thesis-step10, cost: itae, ...}   # optional, informative only

:data:`GAINS` is the one table of which gain names each controller takes (the constructor
keywords of :func:`delta_control.scenarios.make_controller`), their units and whether they
are integers; ``delta sweep --vary``, ``delta tune`` and ``delta run --gains`` use it.
:func:`load_gain_file` checks the controller, the names and the values and returns the
options :func:`~delta_control.scenarios.make_controller` takes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from delta_description.errors import ParameterError


@dataclass(frozen=True)
class GainSpec:
    """One tunable gain: its unit, whether it is an integer, its smallest allowed value."""

    unit: str
    integer: bool = False
    minimum: float = 0.0
    minimum_exclusive: bool = False
    description: str = ""

    def check(self, name: str, value: Any) -> float | int:
        """``value`` as this gain's type, or ParameterError naming the gain, value and bound."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"gain {name} must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ParameterError(f"gain {name} must be finite, got {value!r}")
        low_ok = v > self.minimum if self.minimum_exclusive else v >= self.minimum
        if not low_ok:
            op = ">" if self.minimum_exclusive else ">="
            raise ParameterError(f"gain {name} must be {op} {self.minimum:g}, got {value!r}")
        if self.integer:
            if v != round(v):
                raise ParameterError(f"gain {name} must be an integer, got {value!r}")
            return round(v)
        return v


_KP_PID = GainSpec("N m/rad", description="proportional gain")
_KI_PID = GainSpec("N m/(rad s)", description="integral gain")
_KD_PID = GainSpec("N m s/rad", description="derivative gain")
_N = GainSpec("rad/s", minimum_exclusive=True, description="derivative filter coefficient")
_BW = GainSpec("rad/s", description="extended state observer bandwidth")

#: Controller -> gain name -> spec (same gains on all three joints).
GAINS: dict[str, dict[str, GainSpec]] = {
    "pid": {"kp": _KP_PID, "ki": _KI_PID, "kd": _KD_PID, "n": _N},
    "pdg": {"kp": _KP_PID, "kd": _KD_PID, "n": _N},
    "ctc": {"kp": GainSpec("1/s^2", description="outer-loop stiffness"),
            "kd": GainSpec("1/s", description="outer-loop damping"),
            "ki": GainSpec("1/s^3", description="outer-loop integral gain"),
            "observer_bandwidth_rad_s": _BW},
    "mpc": {"weight_position": GainSpec("1/rad^2", minimum_exclusive=True, description="q_p"),
            "weight_velocity": GainSpec("s^2/rad^2", description="q_v"),
            "weight_input": GainSpec("s^4/rad^2", minimum_exclusive=True, description="r_u"),
            "horizon": GainSpec("intervals", integer=True, minimum=2, description="prediction intervals N"),
            "stride": GainSpec("periods", integer=True, minimum=1, description="prediction interval"),
            "observer_bandwidth_rad_s": _BW},
}


def check_gains(controller: str, gains: dict[str, Any]) -> dict[str, float | int]:
    """``gains`` checked against :data:`GAINS` for ``controller`` (names, types, bounds)."""
    if controller not in GAINS:
        raise ParameterError(f"unknown controller {controller!r}; choose one of {sorted(GAINS)}")
    known = GAINS[controller]
    out: dict[str, float | int] = {}
    for name, value in gains.items():
        if name not in known:
            raise ParameterError(f"controller {controller} has no gain {name!r}; its gains are {sorted(known)}")
        out[name] = known[name].check(name, value)
    return out


@dataclass(frozen=True)
class GainFile:
    """A loaded gain file: the controller, its gains (checked), the informative ``tuned`` block."""

    controller: str
    gains: dict[str, float | int]
    tuned: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "gains", check_gains(self.controller, dict(self.gains)))

    def to_yaml(self, comment: str = "") -> str:
        """The file's text (``comment`` lines first, each prefixed with ``#``)."""
        import yaml

        head = "".join(f"# {line}\n" for line in comment.splitlines()) if comment else ""
        body: dict[str, Any] = {"controller": self.controller, "gains": dict(self.gains)}
        if self.tuned:
            body["tuned"] = dict(self.tuned)
        return head + yaml.safe_dump(body, sort_keys=False, default_flow_style=False)


def parse_gain_file(text: str, where: str = "gain file") -> GainFile:
    """A :class:`GainFile` from YAML text; ParameterError naming ``where`` and the bad entry."""
    import yaml

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"{where}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ParameterError(f"{where}: expected a mapping with 'controller' and 'gains', got {data!r}")
    unknown = sorted(set(data) - {"controller", "gains", "tuned"})
    if unknown:
        raise ParameterError(f"{where}: unknown key(s) {unknown}; expected controller, gains, tuned")
    controller = data.get("controller")
    gains = data.get("gains")
    if not isinstance(controller, str):
        raise ParameterError(f"{where}: 'controller' must be one of {sorted(GAINS)}, got {controller!r}")
    if not isinstance(gains, dict) or not gains:
        raise ParameterError(f"{where}: 'gains' must be a non-empty mapping of gain -> value, got {gains!r}")
    tuned = data.get("tuned") or {}
    if not isinstance(tuned, dict):
        raise ParameterError(f"{where}: 'tuned' must be a mapping, got {tuned!r}")
    try:
        return GainFile(controller, gains, tuned)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def load_gain_file(path: str | Path) -> GainFile:
    """Read and check the gain file at ``path``."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"cannot read gain file {str(p)!r}: {exc.strerror or exc}") from None
    return parse_gain_file(text, str(p))


__all__ = ["GAINS", "GainFile", "GainSpec", "check_gains", "load_gain_file", "parse_gain_file"]
