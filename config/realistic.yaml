# The learning core against the bundled SITL's realistic scenario
# (sitl/scenarios/realistic.yaml: motor lag 0.05 s, drag 1.1 N/(m/s), wind
# 0.58 m/s with gusts, noise on every state). Differences from paper.yaml:
# g = 9.80665, thrust lag 0.05 s, an external-force observer cancelling drag
# and wind in (12), the regression on the total force m v~' (integration by
# parts from the measured p~, v~), and offline smoothing of the stored state.
# The bundled SITL's inner loop is the paper's attitude controller (46)-(51),
# which takes all three body rates as feed-forward.
link:
  body_rates: all

controller:
  vehicle:
    mass_kg: 1.121
    gravity_mps2: 9.80665
    hover_thrust_norm: 0.4994
    # How the thrust answers a setpoint: delay from the state it answers to
    # the motors acting on it, then the motors' first-order lag (s). One
    # model for the applied-control reconstruction and the mass estimate.
    thrust:
      delay_s: 0.01
      time_constant_s: 0.05
  cost:
    q_position: 1.0
    q_velocity: 1.0
    r: 1.0
    kappa_n: 10.0
  reference:
    kind: figure8
    center_enu_m: [0.0, 0.0, 0.5]
    amplitude_m: [1.0, 1.0]
    period_s: 120.0
    anchor: absolute
  outer_loop:
    yaw:
      # psi_d is free in (13); hold the heading the vehicle starts with.
      mode: hold_initial
    observer:
      delta_s: 0.05
      lambda1: 2.0
    body_rate_feed_forward: true
    disturbance_observer:
      enabled: true
      bandwidth_radps: 2.0
      max_force_n: 3.0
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
  # Online mass estimation (core/src/mass.rs, docs/payload.md): first-order motors
  # of 0.05 s, a setpoint acting one 10 ms state period after its state
  # (lockstep), vertical gusts of ~0.2 m/s^2 correlated over ~1 s.
  mass_estimator:
    enabled: true
    disturbance_accel_std_mps2: 0.2
    disturbance_time_s: 1.0
  # Mass-change detection, which starts re-learning (core/src/change_detect.rs).
  mass_change:
    enabled: true
    rel_threshold: 0.10
    confirm_s: 2.0
