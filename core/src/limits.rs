//! Upper bounds on every duration, mass, count, rate and magnitude of the
//! configuration (and of the checkpoint): far beyond any vehicle this
//! daemon can fly, so that a typo (grams for kilograms, a stray exponent)
//! is refused instead of flown. The reasons are in docs/daemon.md,
//! "Limits".

/// Longest duration anywhere (mission length, periods, windows of
/// time): one day, s. A battery multirotor flies under an hour; a
/// tethered one is still serviced daily.
pub const MAX_DURATION_S: f64 = 86_400.0;
/// Heaviest vehicle, kg: the largest (agricultural) multirotors stay
/// below 100 kg take-off mass; 1121 (grams typed as kg) is refused.
pub const MAX_MASS_KG: f64 = 100.0;
/// Highest rate, Hz: no autopilot streams state to a companion faster.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// Largest distance (reference positions, radii, error bounds), m.
pub const MAX_DISTANCE_M: f64 = 10_000.0;
/// Largest speed, m/s.
pub const MAX_SPEED_MPS: f64 = 100.0;
/// Largest acceleration, m/s^2 (10 g).
pub const MAX_ACCEL_MPS2: f64 = 100.0;
/// Largest force, N: about the weight of the heaviest vehicle.
pub const MAX_FORCE_N: f64 = 1_000.0;
/// Largest linear feedback gain, N/m and N/(m/s): 1 m of error would
/// ask for a force the size of the heaviest vehicle's weight.
pub const MAX_GAIN: f64 = 1_000.0;
/// Largest cost weight q_position, q_velocity, r (only their ratios
/// shape the optimum; beyond this they only lose precision).
pub const MAX_COST_WEIGHT: f64 = 1e6;
/// Longest learning window, s (10 x the paper's 100 s): the sample
/// buffer is sized for it at 250 Hz (~42 MB at 1000 s).
pub const MAX_LEARNING_WINDOW_S: f64 = 1_000.0;
/// Most policy iterations per solve (the paper's converge in < 10).
pub const MAX_POLICY_ITERATIONS: usize = 1_000;
/// Most consecutive solves / samples / states any counter asks for.
pub const MAX_CONSECUTIVE: usize = 1_000;
/// Most waypoints of a `waypoints` reference.
pub const MAX_WAYPOINTS: usize = 1_000;
