# turbulence.yaml with a vehicle 40 % heavier than its parameters say from
# the start (a guessed mass, MPC_THR_HOVER left at its default): the
# config mass is 40 % off. It must cost one learning window at most, and
# never a re-learning after the switch.
name: turbulence-heavy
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
  - at_s: 0.0
    mass_scale: 1.4
