"""``delta hw``: the node suite on the real robot: the plant node drives the serial motor drivers.

The same bringup as ``delta sim --mode realtime --actuation motor``, with the plant node's
backend switched to ``serial`` (docs/serial_protocol.md). The plant node first homes the
joints and moves them to the start pose; the other nodes connect once it publishes. The
controller runs inside the plant node on every status frame (:mod:`delta_control.loop`), unless
``--controller-node``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from delta_bringup_scripts.commands._common import add_robot_argument

HELP = "start the suite on the serial motor drivers (real robot or delta driver-emulator) instead of the plant"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", required=True, help="serial device of the driver boards (e.g. /dev/ttyUSB0)")
    parser.add_argument("--baud", type=int, default=460800, help="baud rate (default 460800)")
    parser.add_argument("--controller", choices=("pid", "pdg", "ctc", "mpc"), default=None,
                        help="control law (default ctc: computed torque, run by the bridge on every status frame; "
                             "with --controller-node: pdg)")
    add_robot_argument(parser)
    parser.add_argument("--actuation", choices=("torque", "motor"), default=None,
                        help="motor: the controller's torque goes through its own motor model (deadbeat current law "
                             "on the drivers' measured current) to volts (default); torque: the bridge turns the "
                             "torque into volts with its steady-state motor model and the newest measured speed "
                             "(less precise, see docs/serial_protocol.md; the default with --controller-node: the "
                             "deadbeat law on a current measured 5-10 ms earlier over DDS trips the over-current "
                             "limit)")
    parser.add_argument("--rate", type=float, default=250.0, metavar="HZ",
                        help="status/command exchange rate = control rate (default 250: what the whole Python/DDS "
                             "suite sustains on a shared 2-core machine; the link itself does 500-1000, see "
                             "delta bench hw)")
    parser.add_argument("--counts-per-rev", type=float, nargs=3, default=None, metavar="N",
                        help="encoder counts per motor revolution per joint (default: the robot's actuator)")
    parser.add_argument("--gear-ratio", type=float, nargs=3, default=None, metavar="N",
                        help="gear ratio per joint (default: the robot's actuator)")
    parser.add_argument("--direction", type=float, nargs=3, default=(1.0, 1.0, 1.0), metavar="SIGN",
                        help="+1/-1 per joint between driver counts/duty and joint angle (default 1 1 1)")
    parser.add_argument("--homing", choices=("switch", "none"), default="switch",
                        help="switch: home on the home switches (default); none: the robot was powered up at --offset")
    parser.add_argument("--offset", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar="RAD",
                        help="joint angles at zero counts (with --homing none)")
    parser.add_argument("--home-switch", type=float, nargs=3, default=(-0.5, -0.5, -0.5), metavar="RAD",
                        help="joint angle of each home switch, rad (default -0.5)")
    parser.add_argument("--homing-speed", type=float, default=0.5, metavar="RAD_S", help="homing speed (default 0.5)")
    parser.add_argument("--watchdog", type=float, default=0.25, metavar="S",
                        help="drivers' command timeout (default 0.25)")
    parser.add_argument("--watchdog-action", choices=("hold", "brake", "coast"), default="hold",
                        help="what the drivers do when commands stop (default hold)")
    parser.add_argument("--status-timeout", type=float, default=0.1, metavar="S",
                        help="status age at which the bridge stops commanding (default 0.1)")
    parser.add_argument("--connect-timeout", type=float, default=90.0, metavar="S",
                        help="give up if homing + connecting takes longer (default 90)")
    parser.add_argument("--realtime-priority", type=int, default=40, metavar="N",
                        help="run the bridge's loop under SCHED_FIFO at N, and the trajectory and IK nodes at N - 10, "
                             "when the OS allows (root or CAP_SYS_NICE); 0 = normal scheduling (default 40)")
    parser.add_argument("--min-move", type=float, default=0.6, metavar="S",
                        help="shortest automatically timed move, s (default 0.6: on the emulated drivers 0.3 s "
                             "moves overshoot by up to 0.13 rad, 0.6 s ones within ~1 mm; docs/serial_protocol.md)")
    parser.add_argument("--speed-fraction", type=float, default=0.3, metavar="F",
                        help="automatic move timing: fraction of the speed limits (default 0.3; the simulation "
                             "uses 0.5: a 0.26 m approach then took 0.6 s and overshot by ~25 mm on the drivers)")
    parser.add_argument("--controller-node", action="store_true",
                        help="run the controller as its own node, closing the loop over DDS (default: the bridge "
                             "runs it on every status frame)")
    parser.add_argument("--record", type=Path, default=None, metavar="DIR",
                        help="also record every topic (delta record)")


def plant_parameters(args: argparse.Namespace) -> dict[str, object]:
    """The plant node's serial-backend parameters for the parsed arguments."""
    from delta_bringup_scripts.commands._common import robot_from_args

    robot = robot_from_args(args)
    a = robot.actuator
    cpr = list(args.counts_per_rev) if args.counts_per_rev else [float(a.encoder_counts_per_rev)] * 3
    gear = list(args.gear_ratio) if args.gear_ratio else [float(a.gear_ratio)] * 3
    return {"serial_port": args.port, "serial_baud": args.baud, "encoder_counts_per_rev": cpr, "gear_ratio": gear,
            "joint_direction": [float(d) for d in args.direction], "joint_offset_rad": [float(x) for x in args.offset],
            "homing": args.homing, "home_switch_rad": [float(x) for x in args.home_switch],
            "homing_speed_rad_s": args.homing_speed, "driver_watchdog_s": args.watchdog,
            "driver_watchdog_action": args.watchdog_action, "status_timeout_s": args.status_timeout,
            "homing_timeout_s": max(1.0, min(600.0, args.connect_timeout * 0.8)),
            "realtime_priority": int(args.realtime_priority)}


def run(args: argparse.Namespace) -> int:
    from delta_bringup_scripts.commands import sim

    chain_priority = max(0, int(args.realtime_priority) - 10)  # trajectory and IK nodes
    sim_args = argparse.Namespace(
        controller=args.controller or ("pdg" if args.controller_node else "ctc"), mode="realtime", robot=args.robot,
        rate=args.rate, actuation=args.actuation or ("torque" if args.controller_node else "motor"),
        scenario="", short=False, payload=0.0, model_error=0.0, single_process=False,
        controller_node=args.controller_node,
        trajectory_extra=(("min_move_s", float(args.min_move)), ("speed_fraction", float(args.speed_fraction)),
                          ("realtime_priority", chain_priority)),
        ik_extra=(("realtime_priority", chain_priority),),
        connect_timeout=args.connect_timeout, record=args.record, backend="serial",
        plant_extra=tuple(plant_parameters(args).items()))
    print(f"delta hw: plant node -> serial drivers on {args.port} ({args.baud} baud, {args.rate:g} Hz); "
          f"homing ({args.homing}) before the controller starts", flush=True)
    return sim.run(sim_args)
