"""``delta bag ACTION BAG``: work on a recorded bag's file (``delta bag reindex``, ``delta bag scene``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from delta_bringup_scripts.bag.scene import SceneSettings

HELP = ("bag files: 'reindex' rewrites the summary, indexes and metadata.yaml of a cut-off bag; "
        "'scene' draws the robot in 3-D into a bag")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    p = sub.add_parser("reindex", help="make a bag whose recorder was killed readable by every tool again",
                       description="Rewrite the MCAP summary and indexes and metadata.yaml of a bag from its "
                                   "complete chunks (a recorder killed with SIGKILL or a power loss leaves "
                                   "none); a cut-off last chunk is dropped and reported.")
    p.add_argument("bag", type=Path, help="bag folder (or its .mcap file)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write the repaired bag to this new folder (default: in place)")
    p = sub.add_parser("scene", help="draw the robot in 3-D into a bag (delta sim/hw --record do it when they stop)",
                       description="Add /delta/robot_markers (the robot, 30 Hz) and /delta/robot_trails (desired "
                                   "and measured tool paths, 5 Hz), visualization_msgs/MarkerArray drawn from the "
                                   "recorded joint states, so Foxglove's 3-D panel and RViz show the robot moving.")
    add_scene_arguments(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write the bag with its scene to this new folder (default: in place)")


def add_scene_arguments(p: argparse.ArgumentParser, bag: bool = True) -> None:
    """The scene options (``delta bag scene``, ``delta analyze --scene``)."""
    from delta_bringup_scripts.bag.scene import SceneSettings

    d = SceneSettings()
    if bag:
        p.add_argument("bag", type=Path, help="bag folder (or its .mcap file)")
        p.add_argument("--robot", default=None, help="robot of the run (default: the one stored in the bag)")
    p.add_argument("--scene-rate", type=float, default=d.rate_hz, metavar="HZ",
                   help=f"robot frames per second of recording (default {d.rate_hz:g})")
    p.add_argument("--trail-s", type=float, default=d.trail_s, metavar="S",
                   help=f"robot time the tool-path trails cover (default {d.trail_s:g} s)")


def scene_settings(args: argparse.Namespace) -> SceneSettings:
    """The :class:`SceneSettings` of the scene options."""
    from delta_bringup_scripts.bag.scene import SceneSettings

    return SceneSettings(rate_hz=args.scene_rate, trail_rate_hz=min(SceneSettings().trail_rate_hz, args.scene_rate),
                         trail_s=args.trail_s)


def run(args: argparse.Namespace) -> int:
    if args.action == "scene":
        from delta_bringup_scripts.bag.scene import add_scene

        res = add_scene(args.bag, args.out, robot=args.robot, settings=scene_settings(args))
        print("\n".join(f"delta bag scene: {line}" for line in res.summary().splitlines()))
        return 0
    from delta_bringup_scripts.bag.reindex import reindex

    rep = reindex(args.bag, args.out)
    print("\n".join(f"delta bag reindex: {line}" for line in rep.summary().splitlines()))
    return 0
