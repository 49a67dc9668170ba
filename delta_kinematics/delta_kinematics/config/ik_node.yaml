# Defaults of the inverse kinematics node (delta_kinematics/nodes/ik_node.py); see docs/ros_interfaces.md.
ik_node:
  ros__parameters:
    robot: thesis_delta
    realtime_priority: 0
