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
