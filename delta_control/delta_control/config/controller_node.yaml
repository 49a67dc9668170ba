# Defaults of the controller node (delta_control/nodes/controller_node.py); see docs/ros_interfaces.md.
controller_node:
  ros__parameters:
    robot: thesis_delta
    model_error: 0.0
    controller: ctc
    actuation: torque
    time_mode: lockstep
    rate_hz: 1000.0
    initial_position_rad: [0.5, 0.5, 0.5]
    scenario: ""
    scenario_short: false
    pid_preset: thesis_table_5_6
    gains_file: ""
    setpoint_timeout_s: 1.0
    state_timeout_s: 1.0
    spin_poll_s: 0.001
    realtime_priority: 0
