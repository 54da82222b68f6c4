# irl-pilot beside PX4 on a companion computer (Raspberry Pi / Jetson).
#
# PX4 side (see docs/daemon.md and docs/autopilots.md, "Beside PX4"): an
# onboard MAVLink instance on the companion port, e.g. `mavlink start -d
# /dev/ttyS2 -b 921600 -m onboard` (TELEM2: MAV_1_CONFIG = TELEM2,
# MAV_1_MODE = Onboard, SER_TEL2_BAUD = 921600) or, in PX4 SITL, the default
# `-u 14580 -m onboard -o 14540` (this file's default link). Offboard loss:
# COM_OF_LOSS_T (1 s) then COM_OBL_RC_ACT; set COM_OBL_RC_ACT = 5 (Hold)
# when no RC is bound: the default (0, Position) descends and lands without
# sticks (measured on PX4 SIH: docs/autopilots.md, "Numbers behind the
# settings").
#
# Replace vehicle.mass_kg with your vehicle's mass; the hover thrust is read
# from MPC_THR_HOVER (mission.hover_thrust: vehicle) and the mass estimator
# corrects both in flight.
#
# The controller section is tuned beside real PX4 SIH (PX4 main 2025, SIH
# quad, accelerometer noise 0.4/1.2/1.0 m/s^2 in the hover), not the paper's
# literal one (config/paper.yaml): the pipeline of config/realistic.yaml
# (smoothed regression on the total force, external-force observer) with
# stiffer cost weights and stronger probing. What it learns and how it
# tracks against PX4's own position controller, measured with
# tools/peers/px4_eval.py and tests/real_px4.rs: the README's table (rows
# "beside real PX4 SIH") and docs/autopilots.md, "Flying the daemon beside
# PX4". Every value that differs from paper.yaml says why; the measurements
# behind each are in docs/autopilots.md, "Numbers behind the settings".
link:
  url: "udpin:0.0.0.0:14540"      # PX4 SITL onboard link; serial:/dev/ttyAMA0:921600 on TELEM2
  gcs_url: null                    # e.g. "udpout:192.168.1.10:14550" for QGroundControl
  vehicle_sysid: 0                 # 0 = first autopilot heard (MAV_SYS_ID)
  vehicle_compid: 1
  stream_rate_hz: 100              # ODOMETRY and HIGHRES_IMU via SET_MESSAGE_INTERVAL
  min_rate_fraction: 0.8
  telemetry_rate_hz: 4
  heartbeat_timeout_s: 3
  cpu_dma_latency_us: 0            # PM QoS: no deep CPU idle while flying (docs/daemon.md)
mission:
  arm_and_takeoff: false           # the pilot arms and takes off; the daemon takes over once the take-off is over (docs/autopilots.md)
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
  mcap: true                       # flight.mcap for Foxglove / PlotJuggler
  log_rate_hz: 20
  checkpoint_file: checkpoint.json
controller:
  vehicle:
    mass_kg: 1.121
    gravity_mps2: 9.80665          # PX4's CONSTANTS_ONE_G
    hover_thrust_norm: 0.4994      # replaced by MPC_THR_HOVER at start
    # How the thrust answers a setpoint: delay from the state it answers to
    # the motors acting on it, then the motors' first-order lag (s). One
    # model for the applied-control reconstruction and the mass estimate.
    thrust:
      delay_s: 0.005
      time_constant_s: 0.05
  # What the learner optimises, per axis: the integral of
  # q_position p~^2 + q_velocity v~^2 + the control cost of r (u_c in N,
  # saturated at kappa_n). Closed form (core/src/lqr.rs): K_p =
  # sqrt(q_position / r) N/m, K_v = sqrt((2 m sqrt(q_position r) +
  # q_velocity) / r) N/(m/s). q_position / r trades tracking error for
  # control effort: 16 gives K_p = 4 N/m, K_v = 3.1 N/(m/s) at 1.1 kg
  # (natural frequency 1.9 rad/s, damping 0.74) - stiff enough to hold the
  # slow wander that SIH's vibration noise drives (the softer weights, the
  # paper's q = r = 1 among them, tracked it worse: the cost-weight row of
  # docs/autopilots.md, "Numbers behind the settings"), soft enough for
  # PX4's attitude loop, and the thrust noise it
  # passes from the state noise stays small (tilt commands ~1 deg). Higher
  # q_velocity damps more and tracks less; a larger r does the opposite of
  # q_position. kappa_n bounds |u_c| (about 0.9 g at 1.1 kg).
  cost:
    q_position: 16.0
    q_velocity: 1.0
    r: 1.0
    kappa_n: 10.0
  reference:
    kind: figure8
    center_enu_m: [0.0, 0.0, 0.0]
    amplitude_m: [1.0, 1.0]
    period_s: 120.0
    anchor: start                  # the figure-8 starts where OFFBOARD finds the vehicle
  # PX4's EKF2 reports velocities 0.05-0.3 m/s away from the rate of its own
  # position estimate (SIH, per axis, for tens of seconds). The policy tracks
  # the position, so with the raw velocity it settled K_v / K_p x offset off
  # the reference, and the learning data, centred off the origin, grew
  # quadratic actor terms. The filter takes the slow part of the velocity
  # from the position (docs/learning.md); on SIH it made the quadratic actor
  # terms and the figure-8 error smaller (docs/autopilots.md, "Numbers
  # behind the settings").
  velocity_offset:
    enabled: true
    time_constant_s: 3.0
    max_mps: 0.5
    reset_step_m: 0.2
  outer_loop:
    yaw:
      # psi_d is free in (13): keep the heading PX4 had at the take-over. A
      # fixed heading yaws the vehicle at the entry, in the first seconds of
      # learning data, which roughly doubled the quadratic actor terms on
      # SIH (docs/autopilots.md, "Numbers behind the settings").
      mode: hold_initial
    observer:
      delta_s: 0.05
      lambda1: 2.0
    body_rate_feed_forward: true
    # The force the thrust model does not explain (hover-thrust error, drag,
    # the slow part of SIH's vibration) cancelled in (12).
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
  # Flown while learning; the gate keeps the learned gains within
  # supervisor.gain_ratio_max (4) of these: 1.5 leaves the learned 4 N/m and
  # 3.1 N/(m/s) inside it and lets the probing move the vehicle enough for
  # the regression (stiffer behaviour gains moved it too little: larger
  # quadratic terms; docs/autopilots.md, "Numbers behind the settings").
  behaviour:
    k_position_n_per_m: 1.5
    k_velocity_n_per_mps: 1.5
  # Probing while learning (5% of it while monitoring): 1.2 N horizontal,
  # 0.6 N vertical excite the regression above SIH's noise. The quadratic
  # actor terms (p^2, p v, v^2) are fitted to noise: they shrink with the
  # probing up to 1.2 N and no further (docs/autopilots.md, "Numbers behind
  # the settings").
  probing:
    enabled: true
    amplitude_n: [1.2, 1.2, 0.6]
    independent_axes: false
    axis_time_offset_s: [0.0, 1.7, 3.1]
  learner:
    method: least_squares
    applied_control: total_force
    interval_s: 0.1
    # At least 6 s of data in the first solve (the paper: 3 s): with 3 s the
    # first solves converged on too little data, with large quadratic actor
    # terms (docs/autopilots.md, "Numbers behind the settings").
    min_data_s: 6.0
    solve_every_s: 1.0
    max_window_s: 100.0
    max_condition: 1.0e6
    max_policy_iterations: 30
    policy_tolerance: 1.0e-6
    # Two solves in a row within 0.5% (the paper's, and ardupilot.yaml's).
    # Three bought no accuracy beside SIH (same session, SIH_MASS 0.8 and
    # 1.6, before the regression took the newest mass: actor 4.3 / 7.9 %
    # with three, 4.6 / 5.9 % with two) and cost a second at every switch
    # (docs/autopilots.md, "The issue's masses"). A tighter tolerance
    # switched too late.
    convergence_tolerance: 0.005
    convergence_consecutive: 2
    # Offline smoothing of the stored state before the regression: without
    # it SIH's noise made every solve fail the gate ("linearised gains not
    # positive").
    smoother:
      enabled: true
      position_noise_m: 0.01
      velocity_noise_mps: 0.02
      residual_accel_psd: 1.0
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
    # A window that ran out (max_window_s of probing without an accepted
    # policy) is tried again this long after, with a fresh window.
    retry_after_s: 30.0
  # Online mass estimation (core/src/mass.rs, docs/payload.md); it models
  # the thrust with vehicle.thrust (set time_constant_s to your motors' lag
  # and delay_s to the link + autopilot delay, a few ms over a UART); raise
  # disturbance_accel_std_mps2 in gusty air (steadier, slower after a step).
  # On PX4 SIH it estimates a little more than SIH_MASS: the mass in the
  # units of the thrust model anchored on MPC_THR_HOVER 0.5 (SIH hovers at
  # 0.490), which is the mass (12) and the closed form need
  # (docs/autopilots.md, "Numbers behind the settings").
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
  # An SIH_MASS step in flight is found, confirmed and re-learned: the
  # times are in docs/autopilots.md, "Numbers behind the settings".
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
