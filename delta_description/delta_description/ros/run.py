"""Start, spin and stop nodes the same way in every console script and in single-process bringup."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from delta_description.errors import DeltaError


def apply_realtime_priority(node: Node, priority: int, whole_process: bool = False,
                            others_priority: int | None = None) -> None:
    """Put the calling thread (and the threads it starts from now on; with ``whole_process`` every
    thread of the process, at ``others_priority`` if given) under SCHED_FIFO at ``priority`` when
    the OS allows (:func:`delta_description.realtime.set_realtime_priority`; 0 = leave it) and log
    what happened. Nodes call it from their constructor."""
    if priority:
        from delta_description.realtime import set_realtime_priority

        node.get_logger().info(f"scheduling: {set_realtime_priority(priority, whole_process, others_priority)}")


def make_executor() -> Executor:
    """The executor of every delta node: rclpy's SingleThreadedExecutor.

    (rclpy 7.1.6's experimental EventsExecutor would use less CPU per message, but its timers
    did not fire at all on these machines, and every node here relies on timers for watchdogs.)
    """
    return SingleThreadedExecutor()


def spin_nodes(nodes: Sequence[Node], executor: Executor | None = None, lean: bool = True) -> None:
    """Spin ``nodes`` in this thread until shutdown (Ctrl-C / SIGTERM / rclpy.shutdown).

    ``lean`` (the default): subscriptions on a reused wait set, the rest on the executor
    (:class:`delta_description.ros.spinner.LeanSpinner`); otherwise ``executor.spin()``.
    """
    from delta_description.ros.spinner import LeanSpinner

    ex = executor or make_executor()
    try:
        if lean:
            LeanSpinner(ex, nodes).spin()
        else:
            for n in nodes:
                ex.add_node(n)
            ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():  # a real error, not a callback racing the shutdown of the context
            raise
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


def run_node(name: str, factory: Callable[[], Node], argv: list[str] | None = None) -> int:
    """``main`` of a node's console script: init, build (refusing bad parameters), spin, shut down.

    Returns 0 after a clean shutdown, 2 when the node refused to start (bad parameter, bad robot
    description); the reason goes to stderr.
    """
    rclpy.init(args=sys.argv if argv is None else argv)
    try:
        try:
            node = factory()
        except DeltaError as exc:
            print(f"{name}: refusing to start: {exc}", file=sys.stderr)
            return 2
        spin_nodes([node])
        return 0
    finally:
        rclpy.try_shutdown()
