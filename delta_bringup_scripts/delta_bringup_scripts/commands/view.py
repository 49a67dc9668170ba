"""``delta view [BAG]``: the robot in Foxglove, live from the running suite or from a bag."""

from __future__ import annotations

import argparse
from pathlib import Path

from delta_bringup_scripts.commands._common import add_robot_argument

HELP = "serve the running robot (or a bag) to Foxglove over WebSocket: 3-D scene, every topic, goals"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from delta_bringup_scripts.view.node import add_view_arguments

    parser.add_argument("bag", nargs="?", type=Path, default=None,
                        help="a bag folder or .mcap file to serve with its timing (play, pause, seek from Foxglove); "
                             "without it: the live suite on this ROS_DOMAIN_ID")
    add_robot_argument(parser)
    add_view_arguments(parser)
    parser.add_argument("--loop", action="store_true", help="bag: start over at the end")
    parser.add_argument("--rate", type=float, default=1.0, help="bag: playback speed, x real time (default 1)")


def run(args: argparse.Namespace) -> int:
    from delta_bringup_scripts.view.node import serve_live, settings_from

    settings = settings_from(args)
    if args.bag is None:
        return serve_live(settings)
    from delta_bringup_scripts.view.bag_server import serve_bag

    return serve_bag(args.bag, settings, rate=args.rate, loop=args.loop)
