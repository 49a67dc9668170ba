"""``delta conveyor``: run a simulated conveyor belt on the running suite and report the picks.

This process is the conveyor (``delta_control.nodes.conveyor_node``): it announces the belt's
velocity on ``/delta/conveyor/belt`` and every item, when it appears on the belt, on
``/delta/conveyor/items`` (position at the stamp's time, as a vision system would). The trajectory
node plans each pick as it hears of the item, or refuses it with the reason. The command waits for
a verdict on every item and for the robot to finish, then prints: picks, missed items (each with
the node's reason), picks per minute (first pick's start to the last placement, simulated time),
the tool-to-item position error during the pick dwells (the measured ``/delta/ee_position``
against the item's position at the same stamp, RMS and max; lockstep, where stamps and the
trajectory node's time line are the same simulated time) and the peak joint command.

Exit codes: 0 done (missed items are a result, not an error); 2 bad flags or no suite; 3 the belt
refused; 4 not finished within ``--timeout``.
"""

from __future__ import annotations

import argparse
import math
import re
import time
from typing import Any

import numpy as np

from delta_bringup_scripts.commands._common import add_robot_argument, robot_from_args

HELP = "run a simulated conveyor on the running suite: items announced, picked while moving, placed; metrics"

#: the suite's belt (the trajectory node's default place point, conveyor_place_position, is beside it)
ORIGIN = (-0.35, -0.08, -0.675)

_ACCEPTED = re.compile(r"accepted #\d+: pick item (\d+): from t = ([-0-9.]+) s, meet at t = ([-0-9.]+) s, "
                       r"dwell \[([-0-9.]+), ([-0-9.]+)\] s, placed by t = ([-0-9.]+) s")
_REJECTED = re.compile(r"rejected #\d+: item (\d+): (.*)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--speed", type=float, default=0.2, metavar="M_S", help="belt speed, m/s (default 0.2)")
    parser.add_argument("--direction", type=float, nargs=3, default=(1.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                        help="belt direction, horizontal (default +x)")
    parser.add_argument("--origin", type=float, nargs=3, default=ORIGIN, metavar=("X", "Y", "Z"),
                        help=f"where items appear on the belt (its height is the belt's), m (default {list(ORIGIN)})")
    parser.add_argument("--width", type=float, default=0.1, metavar="M", help="belt width, m (default 0.1)")
    parser.add_argument("--items", type=int, default=4, metavar="N", help="items (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the items' lateral positions and jitter")
    parser.add_argument("--item-period", type=float, default=1.5, metavar="S", help="an item every S s (default 1.5)")
    parser.add_argument("--item-jitter", type=float, default=0.3, metavar="S",
                        help="plus a uniform random delay in [0, S) (default 0.3)")
    add_robot_argument(parser)
    parser.add_argument("--timeout", type=float, default=600.0, metavar="S",
                        help="give up after S wall-clock seconds (default 600)")
    parser.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                        help="give up if no trajectory node is found within S seconds (default 10)")


def run(args: argparse.Namespace) -> int:
    from delta_bringup_scripts.commands._motion import EXIT_REJECTED, EXIT_TIMEOUT, MotionClient
    from delta_control.conveyor import Belt, seeded_items
    from delta_description.errors import DeltaError, InputError

    for flag in ("timeout", "connect_timeout"):
        v = getattr(args, flag)
        if not (math.isfinite(v) and v > 0.0):
            raise InputError(f"--{flag.replace('_', '-')} must be a positive number, got {v!r}")
    robot = robot_from_args(args)
    belt = Belt(tuple(args.origin), tuple(args.direction), args.speed, args.width)
    velocity = belt.velocity(robot)  # refuses NaN / inf / negative / too fast, with the limit
    items = seeded_items(belt, args.items, args.item_period, args.seed, jitter_s=args.item_jitter)

    from delta_control.nodes.conveyor_node import ConveyorNode

    client = MotionClient(args.connect_timeout)
    conveyor = ConveyorNode(velocity, items, lockstep=True)  # lockstep: /clock exists (checked below)
    # the conveyor spins with the client, on its lean loop: the tool position arrives every tick --
    # ~2,000 a second with lockstep at ~2x real time -- and every sample is taken (MotionClient)
    spin = client.spin_for
    try:
        client.wait_for_subscriber(conveyor.pub_items, args.connect_timeout)
        client.add_node(conveyor)
        # lockstep: the plant publishes /clock (every 10 steps while the loop runs); wait for its first
        # message as long as a publisher of it is in the graph (a busy machine may take seconds to match)
        from delta_description.ros import interfaces as ifc

        start = time.monotonic()
        end = start + args.connect_timeout
        while conveyor.clock_ns < 0 and time.monotonic() < end:
            if time.monotonic() - start > 3.0 and conveyor.count_publishers(ifc.CLOCK) == 0:
                break  # no /clock after 3 s: realtime
            spin(0.05)
        lockstep = conveyor.clock_ns >= 0
        if not lockstep:
            client.remove_node(conveyor)
            conveyor.destroy_node()
            conveyor = ConveyorNode(velocity, items, lockstep=False)
            client.add_node(conveyor)
            spin(0.5)
        seen = len(client.watch.statuses)
        conveyor.publish_belt()
        end = time.monotonic() + args.connect_timeout
        verdict = None
        while verdict is None and time.monotonic() < end:
            spin(0.05)
            verdict = next((s for s in client.watch.statuses[seen:] if "belt velocity" in s), None)
        if verdict is None:
            raise DeltaError(f"the trajectory node did not answer the belt velocity within {args.connect_timeout:g} s")
        print(f"delta conveyor: {verdict}", flush=True)
        if verdict.startswith("rejected"):
            return EXIT_REJECTED
        seen = len(client.watch.statuses)
        conveyor.start()
        print(f"delta conveyor: belt {args.speed:g} m/s along {list(args.direction)}, {len(items)} items every "
              f"{args.item_period:g} s (+ up to {args.item_jitter:g} s, seed {args.seed})", flush=True)
        picks: dict[int, tuple[float, ...]] = {}
        missed: dict[int, str] = {}
        t_end = time.monotonic() + args.timeout
        idle_after_all = False
        idle = True  # since the last accepted pick
        while time.monotonic() < t_end:
            spin(0.05)
            for text in client.watch.statuses[seen:]:
                if (m := _ACCEPTED.match(text)) is not None:
                    picks[int(m.group(1))] = tuple(float(m.group(g)) for g in range(2, 7))
                    idle = False
                    print(f"delta conveyor: {text}", flush=True)
                elif (m := _REJECTED.match(text)) is not None:
                    missed[int(m.group(1))] = m.group(2)
                    print(f"delta conveyor: {text}", flush=True)
                elif text == "idle":
                    idle = True
            seen = len(client.watch.statuses)
            if conveyor.done and len(picks) + len(missed) == len(items) and idle:
                idle_after_all = True
                break
        if not idle_after_all:
            print(f"delta conveyor: not finished after {args.timeout:g} s ({len(picks)} picked, {len(missed)} missed "
                  f"of {len(items)})")
            return EXIT_TIMEOUT
        spin(0.5)
        _report(client, conveyor, picks, missed, velocity, lockstep)
        return 0
    finally:
        client.remove_node(conveyor)
        conveyor.destroy_node()
        client.close()


def _report(client: Any, conveyor: Any, picks: dict[int, tuple[float, ...]], missed: dict[int, str],
            velocity: np.ndarray, lockstep: bool) -> None:
    announced = {i: (stamp, p) for i, (_, stamp, p) in enumerate(conveyor.announced)}
    errors = []
    ee = client.watch.ee
    stamps = np.array(sorted(ee), dtype=np.int64)
    for i, (_, _, d0, d1, _) in picks.items():
        stamp, p0 = announced[i]
        sel = stamps[(stamps >= round(d0 * 1e9) - 1000) & (stamps <= round(d1 * 1e9) + 1000)]
        for s in sel.tolist():
            item = p0 + velocity * ((s - stamp) * 1e-9)
            errors.append(float(np.linalg.norm(ee[s] - item)))
    n = len(picks)
    span = (max(v[4] for v in picks.values()) - min(v[0] for v in picks.values())) if picks else 0.0
    print(f"delta conveyor: {n} picked, {len(missed)} missed of {n + len(missed)}; "
          f"{60.0 * n / span if span > 0 else 0.0:.1f} picks/min over {span:.2f} s of simulated time; "
          f"peak joint command {float(np.max(conveyor.peak_effort)):.3f} N m (shoulder_{conveyor.peak_at[1] + 1} at "
          f"t = {conveyor.peak_at[0] * 1e-9:.3f} s)")
    for i, why in sorted(missed.items()):
        print(f"delta conveyor: missed item {i}: {why}")
    if errors and lockstep:
        e = np.array(errors)
        print(f"delta conveyor: tool-to-item error during the pick dwells over {e.size} samples: RMS "
              f"{float(np.sqrt(np.mean(e**2))) * 1e3:.4f} mm, max {float(np.max(e)) * 1e3:.4f} mm")
    elif not lockstep:
        print("delta conveyor: tool-to-item error not measured in realtime (the trajectory node's time line is "
              "not the stamps')")
