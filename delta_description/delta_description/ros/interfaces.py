"""Topic names, frames and QoS profiles of the node suite (one place; see docs/ros_interfaces.md)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

NAMESPACE = "/delta"

#: Cartesian goal, geometry_msgs/Point, metres, base frame.
TARGET = "/delta/target"
#: Cartesian goal with a duration: trajectory_msgs/MultiDOFJointTrajectory, first point's
#: translation (m) and time_from_start (the move's duration; 0 = automatic).
TARGET_TIMED = "/delta/target_timed"
#: Preempting Cartesian goal: replaces the running motion at once (jerk-limited, from the current
#: set-point state); same layout as TARGET_TIMED (time_from_start 0 = as fast as the limits allow).
TARGET_PREEMPT = "/delta/target_preempt"
#: Conveyor items to pick, geometry_msgs/PointStamped: an item's position (m, base frame) at the
#: stamp's time (what a vision system reports), numbered in the order they arrive.
CONVEYOR_ITEMS = "/delta/conveyor/items"
#: The belt's velocity, geometry_msgs/Vector3Stamped (m/s, base frame, horizontal), latched.
CONVEYOR_BELT = "/delta/conveyor/belt"
#: Named motion request ("circle", "pick-place", "home", "stop"), std_msgs/String.
MOTION = "/delta/motion"
#: Desired end-effector path sample (+ preview), trajectory_msgs/MultiDOFJointTrajectory.
CARTESIAN_SETPOINT = "/delta/cartesian_setpoint"
#: Joint set-points (+ preview), trajectory_msgs/JointTrajectory.
JOINT_SETPOINT = "/delta/joint_setpoint"
#: Joint torque command, sensor_msgs/JointState (effort = N m).
JOINT_COMMAND = "/delta/joint_command"
#: Armature voltage command for the motor-mode plant / drivers, sensor_msgs/JointState (effort = V).
MOTOR_COMMAND = "/delta/motor_command"
#: Measured joint state, sensor_msgs/JointState (position rad, velocity rad/s, effort N m).
JOINT_STATES = "/delta/joint_states"
#: Measured end-effector position (forward kinematics), geometry_msgs/PointStamped.
EE_POSITION = "/delta/ee_position"
#: Trajectory node status: "idle", "moving <what>", "rejected <why>", std_msgs/String.
MOTION_STATUS = "/delta/motion_status"
#: Simulated time (lockstep mode), rosgraph_msgs/Clock.
CLOCK = "/clock"
#: Faults and health, diagnostic_msgs/DiagnosticArray.
DIAGNOSTICS = "/diagnostics"

#: Service (std_srvs/Trigger) that starts a plant launched with start_paused.
PLANT_START = "/delta/plant/start"

BASE_FRAME = "base_link"
EE_JOINT_NAME = "end_effector"

#: Control-loop streams: every sample matters (lockstep waits for each one; a recorder may trail
#: the run by up to 1000 samples per topic without losing any).
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: Realtime control streams: only the newest sample matters; a backlog would only add latency.
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
#: The newest sample only, delivered reliably (a follower of /clock that only needs "now").
LATEST_RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: Status: reliable, the last 10 kept for late joiners (with depth 1 a quick second status could
#: replace the first in the writer before it is delivered).
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Goal stream: reliable, volatile (a goal is an event, not a state).
GOAL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def command_topic(actuation: str) -> str:
    """The command topic for an actuation: joint torques (``"torque"``) or motor volts (``"motor"``)."""
    return JOINT_COMMAND if actuation == "torque" else MOTOR_COMMAND
