"""``delta run SCENARIO``: one deterministic closed-loop simulation, metrics table, JSON, plots."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from delta_bringup_scripts.commands._common import add_robot_argument, robot_from_args

HELP = "run a closed-loop scenario (trajectory + controller + simulated plant) and print its metrics"

_SCENARIOS = ("thesis-step20", "thesis-motor-pulse", "thesis-circle", "thesis-step10", "pick-place", "hold", "conveyor")
#: flags of the conveyor scenario -> its builder's keyword arguments
_CONVEYOR = {"speed": "speed_m_s", "items": "items", "seed": "seed", "item_period": "period_s",
             "item_jitter": "jitter_s", "dwell": "dwell_s"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", choices=_SCENARIOS, help="scenario name (see docs/controllers.md)")
    parser.add_argument("--controller", choices=("pid", "pdg", "ctc", "mpc"), default="ctc",
                        help="controller (default ctc)")
    add_robot_argument(parser)
    parser.add_argument("--payload", type=float, default=0.0, metavar="KG",
                        help="unmodelled payload on the simulated robot, kg")
    parser.add_argument("--model-error", type=float, default=0.0, metavar="FRACTION",
                        help="scale every mass of the controller's model by 1 + FRACTION")
    parser.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="control rate (default 1000)")
    parser.add_argument("--mode", choices=("torque", "motor"), default=None,
                        help="override the scenario's plant mode")
    parser.add_argument("--short", action="store_true", help="the shortened run the tests use")
    parser.add_argument("--fastest", action="store_true",
                        help="the scenario's path at its time-optimal timing (TOPP-RA; pick-place, thesis-circle)")
    parser.add_argument("--torque-margin", type=float, default=None, metavar="FRACTION",
                        help="with --fastest: the fraction of the torque limit the plan may use (default 0.85)")
    parser.add_argument("--gains", type=Path, default=None, metavar="FILE",
                        help="the controller's gains from a gain file (written by delta tune)")
    conv = parser.add_argument_group("conveyor scenario")
    conv.add_argument("--speed", type=float, default=None, metavar="M_S", help="belt speed, m/s (default 0.2)")
    conv.add_argument("--items", type=int, default=None, metavar="N", help="items on the belt (default 8, --short 3)")
    conv.add_argument("--seed", type=int, default=None, help="seed of the items' lateral positions and jitter (0)")
    conv.add_argument("--item-period", type=float, default=None, metavar="S", help="an item every S s (1.5)")
    conv.add_argument("--item-jitter", type=float, default=None, metavar="S",
                      help="plus a uniform random delay in [0, S) (0.3)")
    conv.add_argument("--dwell", type=float, default=None, metavar="S", help="pick dwell on the item, s (0.1)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the metrics as JSON")
    parser.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write the figures (PNG) here")


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    return str(v)


def print_metrics(metrics: dict[str, Any], header: str) -> None:
    print(header)
    width = max(len(k) for k in metrics)
    for k, v in metrics.items():
        print(f"  {k:<{width}}  {_fmt(v)}")


def run(args: argparse.Namespace) -> int:
    from delta_control.plots import plot_cartesian, plot_joint_error, plot_torque
    from delta_control.scenarios import run_scenario

    robot = robot_from_args(args)
    scenario_options = {key: getattr(args, flag) for flag, key in _CONVEYOR.items() if getattr(args, flag) is not None}
    if scenario_options and args.scenario != "conveyor":
        from delta_description.errors import InputError

        raise InputError(f"--{', --'.join(f.replace('_', '-') for f, k in _CONVEYOR.items() if k in scenario_options)}"
                         f" only apply to the conveyor scenario, not {args.scenario}")
    options = None
    if args.gains is not None:
        from delta_control.controllers.gain_file import load_gain_file
        from delta_description.errors import ParameterError

        gf = load_gain_file(args.gains)
        if gf.controller != args.controller:
            raise ParameterError(f"{args.gains} holds {gf.controller} gains, but --controller is {args.controller}")
        options = dict(gf.gains)
    fastest: dict[str, Any] = {}
    if args.fastest:
        fastest["fastest"] = True
        if args.torque_margin is not None:
            fastest["torque_margin"] = args.torque_margin
    elif args.torque_margin is not None:
        from delta_description.errors import InputError

        raise InputError("--torque-margin applies to --fastest runs only")
    res = run_scenario(args.scenario, args.controller, robot, payload_kg=args.payload,
                       model_error=args.model_error, rate_hz=args.rate, mode=args.mode, short=args.short,
                       controller_options=options, scenario_options=scenario_options or None, **fastest)
    print_metrics(res.metrics, f"{args.scenario} / {args.controller} / {robot.name} "
                               f"(payload {args.payload} kg, model error {args.model_error:+.0%}, "
                               f"{args.rate:g} Hz, {res.config['mode']} mode)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"config": res.config, "metrics": res.metrics}, indent=2) + "\n",
                             encoding="utf-8")
        print(f"wrote {args.json}")
    if args.plot is not None:
        args.plot.mkdir(parents=True, exist_ok=True)
        stem = f"{args.scenario}_{args.controller}_{robot.name}"
        limit = robot.limits.torque_limit_nm if res.log.kind == "torque" else robot.actuator.supply_voltage_v
        paths = [plot_joint_error(res.log, args.plot / f"{stem}_joint_error.png", stem),
                 plot_torque(res.log, args.plot / f"{stem}_command.png", limit, stem),
                 plot_cartesian(res.log, args.plot / f"{stem}_cartesian.png", res.setup.window, stem)]
        for p in paths:
            print(f"wrote {p}")
    return 0
