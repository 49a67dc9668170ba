"""Run a sweep: check everything, run the missing points on the cluster, keep each on disk.

Order of events (:func:`run_sweep`): the spec, robots and cluster address are checked before
anything runs; ``spec.json`` is written (or, with ``resume``, compared with the one there);
the points already in the journal are skipped; every other point is submitted; each result
is appended to the journal as it arrives; finally the table and plots are written from the
journal (so a resumed sweep's table equals an uninterrupted one's). Ctrl-C (KeyboardInterrupt)
stops the submission, cancels what is running, writes the table of the finished points
(``complete: false``) and re-raises: ``resume=True`` then completes the sweep.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from delta_control.sweep.engine import ClusterConfig, Engine
from delta_control.sweep.point import run_point
from delta_control.sweep.table import JOURNAL_FILE, SPEC_FILE, Journal, write_table
from delta_control.sweep.variables import SweepSpec, make_points, robot_labels
from delta_description import Robot, load_robot
from delta_description.errors import ParameterError


@dataclass(frozen=True)
class Progress:
    """What the progress callback is told after each finished point."""

    done: int
    total: int
    failed: int
    skipped: int
    elapsed_s: float
    last_status: str


@dataclass(frozen=True)
class SweepOutcome:
    """A finished (or interrupted) sweep: counts and the files written."""

    total: int
    done: int
    by_status: dict[str, int]
    csv_path: Path
    json_path: Path
    plots: list[Path]
    elapsed_s: float
    workers: int


def load_robots(spec: SweepSpec) -> dict[str, Robot]:
    """Every robot the sweep uses, loaded (and checked) in the client."""
    return {label: load_robot(label or None) for label in robot_labels(spec)}


def _diff(saved: dict[str, Any], new: dict[str, Any]) -> str:
    keys = [k for k in sorted(set(saved) | set(new)) if saved.get(k) != new.get(k)]
    return "; ".join(f"{k}: saved {saved.get(k)!r}, given {new.get(k)!r}" for k in keys)


def prepare_output(out_dir: Path, spec: SweepSpec | None, resume: bool) -> SweepSpec:
    """Check ``out_dir`` against the request; returns the spec to run.

    New sweep: the directory must not hold one already. ``resume``: it must; a spec given as
    well must equal the saved one (else the difference is named).
    """
    spec_path = out_dir / SPEC_FILE
    if resume:
        if not spec_path.exists():
            raise ParameterError(f"--resume: {out_dir} holds no sweep ({SPEC_FILE} missing)")
        saved_d = json.loads(spec_path.read_text(encoding="utf-8"))
        saved = SweepSpec.from_dict(saved_d)
        if spec is not None and spec.to_dict() != saved.to_dict():
            raise ParameterError(f"--resume: the sweep in {out_dir} differs from the one given: "
                                 f"{_diff(saved.to_dict(), spec.to_dict())}")
        return saved
    if spec is None:
        raise ParameterError("no sweep given (SCENARIO and --vary), and no --resume")
    if spec_path.exists() or (out_dir / JOURNAL_FILE).exists():
        raise ParameterError(f"{out_dir} already holds a sweep; add --resume to complete it, or choose another --out")
    return spec


def run_sweep(spec: SweepSpec | None, out_dir: Path, cluster: ClusterConfig | None = None, *, resume: bool = False,
              progress: Callable[[Progress], None] | None = None, plot_metric: str = "rms_error_m",
              plots: bool = True, on_engine: Callable[[Engine], None] | None = None) -> SweepOutcome:
    """Run (or complete) the sweep ``spec`` into ``out_dir`` (see module docstring).

    ``on_engine`` is called with the started engine (tests use it to reach the cluster).
    """
    cluster = cluster or ClusterConfig()
    spec = prepare_output(out_dir, spec, resume)
    robots = load_robots(spec)
    points = make_points(spec, robots)
    cluster.check()
    out_dir.mkdir(parents=True, exist_ok=True)
    spec_path = out_dir / SPEC_FILE
    if not spec_path.exists():
        spec_path.write_text(json.dumps(spec.to_dict(), indent=1) + "\n", encoding="utf-8")
    journal = Journal(out_dir / JOURNAL_FILE)
    done = journal.read()
    todo = [p for p in points if p.index not in done]
    t0 = time.perf_counter()
    failed = sum(1 for r in done.values() if r["status"] != "ok")
    workers = 0
    try:
        if todo:
            with Engine(cluster) as engine:
                workers = engine.worker_count
                if on_engine is not None:
                    on_engine(engine)
                for pos, result, error in engine.as_completed(run_point, todo):
                    point = todo[pos]
                    if error is not None:
                        why = f"the cluster could not run it: {type(error).__name__}: {error}"
                        result = {"index": point.index, "status": "failed", "config": {}, "metrics": {},
                                  "costs": {}, "reason": why}
                    journal.append(result)
                    done[point.index] = result
                    failed += result["status"] != "ok"
                    if progress is not None:
                        progress(Progress(len(done), len(points), failed, len(points) - len(todo),
                                          time.perf_counter() - t0, result["status"]))
    finally:
        final = journal.read()
        csv_path, json_path = write_table(out_dir, spec, final, len(points))
    written: list[Path] = []
    if plots and final:
        from delta_control.sweep.plots import plot_sweep

        written = plot_sweep(spec, final, out_dir, plot_metric)
    by_status: dict[str, int] = {}
    for r in final.values():
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    return SweepOutcome(len(points), len(final), by_status, csv_path, json_path, written,
                        time.perf_counter() - t0, workers)


__all__ = ["Progress", "SweepOutcome", "load_robots", "prepare_output", "run_sweep"]
