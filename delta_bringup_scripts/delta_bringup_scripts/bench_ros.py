"""``delta bench ros``: the node suite's speed over DDS on this machine.

Measures, with the real node processes (own ROS domain, localhost discovery):

* **lockstep real-time factor**: simulated seconds per wall second while the robot holds, and
  while it follows the thesis circle (a scenario run), at the given control rate;
* **realtime loop**: ``delta sim --mode realtime --rate R --record DIR`` as a user runs it (the
  controller in the plant's loop, the recorder running): achieved plant rate and the jitter of its
  step period (p50/p99/max, share of periods over 2 ms, from the stamps of
  ``/delta/joint_states``), over ``--seconds``;
* **hardware path** (``--only hw``): ``delta driver-emulator``, ``delta hw [--rate] [FLAGS]``
  (``--hw-variant FLAGS``, repeatable: variants one after the other in one run), ``delta target``
  and ``--circles`` runs of ``delta circle``: the circle's RMS / median / max as ``delta circle``
  prints them (readings at their stamps), the *true* error of each circle (the emulator's own
  joint angles at each STATUS against the set-point at that instant), the CPU share of the
  emulator and of each node process over each circle, the plant node's by thread, its look-ahead,
  loop compute time and reading age, and the lockstep figure of the same circle (the in-process
  runner) as the limit;
* **latencies** (receive times in a probe process): joint state -> the command answering it;
  Cartesian set-point -> joint set-point (the IK hop); set-point -> the first command at or after
  its stamp.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from delta_bringup_scripts.bringup import (
    SUITE,
    SuiteConfig,
    pipeline_links,
    start_processes,
    suite_parameters,
    wait_connected,
    write_params_file,
)
from delta_bringup_scripts.cpu import cpu_time_s, thread_cpu_times_s
from delta_bringup_scripts.ros_env import allocate_domain_id, ros_environment
from delta_bringup_scripts.supervisor import Supervisor

#: Steps of the circle measurement (the plant's ``max_steps``: the short thesis circle, 3 s at 1 kHz).
CIRCLE_STEPS = 3001
#: How long the probe waits after the suite's endpoints appear before it starts a paused plant, s.
START_SETTLE_S = 1.0
#: How many times the in-process runner is timed for the DDS / in-process ratio (median).
INPROCESS_RUNS = 3


def _say(text: str) -> None:
    print(text, flush=True)  # progress must show at once, also when piped


class _CpuWindow:
    """The CPU time the processes ``pids`` (name -> pid) take from now on, % of one core."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = pids
        self.t0 = time.monotonic()
        self.cpu0 = {n: cpu_time_s(p) for n, p in pids.items()}

    def shares(self) -> dict[str, float]:
        wall_s = time.monotonic() - self.t0
        return {n: (cpu_time_s(p) - self.cpu0[n]) / wall_s * 100.0 for n, p in self.pids.items()}

    def line(self) -> str:
        """``shares()`` as ``name NN, ...``."""
        return ", ".join(f"{n} {c:.0f}" for n, c in self.shares().items())


class _Probe:
    """Receive times of the suite's messages, as cheaply as the nodes take them (raw bytes, the
    header stamp read at its fixed offset, a LeanSpinner): a probe on the executor with message
    objects cost a good part of a core at 1 kHz on this 2-core machine, next to the suite it measures."""

    def __init__(self) -> None:
        import struct

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

        from delta_description.ros import interfaces as ifc
        from delta_description.ros.spinner import LeanSpinner

        self.rclpy = rclpy
        self.node = rclpy.create_node("delta_bench_probe", start_parameter_services=False)
        self.rx: dict[str, list[tuple[int, float]]] = {"state": [], "cmd": [], "cart": [], "joint": [], "clock": []}
        stamp = struct.Struct("<iI")  # builtin_interfaces/Time, first in every message here (after the CDR header)

        def rec(key: str) -> Callable[[bytes], None]:
            out = self.rx[key]

            def cb(data: bytes) -> None:
                sec, nsec = stamp.unpack_from(data, 4)
                out.append((sec * 1_000_000_000 + nsec, time.monotonic()))
            return cb

        n = self.node
        self._tick_subs = lambda: (
            n.create_subscription(JointState, ifc.JOINT_STATES, rec("state"), ifc.CONTROL_QOS, raw=True),
            n.create_subscription(JointState, ifc.JOINT_COMMAND, rec("cmd"), ifc.CONTROL_QOS, raw=True))
        self.ticks: tuple[Any, ...] | None = self._tick_subs()
        from rosgraph_msgs.msg import Clock

        n.create_subscription(Clock, ifc.CLOCK, rec("clock"), ifc.CONTROL_QOS, raw=True)
        from std_srvs.srv import Trigger

        self.trigger = Trigger
        self.start = n.create_client(Trigger, ifc.PLANT_START)
        n.create_subscription(MultiDOFJointTrajectory, ifc.CARTESIAN_SETPOINT, rec("cart"), ifc.CONTROL_QOS, raw=True)
        n.create_subscription(JointTrajectory, ifc.JOINT_SETPOINT, rec("joint"), ifc.CONTROL_QOS, raw=True)
        from diagnostic_msgs.msg import DiagnosticArray

        #: the plant's /diagnostics values (its own tick timing in realtime), by the report's stamp (ns)
        self.plant_reports: list[tuple[int, dict[str, str]]] = []

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name == "delta: plant":
                    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    self.plant_reports.append((stamp, {kv.key: kv.value for kv in st.values}))

        n.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, on_diag, 10)
        self.spinner = LeanSpinner(SingleThreadedExecutor(), [n])
        self.spinner.refresh()
        self._next_pass = 0.0

    def observe_ticks(self, on: bool) -> None:
        """Subscribe to the per-tick topics (joint states and commands: the latencies), or drop them.
        Their 2,000+ messages/s wake this process on the 2 cores the suite polls on: watched, the
        lockstep circle ran ~25 % slower (median of 6 alternations; docs/benchmarks.md, ros,
        session 10); /clock (every 10th tick) stays."""
        if on and self.ticks is None:
            self.ticks = self._tick_subs()
        elif not on and self.ticks is not None:
            for sub in self.ticks:
                self.node.destroy_subscription(sub)
            self.ticks = None
        self.spinner.refresh()

    def start_plant(self) -> None:
        """Start a paused plant once this probe sees the plant's joint states and the controller's
        commands on the graph, :meth:`clear` first: what was received until then may be a previous
        suite's last messages, still queued in this probe's readers when it last cleared (taken
        late, a /clock stamp of 14 s came first: a negative real-time factor)."""
        from delta_description.ros import interfaces as ifc

        n = self.node
        self.spin(60.0, until=lambda: n.count_publishers(ifc.JOINT_STATES) >= 1
                  and n.count_subscribers(ifc.JOINT_STATES) >= 1 + (self.ticks is not None)
                  and n.count_publishers(ifc.JOINT_COMMAND) >= 1 and self.start.service_is_ready())
        # the graph shows every endpoint a little before each pair has matched: started at once, the
        # plant's first state was lost to the controller ("controller silent" for 1 s, then re-sent)
        self.spin(START_SETTLE_S)
        self.clear()
        future = self.start.call_async(self.trigger.Request())
        self.spin(30.0, until=future.done)

    def quiet_for(self, seconds: float, key: str = "state") -> bool:
        """Nothing received on ``key`` (``rx``) for ``seconds``."""
        st = self.rx[key]
        return bool(st) and time.monotonic() - st[-1][1] > seconds

    def clear(self) -> None:
        for v in self.rx.values():
            v.clear()
        self.plant_reports.clear()

    def spin(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        if self.node.executor is not self.spinner.executor:  # wait_connected spun it on an executor of its own
            self.spinner.executor.add_node(self.node)
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end and not (until and until()):
            self._next_pass = self.spinner.spin_once(now, min(self._next_pass, now + 0.05))


def _pct(x: np.ndarray) -> str:
    if x.size == 0:
        return "n/a"
    p50, p99, mx = np.percentile(x, 50), np.percentile(x, 99), np.max(x)
    return f"p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, max {mx * 1e3:.3f} ms"


def _latency(src: list[tuple[int, float]], dst: list[tuple[int, float]], at_or_after: bool = False) -> np.ndarray:
    """Receive-time difference from each ``src`` stamp to the ``dst`` with the same (or next) stamp."""
    dst_first: dict[int, float] = {}
    for stamp, t in dst:
        dst_first.setdefault(stamp, t)
    stamps = np.array(sorted(dst_first))
    out = []
    for stamp, t in src:
        if at_or_after:
            i = int(np.searchsorted(stamps, stamp))
            if i < stamps.size:
                out.append(dst_first[int(stamps[i])] - t)
        elif stamp in dst_first:
            out.append(dst_first[stamp] - t)
    return np.array([x for x in out if x >= 0.0])


def _plant_timing(reports: list[tuple[int, dict[str, str]]]) -> str:
    """The realtime plant's own figures over the reports (each says its period's rate and
    percentiles, and the ticks and late ticks so far): the rate from the tick count, the late share,
    the median and the largest of the reports' p99, the largest max. Independent of what a
    subscriber loses when the machine is busy."""
    rows = [(t, v) for t, v in reports if "tick_period_p99_ms" in v]
    if len(rows) < 2:
        return "no reports"
    (t0, v0), (t1, v1) = rows[0], rows[-1]
    ticks, late = int(v1["ticks"]) - int(v0["ticks"]), int(v1["late_ticks"]) - int(v0["late_ticks"])
    p99 = np.array([float(v["tick_period_p99_ms"]) for _, v in rows[1:]])
    mx = max(float(v["tick_period_max_ms"]) for _, v in rows[1:])
    return (f"{ticks / ((t1 - t0) * 1e-9):.0f} Hz over {(t1 - t0) * 1e-9:.1f} s, {100.0 * late / max(ticks, 1):.2f} % "
            f"of periods > 2 periods, p99 of each {_reports_period(rows)} report: median {np.median(p99):.3f} ms, "
            f"largest {p99.max():.3f} ms; max {mx:.3f} ms")


def _reports_period(rows: list[tuple[int, dict[str, str]]]) -> str:
    """The reports' mean spacing, as words ("1 s")."""
    return f"{(rows[-1][0] - rows[0][0]) * 1e-9 / (len(rows) - 1):.2g} s"


def _run_suite(cfg: SuiteConfig, env: dict[str, str], probe: _Probe,
               measure: Callable[[dict[str, int]], None]) -> None:
    """Start the suite's node processes, wait until connected, ``measure(pids)`` (node name -> pid)."""
    params = suite_parameters(cfg)
    with Supervisor(env) as sup:
        start_processes(sup, write_params_file(params))
        wait_connected(probe.node, pipeline_links("torque", cfg.time_mode == "lockstep"),
                       [s.name for s in SUITE], 90.0, sup)
        measure({c.name: c.pid for c in sup.children})


def _scratch(name: str) -> Path:
    import tempfile

    return Path(tempfile.mkdtemp(prefix=f"delta_bench_{name}_"))


def _run_command(args: list[str], env: dict[str, str], measure: Callable[[], None]) -> None:
    """Run ``delta ARGS`` (as a user would) until its suite is up, ``measure()``, stop it (Ctrl-C)."""
    from delta_bringup_scripts.cli_process import DeltaProcess

    proc = DeltaProcess(args, env)
    try:
        proc.expect("Ctrl-C to stop", 120.0)
        measure()
    finally:
        proc.stop()


def _true_circle_error(trace: list[tuple[float, ...]], setpoints: list[bytes], wall_minus_mono_s: float,
                       t0: float, t1: float) -> np.ndarray:
    """|FK(true joint angles) - desired tool position| (m) at each emulated STATUS between
    monotonic times ``t0`` and ``t1``: the emulator's own angles (no encoder, no stamp) against the
    Cartesian set-points interpolated at the instant the boards sampled them."""
    from delta_bringup_scripts.bag.analyze import interpolate_at
    from delta_description import load_robot
    from delta_description.ros.cdr import decode_cartesian_setpoint
    from delta_kinematics import DeltaKinematics

    ts = np.zeros(0, dtype=np.int64)
    ps = np.zeros((0, 3))
    for data in setpoints:  # in arrival order; as the loop's SetpointBuffer: a chunk replaces all from its stamp on
        t_ns, offsets, pos, _, _ = decode_cartesian_setpoint(data)
        keep = ts < t_ns
        ts, ps = np.concatenate([ts[keep], t_ns + offsets]), np.concatenate([ps[keep], pos])
    if ts.size == 0:
        return np.zeros(0)
    rec = [r for r in trace if t0 <= r[0] <= t1]
    if not rec:
        return np.zeros(0)
    t_mono = np.array([r[0] for r in rec])
    theta = np.array([r[3] for r in rec])
    at = np.round((t_mono + wall_minus_mono_s) * 1e9).astype(np.int64)
    period = int(np.median(np.diff(ts))) if ts.size > 1 else 1
    desired = interpolate_at(ts, ps, at, period + period // 2)
    ok = np.isfinite(desired).all(axis=1)
    kin = DeltaKinematics.from_robot(load_robot("thesis_delta"))
    tool = kin.forward(theta[ok], strict=False)
    return np.asarray(np.linalg.norm(tool - desired[ok], axis=1))


def _thread_split(pid: int, before: dict[int, float], after: dict[int, float], wall_s: float) -> str:
    """The plant node's CPU over ``wall_s`` by thread, % of one core: the main thread (the executor:
    publishing), the busiest other (the serial link's I/O thread: parsing, the in-loop controller),
    the rest (DDS)."""
    used = {t: after[t] - before.get(t, 0.0) for t in after}
    main = used.pop(pid, 0.0)
    busiest = max(used.values(), default=0.0)
    rest = sum(used.values()) - busiest
    return (f"executor thread {main / wall_s * 100:.0f}, I/O thread {busiest / wall_s * 100:.0f}, "
            f"other threads {rest / wall_s * 100:.0f}")


def _hw_measure(args: argparse.Namespace, env: dict[str, str], flags: list[str]) -> None:
    """``delta driver-emulator`` + ``delta hw [FLAGS]`` + ``delta circle`` (N runs), as a user runs
    them; the circle's RMS / median / max as ``delta circle`` prints them (measured readings at
    their stamps), the *true* error of the same circle (the emulator's joint angles at each STATUS,
    ``DELTA_EMU_TRACE``, against the set-points at that instant), each process's CPU share, and the
    plant node's look-ahead and loop compute time (its diagnostics)."""
    import os
    import pickle
    import re
    import tempfile

    from delta_bringup_scripts.cli_process import DeltaProcess, run_delta
    from delta_bringup_scripts.commands.driver_emulator import TRACE_ENV

    link = os.path.join(tempfile.gettempdir(), f"ttyDELTA-bench-{os.getpid()}")
    trace_file = _scratch("hw_trace") / "trace.pkl"
    emu = DeltaProcess(["driver-emulator", "--link", link], {**env, TRACE_ENV: str(trace_file)})
    hw: DeltaProcess | None = None
    cart = _SetpointRecorder()
    circles: list[tuple[float, float]] = []
    wall_minus_mono = time.time() - time.monotonic()
    try:
        emu.expect(r"driver boards on (\S+)", 30.0)
        rate = [] if args.hw_rate is None else ["--rate", f"{args.hw_rate:g}"]
        hw = DeltaProcess(["hw", "--port", link, *rate, *flags], env)
        hw.expect("Ctrl-C to stop", 120.0)
        shown = next((x for x in hw.lines if x.startswith("delta hw: plant node")), "")
        _say(f"  hw {' '.join(flags) or '(defaults)'}: {shown.strip()}")
        out = run_delta(["target", "0.05", "0.05", "-0.7", "--timeout", "60"], env, 90.0)
        m = re.search(r"final error ([0-9.]+) mm", out.stdout)
        _say(f"    target: final error {m.group(1) if m else '?'} mm")
        pids = {"emulator": emu.proc.pid, **hw.pids()}
        plant_pid = pids.get("plant_node")
        for k in range(args.circles):
            threads0 = thread_cpu_times_s(plant_pid) if plant_pid else {}
            cart.start()
            cpu = _CpuWindow(pids)
            t0 = cpu.t0
            out = run_delta(["circle", "--timeout", "60"], env, 120.0)
            cpu_line = cpu.line()
            t1 = time.monotonic()
            wall = t1 - t0
            m = re.search(r"over (\d+) samples: RMS ([0-9.]+) mm, median ([0-9.]+) mm, max ([0-9.]+) mm", out.stdout)
            res = (f"RMS {m.group(2)} mm, median {m.group(3)} mm, max {m.group(4)} mm ({m.group(1)} samples)"
                   if m else f"no result (exit {out.returncode}): {out.stdout[-300:]} {out.stderr[-300:]}")
            _say(f"    circle {k + 1}: {res}")
            _say(f"      CPU over the circle, % of one core: {cpu_line}")
            if plant_pid:
                split = _thread_split(plant_pid, threads0, thread_cpu_times_s(plant_pid), wall)
                _say(f"      plant node by thread, % of one core: {split}")
            cart.stop()
            circles.append((t0, t1))
        diag = cart.plant_diagnostics()
        if diag:
            _say(f"    plant node: {diag}")
    finally:
        if hw is not None:
            hw.stop()
        emu.stop()
        cart.close()
    if trace_file.exists():
        trace = pickle.loads(trace_file.read_bytes())
        for k, (t0, t1) in enumerate(circles):
            e = _true_circle_error(trace, cart.chunks[k], wall_minus_mono, t0, t1) * 1e3
            if e.size:
                _say(f"    circle {k + 1}, true error (emulated angles at each STATUS vs the set-point then): "
                     f"RMS {np.sqrt(np.mean(e**2)):.4f} mm, median {np.median(e):.4f} mm, max {e.max():.4f} mm "
                     f"({e.size} statuses)")


class _SetpointRecorder:
    """The Cartesian set-point chunks (raw CDR) of each circle, and the plant node's newest
    diagnostics values, in a node of its own (its own context: the probe's spinner is not spun here)."""

    def __init__(self) -> None:
        import threading

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        from delta_description.ros import interfaces as ifc

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("delta_bench_setpoints", context=self.context, start_parameter_services=False)
        self.chunks: list[list[bytes]] = []
        self._current: list[bytes] | None = None
        self._diag: dict[str, str] = {}
        self.node.create_subscription(MultiDOFJointTrajectory, ifc.CARTESIAN_SETPOINT, self._on_chunk,
                                      ifc.CONTROL_QOS, raw=True)
        self.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._on_diag, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        import contextlib

        with contextlib.suppress(Exception):
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.1)

    def _on_chunk(self, data: bytes) -> None:
        if self._current is not None:
            self._current.append(data)

    def _on_diag(self, msg: object) -> None:
        for st in getattr(msg, "status", []):
            if st.name == "delta: plant":
                self._diag = {kv.key: kv.value for kv in st.values}

    def start(self) -> None:
        self._current = []

    def stop(self) -> None:
        time.sleep(0.3)  # the last chunks in flight
        self.chunks.append(self._current or [])
        self._current = None

    def plant_diagnostics(self) -> str:
        keys = ("lookahead_ms", "loop_compute_ms", "reading_age_ms", "ping_rtt_best_ms")
        return ", ".join(f"{k} {self._diag[k]}" for k in keys if k in self._diag)

    def close(self) -> None:
        import contextlib

        self.context.try_shutdown()
        self._thread.join(timeout=2.0)
        with contextlib.suppress(Exception):
            self.node.destroy_node()


def _lockstep_limit(controller: str) -> None:
    from delta_control.scenarios import run_scenario

    ref = run_scenario("thesis-circle", controller)
    err = np.linalg.norm(ref.log.cartesian_true - ref.log.reference.cartesian_position, axis=1) * 1e3
    _say(f"    the limit: the same circle in lockstep (delta run thesis-circle --controller {controller}): "
         f"RMS {np.sqrt(np.mean(err**2)):.4f} mm, median {np.median(err):.4f} mm, max {err.max():.4f} mm")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="delta bench ros", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="control rate (default 1000)")
    parser.add_argument("--seconds", type=float, default=8.0, metavar="S", help="wall time per measurement")
    parser.add_argument("--controller", default="ctc", choices=("pid", "pdg", "ctc", "mpc"))
    parser.add_argument("--only", choices=("lockstep", "circle", "realtime", "hw"), default=None,
                        help="run one measurement only")
    parser.add_argument("--hw-rate", type=float, default=None, metavar="HZ",
                        help="delta hw rate for the hw measurement (default: delta hw's own default)")
    parser.add_argument("--circles", type=int, default=3, metavar="N", help="delta circle runs on delta hw (default 3)")
    parser.add_argument("--hw-variant", action="append", default=None, metavar="FLAGS",
                        help="delta hw flags of one variant of the hw measurement, e.g. \"--reading-stamp arrival "
                             "--no-delay-compensation\" (repeat to compare variants in one run; '' = the defaults; "
                             "default: the defaults only)")
    from delta_bringup_scripts.commands.sim import REALTIME_PRIORITY

    parser.add_argument("--realtime-priority", type=int, default=0, metavar="N",
                        help="lockstep: the plant and controller nodes under SCHED_FIFO at N, as delta sim "
                             f"--realtime-priority N runs them (e.g. {REALTIME_PRIORITY}; default 0 = normal "
                             "scheduling, delta sim's lockstep default)")
    args = parser.parse_args(argv)
    import rclpy

    with allocate_domain_id() as lease:
        env = ros_environment(domain_id=lease.domain_id)
        import os

        os.environ.update(env)
        rclpy.init()
        probe = _Probe()
        try:
            sched = f"SCHED_FIFO {args.realtime_priority}" if args.realtime_priority > 0 else "normal scheduling"
            _say(f"delta bench ros: {args.controller}, {args.rate:g} Hz, ROS_DOMAIN_ID {lease.domain_id}, lockstep "
                 f"plant and controller: {sched}")

            def lockstep_measure(pids: dict[str, int]) -> None:
                probe.spin(30.0, until=lambda: len(probe.rx["state"]) > 200)  # past start-up
                probe.clear()
                cpu = _CpuWindow(pids)
                probe.spin(args.seconds)
                cpu_line = cpu.line()
                st = probe.rx["state"]
                if len(st) < 2:
                    _say("  lockstep: no steps measured")
                    return
                sim_s = (st[-1][0] - st[0][0]) * 1e-9
                wall_s = st[-1][1] - st[0][1]
                _say(f"  lockstep, holding:  {len(st)} steps in {wall_s:.2f} s wall -> "
                      f"{len(st) / wall_s:.0f} steps/s, real-time factor {sim_s / wall_s:.3f}")
                _say(f"    CPU, % of one core: {cpu_line}")
                _say(f"    joint state -> command: {_pct(_latency(st, probe.rx['cmd']))}")
                _say(f"    Cartesian set-point -> joint set-point (IK node): "
                      f"{_pct(_latency(probe.rx['cart'], probe.rx['joint']))}")

            prio = (("realtime_priority", max(0, args.realtime_priority)),)
            if args.only in (None, "lockstep"):
                _run_suite(SuiteConfig(controller=args.controller, rate_hz=args.rate, plant_extra=prio,
                                       controller_extra=prio), env, probe,
                           lockstep_measure)
            probe.clear()

            def circle_measure(pids: dict[str, int]) -> None:
                from delta_sim.nodes.plant_config import PlantNodeConfig

                # simulated time from /clock alone: watching every tick slows the suite (observe_ticks)
                # ends at the last step's /clock (the plant sends one every clock_every_steps)
                end_ns = (CIRCLE_STEPS - 1 - PlantNodeConfig().clock_every_steps) * round(1e9 / args.rate)
                probe.start_plant()
                cpu = _CpuWindow(pids)
                probe.spin(600.0, until=lambda: any(x[0] >= end_ns for x in probe.rx["clock"][-3:])
                           or probe.quiet_for(3.0, "clock"))
                cpu_line = cpu.line()
                first: dict[int, float] = {}
                for stamp, t in probe.rx["clock"]:
                    first.setdefault(stamp, t)  # re-sent (while paused) counts once
                if len(first) < 2:
                    _say("  lockstep, thesis-circle: no steps measured")
                    return
                st = sorted(first.items())
                wall_s = st[-1][1] - st[0][1]
                sim_s = (st[-1][0] - st[0][0]) * 1e-9
                steady = [x for x in st if x[0] >= 200_000_000]  # from t = 0.2 s: past the start-up
                steady_rtf = ((steady[-1][0] - steady[0][0]) * 1e-9 / (steady[-1][1] - steady[0][1])
                              if len(steady) > 1 else float("nan"))
                _say(f"  lockstep, thesis-circle (short, {args.controller}): {sim_s:.2f} s simulated in {wall_s:.2f} s "
                     f"({len(st)} /clock) -> real-time factor {sim_s / wall_s:.3f} (from t = 0.2 s: {steady_rtf:.3f})")
                _say(f"    CPU, % of one core: {cpu_line}")
                from delta_control.scenarios import run_scenario

                # timed INPROCESS_RUNS times, the median taken: one 0.6-1 s run swung 2.5-5.2x within
                # an hour on this VM (docs/benchmarks.md, ros, session 10), and the ratio with it
                rtfs = []
                for _ in range(INPROCESS_RUNS):
                    t0 = time.perf_counter()
                    ref = run_scenario("thesis-circle", args.controller, short=True)
                    ref_sim_s = float(ref.log.t[-1] - ref.log.t[0])
                    rtfs.append(ref_sim_s / (time.perf_counter() - t0))
                inproc_rtf = float(np.median(rtfs))
                inproc_wall = ref_sim_s / inproc_rtf
                _say(f"  in-process runner, same scenario: {inproc_rtf:.3f}x real time ({inproc_wall:.2f} s; median of "
                     f"{INPROCESS_RUNS}, {min(rtfs):.3f}-{max(rtfs):.3f}x); "
                      f"DDS / in-process = {steady_rtf / inproc_rtf:.2f}")

            if args.only in (None, "circle"):
                probe.observe_ticks(False)
                _run_suite(SuiteConfig(controller=args.controller, rate_hz=args.rate, scenario="thesis-circle",
                                       scenario_short=True, max_steps=CIRCLE_STEPS, start_paused=True, plant_extra=prio,
                                       controller_extra=prio), env, probe,
                           circle_measure)
                probe.observe_ticks(True)
            probe.clear()

            def realtime_measure() -> None:
                probe.spin(30.0, until=lambda: len(probe.rx["state"]) > 500)  # past start-up
                probe.clear()
                probe.spin(args.seconds)
                st = probe.rx["state"]
                stamps = np.array([s for s, _ in st], dtype=np.float64) * 1e-9
                periods = np.diff(stamps)
                if periods.size == 0:
                    _say("  realtime: no samples")
                    return
                late = float(np.mean(periods > 2e-3)) * 100.0
                _say(f"  realtime (delta sim --mode realtime --rate {args.rate:g} --record, controller in the plant's "
                     f"loop): {1.0 / np.mean(periods):.0f} Hz achieved; step period {_pct(periods)}; "
                     f"{late:.2f} % of periods > 2 ms")
                _say(f"    the plant's own tick timing (/diagnostics): {_plant_timing(probe.plant_reports)}")

            if args.only in (None, "realtime"):
                _run_command(["sim", "--mode", "realtime", "--rate", f"{args.rate:g}", "--controller", args.controller,
                              "--record", str(_scratch("realtime"))], env, realtime_measure)
            if args.only in (None, "hw"):
                for variant in args.hw_variant or [""]:
                    _hw_measure(args, env, variant.split())
                _lockstep_limit(args.controller)
        finally:
            probe.node.destroy_node()
            rclpy.try_shutdown()
    return 0
