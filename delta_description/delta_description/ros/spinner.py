"""A lean spin loop: one reused wait set, messages and timers handled directly.

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` rebuilds its wait set from every entity
of every node (subscriptions, timers, the lifecycle and parameter services, QoS event handlers,
guard conditions) on each wake-up, in Python, and runs each callback through a task: measured
here, ~0.8 ms per round trip between two processes against ~0.1 ms for a loop that keeps one wait
set and takes the messages itself (``docs/benchmarks.md``, "Where a lockstep tick goes"). In
lockstep every tick is such a round trip (plant -> controller -> plant), so the executor's
overhead, not the computation, set the pace.

:class:`LeanSpinner` keeps the executor for what is rare and takes it off the per-message path:

* **subscriptions, timers and the nodes' guard conditions** wait on one wait set, built once
  (rebuilt only when the nodes' entities change) and refilled with the same handles each turn;
  a ready subscription is emptied at once (``take_message``) and its callback called with
  ``(msg)`` or ``(msg, info)`` as it asked; a ready timer is called and its callback run; a ready
  guard condition's callback runs. These entities move to a callback group the executor never
  executes (:class:`LeanCallbackGroup`), so the executor leaves them out of its wait set and
  nothing is handled twice;
* **services and clients** (lifecycle transitions, parameters, the bringup's calls), the QoS event
  handlers (lost messages, incompatible QoS) and the executor's tasks are the executor's: it makes
  a pass (waits with a zero timeout and runs every callback that is ready) every
  ``housekeeping_period_s`` (20 ms), so a request waits at most that long. They are not in the
  per-message wait set: a lifecycle node has ~13 services, and adding them to it at every wake-up
  and asking which are ready cost ~20 us of CPU per wake-up (measured), i.e. ~45 us per lockstep
  tick for the plant and the controller, against a few ms now and then for a service call.

**Polling after a message** (``poll_s`` > 0, the lockstep plant and controller): the answer to what a
callback just published comes back within a fraction of a millisecond, so after a wake-up that handled a
message the spinner looks for the next one itself (taking from each subscription, ``sched_yield`` between
rounds, so any other runnable thread gets the core), and goes on while messages keep coming within
``poll_s`` of each other, until a timer is due or the executor's pass; then it blocks again. A
blocked wait is woken by Fast DDS's receive thread through a condition variable: a second thread
wake-up per message, ~25 us per hop here, that polling skips (a round trip between two processes:
124 -> 77 us p50, ``docs/benchmarks.md``). It costs CPU only while an answer is due; timers, guard
conditions and the executor pass are served by the next turn's wait, as without it.

One thread does all of it, so there is no second thread contending for the interpreter lock (a
hot loop in a thread of its own next to the executor's was measured slower under load).
Callback groups of these entities are not honoured (one thread runs one callback at a time, so a
mutually exclusive group holds anyway; reentrant groups lose nothing in one thread).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, ShutdownException, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

from delta_description.errors import InputError

#: Wall time between two executor passes when no service or client asks for one, s.
HOUSEKEEPING_PERIOD_S = 0.02
#: At most this many executor callbacks per pass (a backlog cannot starve the subscriptions).
MAX_HOUSEKEEPING_CALLBACKS = 50
#: At most this many messages taken from one subscription per wake-up (then the others get a turn).
MAX_TAKE_PER_SUBSCRIPTION = 100
#: Longest allowed poll after a message, s (a poll is for an answer due within a tick or two).
MAX_POLL_S = 0.01


class LeanCallbackGroup(CallbackGroup):
    """The group of the entities :class:`LeanSpinner` handles itself: an executor never runs them."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        return None


class LeanSpinner:
    """Spin ``nodes`` in the calling thread (see the module docstring).

    Args:
        executor: runs the services, clients, QoS events and tasks (the nodes are added to it).
        nodes: the nodes to spin (one process may spin several: composition).
        housekeeping_period_s: wall time between executor passes when nothing asks for one, s
            (0 < period <= 1).
        poll_s: after a wake-up that handled a message, poll for the next one this long before
            blocking, s (0 <= poll_s <= 0.01; see the module docstring). Default: the largest
            ``spin_poll_s`` attribute of the nodes (0 when none has one).
    """

    def __init__(self, executor: Executor, nodes: Sequence[Node],
                 housekeeping_period_s: float = HOUSEKEEPING_PERIOD_S, poll_s: float | None = None) -> None:
        if not 0.0 < housekeeping_period_s <= 1.0:
            raise InputError(f"housekeeping_period_s must be in (0, 1] s, got {housekeeping_period_s!r}")
        if poll_s is None:
            poll_s = max((float(getattr(n, "spin_poll_s", 0.0)) for n in nodes), default=0.0)
        if not 0.0 <= poll_s <= MAX_POLL_S:
            raise InputError(f"poll_s must be in [0, {MAX_POLL_S}] s, got {poll_s!r}")
        self.poll_s = float(poll_s)
        self.executor = executor
        self.nodes = list(nodes)
        self.housekeeping_period_s = float(housekeeping_period_s)
        for n in self.nodes:
            executor.add_node(n)
        self._group = LeanCallbackGroup()
        self._subs: list[Subscription] = []
        self._timers: list[Any] = []
        self._guards: list[Any] = []
        self._key: tuple[int, ...] = ()
        self._wait_set: Any = None
        self._context = executor.context
        #: Counters (for benchmarks): messages taken, wake-ups with work, executor passes, messages
        #: found by polling.
        self.taken = 0
        self.wakeups = 0
        self.housekeeping_passes = 0
        self.polled = 0

    # ----- entities --------------------------------------------------------------------------
    def refresh(self) -> None:
        """Take over new subscriptions, timers and guard conditions; rebuild the wait set when the
        nodes' entities changed (after every executor pass, and when a handle turned out destroyed)."""
        subs = [s for n in self.nodes for s in n.subscriptions]
        timers = [t for n in self.nodes for t in n.timers]
        guards = [g for n in self.nodes for g in n.guards]
        key = tuple(id(e) for e in (*subs, *timers, *guards))
        if key == self._key:
            return
        entity: Any
        for entity in (*subs, *timers, *guards):
            entity.callback_group = self._group
        self._subs, self._timers, self._guards = subs, timers, guards
        self._key = key
        self._wait_set = _rclpy.WaitSet(len(subs), len(guards), len(timers), 0, 0, 0, self._context.handle)

    # ----- one turn --------------------------------------------------------------------------
    def wait(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` (a timer due sooner ends it) and run what is ready."""
        if not (self._subs or self._timers or self._guards):  # nothing of ours to wait on (rcl refuses an empty set)
            time.sleep(timeout_s)
            return
        ws = self._wait_set
        ws.clear_entities()
        try:
            for s in self._subs:
                ws.add_subscription(s.handle)
            for t in self._timers:
                ws.add_timer(t.handle)
            for g in self._guards:
                ws.add_guard_condition(g.handle)
        except InvalidHandle:  # a callback destroyed an entity: take the nodes' entities anew
            self.refresh()
            return
        ws.wait(max(0, int(timeout_s * 1e9)))
        worked = False
        ready = ws.get_ready_entities("subscription") if self._subs else ()
        took = False
        if ready:
            for s in self._subs:
                if s.handle.pointer in ready:
                    took = self._take(s) or took
                    worked = True
        ready = ws.get_ready_entities("timer") if self._timers else ()
        if ready:
            for t in self._timers:
                if t.handle.pointer in ready:
                    with t.handle:
                        t.handle.call_timer()
                    t.callback()
                    worked = True
        ready = ws.get_ready_entities("guard_condition") if self._guards else ()
        if ready:
            for g in self._guards:
                if g.handle.pointer in ready:
                    g.callback()
                    worked = True
        if worked:
            self.wakeups += 1
        if took and self.poll_s > 0.0:
            self._poll(time.monotonic() + timeout_s)

    def _poll(self, deadline_s: float) -> None:
        """Take from the subscriptions while messages keep coming within ``poll_s`` of each other;
        stop at ``deadline_s`` (monotonic: the turn's end, the next executor pass) or when a timer is
        due, so the next turn's wait serves the timers and the executor."""
        subs, timers, poll_s = self._subs, self._timers, self.poll_s
        idle_end = time.monotonic() + poll_s
        while True:
            before = self.taken
            try:
                for s in subs:
                    self._take(s)
                now = time.monotonic()
                if self.taken > before:
                    self.polled += self.taken - before
                    if now >= deadline_s or any(t.is_ready() for t in timers):
                        return
                    idle_end = now + poll_s
                    continue
            except InvalidHandle:  # a callback destroyed an entity: the next wait refreshes
                return
            if now >= idle_end:
                return
            os.sched_yield()

    def _take(self, s: Subscription) -> bool:
        """Empty ``s`` (at most MAX_TAKE_PER_SUBSCRIPTION messages), calling its callback; True if
        it had a message."""
        with_info = s._callback_type is Subscription.CallbackType.WithMessageInfo
        handle, cls, raw, callback = s.handle, s.msg_type, s.raw, s.callback
        took = False
        for _ in range(MAX_TAKE_PER_SUBSCRIPTION):
            with handle:
                got = handle.take_message(cls, raw)
            if got is None:
                return took
            took = True
            self.taken += 1
            if with_info:
                callback(got[0], got[1])
            else:
                callback(got[0])
        return took

    def housekeeping(self) -> int:
        """One executor pass: run every callback of the executor that is ready now (services,
        clients, QoS events, tasks); returns how many ran."""
        self.housekeeping_passes += 1
        ran = 0
        for _ in range(MAX_HOUSEKEEPING_CALLBACKS):
            try:
                handler = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)[0]
            except TimeoutException:
                break
            handler()
            exc = handler.exception()
            if exc is not None:
                raise exc
            ran += 1
        return ran

    def spin_once(self, now_s: float, next_housekeeping_s: float, timeout_s: float = math.inf) -> float:
        """One turn at monotonic time ``now_s``: an executor pass if one is due, then wait for and
        handle the nodes' entities until the next one (or for at most ``timeout_s``). Returns the
        time of the next pass."""
        if now_s >= next_housekeeping_s:
            self.housekeeping()
            self.refresh()
            next_housekeeping_s = now_s + self.housekeeping_period_s
        self.wait(max(0.0, min(next_housekeeping_s, now_s + timeout_s) - now_s))
        return next_housekeeping_s

    def spin(self) -> None:
        """Until the context shuts down (Ctrl-C and SIGTERM through rclpy's handler, rclpy.shutdown)."""
        self.refresh()
        next_pass = 0.0
        try:
            while self._context.ok():
                next_pass = self.spin_once(time.monotonic(), next_pass)
        except (ShutdownException, ExternalShutdownException):
            pass
