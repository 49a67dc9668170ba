"""``delta sim``: bring up the simulated robot (plant, IK, controller, trajectory nodes)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from delta_bringup_scripts.commands._common import add_robot_argument

if TYPE_CHECKING:
    from delta_bringup_scripts.bringup import SuiteConfig

#: Default control rates. Simulated time runs at any rate; the realtime plant loop (the controller
#: in it, under SCHED_FIFO) holds ~980-1000 Hz of 1 kHz on this project's 2-core machines with the
#: recorder running (docs/benchmarks.md, "realtime 1 kHz").
LOCKSTEP_RATE_HZ = 1000.0
REALTIME_RATE_HZ = 1000.0
#: ``delta sim --mode realtime``: SCHED_FIFO priority of the plant node's loop (as ``delta hw``'s). In
#: lockstep the plant and controller run under SCHED_FIFO only when ``--realtime-priority`` is given:
#: lockstep runs flat out, so under SCHED_FIFO it takes ~1.2 of 2 cores ahead of everything else, and
#: the planning and the command-line clients the user waits on got slower (docs/benchmarks.md,
#: "lockstep under SCHED_FIFO": 2x real time under load, but `make demo` 57-61 s against 39-45 s).
REALTIME_PRIORITY = 40

HELP = "start the simulated robot: every node as its own process (Ctrl-C stops them all)"

#: Nodes ``--respawn`` restarts when they exit. Only the controller node, and in lockstep only:
#: its state (the control law's integrators and observer, the last command) is rebuilt from the
#: joint state the waiting plant re-sends, and simulated time stands still while it is gone, so
#: the motion goes on where it stopped. Not the others:
#: * the plant node owns the robot's state and simulated time: a new one would start over at
#:   t = 0 in the initial pose (a jump of the simulated robot; on hardware a new connect and
#:   homing), be unconfigured (the bringup would have to configure and activate it again), and
#:   the other nodes would meet a clock gone backwards;
#: * the trajectory node owns the motion queue and its time line: a new one starts from
#:   ``initial_position_rad`` with an empty queue, so the set-point would jump from where the
#:   robot is to the start pose;
#: * the IK node is a pure function, but while it is gone simulated time does not stop: the
#:   controller holds its last set-point after ``setpoint_timeout_s`` and answers on its own,
#:   the trajectory's time line runs on, and a restarted IK node would hand the controller a
#:   set-point that jumped ahead along the motion.
#: In realtime every node's absence lets the trajectory's wall-clock time line run on, so a
#: restart would resume with such a jump: ``--respawn`` is lockstep only.
RESPAWNED: tuple[str, ...] = ("controller_node",)
#: Most restarts of one node in one run (a node that keeps crashing is left down, and said so).
MAX_RESPAWNS = 5
#: Exit code of a node that refused to start (bad parameter, bad robot file): restarting it with
#: the same parameters would fail the same way.
REFUSED_TO_START = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=("pid", "pdg", "ctc", "mpc"), default="ctc",
                        help="control law (default ctc)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: simulated time, the plant steps when the command arrives (default); "
                             "realtime: the plant integrates against the wall clock")
    add_robot_argument(parser)
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help=f"control rate (default {LOCKSTEP_RATE_HZ:g} in lockstep and {REALTIME_RATE_HZ:g} in "
                             "realtime, Hz)")
    parser.add_argument("--realtime-priority", type=int, default=None, metavar="N",
                        help="run the robot's loop under SCHED_FIFO at N when the OS allows (root or CAP_SYS_NICE; as "
                             "delta hw): realtime, the plant node's loop (plant and in-loop controller; default "
                             f"{REALTIME_PRIORITY}); lockstep, the plant and the controller node, every thread "
                             "(default: normal scheduling; faster on a busy machine, at the cost of everything else); "
                             "0 = normal scheduling")
    parser.add_argument("--actuation", choices=("torque", "motor"), default=None,
                        help="plant input: joint torque (default) or motor volts")
    parser.add_argument("--gains", type=Path, default=None, metavar="FILE",
                        help="the controller node's gains from a gain file (written by delta tune); realtime: "
                             "with --controller-node")
    parser.add_argument("--scenario", default="", help="play a delta run scenario from t = 0 instead of serving goals")
    parser.add_argument("--short", action="store_true", help="the scenario's shortened version")
    parser.add_argument("--payload", type=float, default=0.0, metavar="KG", help="unmodelled payload on the plant")
    parser.add_argument("--model-error", type=float, default=0.0, metavar="FRACTION",
                        help="scale the controller model's masses by 1 + FRACTION")
    parser.add_argument("--controller-node", action="store_true",
                        help="realtime: run the controller as its own node, closing the loop over DDS (by default "
                             "the plant node runs it in its loop: no DDS hop between measurement and command). "
                             "Lockstep always runs the controller node")
    parser.add_argument("--single-process", action="store_true",
                        help="run every node in this process on one executor")
    parser.add_argument("--connect-timeout", type=float, default=60.0, metavar="S",
                        help="give up if the nodes are not connected after S seconds (default 60)")
    parser.add_argument("--record", type=Path, default=None, metavar="DIR",
                        help="also record every topic to a bag DIR/delta_<YYYYmmdd_HHMMSS>/ (see delta record)")
    add_view_flags(parser)
    parser.add_argument("--respawn", action="store_true",
                        help=f"restart the controller node when it exits (lockstep; up to {MAX_RESPAWNS} times): "
                             "simulated time stands still until it is back, then the motion goes on")


def add_view_flags(parser: argparse.ArgumentParser) -> None:
    """``--view`` and its address (``delta sim``, ``delta hw``)."""
    parser.add_argument("--view", action="store_true",
                        help="also serve the robot to Foxglove (delta view, as a process of its own)")
    parser.add_argument("--view-host", default="127.0.0.1", metavar="HOST",
                        help="--view: address to serve on (default 127.0.0.1: this machine only)")
    parser.add_argument("--view-port", type=int, default=8765, metavar="PORT",
                        help="--view: WebSocket port (default 8765; 0 = any free one, printed)")


def view_argv(args: argparse.Namespace) -> list[str] | None:
    """The view process's command line for ``--view`` (``None`` without it)."""
    if not getattr(args, "view", False):
        return None
    import sys

    return [sys.executable, "-m", "delta_bringup_scripts.view.node", "--robot", args.robot or "thesis_delta",
            "--host", args.view_host, "--port", str(args.view_port)]


def suite_config(args: argparse.Namespace) -> SuiteConfig:
    """The bringup configuration of the parsed ``delta sim`` arguments."""
    from delta_bringup_scripts.bringup import SuiteConfig

    # realtime: the plant node's loop (with the controller in it), SCHED_FIFO by default. Lockstep,
    # when asked: the plant and the controller node, every thread of both (they take turns on each
    # tick's critical path). The set-point chain (trajectory and IK nodes) works ahead (chunks,
    # lead): normal scheduling, as are the recorder, the view and the clients.
    asked = args.realtime_priority
    if args.mode == "realtime":
        priority = REALTIME_PRIORITY if asked is None else max(0, int(asked))
        lockstep_priority = 0
    else:
        priority = lockstep_priority = 0 if asked is None else max(0, int(asked))
    return SuiteConfig(controller=args.controller, time_mode=args.mode, robot=args.robot or "thesis_delta",
                       rate_hz=args.rate or (LOCKSTEP_RATE_HZ if args.mode == "lockstep" else REALTIME_RATE_HZ),
                       actuation=args.actuation, scenario=args.scenario,
                       scenario_short=args.short, payload_kg=args.payload, model_error=args.model_error,
                       # a recorded simulation starts paused (the bag holds it from step 0)
                       start_paused=args.record is not None,
                       controller_in_loop=args.mode == "realtime" and not args.controller_node and not args.scenario,
                       managed=not args.single_process,
                       gains_file="" if args.gains is None else str(Path(args.gains).resolve()),
                       plant_extra=(("realtime_priority", priority),),
                       controller_extra=(("realtime_priority", lockstep_priority),))


def run(args: argparse.Namespace) -> int:
    return run_suite(suite_config(args), "delta sim", record=args.record, connect_timeout=args.connect_timeout,
                     single_process=args.single_process, respawn=args.respawn, view=view_argv(args))


def respawn_refusal(name: str, returncode: int, restarts: int) -> str | None:
    """Why ``--respawn`` does not restart node ``name`` that exited with ``returncode`` after
    ``restarts`` restarts; ``None``: restart it."""
    if name not in RESPAWNED:
        return f"only {', '.join(RESPAWNED)} is restarted (see delta sim --help)"
    if returncode == REFUSED_TO_START:
        return "it refused to start (exit code 2): it would again"
    if restarts >= MAX_RESPAWNS:
        return f"it was restarted {restarts} times already (at most {MAX_RESPAWNS})"
    return None


def check_respawn(cfg: SuiteConfig, single_process: bool) -> None:
    """Refuse ``--respawn`` where it cannot work (InputError naming the setting)."""
    from delta_description.errors import InputError

    if single_process:
        raise InputError("--respawn restarts node processes: drop --single-process")
    if cfg.time_mode != "lockstep":
        raise InputError(f"--respawn needs lockstep (got --mode {cfg.time_mode}): in realtime the trajectory runs on "
                         "the wall clock while a node is gone, so a restarted node would resume with a jump")


def run_suite(cfg: SuiteConfig, label: str, record: Path | None, connect_timeout: float,
              single_process: bool = False, respawn: bool = False, view: list[str] | None = None) -> int:
    """Bring the suite of ``cfg`` up (``delta sim``, ``delta hw``), wait until Ctrl-C / SIGTERM, stop it.

    Separate processes: start them, wait until every topic link is matched, drive the plant node's
    lifecycle (configure, activate: printed), start a paused plant once the recorder hears every
    topic, then watch the children: one that exits is reported (the others keep running) and, with
    ``respawn``, a node of :data:`RESPAWNED` is started again (:func:`respawn_refusal`).
    ``view``: the command line of the Foxglove view process (``--view``), started before the nodes.
    ``label`` prefixes every line printed.
    """
    if respawn:
        check_respawn(cfg, single_process)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from delta_bringup_scripts.bringup import (
        PLANT,
        make_nodes,
        pipeline_links,
        start_processes,
        suite_parameters,
        wait_connected,
        write_params_file,
    )
    from delta_bringup_scripts.lifecycle import bring_up
    from delta_bringup_scripts.ros_env import ros_environment
    from delta_bringup_scripts.supervisor import Shutdown, Supervisor, handle_signals
    from delta_description.ros.run import spin_nodes

    params = suite_parameters(cfg)
    actuation = params["plant_node"]["actuation"]
    links = pipeline_links(actuation, cfg.time_mode == "lockstep", cfg.controller_in_loop)
    names = [s.name for s in cfg.nodes]
    if single_process:
        if record is not None:
            from delta_description.errors import InputError

            raise InputError("--record runs the recorder as a process of its own: drop --single-process")
        if view is not None:
            from delta_description.errors import InputError

            raise InputError("--view runs the view as a process of its own: drop --single-process")
        rclpy.init()
        nodes = make_nodes(params, cfg.nodes)
        print(f"{label}: {', '.join(names)} in one process (pid {os.getpid()}), "
              f"{cfg.time_mode}, controller {cfg.controller}; Ctrl-C to stop", flush=True)
        try:
            spin_nodes(nodes)
        finally:
            rclpy.try_shutdown()
        return 0

    env = ros_environment()
    params_file = write_params_file(params)
    handle_signals()
    sup = Supervisor(env)
    bag_dir: Path | None = None
    try:
        if record is not None:
            # The plant starts paused (it only re-sends its initial state, and the trajectory node
            # answers a repeated clock by re-sending its first set-points): it is started once the
            # recorder hears every publisher, so the bag holds the run from its first period.
            from delta_bringup_scripts.bag.recorder_node import start_recorder, wait_recorder_matched
            from delta_description.ros import interfaces as ifc

            bag_dir = recording = start_recorder(sup, record, params_file)
        if view is not None:
            sup.start("view", view)
        start_processes(sup, params_file, cfg.nodes)
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # our handlers stop the children
        watcher = rclpy.create_node("delta_sim_supervisor")
        try:
            took = wait_connected(watcher, links, names, connect_timeout, sup)
            if cfg.managed:
                bring_up(watcher, PLANT.name, connect_timeout, lambda line: print(f"{label}: {line}", flush=True))
            if record is not None:
                recorded = sorted({*links, ifc.EE_POSITION, ifc.JOINT_STATES, ifc.command_topic(actuation)})
                wait_recorder_matched(sup, recording, recorded, connect_timeout)
            if cfg.start_paused:
                start_plant(watcher, connect_timeout)
            where = " in the plant loop" if cfg.controller_in_loop else ""
            print(f"{label}: connected in {took:.2f} s ({cfg.time_mode}, controller {cfg.controller}{where}, "
                  f"{actuation} actuation, robot {cfg.robot}, {cfg.rate_hz:g} Hz"
                  + (f", scenario {cfg.scenario}" if cfg.scenario else "") + ")", flush=True)
            for c in sup.children:
                print(f"  {c.name:16s} pid {c.pid}", flush=True)
            print(f"  parameters: {params_file}", flush=True)
            print("Ctrl-C to stop.", flush=True)
            reported: set[str] = set()
            while True:
                for c in sup.dead():
                    if c.name in reported:
                        continue
                    code = c.popen.returncode
                    why_not = respawn_refusal(c.name, code, c.restarts) if respawn else "no --respawn"
                    if why_not is None:
                        new = sup.restart(c)
                        print(f"{label}: {c.name} (pid {c.pid}) exited with code {code}; restarted "
                              f"({new.restarts} of {MAX_RESPAWNS}), the plant holds until it is back", flush=True)
                        print(f"  {new.name:16s} pid {new.pid}", flush=True)
                        continue
                    reported.add(c.name)
                    print(f"{label}: {c.name} (pid {c.pid}) exited with code {code}; "
                          "the others keep running (the plant holds)"
                          + (f"; not restarted: {why_not}" if respawn else ""), flush=True)
                if len(reported) == len(sup.children):
                    return 1
                rclpy.spin_once(watcher, timeout_sec=0.2)
        finally:
            watcher.destroy_node()
            rclpy.try_shutdown()
    except Shutdown:
        pass
    finally:
        codes = sup.stop()
        print(f"{label}: stopped " + ", ".join(f"{n} ({c})" for n, c in codes.items()), flush=True)
        if bag_dir is not None:  # the recorder stays lean: the scene is drawn from the bag afterwards
            from delta_bringup_scripts.bag.scene import scene_after_recording

            scene_after_recording(bag_dir, label)
    return 0


def start_plant(node: object, timeout_s: float) -> None:
    """Call the plant's start service (``/delta/plant/start``) from ``node`` and wait for it."""
    import rclpy
    from std_srvs.srv import Trigger

    from delta_description.errors import DeltaError
    from delta_description.ros import interfaces as ifc

    client = node.create_client(Trigger, ifc.PLANT_START)  # type: ignore[attr-defined]
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise DeltaError(f"the plant's {ifc.PLANT_START} service did not appear within {timeout_s:g} s")
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)  # type: ignore[arg-type]
    if not future.done() or not future.result().success:
        raise DeltaError("the plant did not start")
