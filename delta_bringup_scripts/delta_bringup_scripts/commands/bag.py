"""``delta bag ACTION BAG``: work on a recorded bag's file (``delta bag reindex``)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "bag maintenance: 'reindex' rewrites the summary, indexes and metadata.yaml of a cut-off bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    p = sub.add_parser("reindex", help="make a bag whose recorder was killed readable by every tool again",
                       description="Rewrite the MCAP summary and indexes and metadata.yaml of a bag from its "
                                   "complete chunks (a recorder killed with SIGKILL or a power loss leaves "
                                   "none); a cut-off last chunk is dropped and reported.")
    p.add_argument("bag", type=Path, help="bag folder (or its .mcap file)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write the repaired bag to this new folder (default: in place)")


def run(args: argparse.Namespace) -> int:
    from delta_bringup_scripts.bag.reindex import reindex

    res = reindex(args.bag, args.out)
    print("\n".join(f"delta bag reindex: {line}" for line in res.summary().splitlines()))
    return 0
