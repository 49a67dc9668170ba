# Defaults of the plant node (delta_sim/nodes/plant_node.py); every parameter is documented in
# docs/ros_interfaces.md. Override with --ros-args -p name:=value or a params file.
plant_node:
  ros__parameters:
    robot: thesis_delta
    payload_kg: 0.0
    actuation: torque
    time_mode: lockstep
    rate_hz: 1000.0
    initial_position_rad: [0.5, 0.5, 0.5]
    forearm_model: rigid
    encoder_quantization: true
    noise_std_rad: 0.0
    seed: 0
    command_timeout_s: 1.0
    resend_period_s: 0.1
    hold_stiffness_nm_per_rad: 200.0
    hold_damping_nm_s_per_rad: 8.0
    max_steps: 0
    diagnostics_period_s: 1.0
    start_paused: false
    # in-loop control (realtime; delta sim --mode realtime and delta hw set it)
    controller: ""
    controller_model_error: 0.0
    setpoint_timeout_s: 1.0
    realtime_priority: 0
    backend: sim
    # backend: serial (the motor drivers; delta hw sets these)
    serial_port: ""
    serial_baud: 460800
    encoder_counts_per_rev: [2048.0, 2048.0, 2048.0]
    gear_ratio: [31.0, 31.0, 31.0]
    joint_direction: [1.0, 1.0, 1.0]
    joint_offset_rad: [0.0, 0.0, 0.0]
    homing: switch
    home_switch_rad: [-0.5, -0.5, -0.5]
    homing_speed_rad_s: 0.5
    homing_timeout_s: 30.0
    status_timeout_s: 0.1
    driver_watchdog_s: 0.25
    driver_watchdog_action: hold
    velocity_filter_s: 0.002
    current_limit_a: 30.0
    encoder_mismatch_rad_s: 0.02
    command_max_age_s: 0.02
    reconnect_period_s: 0.5
