"""``delta bench sweep``: runs per minute on 1 and 2 Dask workers, and the engine's per-run overhead.

Phases, all on the same points (``--points`` short runs of one scenario, a grid over kp):

1. **plain loop**: :func:`~delta_control.sweep.point.run_point` in this process, one after
   the other (after one warm-up run, so imports are not counted);
2. **1 worker**, **2 workers**: a LocalCluster of that many single-threaded worker processes;
   each worker first runs one warm-up point (imports, Pinocchio model), then the batch is timed
   from the first submission to the last result. The cluster's start and the warm-up are
   reported apart;
3. **empty tasks**: ``--empty`` tasks that do nothing, on the 1-worker cluster: the engine's
   own cost per task (scheduling, serialisation, the round trip), without a run.

Per-run overhead = (1-worker batch time - plain loop time) / points. The ratio 2 workers /
1 worker is what the second core buys (on a 2-core machine with other load, less than 2).
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

from delta_control.sweep.engine import ClusterConfig, Engine
from delta_control.sweep.point import run_point
from delta_control.sweep.variables import SweepPoint, build_spec, make_points


def _nothing(x: Any) -> Any:
    return x


def _points(scenario: str, controller: str, n: int, short: bool) -> list[SweepPoint]:
    spec = build_spec(scenario, controller, [f"kp=10:40:{n}"] if controller in ("pid", "pdg")
                      else [f"kp=1000:2000:{n}"] if controller == "ctc" else [f"weight_position=1e6:4e6:{n}"],
                      short=short)
    from delta_description import load_robot

    return make_points(spec, {"": load_robot()})


def _batch(engine: Engine, points: list[SweepPoint]) -> tuple[float, list[dict[str, Any]]]:
    t0 = time.perf_counter()
    out = engine.map(run_point, points)
    dt = time.perf_counter() - t0
    bad = [err for _, err in out if err is not None]
    if bad:
        raise RuntimeError(f"{len(bad)} task(s) failed on the cluster: {bad[0]!r}")
    return dt, [r for r, _ in out]


def _cluster(workers: int, points: list[SweepPoint]) -> dict[str, Any]:
    t0 = time.perf_counter()
    with Engine(ClusterConfig(workers=workers)) as engine:
        started = time.perf_counter() - t0
        t1 = time.perf_counter()
        # One warm-up point per worker, pinned, so every worker has imported and built its models.
        addrs = sorted(engine.client.scheduler_info(n_workers=-1)["workers"])
        warm = [engine.client.submit(run_point, points[0], pure=False, workers=[a]) for a in addrs]
        engine.client.gather(warm)
        warmed = time.perf_counter() - t1
        batch, results = _batch(engine, points)
    return {"start_s": started, "warm_s": warmed, "batch_s": batch, "runs_per_min": 60.0 * len(points) / batch,
            "results": results}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="delta bench sweep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="thesis-step10")
    ap.add_argument("--controller", default="pid", choices=("pid", "pdg", "ctc", "mpc"))
    ap.add_argument("--points", type=int, default=24, help="runs per phase (default 24)")
    ap.add_argument("--full", action="store_true", help="full-length scenario runs (default: --short ones)")
    ap.add_argument("--empty", type=int, default=200, help="empty tasks for the engine's own cost (default 200)")
    args = ap.parse_args(argv)
    if args.points < 2:
        ap.error(f"--points must be >= 2, got {args.points}")
    points = _points(args.scenario, args.controller, args.points, not args.full)
    n = len(points)
    print(f"delta bench sweep: {n} runs of {args.scenario}{'' if args.full else ' --short'} / {args.controller}, "
          f"{os.cpu_count()} cores", flush=True)
    run_point(points[0])  # warm-up: imports and model construction
    t0 = time.perf_counter()
    plain = [run_point(p) for p in points]
    t_plain = time.perf_counter() - t0
    print(f"  plain loop:   {t_plain:7.2f} s  {60 * n / t_plain:7.1f} runs/min  ({1e3 * t_plain / n:.0f} ms per run)",
          flush=True)
    one = _cluster(1, points)
    print(f"  1 worker:     {one['batch_s']:7.2f} s  {one['runs_per_min']:7.1f} runs/min  (cluster start "
          f"{one['start_s']:.2f} s, warm-up {one['warm_s']:.2f} s)", flush=True)
    two = _cluster(2, points)
    print(f"  2 workers:    {two['batch_s']:7.2f} s  {two['runs_per_min']:7.1f} runs/min  (cluster start "
          f"{two['start_s']:.2f} s, warm-up {two['warm_s']:.2f} s)", flush=True)
    with Engine(ClusterConfig(workers=1)) as engine:
        engine.client.submit(_nothing, 0, pure=False).result()
        t1 = time.perf_counter()
        engine.map(_nothing, list(range(args.empty)))
        t_empty = time.perf_counter() - t1
    overhead = (one["batch_s"] - t_plain) / n
    print(f"  ratio 2 / 1 workers: {two['runs_per_min'] / one['runs_per_min']:.2f}x")
    print(f"  engine overhead per run (1 worker - plain loop): {1e3 * overhead:+.1f} ms "
          f"({100 * overhead / (t_plain / n):+.1f} % of a run)")
    print(f"  empty task round trip on 1 worker: {1e3 * t_empty / args.empty:.2f} ms per task ({args.empty} tasks)")
    same = all(a["metrics"] == b["metrics"] and a["status"] == b["status"]
               for a, b in zip(plain, two["results"], strict=True))
    print(f"  2-worker results equal the plain loop's: {'yes' if same else 'NO'}")
    return 0 if same else 1


__all__ = ["main"]
