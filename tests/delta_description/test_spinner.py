"""LeanSpinner with real rclpy entities in one process (real DDS between two nodes)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from delta_description.errors import InputError
from delta_description.ros.spinner import LeanCallbackGroup, LeanSpinner

QOS = 100  # keep-last depth: holds every message of the burst below


@pytest.fixture
def context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def test_messages_timers_and_services_all_run_and_nothing_twice(context: Context) -> None:
    served = 0
    got: list[int] = []
    infos: list[bool] = []
    ticks: list[float] = []
    node = Node("lean_under_test", context=context, start_parameter_services=False)

    def on_msg(msg: Int32, info: dict) -> None:
        got.append(msg.data)
        infos.append("source_timestamp" in info)

    def serve(req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        nonlocal served
        served += 1
        resp.success = True
        return resp

    node.create_subscription(Int32, "/lean_test", on_msg, QOS)  # (msg, info) callback
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    node.create_service(Trigger, "/lean_test_srv", serve)
    peer = Node("peer", context=context, start_parameter_services=False)
    pub = peer.create_publisher(Int32, "/lean_test", QOS)
    client = peer.create_client(Trigger, "/lean_test_srv")
    peer_ex = SingleThreadedExecutor(context=context)
    peer_ex.add_node(peer)
    spinner = LeanSpinner(SingleThreadedExecutor(context=context), [node])
    spinner.refresh()
    assert all(isinstance(s.callback_group, LeanCallbackGroup) for s in node.subscriptions)

    def turn(seconds: float) -> None:
        end = time.monotonic() + seconds
        nxt = 0.0
        while time.monotonic() < end:
            nxt = spinner.spin_once(time.monotonic(), nxt)
            peer_ex.spin_once(timeout_sec=0.0)

    while pub.get_subscription_count() < 1 or not client.service_is_ready():
        turn(0.05)
    for i in range(50):
        pub.publish(Int32(data=i))
    future = client.call_async(Trigger.Request())
    turn(0.5)
    assert got == list(range(50)), "every message once, in order"
    assert all(infos)
    assert spinner.taken == 50
    assert future.done() and future.result().success and served == 1
    # a 10 ms timer over ~0.5 s of turns: it ran, at about its period (the VM may stall a turn)
    assert len(ticks) >= 20


def test_bad_housekeeping_period_is_refused(context: Context) -> None:
    with pytest.raises(InputError, match=r"housekeeping_period_s must be in \(0, 1\] s, got 0"):
        LeanSpinner(SingleThreadedExecutor(context=context), [], housekeeping_period_s=0.0)


def _echo_chain(context: Context, poll_s: float, hops: int) -> tuple[LeanSpinner, list[int], list[float]]:
    """Two nodes in one spinner bounce a counter ping -> pong -> ping ... ``hops`` times (each callback
    publishes the answer, as the lockstep plant and controller do); a 10 ms timer runs meanwhile."""
    got: list[int] = []
    ticks: list[float] = []
    a = Node("chain_a", context=context, start_parameter_services=False)
    b = Node("chain_b", context=context, start_parameter_services=False)
    b.spin_poll_s = poll_s  # type: ignore[attr-defined]  # what the plant and controller nodes set
    pub_ab = a.create_publisher(Int32, "/chain_ab", QOS)
    pub_ba = b.create_publisher(Int32, "/chain_ba", QOS)

    def on_ab(msg: Int32) -> None:
        got.append(msg.data)
        if msg.data < hops:
            pub_ba.publish(Int32(data=msg.data + 1))

    def on_ba(msg: Int32) -> None:
        got.append(msg.data)
        if msg.data < hops:
            pub_ab.publish(Int32(data=msg.data + 1))

    b.create_subscription(Int32, "/chain_ab", on_ab, QOS)
    a.create_subscription(Int32, "/chain_ba", on_ba, QOS)
    a.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    spinner = LeanSpinner(SingleThreadedExecutor(context=context), [a, b])
    spinner.refresh()
    end = time.monotonic() + 10.0
    nxt = 0.0
    while (pub_ab.get_subscription_count() < 1 or pub_ba.get_subscription_count() < 1) and time.monotonic() < end:
        nxt = spinner.spin_once(time.monotonic(), nxt)
    pub_ab.publish(Int32(data=0))
    while len(got) < hops + 1 and time.monotonic() < end:
        nxt = spinner.spin_once(time.monotonic(), nxt)
    t_chain = time.monotonic()
    while time.monotonic() < t_chain + 0.05:  # let the timer run once more
        nxt = spinner.spin_once(time.monotonic(), nxt)
    return spinner, got, ticks


def test_polling_takes_the_answer_without_blocking_and_keeps_timers(context: Context) -> None:
    """With ``poll_s`` the answer published by a callback is found by polling (no blocking wait in
    between): in this chain every message after the first is an answer that lands within the poll.
    Every message is handled once, in order, and the timer keeps running while the chain does (each
    turn ends after one polled message, so the next turn's wait serves the timers)."""
    hops = 400
    spinner, got, ticks = _echo_chain(context, 0.002, hops)
    assert spinner.poll_s == 0.002  # the largest spin_poll_s of the nodes
    assert got == list(range(hops + 1))
    assert spinner.polled >= 0.9 * hops, spinner.polled  # (a turn that starts with a timer takes one by wait)
    assert len(ticks) >= 3


def test_without_polling_nothing_is_polled(context: Context) -> None:
    spinner, got, _ = _echo_chain(context, 0.0, 50)
    assert spinner.poll_s == 0.0 and spinner.polled == 0
    assert got == list(range(51))


def test_bad_poll_period_is_refused(context: Context) -> None:
    with pytest.raises(InputError, match=r"poll_s must be in \[0, 0.01\] s, got 0.5"):
        LeanSpinner(SingleThreadedExecutor(context=context), [], poll_s=0.5)
