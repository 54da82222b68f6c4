# The paper's vehicle with the realism a test engineer expects, at PX4 SIH-like
# values: first-order motor lag 0.05 s, linear drag ~1 N/(m/s) per kg, angular
# damping 0.025 N m/(rad/s), light wind with gusts, noise on every published
# state (EKF-output level for position/velocity/attitude, raw IMU level for
# the gyro and accelerometer).
name: realistic
vehicle:
  mass_kg: 1.121
  inertia_diag_kgm2: [0.01, 0.0082, 0.0148]
  max_thrust_n: 22.0
  gravity_mps2: 9.80665
motors:
  model: first_order
  time_constant_s: 0.05
aero:
  drag_n_per_mps: 1.1
  angular_damping_nm_per_radps: 0.025
wind:
  constant_ned_mps: [0.5, 0.3, 0.0]
  gusts:
    sigma_ned_mps: [0.3, 0.3, 0.1]
    time_constant_s: 2.0
noise:
  position_m: 0.01
  velocity_mps: 0.02
  attitude_rad: 0.005
  rate_radps: 0.03
  accel_mps2: 0.5
initial:
  airborne: true
  position_ned_m: [0.0, 1.0, -0.5]
