"""Plots of a sweep's table: a metric against one variable, heat maps against two.

* Grid, one variable: the metric against it (points that did not end ``ok`` marked x).
* Grid, two or more: one line per value of the second variable against the first, and a heat
  map over the first two (cells whose run did not end ``ok`` left blank). With more than two
  variables each line/cell shows the *worst* (largest) value over the others.
* Random samples: the metric against each variable (scatter), and the first two coloured by it.

Robot axes are categorical (evenly spaced ticks); ``:log`` ranges get log axes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from delta_control.sweep.table import table_rows
from delta_control.sweep.variables import Axis, SweepSpec
from delta_description.errors import ParameterError

#: Table columns a plot can show (nested ones as ``name.key`` / ``name.0``, e.g. ``rms_error_xyz_m.2``).
PLOTTABLE = ("rms_error_m", "max_error_m", "rms_error_xyz_m", "max_error_xyz_m", "joint_rms_error_rad",
             "joint_max_error_rad", "peak_torque_nm", "peak_torque_per_joint_nm", "peak_voltage_v",
             "saturated_fraction", "overshoot_pct", "settling_time_s", "rise_time_s", "steady_state_error_rad",
             "fallback_steps",
             "torque_limit_violation_nm", "cost")


def check_metric(metric: str) -> str:
    """Refuse a plot metric that is no table column (before anything runs)."""
    head = metric.split(".", 1)[0]
    if head not in PLOTTABLE or (head == "cost" and metric.split(".", 1)[-1] not in ("rms", "max", "itae", "settling")):
        raise ParameterError(f"--metric {metric!r} is not a table column; choose one of "
                             f"{', '.join(p for p in PLOTTABLE if p != 'cost')}, cost.rms, cost.max, cost.itae, "
                             f"cost.settling")
    return metric


def _num(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _positions(axis: Axis) -> tuple[list[Any], dict[Any, float]]:
    vals = list(axis.values)
    numeric = all(isinstance(v, (int, float)) for v in vals)
    return vals, {v: (float(v) if numeric else float(i)) for i, v in enumerate(vals)}


def _label(spec: SweepSpec, metric: str) -> str:
    return f"{metric}  ({spec.scenario}, {spec.controller})"


def plot_sweep(spec: SweepSpec, done: dict[int, dict[str, Any]], out_dir: Path, metric: str = "rms_error_m"
               ) -> list[Path]:
    """Write the sweep's figures (PNG) into ``out_dir``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = table_rows(spec, spec.point_values(), done)
    if not rows:
        return []
    ok = [r for r in rows if r["status"] == "ok" and _num(r.get(metric)) == _num(r.get(metric))]
    bad = [r for r in rows if r not in ok]
    out: list[Path] = []
    axes = spec.axes
    stem = f"sweep_{metric.replace('.', '_')}"
    if spec.samples is not None:
        for a in axes:
            fig, ax = plt.subplots(figsize=(6.4, 4.2))
            _, pos = _positions(a) if a.low is None else ([], {})
            xs = [pos[r[a.name]] if pos else float(r[a.name]) for r in ok]
            ax.scatter(xs, [float(r[metric]) for r in ok], s=14, label="ok")
            if bad:
                bx = [pos[r[a.name]] if pos else float(r[a.name]) for r in bad]
                lo = min((float(r[metric]) for r in ok), default=0.0)
                ax.scatter(bx, [lo] * len(bx), marker="x", color="red", label="not ok")
            if a.log:
                ax.set_xscale("log")
            ax.set_xlabel(a.name)
            ax.set_ylabel(_label(spec, metric))
            ax.grid(True, alpha=0.3)
            ax.legend()
            p = out_dir / f"{stem}_vs_{a.name}.png"
            fig.tight_layout()
            fig.savefig(p, dpi=110)
            plt.close(fig)
            out.append(p)
        if len(axes) >= 2 and ok:
            a, b = axes[0], axes[1]
            fig, ax = plt.subplots(figsize=(6.4, 5.0))
            sc = ax.scatter([_num(r[a.name]) for r in ok], [_num(r[b.name]) for r in ok],
                            c=[float(r[metric]) for r in ok], cmap="viridis", s=22)
            fig.colorbar(sc, ax=ax, label=metric)
            ax.set_xlabel(a.name)
            ax.set_ylabel(b.name)
            ax.set_title(f"{spec.scenario}, {spec.controller}")
            p = out_dir / f"{stem}_{a.name}_{b.name}.png"
            fig.tight_layout()
            fig.savefig(p, dpi=110)
            plt.close(fig)
            out.append(p)
        return out
    a = axes[0]
    a_vals, a_pos = _positions(a)

    def worst(select: dict[str, Any]) -> float:
        vals = [float(r[metric]) for r in ok if all(r[k] == v for k, v in select.items())]
        return max(vals) if vals else math.nan

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    groups: list[tuple[str, dict[str, Any]]] = [("", {})]
    if len(axes) >= 2:
        groups = [(f"{axes[1].name} = {v}", {axes[1].name: v}) for v in axes[1].values]
    for label, sel in groups:
        ys = [worst({a.name: v, **sel}) for v in a_vals]
        ax.plot([a_pos[v] for v in a_vals], ys, marker="o", label=label or None)
    for r in bad:
        ax.axvline(a_pos[r[a.name]], color="red", alpha=0.15)
    if bad:
        ax.plot([], [], color="red", alpha=0.4, label="a point here did not end ok")
    if not all(isinstance(v, (int, float)) for v in a_vals):
        ax.set_xticks([a_pos[v] for v in a_vals], [str(v) for v in a_vals])
    elif a.log:
        ax.set_xscale("log")
    ax.set_xlabel(a.name)
    ax.set_ylabel(_label(spec, metric))
    ax.grid(True, alpha=0.3)
    if len(groups) > 1 or bad:
        ax.legend(fontsize=8)
    if len(axes) > 2:
        ax.set_title("worst over " + ", ".join(x.name for x in axes[2:]))
    p = out_dir / f"{stem}_vs_{a.name}.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    out.append(p)
    if len(axes) >= 2:
        b = axes[1]
        b_vals, _ = _positions(b)
        grid = np.array([[worst({a.name: va, b.name: vb}) for va in a_vals] for vb in b_vals])
        fig, ax = plt.subplots(figsize=(6.4, 5.0))
        im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, label=metric)
        ax.set_xticks(range(len(a_vals)), [f"{v:.4g}" if isinstance(v, float) else str(v) for v in a_vals],
                      rotation=45)
        ax.set_yticks(range(len(b_vals)), [f"{v:.4g}" if isinstance(v, float) else str(v) for v in b_vals])
        ax.set_xlabel(a.name)
        ax.set_ylabel(b.name)
        title = f"{spec.scenario}, {spec.controller}: {metric}"
        if len(axes) > 2:
            title += " (worst over the rest)"
        ax.set_title(title, fontsize=9)
        p = out_dir / f"{stem}_{a.name}_{b.name}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append(p)
    return out


__all__ = ["plot_sweep"]
