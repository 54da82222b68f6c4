# A vehicle like PX4 SIH (sitl/scenarios/px4-sih.yaml), airborne, with a
# state estimate like PX4's EKF2 on SIH: white noise, and a velocity that
# disagrees with the rate of the position by a constant offset (measured on
# PX4 SIH over learning windows: 0.05-0.3 m/s per axis). With
# config/px4.yaml's controller.velocity_offset off, the stiff learned policy
# settles K_v / K_p x offset away from the reference and the quadratic actor
# terms grow; tests/learning_velocity_offset.rs flies both.
name: velocity-offset
vehicle:
  mass_kg: 1.0
  inertia_diag_kgm2: [0.025, 0.025, 0.03]
  max_thrust_n: 20.0
  gravity_mps2: 9.80665
motors:
  model: first_order
  time_constant_s: 0.05
aero:
  drag_n_per_mps: 0.1
  angular_damping_nm_per_radps: 0.01
attitude_control:
  kp: 6.0
  kd: 1.2
noise:
  position_m: 0.01
  velocity_mps: 0.02
  attitude_rad: 0.005
  rate_radps: 0.03
  accel_mps2: 0.5
  velocity_offset_ned_mps: [0.05, 0.15, -0.12]
initial:
  airborne: true
  position_ned_m: [0.0, 0.0, -2.5]
