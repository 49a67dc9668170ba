"""The plant node's lifecycle, on a real rclpy node and real services (own context, this session's
ROS domain): transitions in order and out of order, and failing configures that leave the node
unconfigured and holding nothing (the serial cases on the emulated drivers over a real pty)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import rclpy
import serial
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from delta_description import load_robot
from delta_description.errors import ParameterError
from delta_description.ros import interfaces as ifc
from delta_sim.hardware import protocol as P
from delta_sim.hardware.emulator import DriverEmulator
from delta_sim.nodes.plant_node import PlantNode

pytestmark = pytest.mark.system


class Rig:
    """A plant node (``autostart: false``) and a client node on one executor in a thread."""

    def __init__(self, **params: Any) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.plant = PlantNode(context=self.ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in {"autostart": False, **params}.items()])
        self.client = Node("lifecycle_probe", context=self.ctx)
        self.states: list[float] = []
        self.client.create_subscription(JointState, ifc.JOINT_STATES, lambda m: self.states.append(time.monotonic()),
                                        ifc.CONTROL_QOS)
        self.change = self.client.create_client(ChangeState, "/plant_node/change_state")
        self.get = self.client.create_client(GetState, "/plant_node/get_state")
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.plant)
        self.ex.add_node(self.client)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()
        assert self.change.wait_for_service(10.0) and self.get.wait_for_service(10.0)

    def _call(self, client: Any, request: Any, timeout_s: float) -> Any:
        future = client.call_async(request)
        end = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < end:
            time.sleep(0.01)
        assert future.done(), "no answer from the plant node (did its executor die?)"
        return future.result()

    def transition(self, label: str, timeout_s: float = 60.0) -> bool:
        return bool(self._call(self.change, ChangeState.Request(transition=Transition(label=label)), timeout_s).success)

    def state(self) -> str:
        return str(self._call(self.get, GetState.Request(), 10.0).current_state.label)

    def close(self) -> None:
        self.ex.shutdown()
        self.plant.destroy_node()
        self.client.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def rig_factory(ros_env: dict[str, str]) -> Iterator[Any]:
    rigs: list[Rig] = []

    def make(**params: Any) -> Rig:
        rigs.append(Rig(**params))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def test_transitions_in_order_and_out_of_order(rig_factory: Any) -> None:
    rig = rig_factory(time_mode="realtime", rate_hz=200.0)
    assert rig.state() == "unconfigured"
    assert not rig.transition("activate")  # refused: not configured; the node stays alive
    assert rig.thread.is_alive() and rig.state() == "unconfigured"
    assert rig.transition("configure") and rig.state() == "inactive"
    time.sleep(0.3)
    assert rig.states == []  # inactive: nothing is published
    assert not rig.transition("configure")  # refused: already configured
    assert rig.transition("activate") and rig.state() == "active"
    t0 = time.monotonic()
    while len(rig.states) < 20 and time.monotonic() - t0 < 10.0:
        time.sleep(0.02)
    assert len(rig.states) >= 20  # active: the realtime stepper publishes
    assert rig.transition("deactivate") and rig.state() == "inactive"
    time.sleep(0.1)
    n = len(rig.states)
    time.sleep(0.3)
    assert len(rig.states) == n  # stepping stopped
    assert rig.transition("cleanup") and rig.state() == "unconfigured"
    assert rig.plant.backend is None
    assert rig.transition("configure") and rig.transition("activate")  # again, from scratch
    assert rig.transition("shutdown") and rig.state() == "finalized"
    assert rig.plant.backend is None


def test_a_bad_parameter_combination_fails_configure_and_leaves_it_unconfigured(rig_factory: Any) -> None:
    rig = rig_factory(backend="serial", time_mode="lockstep", **{"serial.port": "/nonexistent/ttyDELTA"})
    assert not rig.transition("configure")
    assert rig.state() == "unconfigured" and rig.plant.backend is None
    assert isinstance(rig.plant.configure_error, ParameterError)
    assert "real time only" in str(rig.plant.configure_error)


def test_a_wrong_port_fails_configure(rig_factory: Any) -> None:
    rig = rig_factory(backend="serial", time_mode="realtime", actuation="motor",
                      **{"serial.port": "/nonexistent/ttyDELTA", "serial.homing_timeout_s": 1.0})
    assert not rig.transition("configure", timeout_s=30.0)
    assert rig.state() == "unconfigured" and rig.plant.backend is None
    assert "/nonexistent/ttyDELTA" in str(rig.plant.configure_error)


def test_a_wrong_boot_id_fails_configure_and_releases_the_port(rig_factory: Any) -> None:
    with DriverEmulator(load_robot("thesis_delta")) as emu:
        wrong = (emu.boot_id + 1) & 0xFFFFFFFF or 1
        rig = rig_factory(backend="serial", time_mode="realtime", actuation="motor", rate_hz=250.0,
                          **{"serial.port": emu.device, "serial.expected_boot_id": wrong})
        assert not rig.transition("configure", timeout_s=60.0)
        assert rig.state() == "unconfigured" and rig.plant.backend is None
        assert f"{emu.boot_id:08x}" in str(rig.plant.configure_error).lower()
        # holding nothing: the port can be opened exclusively, the drivers were never enabled
        with serial.Serial(emu.device, exclusive=True, timeout=0):
            pass
        assert emu.state == P.DriverState.DISABLED  # never enabled (the boot id is checked first)


def test_autostart_refuses_a_bad_combination_at_construction(ros_env: dict[str, str]) -> None:
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with pytest.raises(ParameterError, match=r"\+1 or -1"):
            PlantNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in {
                "backend": "serial", "time_mode": "realtime", "serial.port": "/nonexistent/ttyDELTA",
                "serial.direction": [1.0, 0.5, 1.0]}.items()])
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize(("overrides", "poll_s"), [
    ({}, 0.001),  # lockstep: the spinner polls for the controller's answer
    ({"realtime_priority": 40}, 0.0),  # under SCHED_FIFO a yield lets no normal task run: no polling
    ({"time_mode": "realtime"}, 0.0),  # realtime: the plant's own timer paces it
    ({"spin_poll_s": 0.0}, 0.0),
])
def test_the_plant_polls_only_in_lockstep_under_normal_scheduling(ros_env: dict[str, str],
                                                                  overrides: dict[str, object], poll_s: float) -> None:
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = PlantNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in
                                                            {"autostart": False, **overrides}.items()])
        assert node.spin_poll_s == poll_s
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
