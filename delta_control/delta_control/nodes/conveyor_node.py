"""The simulated conveyor: announces a belt's velocity and its items as a vision system would.

* ``/delta/conveyor/belt`` (``geometry_msgs/Vector3Stamped``, latched): the belt's velocity, m/s;
* ``/delta/conveyor/items`` (``geometry_msgs/PointStamped``, frame ``base_link``): each item when it
  appears on the belt, its position at the stamp's time.

Time: in lockstep the node follows ``/clock`` (simulated time): the items' times are counted from
the first clock after :meth:`ConveyorNode.start` plus ``lead_s``, and each item is announced on the
first clock at or after its time, stamped with its time (position at that time). In realtime a
wall timer (10 ms) announces each item once its time has come, stamped with the node's clock and
placed where the belt has carried it by then. The node only publishes: whoever picks (the
trajectory node) plans from the stamp and the belt velocity, as it would with a camera.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from delta_control.conveyor import Item
from delta_description.ros import interfaces as ifc
from delta_description.ros.convert import time_msg, time_ns
from delta_description.validation import FloatArray

NODE_NAME = "conveyor_node"


class ConveyorNode(Node):
    """Publishes ``velocity`` (m/s) and ``items`` (times relative to the start, s).

    Args:
        velocity: the belt's velocity, m/s (checked by whoever built it, :func:`belt_velocity`).
        items: the items, ``t_s`` counted from the start.
        lockstep: follow ``/clock`` (else the wall clock).
        lead_s: the first item's time origin is this long after the start, s.
    """

    def __init__(self, velocity: FloatArray, items: list[Item], lockstep: bool, lead_s: float = 0.5,
                 **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.velocity = np.asarray(velocity, dtype=np.float64)
        self.items = sorted(items, key=lambda it: it.t_s)
        self.lockstep, self.lead_ns = lockstep, round(lead_s * 1e9)
        self.begin_ns: int | None = None
        self.started = False
        self.announced: list[tuple[Item, int, FloatArray]] = []  # item, stamp (ns), position then
        self.clock_ns = -1
        #: largest |joint command| (N m) stamped after the start, per joint
        self.peak_effort = np.zeros(3)
        self.start_ns: int | None = None
        #: stamp (ns) and joint of the largest command
        self.peak_at: tuple[int, int] = (-1, -1)
        self.pub_belt = self.create_publisher(Vector3Stamped, ifc.CONVEYOR_BELT, ifc.LATCHED_QOS)
        self.pub_items = self.create_publisher(PointStamped, ifc.CONVEYOR_ITEMS, ifc.GOAL_QOS)
        self.create_subscription(JointState, ifc.JOINT_COMMAND, self._on_command, ifc.CONTROL_QOS)
        if lockstep:
            # only the newest clock matters (a backlog would date the items in the past)
            self.create_subscription(Clock, ifc.CLOCK, self._on_clock, ifc.LATEST_RELIABLE_QOS)
        else:
            self.create_timer(0.01, self._on_timer)

    def publish_belt(self) -> None:
        msg = Vector3Stamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = ifc.BASE_FRAME
        msg.vector.x, msg.vector.y, msg.vector.z = (float(x) for x in self.velocity)
        self.pub_belt.publish(msg)

    def start(self) -> None:
        """Count the items' times from the next clock (lockstep) or now (realtime), plus ``lead_s``."""
        self.started = True
        if self.lockstep:
            self.start_ns = max(self.clock_ns, 0)
        else:
            self.start_ns = self.get_clock().now().nanoseconds
            self.begin_ns = self.start_ns + self.lead_ns

    @property
    def done(self) -> bool:
        """Every item announced."""
        return len(self.announced) == len(self.items)

    def _on_command(self, msg: JointState) -> None:
        # stamped after the start only: the queue still holds commands from before it
        if self.start_ns is not None and len(msg.effort) == 3 and time_ns(msg.header.stamp) >= self.start_ns:
            e = np.abs(np.asarray(msg.effort, dtype=np.float64))
            if e.max() > self.peak_effort.max():
                self.peak_at = (time_ns(msg.header.stamp), int(np.argmax(e)))
            self.peak_effort = np.maximum(self.peak_effort, e)

    def _announce(self, now_ns: int, stamp_at_item_time: bool) -> None:
        if self.begin_ns is None:
            return
        while not self.done:
            item = self.items[len(self.announced)]
            due_ns = self.begin_ns + round(item.t_s * 1e9)
            if due_ns > now_ns:
                return
            stamp = due_ns if stamp_at_item_time else now_ns
            p = item.position + self.velocity * ((stamp - due_ns) * 1e-9)
            msg = PointStamped()
            msg.header.stamp = time_msg(stamp)
            msg.header.frame_id = ifc.BASE_FRAME
            msg.point.x, msg.point.y, msg.point.z = (float(x) for x in p)
            self.pub_items.publish(msg)
            self.announced.append((item, stamp, p))

    def _on_clock(self, msg: Clock) -> None:
        now = time_ns(msg.clock)
        self.clock_ns = max(self.clock_ns, now)
        if self.started and self.begin_ns is None:
            self.begin_ns = now + self.lead_ns
        self._announce(now, stamp_at_item_time=True)

    def _on_timer(self) -> None:
        self._announce(self.get_clock().now().nanoseconds, stamp_at_item_time=False)


__all__ = ["NODE_NAME", "ConveyorNode"]
