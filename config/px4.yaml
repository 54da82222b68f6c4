# irl-pilot beside PX4 on a companion computer (Raspberry Pi / Jetson).
#
# PX4 side (see docs/daemon.md): an onboard MAVLink instance on the companion
# port, e.g. `mavlink start -d /dev/ttyS2 -b 921600 -m onboard` (TELEM2:
# MAV_1_CONFIG = TELEM2, MAV_1_MODE = Onboard, SER_TEL2_BAUD = 921600) or, in
# PX4 SITL, the default `-u 14580 -m onboard -o 14540` (this file's default
# link). Offboard loss: COM_OF_LOSS_T (1 s) then COM_OBL_RC_ACT.
#
# The controller section is the paper's (config/paper.yaml) with the
# figure-8 anchored where the vehicle is when offboard starts.
# Replace vehicle.mass_kg with your vehicle's mass; the hover thrust is read
# from MPC_THR_HOVER (mission.hover_thrust: vehicle).
link:
  url: "udpin:0.0.0.0:14540"      # PX4 SITL onboard link; serial:/dev/ttyAMA0:921600 on TELEM2
  gcs_url: null                    # e.g. "udpout:192.168.1.10:14550" for QGroundControl
  vehicle_sysid: 0                 # 0 = first autopilot heard (MAV_SYS_ID)
  vehicle_compid: 1
  stream_rate_hz: 100              # ODOMETRY and HIGHRES_IMU via SET_MESSAGE_INTERVAL
  min_rate_fraction: 0.8
  telemetry_rate_hz: 4
  heartbeat_timeout_s: 3
mission:
  arm_and_takeoff: false           # the pilot arms and takes off; the daemon takes over when airborne
  takeoff_altitude_m: 2.0
  vehicle_timeout_s: 30
  stream_before_offboard_s: 1.0
  offboard_timeout_s: 10
  takeoff_timeout_s: 120
  duration_s: 200
  hand_back: hold                  # AUTO.LOITER at the end and on shutdown
  hover_thrust: vehicle            # read MPC_THR_HOVER
failsafe:
  state_timeout_s: 0.5
  max_invalid_states: 5
  max_abs_position_m: 1000
  max_speed_mps: 20
  max_rate_radps: 10
  max_tilt_deg: 70
  tracking_fallback_m: 2.5
  tracking_hand_back_m: 5.0
  max_weight_abs: 100
  hand_back: hold
records:
  dir: /var/lib/irl-pilot          # systemd StateDirectory
  flight_log: true
  log_rate_hz: 20
  checkpoint_file: checkpoint.json
controller:
  vehicle:
    mass_kg: 1.121
    gravity_mps2: 9.8
    hover_thrust_norm: 0.4994
    thrust_lag_s: 0.0
  cost:
    q_position: 1.0
    q_velocity: 1.0
    r: 1.0
    kappa_n: 10.0
  reference:
    kind: figure8
    center_enu_m: [0.0, 0.0, 0.0]
    amplitude_m: [1.0, 1.0]
    period_s: 120.0
    anchor: start
  outer_loop:
    yaw:
      mode: fixed
      psi_enu_rad: 0.0
    observer:
      delta_s: 0.05
      lambda1: 2.0
    body_rate_feed_forward: true
  behaviour:
    k_position_n_per_m: 1.0
    k_velocity_n_per_mps: 1.0
  probing:
    enabled: true
    amplitude_n: [0.3, 0.3, 0.15]
    independent_axes: false
    axis_time_offset_s: [0.0, 1.7, 3.1]
  learner:
    method: least_squares
    applied_control: total_force
    interval_s: 0.1
    min_data_s: 3.0
    solve_every_s: 1.0
    max_window_s: 100.0
    max_condition: 1.0e6
    max_policy_iterations: 30
    policy_tolerance: 1.0e-6
    convergence_tolerance: 0.005
    convergence_consecutive: 2
    gradient:
      gamma_critic: 50.0
      gamma_actor: 5.0
  supervisor:
    gain_ratio_max: 4.0
    monotone_range_m: 1.0
    monotone_range_mps: 1.0
    residual_max: 0.2
    switch_blend_s: 0.5
    fallback_error_m: 2.0
  # Online mass estimation (src/mass.rs, docs/payload.md). Set
  # motor_time_constant_s to your motors' lag and thrust_delay_s to the
  # link + autopilot delay (a few ms over a UART); raise
  # disturbance_accel_std_mps2 in gusty air (steadier, slower after a step).
  mass_estimator:
    enabled: true
    motor_time_constant_s: 0.05
    thrust_delay_s: 0.005
    disturbance_accel_std_mps2: 0.2
    disturbance_time_s: 1.0
  # Mass-change detection, which starts re-learning (src/change_detect.rs).
  mass_change:
    enabled: true
    rel_threshold: 0.10
    confirm_s: 2.0
