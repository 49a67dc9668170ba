"""``delta bench TARGET``: benchmarks that print numbers (see docs/benchmarks.md)."""

from __future__ import annotations

import argparse
import importlib

HELP = "run a benchmark and print its numbers (kinematics, plant, ...)"

#: Benchmark target -> "module:function"; the function takes the remaining argv and returns
#: an exit code. Each library owns its benchmark next to the code it measures.
TARGETS: dict[str, str] = {
    "kinematics": "delta_kinematics.bench:main",
    "plant": "delta_sim.bench:main",
    "ros": "delta_bringup_scripts.bench_ros:main",
    "mpc": "delta_control.bench:main",
    "motion": "delta_control.bench_motion:main",
    "record": "delta_bringup_scripts.bag.bench:main",
    "hw": "delta_sim.hardware.bench:main",
    "hw-delay": "delta_control.bench_hw_delay:main",
    "sweep": "delta_control.sweep.bench:main",
    "view": "delta_bringup_scripts.view.bench:main",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", choices=sorted(TARGETS), help="what to benchmark")
    parser.add_argument("bench_args", nargs=argparse.REMAINDER,
                        help="options of the benchmark (see delta bench TARGET --help)")


def run(args: argparse.Namespace) -> int:
    module, func = TARGETS[args.target].split(":")
    fn = getattr(importlib.import_module(module), func)
    code: int = fn(list(args.bench_args))
    return code
