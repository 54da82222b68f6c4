# Outdoor air with Dryden turbulence (MIL-F-8785C low altitude, as MATLAB's
# Dryden block and PX4/ArduPilot-style simulators have it): 6 m/s at 20 ft
# (6.1 m) from the north-east, weakening toward the ground as ArduCopter's
# square-root profile (SIM_WIND_T 0) with its full speed at 6.1 m: 4.2 m/s
# at the 3 m flown. Dryden turbulence for W20 = 6 m/s (below MIL-F-8785C's
# "light", 15 kt): at the 10 ft floor sigma_w 0.6 m/s, sigma_u = sigma_v
# 1.18 m/s, L_w 3.0 m, L_u = L_v 23 m, carried past at about 4.2 m/s (time
# scales 0.7 s vertical, 5.5 s along the wind). Slower, larger eddies than
# turbulence.yaml's (ArduPilot's 2 m/s at 41 ms). The rotors lose thrust
# to the air flowing into them as in turbulence.yaml. Constant mass: any
# mass step or re-learning here is the air's doing.
name: dryden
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
