# A vehicle like PX4 SITL's SIH quadrotor (airframe 10040_sihsim_quadx) at its
# defaults: SIH_MASS 1.0 kg, SIH_T_MAX 5 N per rotor (20 N total, so
# MPC_THR_HOVER 0.49), SIH_IXX/IYY 0.025, SIH_IZZ 0.03 kg m^2, on the ground
# at PX4's Zurich home, disarmed. The conformance test flies it beside the real
# PX4 SIH (sitl/tests/conformance.rs).
name: px4-sih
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
initial:
  airborne: false
  position_ned_m: [0.0, 0.0, 0.0]
