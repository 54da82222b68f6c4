# The paper's case (Section 4): m = 1.121 kg, J = diag(0.01, 0.0082, 0.0148),
# g = 9.8, ideal actuators, no drag, no wind, no noise, attitude gains kp 4, kd 0.5.
# Starts airborne at the figure-8 (52) start p_d(0) = [1, 0, 0.5] (paper z-up,
# ENU) = NED (0, 1, -0.5), level, attitude target preset to hover thrust.
name: paper
vehicle:
  mass_kg: 1.121
  inertia_diag_kgm2: [0.01, 0.0082, 0.0148]
  # The paper gives no thrust limit; thrust-to-weight 2 (MPC_THR_HOVER = 0.4994).
  max_thrust_n: 22.0
  gravity_mps2: 9.8
motors:
  model: ideal
attitude_control:
  kp: 4.0
  kd: 0.5
physics:
  rate_hz: 1000
initial:
  airborne: true
  position_ned_m: [0.0, 1.0, -0.5]
  yaw_rad: 0.0
