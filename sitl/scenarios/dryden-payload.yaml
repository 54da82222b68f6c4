# dryden.yaml with a payload: the true mass x1.2 at 60 s (1.345 kg), back
# to nominal at 120 s, in the same Dryden air.
name: dryden-payload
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
  # Four 10-inch props.
  prop_disc_area_m2: 0.2
wind:
  constant_ned_mps: [-4.243, -4.243, 0.0]
  profile:
    kind: square_root
    full_altitude_m: 6.096
  dryden:
    wind_at_6m_mps: 6.0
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
    mass_scale: 1.2
  - at_s: 120
    mass_scale: 1.0
