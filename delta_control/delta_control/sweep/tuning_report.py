"""The report's section "thesis PID gains against tuned ones" (``delta report``, or on its own).

For thesis-step20 (table 5.3 PD), thesis-step10 and thesis-circle (table 5.6 PID), nominal and
with model error (the plant carries 0.5 kg the controller does not know, the controller's
model is 20 % heavy -- the report's "payload" variant; the PID uses the model only for its
bumpless start), ``delta tune`` searches kp, ki, kd (N fixed at the table's) from the thesis
gains; each tuned set is then also run on the other variant (robustness of the tuning). Costs:
ITAE for the steps (the classic step-tuning criterion; the 2 % settling time is a step function of
the gains and table 5.3 never settles at all), RMS error for the circle.

The section sits between :data:`BEGIN` and :data:`END` in the report, so
:func:`replace_section` can regenerate it alone (``delta report --section tuning``) without
rerunning the other sections. Tuned gain files go to ``docs/tuned_gains/``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from delta_control.sweep.engine import ClusterConfig, Engine
from delta_control.sweep.point import run_point
from delta_control.sweep.tune import TuneResult, TuneSpec, tune
from delta_control.sweep.variables import SweepPoint
from delta_description import load_robot
from delta_description.errors import ParameterError

BEGIN = "<!-- section:tuning: regenerate alone with `delta report --section tuning` -->"
END = "<!-- /section:tuning -->"

CASES: tuple[tuple[str, str, str], ...] = (
    ("thesis-step20", "itae", "table 5.3"),
    ("thesis-step10", "itae", "table 5.6"),
    ("thesis-circle", "rms", "table 5.6"),
)
VARIANTS: dict[str, dict[str, float]] = {"nominal": {}, "model error": {"payload_kg": 0.5, "model_error": 0.2}}


def _g(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    if v is None:
        return "did not settle"
    if isinstance(v, float) and math.isnan(v):
        return "-"
    return f"{float(v) * scale:.{digits}g}"


def _sec(v: Any) -> str:
    return "did not settle" if v is None else f"{float(v):.3g} s"


def _gains(g: dict[str, Any]) -> str:
    return " / ".join(f"{g[k]:.3g}" for k in ("kp", "ki", "kd"))


def _cost_text(cost: str, v: float) -> str:
    return f"{v * 1e3:.3g} mm" if cost == "rms" else f"{v * 1e3:.3g} mm s^2" if cost == "itae" else f"{v:.3g} s"


def run_tuning(short: bool = False, budget: int = 45, cluster: ClusterConfig | None = None,
               gains_dir: Path | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Tune every case and variant; evaluate each tuned set on the other variant."""
    if budget < 1:
        raise ParameterError(f"budget must be >= 1, got {budget!r}")
    robot = load_robot("thesis_delta")
    tuned: dict[tuple[str, str], TuneResult] = {}
    cross: dict[tuple[str, str], dict[str, Any]] = {}
    t0 = time.perf_counter()
    with Engine(cluster or ClusterConfig()) as engine:
        for scen, cost, _ in CASES:
            for variant, settings in VARIANTS.items():
                t1 = time.perf_counter()
                spec = TuneSpec(scen, "pid", cost, budget, short, tuple(settings.items()))
                res = tune(spec, robot, engine)
                tuned[(scen, variant)] = res
                log(f"  tune {scen:<14} {variant:<12} {cost}: {res.start.cost:.4g} -> {res.best.cost:.4g} "
                    f"({len(res.history)} runs, {time.perf_counter() - t1:.0f} s)")
                if gains_dir is not None:
                    gains_dir.mkdir(parents=True, exist_ok=True)
                    name = f"{scen}_pid_{cost}{'' if variant == 'nominal' else '_model_error'}.yaml"
                    (gains_dir / name).write_text(res.gain_file().to_yaml(
                        f"delta tune {scen} --controller pid --cost {cost} --budget {budget}"
                        + "".join(f" --set {k}={v:g}" for k, v in settings.items())), encoding="utf-8")
        # Each tuned set on the other variant.
        points: list[SweepPoint] = []
        keys: list[tuple[str, str]] = []
        for (scen, variant), res in tuned.items():
            other = next(v for v in VARIANTS if v != variant)
            points.append(SweepPoint(len(points), scen, "pid", short, {}, robot, dict(VARIANTS[other]),
                                     dict(res.best.gains)))
            keys.append((scen, variant))
        for key, (out, err) in zip(keys, engine.map(run_point, points), strict=True):
            cross[key] = out if err is None else {"status": "failed", "reason": str(err), "costs": {}, "metrics": {}}
    return {"tuned": tuned, "cross": cross, "budget": budget, "short": short, "elapsed_s": time.perf_counter() - t0}


def section(data: dict[str, Any]) -> str:
    """The markdown of the section (between the markers)."""
    tuned: dict[tuple[str, str], TuneResult] = data["tuned"]
    cross: dict[tuple[str, str], dict[str, Any]] = data["cross"]
    md = [BEGIN, "## 7. The thesis's PID gains against tuned ones (`delta tune`)\n"]
    md.append("The thesis tuned its PID gains on a linearized Simulink model (sections 5.5-5.7, 5.13). Here "
              "`delta tune SCENARIO --controller pid` searches kp, ki and kd (N kept at the table's value) on the "
              "nonlinear plant, starting from the thesis's gains (evaluation 0), with scipy's differential "
              f"evolution: {data['budget']} closed-loop runs per row, run on Dask (docs/sweeps.md). Bounds: a "
              "decade either way of the thesis's kp and kd, ki from 0 to 10 x max(ki, kp), and kd <= "
              "5 N m / (N x one encoder count) so that a single count through the derivative cannot command the "
              "torque limit; every run clips at 5 N m. Cost: ITAE of the tool error for the steps, RMS for the "
              "circle (settling time is a step function of the gains, and table 5.3 never settles: its "
              "gravity sag, section 1). *Model error*: 0.5 kg unmodelled payload and a 20 % heavy model "
              "(the PID only uses the model for its bumpless start, so for it this is a heavier plant). "
              "The last column runs the row's tuned gains on the other variant.\n")
    rows = []
    for scen, cost, table in CASES:
        for variant in VARIANTS:
            res = tuned[(scen, variant)]
            s, b = res.start, res.best
            other = cross[(scen, variant)]
            oc = other.get("costs", {}).get(cost)
            other_text = (_cost_text(cost, float(oc)) if other.get("status") == "ok" and oc is not None
                          else other.get("status", "-"))
            sm, bm = s.metrics, b.metrics
            if scen == "thesis-circle":
                detail = (f"RMS {_g(sm.get('rms_error_m'), 1e3)} -> {_g(bm.get('rms_error_m'), 1e3)} mm, "
                          f"max {_g(sm.get('max_error_m'), 1e3)} -> {_g(bm.get('max_error_m'), 1e3)} mm")
            else:
                detail = (f"overshoot {_g(sm.get('overshoot_pct'))} -> {_g(bm.get('overshoot_pct'))} %, "
                          f"settling {_sec(sm.get('settling_time_s'))} -> {_sec(bm.get('settling_time_s'))}, "
                          f"ss error {_g(sm.get('steady_state_error_rad'))} -> "
                          f"{_g(bm.get('steady_state_error_rad'))} rad")
            rows.append([scen, variant, f"{table}: {_gains(s.gains)}", _cost_text(cost, s.cost), _gains(b.gains),
                         _cost_text(cost, b.cost), f"{s.cost / b.cost:.2g}x" if b.cost > 0 else "-", detail,
                         other_text])
    header = ["scenario", "plant", "thesis kp / ki / kd", "thesis cost", "tuned kp / ki / kd", "tuned cost",
              "better by", "thesis -> tuned", "tuned, other plant"]
    md.append("| " + " | ".join(header) + " |")
    md.append("|" + "|".join("---" for _ in header) + "|")
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md.append("")
    md.append("Units: kp N m/rad, ki N m/(rad s), kd N m s/rad; ITAE in mm s^2. The tuned gain files are in "
              "`docs/tuned_gains/` (`delta run SCENARIO --controller pid --gains FILE`). Regenerated alone with "
              f"`delta report --section tuning` ({data['elapsed_s']:.0f} s on this machine's 2 cores"
              f"{', short runs' if data['short'] else ''}); deterministic, so reruns give the same gains.\n")
    md.append(END)
    return "\n".join(md) + "\n"


def replace_section(markdown: str, new_section: str) -> str:
    """``markdown`` with its tuning section replaced by ``new_section`` (appended before the
    report's closing line, or at the end, when it has none yet)."""
    from delta_control.report import replace_marked_section

    return replace_marked_section(markdown, new_section, BEGIN, END, "\n_Report generated in", last=True)


__all__ = ["BEGIN", "CASES", "END", "VARIANTS", "replace_section", "run_tuning", "section"]
