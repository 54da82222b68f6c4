# irl-pilot beside ArduPilot Copter on a companion computer.
#
# ArduPilot side (see docs/daemon.md): SERIALn_PROTOCOL = 2 (MAVLink2) on the
# companion UART, SERIALn_BAUD = 921; GUID_OPTIONS bit 3 (value 8) set so that
# SET_ATTITUDE_TARGET.thrust is thrust, not a climb-rate stick (the daemon
# checks it and refuses to fly otherwise); GUID_TIMEOUT ~3 s (attitude
# target timeout). The daemon flies in GUIDED_NOGPS (mode 20) and hands back
# to LOITER or LAND. Hover thrust from MOT_THST_HOVER.
link:
  url: "serial:/dev/serial0:921600"
  gcs_url: null
  vehicle_sysid: 0
  vehicle_compid: 1
  stream_rate_hz: 100
  min_rate_fraction: 0.5           # ArduPilot's ODOMETRY rate is bounded by the loop and the UART
  telemetry_rate_hz: 4
  heartbeat_timeout_s: 3
mission:
  arm_and_takeoff: true
  takeoff_altitude_m: 2.0
  vehicle_timeout_s: 30
  stream_before_offboard_s: 3.0
  offboard_timeout_s: 10
  takeoff_timeout_s: 120
  duration_s: 200
  hand_back: hold                  # LOITER
  hover_thrust: vehicle            # read MOT_THST_HOVER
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
  dir: /var/lib/irl-pilot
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
    q_position: 25.0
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
    disturbance_observer:
      enabled: true
      bandwidth_radps: 2.0
      max_force_n: 3.0
    body_rate_feed_forward: true
  behaviour:
    k_position_n_per_m: 3.0
    k_velocity_n_per_mps: 2.0
  probing:
    enabled: true
    amplitude_n: [2.0, 2.0, 2.0]
    independent_axes: false
    axis_time_offset_s: [0.0, 1.7, 3.1]
  learner:
    method: least_squares
    applied_control: total_force
    interval_s: 0.1
    min_data_s: 5.0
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
    smoother:
      enabled: true
      position_noise_m: 0.01
      velocity_noise_mps: 0.02
      residual_accel_psd: 1.0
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
