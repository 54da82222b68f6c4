# Realistic vehicle in gusty air: 2 m/s mean wind from the south-west
# (blowing north-east) with 1.5 m/s gusts, a 4 m/s squall blowing north from
# 60 s to 90 s.
name: gusts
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
  constant_ned_mps: [1.4, 1.4, 0.0]
  gusts:
    sigma_ned_mps: [1.5, 1.5, 0.3]
    time_constant_s: 1.5
noise:
  position_m: 0.01
  velocity_mps: 0.02
  attitude_rad: 0.005
  rate_radps: 0.03
  accel_mps2: 0.5
initial:
  airborne: true
  position_ned_m: [0.0, 1.0, -0.5]
events:
  - at_s: 60
    wind_ned_mps: [4.0, 0.0, 0.0]
  - at_s: 90
    wind_ned_mps: [1.4, 1.4, 0.0]
