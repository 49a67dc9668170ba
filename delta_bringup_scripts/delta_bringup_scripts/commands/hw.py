"""``delta hw``: the node suite on the real robot: the plant node drives the serial motor drivers.

The same bringup as ``delta sim --mode realtime --actuation motor``, with the plant node's
backend switched to ``serial`` (docs/serial_protocol.md). The serial flags are the plant node's
``serial.*`` parameters, generated from :class:`delta_sim.hardware.config.SerialConfig`. This
command drives the plant node's lifecycle and prints it: *configure* connects, checks the
drivers, homes the joints and moves them to the start pose; *activate* starts control. The
controller runs inside the plant node on every status frame (:mod:`delta_control.loop`), unless
``--controller-node``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from delta_bringup_scripts.commands._common import add_robot_argument
from delta_bringup_scripts.commands.sim import add_view_flags

if TYPE_CHECKING:
    from delta_bringup_scripts.bringup import SuiteConfig
    from delta_sim.hardware.config import SerialConfig

HELP = "start the suite on the serial motor drivers (real robot or delta driver-emulator) instead of the plant"
#: Default control rate with the controller in the bridge's loop, Hz. The loop tracks the circle
#: better at 1 kHz (``--rate 1000``) than at 250 Hz (docs/benchmarks.md, hw, "sessions 8-10": RMS
#: 0.026-0.035 mm against 0.035-0.048 mm quiet; 0.026-0.039 against 0.078-0.087 with a busy process
#: beside it), the bridge's DDS threads at SCHED_FIFO just below its loop
#: (plant_node.DDS_PRIORITY_BELOW). But beside the emulator on 2 cores the SCHED_FIFO loops then take
#: ~1.6 cores and leave ~0.3 to everything else: with the recorder running, `delta circle` took 30-36
#: s and received 100-200 tool positions in a slow hour, which failed the fresh-clone CI of c68f3e8
#: (test_new_user_session_target_and_circle, twice). So 250 Hz stays the default on this machine;
#: real driver boards take the emulator's share off the host (1 kHz needs 921 600 baud, which
#: SerialConfig checks).
IN_LOOP_RATE_HZ = 250.0
#: ... and with ``--controller-node`` (the loop closed over DDS), Hz.
CONTROLLER_NODE_RATE_HZ = 250.0


def rate_hz(args: argparse.Namespace) -> float:
    """The control rate of the parsed arguments (``--rate``, or the default of the loop's kind)."""
    if args.rate is not None:
        return float(args.rate)
    return CONTROLLER_NODE_RATE_HZ if args.controller_node else IN_LOOP_RATE_HZ


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from delta_description.settings import add_flags
    from delta_sim.hardware.config import SerialConfig, status_line_bits_per_s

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
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help=f"status/command exchange rate = control rate (default {IN_LOOP_RATE_HZ:g}, "
                             f"{CONTROLLER_NODE_RATE_HZ:g} with --controller-node, whose loop closes over DDS; the "
                             f"line must carry it: 1 kHz needs --baud >= {status_line_bits_per_s(1000.0):.0f}. With "
                             "delta driver-emulator on the "
                             "same 2-core machine, 1 kHz tracks ~2x better but leaves ~0.3 core to everything else: "
                             "with the recorder or a busy process the commands can take tens of seconds; 250 Hz "
                             "leaves ~0.8-1 core. docs/benchmarks.md, hw)")
    group = parser.add_argument_group("serial drivers (the plant node's serial.* parameters)")
    add_flags(group, SerialConfig, defaults={"counts_per_rev": "the robot's actuator", "gear_ratio":
                                             "the robot's actuator"})
    parser.add_argument("--connect-timeout", type=float, default=90.0, metavar="S",
                        help="give up if connecting + homing (the plant node's configure) takes longer (default 90)")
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
    add_view_flags(parser)


def serial_config(args: argparse.Namespace) -> SerialConfig:
    """The serial settings of the parsed arguments (validated: a bad value is refused here, naming it);
    counts per revolution and gear ratio default to the robot's actuator."""
    from delta_bringup_scripts.commands._common import robot_from_args
    from delta_description.settings import values_from_flags
    from delta_sim.hardware.config import SerialConfig

    a = robot_from_args(args).actuator
    given = values_from_flags(args, SerialConfig)
    if not given.get("port"):
        from delta_description.errors import ParameterError

        raise ParameterError("delta hw: --port is required: the serial device of the driver boards "
                             "(delta driver-emulator prints it)")
    return SerialConfig(**{"counts_per_rev": (float(a.encoder_counts_per_rev),) * 3,
                           "gear_ratio": (float(a.gear_ratio),) * 3, **given, "rate_hz": rate_hz(args)})


def suite_config(args: argparse.Namespace, serial: SerialConfig) -> SuiteConfig:
    """The bringup of the parsed ``delta hw`` arguments: the suite with the plant node on the drivers
    (``serial``: :func:`serial_config` of the same arguments)."""
    from delta_bringup_scripts.bringup import SuiteConfig
    from delta_description.settings import as_params
    from delta_sim.nodes.plant_config import SERIAL_PREFIX

    chain_priority = max(0, int(args.realtime_priority) - 10)  # trajectory and IK nodes
    return SuiteConfig(
        controller=args.controller or ("pdg" if args.controller_node else "ctc"), time_mode="realtime",
        robot=args.robot or "thesis_delta", rate_hz=rate_hz(args),
        actuation=args.actuation or ("torque" if args.controller_node else "motor"),
        controller_in_loop=not args.controller_node, backend="serial", managed=True,
        plant_extra=(*as_params(serial, SERIAL_PREFIX).items(), ("realtime_priority", int(args.realtime_priority))),
        trajectory_extra=(("min_move_s", float(args.min_move)), ("speed_fraction", float(args.speed_fraction)),
                          ("realtime_priority", chain_priority)),
        ik_extra=(("realtime_priority", chain_priority),))


def run(args: argparse.Namespace) -> int:
    from delta_bringup_scripts.commands.sim import run_suite, view_argv

    serial = serial_config(args)
    cfg = suite_config(args, serial)
    print(f"delta hw: plant node -> serial drivers on {serial.port} ({serial.baud} baud, {rate_hz(args):g} Hz); "
          f"homing ({serial.homing}) in its configure transition, before the controller starts", flush=True)
    return run_suite(cfg, "delta hw", record=args.record, connect_timeout=args.connect_timeout, view=view_argv(args))
