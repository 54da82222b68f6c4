# turbulence.yaml with a payload of 30 %: the true mass x1.3 at 60 s (1.457 kg),
# back to nominal at 120 s (-23 %). What the estimator must find in this air
# (within 3 s), and re-learn for, while the air alone raises nothing.
name: turbulence-payload-30
vehicle:
  mass_kg: 1.121
  inertia_diag_kgm2: [0.01, 0.0082, 0.0148]
  max_thrust_n: 22.0
  gravity_mps2: 9.80665
motors:
  model: first_order
  time_constant_s: 0.05
aero:
  drag_n_per_mps: 0.3
  angular_damping_nm_per_radps: 0.025
  prop_disc_area_m2: 0.2
wind:
  constant_ned_mps: [-4.243, -4.243, 0.0]
  turbulence_mps: 2.0
  # ArduCopter's default profile (SIM_WIND_T 0, SIM_WIND_T_ALT 60): at 3 m
  # the 6 m/s wind blows sqrt(3 / 60) x 6 = 1.3 m/s.
  profile:
    kind: square_root
    full_altitude_m: 60.0
noise:
  position_m: 0.01
  velocity_mps: 0.02
  attitude_rad: 0.005
  rate_radps: 0.03
  accel_mps2: 0.5
initial:
  airborne: true
  position_ned_m: [0.0, 1.0, -3.0]
events:
  - at_s: 60
    mass_scale: 1.3
  - at_s: 120
    mass_scale: 1.0
