"""``delta stop``: the fastest jerk-limited stop of the running suite's motion, then hold."""

from __future__ import annotations

import argparse

from delta_bringup_scripts.commands._motion import add_wait_arguments, run_motion

HELP = "stop the robot as fast as its limits allow (jerk-limited), drop queued motions, hold"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_wait_arguments(parser, default_timeout_s=30.0)


def run(args: argparse.Namespace) -> int:
    return run_motion("stop", args)
