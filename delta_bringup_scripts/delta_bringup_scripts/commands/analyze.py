"""``delta analyze BAG``: the metrics of ``delta run`` (and timing) computed from a recorded run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "compute tracking, torque, step and timing metrics of a recorded bag; write JSON and PNG plots"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="bag folder (or its .mcap file)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the results as JSON")
    parser.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write the figures (PNG) here")
    parser.add_argument("--scenario", default=None,
                        help="evaluate as this delta run scenario (default: the one stored in the bag, if any)")
    parser.add_argument("--short", action="store_true", default=None, help="the scenario's shortened version")
    parser.add_argument("--robot", default=None, help="robot of the run (default: the one stored in the bag)")
    parser.add_argument("--scene", action="store_true",
                        help="first draw the robot in 3-D into the bag, in place (as delta bag scene)")
    from delta_bringup_scripts.commands.bag import add_scene_arguments

    add_scene_arguments(parser, bag=False)


def run(args: argparse.Namespace) -> int:
    from delta_bringup_scripts.bag.analyze import analyze, write_plots
    from delta_bringup_scripts.commands.run import print_metrics

    if args.scene:
        from delta_bringup_scripts.bag.scene import add_scene
        from delta_bringup_scripts.commands.bag import scene_settings

        drawn = add_scene(args.bag, robot=args.robot, settings=scene_settings(args))
        print("\n".join(f"delta analyze: {line}" for line in drawn.summary().splitlines()))
    res = analyze(args.bag, scenario=args.scenario, short=args.short, robot=args.robot)
    b = res.bag
    if not b["complete"]:
        print(f"delta analyze: WARNING: the bag was truncated ({b['truncation']}); analysing what is there")
    print(f"delta analyze: {b['path']}: {b['message_count']} messages, {b['duration_s']:.2f} s, "
          f"{b['rows']} control periods (stamps {b['first_stamp_ns'] * 1e-9:.3f}..{b['last_stamp_ns'] * 1e-9:.3f} s"
          + (f", {b['missing_steps']} missing" if b["missing_steps"] else "") + ")")
    cfg = res.config
    header = " / ".join(str(x) for x in (cfg["scenario"] or "recorded session", cfg["controller"] or "?",
                                         cfg["robot"])) + " (measured signals)"
    print_metrics(res.metrics, header)
    t = res.timing
    timing_rows = {k: v for k, v in t.items() if k != "topics"}
    print_metrics(timing_rows, "timing (wall clock, receive times)")
    print("  rates:")
    for topic, v in t["topics"].items():
        rate = "-" if v["rate_hz"] is None else f"{v['rate_hz']:.1f} Hz"
        dup = f", {v['duplicates']} re-sent" if v.get("duplicates") else ""
        print(f"    {topic:32s} {v['count']:8d} msgs  {rate}{dup}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res.as_json(), indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    if args.plot is not None:
        stem = Path(b["path"]).name.removesuffix(".mcap")
        for p in write_plots(res, args.plot, stem):
            print(f"wrote {p}")
    return 0
