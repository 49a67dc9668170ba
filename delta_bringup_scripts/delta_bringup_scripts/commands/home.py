"""``delta home``: run the named motion 'home' on the running suite and wait until it is done."""

from __future__ import annotations

import argparse

from delta_bringup_scripts.commands._motion import add_fastest_argument, add_wait_arguments, run_motion

HELP = "run the 'home' motion (parameters of the trajectory node) and print the tracking error"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_fastest_argument(parser)
    add_wait_arguments(parser, default_timeout_s=300.0)


def run(args: argparse.Namespace) -> int:
    return run_motion("home", args)
