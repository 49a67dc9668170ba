"""Shared client side of ``delta target``, ``delta circle``, ``delta pick-place``, ``delta home``, ``delta stop``.

The client publishes a request to the running suite, waits for the trajectory node's verdict on
``/delta/motion_status`` (``accepted #n: ...`` or ``rejected #n: ...``) and then, unless
``--no-wait``, until the motion is done (status ``idle``) and the measured tool position has
settled, printing the final error and, for a motion, the tracking error along the way (measured
``/delta/ee_position`` against ``/delta/cartesian_setpoint`` at equal stamps).

Failing fast: no trajectory node within ``--connect-timeout`` (or no verdict) is an error (exit
code 2); a request refused -- the trajectory node also refuses motions while the control loop
does not run, saying why -- exits 3; a loop that stops during the motion (status ``stalled:
<why>``) or set-points that stop coming is waited for ``--stall-timeout`` (a ``delta sim
--respawn`` brings a crashed controller back in a few seconds), then the client gives up (exit
code 5); no arrival within ``--timeout`` exits 4. SIGINT and SIGTERM end it with 130 / 143
(``delta_bringup_scripts.cli``), without a traceback.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from delta_description.errors import DeltaError

EXIT_REJECTED = 3
EXIT_TIMEOUT = 4
EXIT_STALLED = 5


def add_wait_arguments(parser: argparse.ArgumentParser, default_timeout_s: float) -> None:
    parser.add_argument("--no-wait", action="store_true", help="publish and return without waiting")
    parser.add_argument("--timeout", type=float, default=default_timeout_s, metavar="S",
                        help=f"give up waiting after S wall-clock seconds (default {default_timeout_s:g})")
    parser.add_argument("--tolerance", type=float, default=1e-3, metavar="M",
                        help="arrival tolerance on the tool position, m (default 0.001)")
    parser.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                        help="give up if no trajectory node is found, or it does not answer, within S seconds "
                             "(default 10)")
    parser.add_argument("--stall-timeout", type=float, default=15.0, metavar="S",
                        help="give up if the control loop stops during the motion and does not run again within "
                             "S seconds (default 15)")


def add_fastest_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fastest", action="store_true",
                        help="run the motion (and its approach) at the time-optimal timing: TOPP-RA under the joint "
                             "speed, acceleration and torque limits, the torque at the trajectory node's "
                             "fastest_torque_margin")


def check_wait_arguments(args: argparse.Namespace) -> None:
    """Refuse non-positive or non-finite waiting times (InputError naming the flag and value)."""
    from delta_description.errors import InputError

    for flag in ("timeout", "connect_timeout", "stall_timeout", "tolerance"):
        v = getattr(args, flag)
        if not (math.isfinite(v) and v > 0.0):
            raise InputError(f"--{flag.replace('_', '-')} must be a positive number, got {v!r}")


class LoopProgress:
    """What the client makes of the loop while it waits for a motion (wall times as arguments, s).

    Fed the trajectory node's statuses (``stalled: <why>``, ``resumed: ...``) and the arrival of
    set-points; :meth:`give_up` says when waiting is pointless: the loop stopped (or set-points
    stopped coming) for longer than ``stall_timeout_s``.

    Args:
        stall_timeout_s: how long a stopped loop is waited for, s.
        now_s: the time waiting starts, s.
    """

    def __init__(self, stall_timeout_s: float, now_s: float) -> None:
        self.stall_timeout_s = float(stall_timeout_s)
        self.stalled_since: float | None = None
        self.reason = ""
        self.last_setpoint_s = now_s

    def status(self, text: str, now_s: float) -> str | None:
        """A status line arrived; returns what to tell the user, if anything."""
        if text.startswith("stalled: ") and self.stalled_since is None:
            self.stalled_since, self.reason = now_s, text[len("stalled: "):]
            return (f"the control loop stopped: {self.reason}; waiting up to {self.stall_timeout_s:g} s for it to "
                    "run again")
        if text.startswith("resumed") and self.stalled_since is not None:
            self.stalled_since = None
            self.last_setpoint_s = now_s
            return "the control loop runs again"
        return None

    def setpoint(self, now_s: float) -> None:
        """A set-point message arrived."""
        self.last_setpoint_s = max(self.last_setpoint_s, now_s)

    def give_up(self, now_s: float) -> str | None:
        """``None`` while waiting still makes sense, else why it does not."""
        if self.stalled_since is not None:
            if now_s - self.stalled_since > self.stall_timeout_s:
                return (f"the control loop stopped ({self.reason}) and did not run again within "
                        f"{self.stall_timeout_s:g} s")
            return None
        silent = now_s - self.last_setpoint_s
        if silent > self.stall_timeout_s:
            return f"no set-point from the trajectory node for {silent:.1f} s (is it running?)"
        return None


#: How long a client waits for the first tool position and set-point before it sends, s.
STREAMS_WAIT_S = 2.0


@dataclass
class Watch:
    """What the client hears from the suite."""

    statuses: list[str] = field(default_factory=list)
    ee: dict[int, np.ndarray] = field(default_factory=dict)
    desired: dict[int, np.ndarray] = field(default_factory=dict)
    last_ee: np.ndarray | None = None
    last_ee_ns: int = -1
    #: wall time (time.monotonic) of the newest set-point message, s
    last_setpoint_s: float = -math.inf


@dataclass(frozen=True)
class Arrival:
    """How waiting for a motion ended: done (arrived / idle), the final tool error (m, NaN if
    unknown) and, if the client gave up because the loop stopped, why."""

    done: bool
    error_m: float
    stopped: str | None = None


class LeanSpin:
    """Spin an executor's nodes in the calling thread on a
    :class:`~delta_description.ros.spinner.LeanSpinner`: each wake-up takes every message that is
    ready (the tool position comes every tick, 1-2 kHz with a fast lockstep loop: more than an
    executor's one callback per turn takes, so samples were dropped), and an executor pass every
    ``housekeeping_period_s`` (20 ms) serves what the executor keeps (service calls and their
    answers, futures, parameter services). The spinner is made anew when the executor's nodes
    change (a node added or removed), with an executor pass at once. ``signals.check()`` after every
    wake-up raises :class:`~delta_bringup_scripts.supervisor.Shutdown` once SIGINT / SIGTERM came.

    Args:
        executor: holds the nodes (and runs their services, clients and tasks).
        signals: a :class:`~delta_bringup_scripts.supervisor.DeferredSignals`.
    """

    def __init__(self, executor: Any, signals: Any) -> None:
        self.executor, self.signals = executor, signals
        self.spinner: Any = None
        self._nodes: frozenset[int] = frozenset()
        self.next_pass = 0.0

    def once(self, timeout_s: float) -> None:
        """One wake-up: an executor pass if one is due, then wait up to ``timeout_s`` (less if the
        next pass comes sooner) and handle every message, timer and guard condition that is ready."""
        from delta_description.ros.spinner import LeanSpinner

        nodes = list(self.executor.get_nodes())
        key = frozenset(id(n) for n in nodes)
        if self.spinner is None or key != self._nodes:
            self.spinner, self._nodes, self.next_pass = LeanSpinner(self.executor, nodes), key, 0.0
            self.spinner.refresh()
        self.next_pass = self.spinner.spin_once(time.monotonic(), self.next_pass, timeout_s)
        self.signals.check()

    def __call__(self, seconds: float) -> None:
        """Wake-ups for ``seconds`` of wall time (at least one)."""
        end = time.monotonic() + seconds
        while True:
            self.once(max(0.0, end - time.monotonic()))
            if time.monotonic() >= end:
                return


class MotionClient:
    """A short-lived node that sends one request and watches its outcome. It spins on
    :class:`LeanSpin` (every tool sample of a fast stream); other nodes of the same process (the
    conveyor) join it with :meth:`add_node`."""

    def __init__(self, connect_timeout_s: float = 10.0) -> None:
        import rclpy
        from geometry_msgs.msg import Point, PointStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        from delta_bringup_scripts.supervisor import DeferredSignals
        from delta_description.ros import interfaces as ifc
        from delta_description.ros.convert import cartesian_setpoint_arrays, time_ns

        self.rclpy = rclpy
        self.connect_timeout_s = float(connect_timeout_s)
        # SIGINT / SIGTERM are noted and raised (Shutdown) between spin calls: rclpy's own handlers
        # would shut the context down under a spinning call (ExternalShutdownException), and an
        # exception raised inside one comes out as a RuntimeError (DeferredSignals).
        self.signals = DeferredSignals().install()
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"delta_cli_{int(time.time() * 1000) % 10**8}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.spin = LeanSpin(self.executor, self.signals)
        self.watch = Watch()
        #: index in ``watch.statuses`` after the last verdict (:meth:`send`): what came since is news
        self.after_verdict = 0
        w = self.watch

        def on_status(m: Any) -> None:
            w.statuses.append(m.data)

        def on_ee(m: Any) -> None:
            p = np.array([m.point.x, m.point.y, m.point.z])
            t = time_ns(m.header.stamp)
            w.ee[t] = p
            w.last_ee = p
            w.last_ee_ns = max(w.last_ee_ns, t)

        def on_desired(m: Any) -> None:
            # every point: real time sends chunks of samples; a preview point is overwritten by
            # the later message that carries it as its sample
            t, offsets, p, _, _ = cartesian_setpoint_arrays(m)
            for off, pj in zip(offsets, p, strict=True):
                w.desired[int(t + off)] = pj
            w.last_setpoint_s = time.monotonic()

        n = self.node
        n.create_subscription(String, ifc.MOTION_STATUS, on_status, ifc.LATCHED_QOS)
        n.create_subscription(PointStamped, ifc.EE_POSITION, on_ee, ifc.CONTROL_QOS)
        n.create_subscription(MultiDOFJointTrajectory, ifc.CARTESIAN_SETPOINT, on_desired, ifc.CONTROL_QOS)
        self.pub_target = n.create_publisher(Point, ifc.TARGET, ifc.GOAL_QOS)
        self.pub_timed = n.create_publisher(MultiDOFJointTrajectory, ifc.TARGET_TIMED, ifc.GOAL_QOS)
        self.pub_preempt = n.create_publisher(MultiDOFJointTrajectory, ifc.TARGET_PREEMPT, ifc.GOAL_QOS)
        self.pub_motion = n.create_publisher(String, ifc.MOTION, ifc.GOAL_QOS)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=0.0)
            self.node.destroy_node()
            self.rclpy.try_shutdown()
        finally:
            self.signals.restore()

    def add_node(self, node: Any) -> None:
        """Spin ``node`` with the client's (in this thread, from the next wake-up on)."""
        self.executor.add_node(node)

    def remove_node(self, node: Any) -> None:
        self.executor.remove_node(node)

    def spin_once(self, timeout_s: float) -> None:
        """One wake-up of the client's nodes (:meth:`LeanSpin.once`: every message that is ready,
        waiting up to ``timeout_s`` for one); raises Shutdown (after it) if SIGINT / SIGTERM came."""
        self.spin.once(timeout_s)

    def spin_for(self, seconds: float) -> None:
        """Wake-ups for ``seconds`` of wall time."""
        self.spin(seconds)

    def wait_for_subscriber(self, pub: Any, timeout_s: float) -> None:
        """Wait until the trajectory node itself subscribes ``pub``'s topic (a recorder also
        subscribes every topic: any subscriber is not enough), then a little for the match."""
        end = time.monotonic() + timeout_s
        topic = pub.topic_name
        def matched() -> bool:
            infos = self.node.get_subscriptions_info_by_topic(topic)
            return (any(i.node_name == "trajectory_node" for i in infos)
                    and pub.get_subscription_count() >= len(infos))

        while not matched():
            if time.monotonic() > end:
                import os

                raise DeltaError(f"no trajectory node is listening on {topic} after {timeout_s:g} s: is `delta sim` "
                                 f"(or `delta hw`) running on this ROS_DOMAIN_ID "
                                 f"({os.environ.get('ROS_DOMAIN_ID', '0')})?")
            self.spin_once(0.05)
        self.spin_for(0.3)  # both ends matched; the latched status arrives before we publish
        # The tool positions come from the plant node and the set-points from the trajectory node:
        # each topic matches on its own, not when the trajectory node's subscription did (in one
        # fresh-clone demo, `delta home`, 0.4 s at ~2x real time, ended with 0 tool samples; a plant
        # busy polling may answer discovery later). Wait for both streams, briefly: a loop that is
        # not running sends neither, and the trajectory node then refuses the request with the reason.
        streams_end = min(end, time.monotonic() + STREAMS_WAIT_S)
        w = self.watch
        while (w.last_ee_ns < 0 or w.last_setpoint_s == -math.inf) and time.monotonic() < streams_end:
            self.spin_once(0.02)

    def send(self, pub: Any, msg: Any, timeout_s: float) -> tuple[bool, str]:
        """Publish and wait for the verdict: (accepted, status text).

        Raises:
            DeltaError: no trajectory node within ``connect_timeout_s`` (nor ``timeout_s``), or no
                verdict within that time after publishing.
        """
        wait_s = min(timeout_s, self.connect_timeout_s)
        self.wait_for_subscriber(pub, wait_s)
        seen = len(self.watch.statuses)
        pub.publish(msg)
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            self.spin_once(0.05)
            for i, text in enumerate(self.watch.statuses[seen:], start=seen):
                if text.startswith(("accepted", "rejected")):
                    self.after_verdict = i + 1
                    return text.startswith("accepted"), text
        raise DeltaError(f"the trajectory node did not answer the request within {wait_s:g} s (it is in the ROS "
                         "graph but silent: a killed node stays listed there for a while)")

    #: The tool must stay within the tolerance this long (by its stamps) to count as arrived: a
    #: transient that passes through the tolerance on its way to an overshoot has not arrived.
    settle_s = 0.3

    def wait_done(self, goal: np.ndarray | None, tolerance_m: float, timeout_s: float, stall_timeout_s: float,
                  say: Any = print) -> Arrival:
        """Wait for status idle (after the verdict) and, with ``goal``, for the tool to settle within
        the tolerance (``settle_s`` of measurements in a row); give up early when the loop stops
        for longer than ``stall_timeout_s`` (:class:`LoopProgress`; ``say`` prints its notes).
        """
        seen = self.after_verdict
        t0 = time.monotonic()
        end = t0 + timeout_s
        progress = LoopProgress(stall_timeout_s, t0)
        idle = False
        inside_since: int | None = None  # stamp of the first measurement of the current run inside
        while time.monotonic() < end:
            self.spin_once(0.05)
            now = time.monotonic()
            fresh = self.watch.statuses[seen:]
            seen += len(fresh)
            for text in fresh:
                idle = idle or text == "idle"
                note = progress.status(text, now)
                if note is not None:
                    say(note)
            progress.setpoint(self.watch.last_setpoint_s)
            why = progress.give_up(now)
            if why is not None:
                return Arrival(False, self._error(goal), why)
            if not idle:
                continue
            if goal is None:
                self.spin_for(0.2)
                break
            latest = self.watch.last_ee_ns
            if latest < 0:
                continue
            if np.linalg.norm(self.watch.ee[latest] - goal) > tolerance_m:
                inside_since = None
            elif inside_since is None:
                inside_since = latest
            elif (latest - inside_since) * 1e-9 >= self.settle_s:
                break
        err = self._error(goal)
        ok = idle and (goal is None or (inside_since is not None and err <= tolerance_m))
        return Arrival(ok, err)

    def _error(self, goal: np.ndarray | None) -> float:
        p = self.watch.last_ee
        return math.nan if p is None or goal is None else float(np.linalg.norm(p - goal))

    def tracking_error(self, since_ns: int) -> tuple[float, float, float, int, int]:
        """:func:`tracking_error` of what this client heard."""
        return tracking_error(self.watch, since_ns)


def tracking_error(w: Watch, since_ns: int) -> tuple[float, float, float, int, int]:
    """RMS, median and max |measured - desired| tool position (m) in ``w`` over stamps after ``since_ns``,
    the number of samples compared, and the number of control periods the compared span holds
    (set-point ticks from the first to the last sample: fewer samples than that = tool
    positions this client did not get: it fell behind, starved of CPU next to a real-time loop, or
    the suite did not publish them)."""
    common = sorted(t for t in w.ee.keys() & w.desired.keys() if t > since_ns)
    n_ee = sum(1 for t in w.ee if t > since_ns)
    if common and len(common) >= n_ee // 2:  # lockstep: measured and desired share the stamps t_k
        e = np.linalg.norm(np.stack([w.ee[t] - w.desired[t] for t in common]), axis=1)
        span = sum(1 for t in w.desired if common[0] <= t <= common[-1])
        return (*_stats(e), span)
    # realtime: the plant stamps its own ticks; compare with the set-point interpolated linearly
    # at each measurement's stamp between the two ticks around it (at most 1.5 periods apart)
    from delta_bringup_scripts.bag.analyze import interpolate_at

    ds = np.array(sorted(t for t in w.desired if t > since_ns), dtype=np.int64)
    es = np.array(sorted(t for t in w.ee if t > since_ns), dtype=np.int64)
    if ds.size < 2 or es.size == 0:
        return math.nan, math.nan, math.nan, 0, 0
    period = int(np.median(np.diff(ds)))
    desired = interpolate_at(ds, np.stack([w.desired[int(t)] for t in ds]), es, period + period // 2)
    ok = np.isfinite(desired).all(axis=1)
    if not ok.any():
        return math.nan, math.nan, math.nan, 0, 0
    compared = es[ok]
    measured = np.stack([w.ee[int(t)] for t in compared])
    span = int(np.count_nonzero((ds >= compared[0]) & (ds <= compared[-1])))
    return (*_stats(np.linalg.norm(measured - desired[ok], axis=1)), span)


#: ``delta circle`` etc. say so when they compared fewer than this share of the control periods.
MISSED_SHARE = 0.95


def _stats(e: np.ndarray) -> tuple[float, float, float, int]:
    return float(np.sqrt(np.mean(e**2))), float(np.median(e)), float(np.max(e)), int(e.size)


def run_motion(name: str, args: argparse.Namespace) -> int:
    """``delta circle|pick-place|home``: request the named motion, wait, print tracking errors."""
    from std_msgs.msg import String

    check_wait_arguments(args)
    client = MotionClient(args.connect_timeout)
    try:
        t_wall = time.monotonic()
        request = f"{name} fastest" if getattr(args, "fastest", False) else name
        ok, text = client.send(client.pub_motion, String(data=request), args.timeout)
        print(f"delta {name}: {text}", flush=True)
        if not ok:
            return EXIT_REJECTED
        if args.no_wait:
            return 0
        start_stamp = max(client.watch.ee, default=0)
        res = client.wait_done(None, args.tolerance, args.timeout, args.stall_timeout,
                               lambda line: print(f"delta {name}: {line}", flush=True))
        rms, med, mx, n, span = client.tracking_error(start_stamp)
        took = time.monotonic() - t_wall
        if res.stopped is not None:
            print(f"delta {name}: gave up: {res.stopped}", flush=True)
            return EXIT_STALLED
        if not res.done:
            print(f"delta {name}: not finished after {args.timeout:g} s")
            return EXIT_TIMEOUT
        missed = (f" ({n} of the {span} control periods: the others' tool positions did not reach this client)"
                  if n < MISSED_SHARE * span else "")
        print(f"delta {name}: done in {took:.1f} s wall; tracking error over {n} samples: "
              f"RMS {rms * 1e3:.4f} mm, median {med * 1e3:.4f} mm, max {mx * 1e3:.4f} mm{missed}")
        return 0
    finally:
        client.close()
