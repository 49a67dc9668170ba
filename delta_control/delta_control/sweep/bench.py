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

Both clusters are started (and warmed) first; then the phases run interleaved ``--repeat``
times and each keeps its fastest batch (the machine is shared: load from other jobs hits every
phase alike).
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


def _start(workers: int, points: list[SweepPoint]) -> tuple[Engine, float, float]:
    """A started LocalCluster whose every worker has run one warm-up point (imports, models)."""
    t0 = time.perf_counter()
    engine = Engine(ClusterConfig(workers=workers)).__enter__()
    started = time.perf_counter() - t0
    t1 = time.perf_counter()
    addrs = sorted(engine.client.scheduler_info(n_workers=-1)["workers"])
    engine.client.gather([engine.client.submit(run_point, points[0], pure=False, workers=[a]) for a in addrs])
    return engine, started, time.perf_counter() - t1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="delta bench sweep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="thesis-step10")
    ap.add_argument("--controller", default="pid", choices=("pid", "pdg", "ctc", "mpc"))
    ap.add_argument("--points", type=int, default=24, help="runs per phase (default 24)")
    ap.add_argument("--full", action="store_true", help="full-length scenario runs (default: --short ones)")
    ap.add_argument("--empty", type=int, default=200, help="empty tasks for the engine's own cost (default 200)")
    ap.add_argument("--repeat", type=int, default=3, help="batches per phase, the best counts (default 3)")
    args = ap.parse_args(argv)
    if args.points < 2:
        ap.error(f"--points must be >= 2, got {args.points}")
    points = _points(args.scenario, args.controller, args.points, not args.full)
    n = len(points)
    print(f"delta bench sweep: {n} runs of {args.scenario}{'' if args.full else ' --short'} / {args.controller}, "
          f"{os.cpu_count()} cores", flush=True)
    run_point(points[0])  # warm-up: imports and model construction
    one, start1, warm1 = _start(1, points)
    try:
        two, start2, warm2 = _start(2, points)
    except BaseException:
        one.close()
        raise
    best = {"plain": float("inf"), "one": float("inf"), "two": float("inf"), "empty": float("inf")}
    plain: list[dict[str, Any]] = []
    two_results: list[dict[str, Any]] = []
    try:
        # Phases interleaved, best of --repeat each: load from other jobs hits them alike.
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            plain = [run_point(p) for p in points]
            best["plain"] = min(best["plain"], time.perf_counter() - t0)
            best["one"] = min(best["one"], _batch(one, points)[0])
            dt, two_results = _batch(two, points)
            best["two"] = min(best["two"], dt)
            t1 = time.perf_counter()
            one.map(_nothing, list(range(args.empty)))
            best["empty"] = min(best["empty"], time.perf_counter() - t1)
    finally:
        two.close()  # the reverse of the start: each cluster restores the log levels it found
        one.close()
    t_plain, t_one, t_two, t_empty = best["plain"], best["one"], best["two"], best["empty"]
    print(f"  plain loop:   {t_plain:7.2f} s  {60 * n / t_plain:7.1f} runs/min  ({1e3 * t_plain / n:.0f} ms per run)")
    print(f"  1 worker:     {t_one:7.2f} s  {60 * n / t_one:7.1f} runs/min  (cluster start {start1:.2f} s, "
          f"warm-up {warm1:.2f} s)")
    print(f"  2 workers:    {t_two:7.2f} s  {60 * n / t_two:7.1f} runs/min  (cluster start {start2:.2f} s, "
          f"warm-up {warm2:.2f} s)")
    overhead = (t_one - t_plain) / n
    print(f"  ratio 2 / 1 workers: {t_one / t_two:.2f}x")
    print(f"  engine overhead per run (1 worker - plain loop): {1e3 * overhead:+.1f} ms "
          f"({100 * overhead / (t_plain / n):+.1f} % of a run)")
    print(f"  empty task round trip on 1 worker: {1e3 * t_empty / args.empty:.2f} ms per task ({args.empty} tasks)")
    same = all(a["metrics"] == b["metrics"] and a["status"] == b["status"]
               for a, b in zip(plain, two_results, strict=True))
    print(f"  2-worker results equal the plain loop's: {'yes' if same else 'NO'}")
    return 0 if same else 1


__all__ = ["main"]
