"""``delta sweep SCENARIO --controller C --vary NAME=START:STOP:COUNT ...``: many runs on Dask, one table."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, TextIO

HELP = "run a scenario over a grid (or random samples) of plant, loop and gain values on Dask; CSV/JSON table, plots"

EPILOG = """variables: payload_kg, model_error, friction_scale, encoder_counts, rate_hz, delay_s, robot, and the
controller's gains (pid: kp ki kd n; pdg: kp kd n; ctc: kp kd ki observer_bandwidth_rad_s; mpc: weight_position
weight_velocity weight_input horizon stride observer_bandwidth_rad_s). Ranges: START:STOP:COUNT[:log] or
V1,V2,... (robot: names or YAML files). With --seeds N: N seeded random samples, ranges START:STOP[:log].
See docs/sweeps.md."""


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cluster", default=None, metavar="tcp://HOST:PORT",
                        help="an existing Dask scheduler (default: a local cluster, one worker process per core)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes of the local cluster (default: the number of cores)")
    parser.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                        help="wait this long for --cluster's scheduler and a worker (default 10 s)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario name, as for delta run (optional with --resume; checked before anything runs)")
    parser.add_argument("--controller", choices=("pid", "pdg", "ctc", "mpc"), default="ctc",
                        help="controller (default ctc)")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=RANGE",
                        help="a variable and its range; repeat for a grid over several")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="fixed",
                        help="a variable held at VALUE for every point (e.g. --set model_error=0.2)")
    parser.add_argument("--gains", type=Path, default=None, metavar="FILE",
                        help="start from the gains of this gain file (delta tune writes them)")
    parser.add_argument("--seeds", type=int, default=None, metavar="N",
                        help="N seeded random samples of the ranges instead of the grid")
    parser.add_argument("--seed", type=int, default=0, help="base seed of --seeds (default 0)")
    parser.add_argument("--short", action="store_true", help="the shortened scenario runs (as the tests)")
    parser.add_argument("--out", type=Path, default=Path("build/sweep"), metavar="DIR",
                        help="output directory (default build/sweep)")
    parser.add_argument("--resume", action="store_true",
                        help="complete the interrupted sweep in --out (its spec.json; a spec given must match)")
    parser.add_argument("--metric", default="rms_error_m", help="what the plots show (a table column)")
    parser.add_argument("--no-plots", action="store_true", help="write the table only")
    add_cluster_arguments(parser)


class ProgressBar:
    """One updating line on a terminal; a line per 10 % otherwise (logs, CI)."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self.tty = self.stream.isatty()
        self._last_decile = -1

    def __call__(self, p: Any) -> None:
        frac = p.done / p.total if p.total else 1.0
        run = p.done - p.skipped
        rate = run / p.elapsed_s * 60.0 if p.elapsed_s > 0 else 0.0
        left = p.total - p.done
        eta = f", ~{left / (run / p.elapsed_s):.0f} s left" if run and left else ""
        fill = round(frac * self.width)
        text = (f"[{'#' * fill}{'.' * (self.width - fill)}] {p.done}/{p.total} points, {p.failed} not ok, "
                f"{rate:.0f} runs/min{eta}")
        if self.tty:
            self.stream.write("\r" + text + ("\n" if p.done == p.total else ""))
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile != self._last_decile or p.done == p.total:
                self._last_decile = decile
                print(text, file=self.stream, flush=True)


def cluster_from_args(args: argparse.Namespace) -> Any:
    from delta_control.sweep.engine import ClusterConfig

    return ClusterConfig(address=args.cluster, workers=args.workers, connect_timeout_s=args.connect_timeout)


def run(args: argparse.Namespace) -> int:
    from delta_control.controllers.gain_file import load_gain_file
    from delta_control.sweep.plots import check_metric
    from delta_control.sweep.run import prepare_output, run_sweep
    from delta_control.sweep.variables import build_spec
    from delta_description.errors import ParameterError

    check_metric(args.metric)
    cluster = cluster_from_args(args)
    spec = None
    if args.scenario is not None or args.vary:
        if args.scenario is None:
            raise ParameterError("SCENARIO is missing")
        gains: dict[str, Any] = {}
        if args.gains is not None:
            gf = load_gain_file(args.gains)
            if gf.controller != args.controller:
                raise ParameterError(f"{args.gains} holds {gf.controller} gains, but --controller is {args.controller}")
            gains = dict(gf.gains)
        spec = build_spec(args.scenario, args.controller, args.vary, args.fixed, args.short, args.seeds, args.seed,
                          gains)
    elif not args.resume:
        raise ParameterError("give SCENARIO and at least one --vary NAME=RANGE (or --resume)")
    spec = prepare_output(args.out, spec, args.resume) if args.out.exists() else spec
    if spec is None:
        raise ParameterError(f"--resume: {args.out} holds no sweep")
    from delta_control.sweep.run import load_robots

    load_robots(spec)
    cluster.check()
    n = len(spec.point_values())
    print(f"delta sweep: {spec.scenario} / {spec.controller}: {n} points ({' x '.join(a.name for a in spec.axes)}) "
          f"on {cluster.describe()}, into {args.out}", flush=True)
    t0 = time.perf_counter()
    try:
        out = run_sweep(spec, args.out, cluster, resume=args.resume, progress=ProgressBar(),
                        plot_metric=args.metric, plots=not args.no_plots)
    except KeyboardInterrupt:
        print(f"\ndelta sweep: interrupted; the finished points are in {args.out} "
              f"(sweep.csv, points.jsonl); `delta sweep --resume --out {args.out}` completes it", file=sys.stderr)
        raise
    status = ", ".join(f"{k} {v}" for k, v in sorted(out.by_status.items()))
    print(f"{out.done}/{out.total} points ({status}) in {time.perf_counter() - t0:.1f} s")
    for p in (out.csv_path, out.json_path, *out.plots):
        print(f"wrote {p}")
    return 0
