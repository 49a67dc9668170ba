"""``delta target X Y Z``: send one Cartesian goal to the running suite and wait for arrival."""

from __future__ import annotations

import argparse
import time

import numpy as np

from delta_bringup_scripts.commands._common import add_robot_argument, robot_from_args
from delta_bringup_scripts.commands._motion import (
    EXIT_REJECTED,
    EXIT_STALLED,
    EXIT_TIMEOUT,
    MotionClient,
    add_wait_arguments,
    check_wait_arguments,
)

HELP = "move the tool to X Y Z (metres, base frame) and wait until it arrives"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("x", type=float)
    parser.add_argument("y", type=float)
    parser.add_argument("z", type=float)
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="duration of the move, s, at most 60 (default: timed automatically within the limits)")
    parser.add_argument("--fastest", action="store_true",
                        help="the time-optimal timing of the straight line (TOPP-RA under the joint speed, "
                             "acceleration and torque limits, the torque at the trajectory node's "
                             "fastest_torque_margin)")
    parser.add_argument("--now", action="store_true",
                        help="replace the current motion at once (jerk-limited from the current set-point state, "
                             "queued motions dropped) instead of queueing behind it; refused, with the robot keeping "
                             "its course, when the new trajectory breaks a limit")
    add_robot_argument(parser)
    add_wait_arguments(parser, default_timeout_s=120.0)


def run(args: argparse.Namespace) -> int:
    from delta_description.errors import InputError
    from delta_kinematics import DeltaKinematics

    goal = np.array([args.x, args.y, args.z])
    if not np.isfinite(goal).all():
        raise InputError(f"target {goal.tolist()} m is not finite")
    if args.fastest and (args.duration is not None or args.now):
        raise InputError("--fastest takes no --duration, and --now is already as fast as the limits allow "
                         "(jerk-limited): give one of them")
    if args.duration is not None:
        from delta_control.sequencer import MAX_MOVE_S  # (~0.2 s of imports: only when needed)

        if not (np.isfinite(args.duration) and 0 < args.duration <= MAX_MOVE_S):
            raise InputError(f"--duration must be a positive number of seconds up to {MAX_MOVE_S:g} (the longest "
                             f"move), got {args.duration!r}")
    check_wait_arguments(args)
    robot = robot_from_args(args)
    theta = DeltaKinematics.from_robot(robot).inverse(goal)  # refuses an unreachable goal before sending
    print(f"delta target: {goal.tolist()} m -> joints {np.round(theta, 5).tolist()} rad")

    from geometry_msgs.msg import Point

    from delta_description.ros.convert import cartesian_setpoint_msg, duration_msg

    client = MotionClient(args.connect_timeout)
    try:
        t0 = time.monotonic()
        if args.duration is None and not args.now and not args.fastest:
            ok, text = client.send(client.pub_target, Point(x=args.x, y=args.y, z=args.z), args.timeout)
        else:  # duration 0 = automatic (--now: as fast as the limits allow)
            msg = cartesian_setpoint_msg(0, 0, goal, np.zeros(3), np.zeros(3))
            msg.points[0].time_from_start = duration_msg(round((args.duration or 0.0) * 1e9))
            # the goal options (docs/ros_interfaces.md): none, or 'fastest' (not the set-point's 'end_effector')
            msg.joint_names = ["fastest"] if args.fastest else []
            ok, text = client.send(client.pub_preempt if args.now else client.pub_timed, msg, args.timeout)
        print(f"delta target: {text}", flush=True)
        if not ok:
            return EXIT_REJECTED
        if args.no_wait:
            return 0
        res = client.wait_done(goal, args.tolerance, args.timeout, args.stall_timeout,
                               lambda line: print(f"delta target: {line}", flush=True))
        done, err = res.done, res.error_m
        took = time.monotonic() - t0
        if res.stopped is not None:
            print(f"delta target: gave up: {res.stopped} (error {err * 1e3:.3f} mm)", flush=True)
            return EXIT_STALLED
        if not done:
            print(f"delta target: not arrived after {args.timeout:g} s (error {err * 1e3:.3f} mm)")
            return EXIT_TIMEOUT
        print(f"delta target: arrived in {took:.1f} s wall; final error {err * 1e3:.4f} mm")
        return 0
    finally:
        client.close()
