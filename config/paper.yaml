# Reproduces Section 4 of the paper with the bundled SITL's paper scenario
# (sitl/scenarios/paper.yaml): m = 1.121 kg, Q = I, R = I, kappa = 10,
# T = 0.1 s, behaviour policy u_c = -p~ - v~, probing (53), observer
# delta = 1/20 s (the paper's "delta = 20" read as a time scale), lambda1 = 2,
# figure-8 (52), learning window at most 100 s. Least squares is the learner;
# set learner.method: gradient for the paper's law (39) with Gamma = diag(50 I9, 5 I15).
# The bundled SITL's inner loop is the paper's attitude controller (46)-(51),
# which takes all three body rates as feed-forward.
link:
  body_rates: all

controller:
  vehicle:
    mass_kg: 1.121
    gravity_mps2: 9.8
    hover_thrust_norm: 0.4994
    # How the thrust answers a setpoint: delay from the state it answers to
    # the motors acting on it, then the motors' first-order lag (s). One
    # model for the applied-control reconstruction and the mass estimate.
    thrust:
      delay_s: 0.01
      time_constant_s: 0.0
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
  # Online mass estimation (core/src/mass.rs, docs/payload.md). The paper vehicle
  # has ideal motors; a setpoint acts one state period (10 ms at 100 Hz)
  # after its state in the bundled SITL's lockstep (vehicle.thrust.delay_s;
  # a few ms free-running or on a UART). No gusts: a small disturbance term, so that a
  # payload step is found within a few samples.
  mass_estimator:
    enabled: true
    disturbance_accel_std_mps2: 0.05
    disturbance_time_s: 1.0
  # Mass-change detection, which starts re-learning (core/src/change_detect.rs).
  mass_change:
    enabled: true
    rel_threshold: 0.10
    confirm_s: 2.0
