"""``delta tune SCENARIO --controller C --cost COST [--budget N]``: search the gains, print a gain file."""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path
from typing import Any

from delta_bringup_scripts.commands._common import add_robot_argument, robot_from_args
from delta_bringup_scripts.commands.sweep import add_cluster_arguments, cluster_from_args

HELP = "tune a controller's gains on a scenario (scipy differential evolution, runs on Dask); prints a gain file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario name, as for delta run (checked before anything runs)")
    parser.add_argument("--controller", choices=("pid", "pdg", "ctc", "mpc"), required=True, help="controller")
    parser.add_argument("--cost", choices=("rms", "max", "itae", "settling"), default="rms",
                        help="what to minimise (default rms; settling: set-point scenarios only)")
    parser.add_argument("--budget", type=int, default=60, metavar="N", help="closed-loop runs at most (default 60)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="fixed",
                        help="a plant/loop variable for every run (e.g. --set model_error=0.2 --set payload_kg=0.5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    parser.add_argument("--short", action="store_true", help="the shortened scenario runs")
    add_robot_argument(parser)
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="gain file to write (default build/tune/SCENARIO_CONTROLLER_COST.yaml); the cost "
                             "history goes next to it (.history.csv)")
    add_cluster_arguments(parser)


def _gains_text(g: dict[str, Any]) -> str:
    return " ".join(f"{k}={v:.4g}" for k, v in g.items())


def run(args: argparse.Namespace) -> int:
    from delta_control.sweep.engine import Engine
    from delta_control.sweep.tune import PENALTY, TuneSpec, tune
    from delta_control.sweep.variables import parse_fixed

    cluster = cluster_from_args(args)
    spec = TuneSpec(args.scenario, args.controller, args.cost, args.budget, args.short,
                    parse_fixed(args.controller, args.fixed), args.seed)
    robot = robot_from_args(args)
    out = args.out or Path("build/tune") / f"{args.scenario}_{args.controller}_{args.cost}.yaml"
    cluster.check()
    print(f"delta tune: {args.scenario} / {args.controller}, cost {args.cost}, budget {args.budget} runs, on "
          f"{cluster.describe()}", flush=True)
    print("  eval        cost   best so far  status  gains", flush=True)

    def show(ev: Any, best: Any) -> None:
        cost = "penalty" if ev.cost >= PENALTY else f"{ev.cost:.5g}"
        print(f"  {ev.number:4d} {cost:>11} {best.cost:>13.5g}  {ev.status:<7} {_gains_text(ev.gains)}"
              + (f"  ({ev.reason})" if ev.reason else ""), flush=True)

    t0 = time.perf_counter()
    with Engine(cluster) as engine:
        res = tune(spec, robot, engine, progress=show)
    elapsed = time.perf_counter() - t0
    gf = res.gain_file()
    text = gf.to_yaml(f"delta tune {args.scenario} --controller {args.controller} --cost {args.cost} "
                      f"--budget {args.budget}\nuse with: delta run {args.scenario} --controller {args.controller} "
                      f"--gains {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    hist = out.with_suffix(".history.csv")
    with hist.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        names = list(res.start.gains)
        w.writerow(["evaluation", "cost", "status", "reason", *names])
        for ev in res.history:
            w.writerow([ev.number, repr(ev.cost), ev.status, ev.reason, *(repr(ev.gains[n]) for n in names)])
    print(f"start  {args.cost} = {res.start.cost:.5g}  ({_gains_text(res.start.gains)})")
    print(f"best   {args.cost} = {res.best.cost:.5g}  ({_gains_text(res.best.gains)}), evaluation "
          f"{res.best.number} of {len(res.history)} ({res.population} x {res.generations} generations, "
          f"{elapsed:.1f} s)")
    print("--- gain file ---")
    sys.stdout.write(text)
    print("---")
    print(f"wrote {out}")
    print(f"wrote {hist}")
    return 0
