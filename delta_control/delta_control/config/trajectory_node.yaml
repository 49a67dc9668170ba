# Defaults of the trajectory node (delta_control/nodes/trajectory_node.py); see docs/ros_interfaces.md.
trajectory_node:
  ros__parameters:
    robot: thesis_delta
    time_mode: lockstep
    rate_hz: 1000.0
    preview_steps: 0
    initial_position_rad: [0.5, 0.5, 0.5]
    home_position_rad: [0.5, 0.5, 0.5]
    circle_center: [0.0, 0.0, -0.7]
    circle_radius_m: 0.1
    circle_frequency_hz: 0.5
    circle_cycles: 2.0
    circle_ramp_s: 1.0
    pick_position: [-0.1525, 0.0, -0.75]
    pick_cycles: 1
    speed_fraction: 0.5
    min_move_s: 0.3
    fastest_torque_margin: 0.85
    check_torque: true
    lead_s: 0.2
    chunk_steps: 50
    lockstep_chunk_steps: 50
    conveyor_place_position: [-0.15, 0.1, -0.645]
    conveyor_pick_dwell_s: 0.1
    scenario: ""
    scenario_short: false
    realtime_priority: 0
