# irl-pilot beside ArduPilot Copter on a companion computer
# (docs/autopilots.md "Beside ArduPilot Copter", checked on ArduCopter 4.7
# SITL; tests/real_ardupilot.rs flies this file).
#
# ArduPilot parameters the user sets (in the GCS):
#   SERIALn_PROTOCOL = 2 (MAVLink 2) on the companion port, SERIALn_BAUD = 921
#   GUID_OPTIONS = 8 (bit 3): SET_ATTITUDE_TARGET.thrust is thrust, not a
#     climb-rate stick. Required: the daemon reads it and refuses to fly
#     without it.
#   GUID_TIMEOUT = 3 (default, s): GUIDED_NOGPS holds the last setpoint this
#     long if the daemon falls silent, then levels (altitude held, no
#     position hold). Keep failsafe.state_timeout_s well below it.
#   No RC is needed; do not use LOITER/ALT_HOLD as hand-back modes without
#   one (they follow the throttle stick: with none they descend at 2 m/s).
# Start the daemon once the vehicle has a position (LOCAL_POSITION_NED);
# arming refusals (EKF not yet on GPS) are retried until takeoff_timeout_s.
#
# What the daemon does: take-off in GUIDED (arm, NAV_TAKEOFF), hover there
# for stream_before_offboard_s while it measures the thrust GUIDED flies
# (ATTITUDE_TARGET.thrust; MOT_THST_HOVER, read first, was 6.5% high in
# SITL), then GUIDED_NOGPS with attitude + thrust setpoints (body rates
# masked). No setpoint leaves outside GUIDED_NOGPS: GUIDED would fly it as
# its own angle target. Hand-back: GUIDED (holds position without sticks),
# LAND if refused; the stream stops when the mode command leaves.
link:
  url: "serial:/dev/serial0:921600"
  gcs_url: null
  vehicle_sysid: 0
  vehicle_compid: 1
  stream_rate_hz: 100
  min_rate_fraction: 0.5           # state rate bounded by the loop and the UART
  telemetry_rate_hz: 4
  heartbeat_timeout_s: 3
  cpu_dma_latency_us: 0            # PM QoS: no deep CPU idle while flying (docs/daemon.md)
mission:
  arm_and_takeoff: true            # GUIDED, arm (retried), NAV_TAKEOFF; false: the pilot takes off
  takeoff_altitude_m: 2.0
  vehicle_timeout_s: 30
  stream_before_offboard_s: 3.0    # GUIDED hover before GUIDED_NOGPS; hover thrust from its 2nd half
  offboard_timeout_s: 10
  takeoff_timeout_s: 120
  duration_s: 200
  hand_back: hold                  # GUIDED (LAND if refused)
  hover_thrust: vehicle            # MOT_THST_HOVER, then the thrust flown in GUIDED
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
  mcap: true                       # flight.mcap for Foxglove / PlotJuggler
  log_rate_hz: 20
  checkpoint_file: checkpoint.json
controller:
  vehicle:
    mass_kg: 1.121
    gravity_mps2: 9.8
    hover_thrust_norm: 0.4994
    # How the thrust answers a setpoint: delay from the state it answers to
    # the motors acting on it, then the motors' first-order lag (s). One
    # model for the applied-control reconstruction and the mass estimate.
    thrust:
      delay_s: 0.005
      time_constant_s: 0.05
  # Cost weights: what the learner optimises. Per axis K1 = sqrt(q_position
  # / r) N/m, K2 = sqrt((2 m sqrt(q_position r) + q_velocity) / r) N/(m/s).
  # q_position/r buys stiffness: the figure-8 error here is mostly the steady
  # offset K2 b / K1 from ArduCopter's velocity-estimate bias b, so a
  # stiffer position weight tracks closer but costs larger, noisier actor
  # weights (at 100 the quadratic terms pass the 0.01 bound) and more force
  # (measured: docs/autopilots.md, "Numbers behind the settings", and the
  # cost-weight table of "Beside ArduPilot Copter"); q_velocity adds damping; r prices
  # force (thrust and tilt). Behaviour gains are kept within
  # supervisor.gain_ratio_max of the learned ones.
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
  # ArduCopter SITL's EKF3 reports velocities 1.4-1.8 cm/s off the rate of
  # its own position estimate (north, east): with the raw velocity the learned
  # policy settled K_v / K_p x that (1-3 cm) off the figure-8, most of its
  # tracking error. The filter takes the slow part of the velocity from the
  # position (docs/learning.md).
  velocity_offset:
    enabled: true
    time_constant_s: 3.0
    max_mps: 0.5
    reset_step_m: 0.2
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
      # Vertical: a downdraft through the rotors costs thrust at once; in
      # ArduCopter-like turbulence the down-axis RMS fell from 0.086 to
      # 0.034 m at 16 rad/s (lockstep, 6 seeds), switch times unchanged
      # (docs/payload.md, "Outdoor air").
      vertical_bandwidth_radps: 16.0
      # 8 N: a 9 m/s wind on ArduCopter SITL's frame takes ~4.8 N (a 24 deg
      # lean); at 3 N the rest showed as a 0.27 m steady offset
      # (docs/autopilots.md, "Wind and turbulence beside ArduCopter").
      max_force_n: 8.0
    body_rate_feed_forward: true
  behaviour:
    k_position_n_per_m: 3.0
    k_velocity_n_per_mps: 2.0
  probing:
    enabled: true
    # Large enough that the quadratic actor terms are determined (0.3 N:
    # 0.23, 1 N: 0.023, 2 N: 0.007 at q_position 100/100/25); the learned
    # policy keeps monitor_fraction (5%) of it.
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
    # A window that ran out (max_window_s of probing without an accepted
    # policy) is tried again this long after, with a fresh window.
    retry_after_s: 30.0
  # Online mass estimation (core/src/mass.rs, docs/payload.md); it models
  # the thrust with vehicle.thrust (set time_constant_s to your motors' lag
  # and delay_s to the link + autopilot delay, a few ms over a UART); raise
  # disturbance_accel_std_mps2 in gusty air (steadier, slower after a step).
  mass_estimator:
    enabled: true
    disturbance_accel_std_mps2: 0.2
    disturbance_time_s: 1.0
    # Outdoor air: the disturbance fitted to the flight (20 s of 0.5 s
    # blocks; steps believed once 2 s of it are in) and a step believed
    # only after 1 s of flight since it (docs/payload.md, "Outdoor air").
    disturbance_fit_time_s: 20.0
    step_confirm_s: 1.0
    # Steps of 20 % and more are what a payload is; the jump test (a
    # 40 ms window) cannot tell one from a burst of turbulence.
    step_min_rel: 0.2
    step_threshold: 12.0
    jump_sigma: 0.0
    step_significance_sigma: 4.0
    # The rotors' inflow loss is one-sided: the air makes a vehicle look
    # heavier (up to +15 % over 2 s, 9 % over 4 s: 100 seeds of
    # turbulence.yaml), never lighter. A heavier step is re-fitted 2 s after
    # it at 7 sigma (a 30 % payload), then once more at 4 s (a 20 % one);
    # a lighter one after step_confirm_s (docs/payload.md, "Outdoor air").
    step_confirm_increase_s: 2.0
    step_significance_increase_sigma: 7.0
    step_reconfirm_increase_s: 4.0
    step_lookback_s: 5.0
  # Mass-change detection, which starts re-learning (core/src/change_detect.rs).
  mass_change:
    enabled: true
    # The Bellman test calibrated to the air: the first 5 residuals after
    # each switch are the learned policy's own level; alarm above 5x it.
    bellman_calibration_windows: 5
    bellman_calibration_factor: 5.0
    # 15 %: a payload is 20 % and more; the estimate in turbulence wanders
    # by up to 12 % (tests/outdoor_air.rs).
    rel_threshold: 0.15
    # The estimator's own persistence (1-4 s) has confirmed a step already.
    confirm_s: 0.5
    # 0.25: in 400 turbulence.yaml flights at constant mass the residual
    # held over 3 windows reached 0.147 (it climbs as the estimate settles
    # a few % from the switch's mass; 0.15 re-learned 1 flight in 100 in
    # some runs); a +30 % payload that the estimate's test is not allowed to
    # see gives 0.52-0.92 and is still found by this test alone.
    bellman_threshold: 0.25
