# The paper's vehicle picks up a payload: true mass +30% at 150 s (1.457 kg),
# back to nominal at 300 s. MPC_THR_HOVER stays at the nominal value (as on a
# real PX4 whose parameter was tuned empty), so the companion must notice.
name: payload
vehicle:
  mass_kg: 1.121
  inertia_diag_kgm2: [0.01, 0.0082, 0.0148]
  max_thrust_n: 22.0
  gravity_mps2: 9.8
initial:
  airborne: true
  position_ned_m: [0.0, 1.0, -0.5]
events:
  - at_s: 150
    mass_scale: 1.3
  - at_s: 300
    mass_scale: 1.0
