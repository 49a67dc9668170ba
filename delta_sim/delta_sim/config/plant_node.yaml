# Defaults of the plant node, GENERATED from the field declarations in
# delta_sim/nodes/plant_config.py (PlantNodeConfig) and delta_sim/hardware/config.py
# (SerialConfig, prefix 'serial.'): edit those, then run
#   python -m delta_sim.nodes.plant_config > delta_sim/delta_sim/config/plant_node.yaml
# Every parameter is documented in docs/ros_interfaces.md. Override with
# --ros-args -p name:=value (e.g. -p serial.port:=/dev/ttyUSB0) or a params file.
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
    clock_every_steps: 10
    resend_period_s: 0.1
    spin_poll_s: 0.001
    hold_stiffness_nm_per_rad: 200.0
    hold_damping_nm_s_per_rad: 8.0
    max_steps: 0
    diagnostics_period_s: 1.0
    start_paused: false
    autostart: true
    controller: ''
    controller_model_error: 0.0
    setpoint_timeout_s: 1.0
    realtime_priority: 0
    backend: sim
    serial:
      port: ''
      baud: 921600
      counts_per_rev: [2048.0, 2048.0, 2048.0]
      gear_ratio: [31.0, 31.0, 31.0]
      direction: [1.0, 1.0, 1.0]
      offset_rad: [0.0, 0.0, 0.0]
      homing: switch
      home_switch_rad: [-0.5, -0.5, -0.5]
      homing_speed_rad_s: 0.5
      homing_timeout_s: 30.0
      status_timeout_s: 0.1
      driver_watchdog_s: 0.25
      watchdog_action: hold
      velocity_filter_s: 0.002
      current_limit_a: 30.0
      encoder_mismatch_rad_s: 0.02
      reconnect_period_s: 0.5
      command_max_age_s: 0.02
      reading_stamp: taken
      clock_sync_period_s: 0.05
      delay_compensation: true
      expected_boot_id: 0
      deactivate_action: hold
