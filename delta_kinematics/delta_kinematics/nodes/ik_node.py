"""The inverse kinematics node: desired tool path in, joint set-points out.

Subscribes ``/delta/cartesian_setpoint`` (``trajectory_msgs/MultiDOFJointTrajectory``: the sample
at ``header.stamp`` and a preview), maps every point through
:func:`delta_kinematics.motion.inverse_motion`, and publishes ``/delta/joint_setpoint``
(``trajectory_msgs/JointTrajectory``, same stamp, same point times). A set-point with an
unreachable or non-finite point is rejected whole, logged and counted on ``/diagnostics``: nothing
is published for it, so the controller keeps its last set-point and the robot holds.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from delta_description import load_robot
from delta_description.errors import DeltaError
from delta_description.ros import interfaces as ifc
from delta_description.ros.cdr import decode_cartesian_setpoint, encode_joint_setpoint
from delta_description.ros.convert import diagnostic_array
from delta_description.ros.params import ParamSpec, declare_parameters, load_defaults
from delta_description.ros.run import apply_realtime_priority, run_node
from delta_kinematics.kinematics import DeltaKinematics
from delta_kinematics.motion import inverse_motion

NODE_NAME = "ik_node"
PARAMS = [ParamSpec("robot", str, "robot description: a YAML file path or a packaged robot name"),
          ParamSpec("realtime_priority", int, "run this node under SCHED_FIFO at this priority when the OS allows "
                    "(delta hw: the set-point chain must keep up with the robot); 0 = normal scheduling",
                    min=0, max=99)]


class IKNode(Node):
    """Cartesian set-points to joint set-points (see the module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        p = declare_parameters(self, PARAMS, load_defaults("delta_kinematics", NODE_NAME))
        apply_realtime_priority(self, p["realtime_priority"])
        self.kin = DeltaKinematics.from_robot(load_robot(p["robot"]))
        self.rejected = 0
        self.pub = self.create_publisher(JointTrajectory, ifc.JOINT_SETPOINT, ifc.CONTROL_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS, 10)
        # raw: chunks in and out as CDR bytes (delta_description.ros.cdr; message objects cost ms per chunk)
        self.create_subscription(MultiDOFJointTrajectory, ifc.CARTESIAN_SETPOINT, self._on_setpoint,
                                 ifc.CONTROL_QOS, raw=True)

    def _on_setpoint(self, data: bytes) -> None:
        try:
            t_ns, offsets, p, v, a = decode_cartesian_setpoint(data)
            theta, theta_dot, theta_ddot = inverse_motion(self.kin, p, v, a)
        except DeltaError as exc:
            self.rejected += 1
            self.get_logger().error(f"rejected Cartesian set-point #{self.rejected}: {exc}",
                                    throttle_duration_sec=1.0)
            self.pub_diag.publish(diagnostic_array(
                self.get_clock().now().to_msg(), "delta: inverse kinematics", "delta_kinematics",
                DiagnosticStatus.ERROR, f"rejected set-point: {exc}", [("rejected", self.rejected)]))
            return
        self.pub.publish(encode_joint_setpoint(t_ns, offsets, theta, theta_dot, theta_ddot))


def main(argv: list[str] | None = None) -> int:
    """Console script ``delta_ik_node``."""
    return run_node(NODE_NAME, IKNode, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
