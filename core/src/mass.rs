//! Online mass / hover-thrust estimator for the vertical dynamics.
//!
//! The outer loop needs the vehicle's mass in (12) (`u_f = m_hat |u_c + g e3 + ..|`):
//! with a wrong mass the gravity bias makes the vehicle sag and breaks the
//! z-axis regression (a 30 % error sags the vehicle ~3.3 m: docs/payload.md).
//! Under the linear thrust model of docs/payload.md, "Thrust model",
//!
//! ```text
//! thrust_n = thrust_norm * m_nominal * g / hover_thrust_nominal
//! ```
//!
//! so the thrust per unit mass is `g * thrust_norm / hover_thrust` with
//! `hover_thrust = hover_thrust_nominal * m / m_nominal` the normalised thrust
//! that holds the *actual* mass. Estimating the mass is estimating the hover
//! thrust.
//!
//! # Filter
//!
//! A scalar Kalman filter on the **inverse** hover thrust `x = 1 / hover_thrust`
//! (random walk), in which the measurement is exactly linear (no EKF
//! linearisation, unlike PX4's `mc_hover_thrust_estimator`, which is the anchor):
//!
//! * IMU: the specific force rotated to NED, vertical (up) component,
//!   `y = -(R(q) f_frd)_z + c_drag v_up`, measures `y = g cos(tilt) T_motor x`.
//!   The vertical projection, not the thrust axis, because the drag of a
//!   horizontal wind is horizontal: on the thrust axis of a vehicle leaning
//!   into a 2 m/s wind it would bias the estimate by several per cent.
//! * Velocity (fused with the IMU, or alone without one): the vertical
//!   velocity increment over a short window, `y = dv_up/dt + g + c_drag v_up`,
//!   measures `y = g * mean(cos(tilt) * T_motor) * x`.
//!
//! `T_motor` is the commanded thrust passed through a first-order motor lag
//! model (exact zero-order-hold discretisation), so commanded thrust and
//! measured acceleration are aligned in time.
//!
//! Beyond the anchor:
//!
//! * gusts are modelled: a correlated vertical disturbance (std
//!   `disturbance_accel_std_mps2`, correlation `disturbance_time_s`) enters
//!   each sample's variance as its white equivalent `sigma^2 2 tau / dt`, so
//!   neither the gain nor the step detector grows arbitrarily eager at high
//!   rates with a quiet IMU (an accelerometer cannot tell a gust from mass);
//! * adaptive white measurement noise per source (innovation variance, each
//!   sample clipped at the gate so that a step cannot inflate it);
//! * a sigma gate on outliers;
//! * a two-sided CUSUM (log-likelihood ratio for a relative hover-thrust
//!   step of `step_min_rel`) on the innovations; when it fires, a
//!   generalised-likelihood-ratio split of a short history finds the change
//!   time and the state is re-estimated by least squares on the samples after
//!   it, so re-convergence uses all post-step data and no pre-step sample;
//! * a step undone within `transient_max_s` was a gust: the estimate before
//!   it is restored.
//! * a step to a heavier vehicle may be made to wait longer and stand
//!   further out (`step_confirm_increase_s`, `step_significance_increase_sigma`,
//!   a second re-fit at `step_reconfirm_increase_s`) than one to a lighter
//!   vehicle: the rotors' inflow loss is one-sided, so turbulence can mimic
//!   a payload picked up for a second or two, never one dropped.
//!
//! Nothing is estimated on the ground; on take-off the covariance is
//! re-opened (payloads are usually changed on the ground).
//!
//! Pure and clock-free: time is the `time_us` argument.

use std::collections::VecDeque;

use crate::thrust::ThrustResponse;
use irl_range::Range;

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A configuration value is out of its valid range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("controller.mass_estimator.{key}: {reason}")]
pub struct MassConfigError {
    /// The offending key (relative to `controller.mass_estimator`).
    pub key: &'static str,
    /// Why it is refused.
    pub reason: String,
}

/// Tuning of the mass estimator (`controller.mass_estimator` in the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MassEstimatorConfig {
    /// Run the estimator. When false the nominal mass is reported unchanged.
    pub enabled: bool,
    /// Prior standard deviation of the hover thrust (normalised thrust, 0..1),
    /// also used to re-open the covariance on take-off.
    pub hover_thrust_prior_std: f64,
    /// Random-walk process noise of the hover thrust (normalised thrust per
    /// sqrt(second)): how fast battery sag etc. may move it between steps.
    pub hover_thrust_process_noise: f64,
    /// Initial standard deviation of the IMU acceleration measurement (m/s^2).
    pub accel_noise_std_mps2: f64,
    /// Lower bound of the adapted measurement noise (m/s^2).
    pub accel_noise_min_mps2: f64,
    /// Upper bound of the adapted measurement noise (m/s^2).
    pub accel_noise_max_mps2: f64,
    /// Time constant of the measurement-noise adaptation (s); 0 disables it.
    pub noise_adapt_time_s: f64,
    /// Samples whose innovation exceeds this many standard deviations do not
    /// update the state (they still feed the step detector, clipped).
    pub gate_sigma: f64,
    /// Smallest relative hover-thrust (= mass) step the CUSUM is tuned for
    /// (dimensionless, e.g. 0.1 = 10 %).
    pub step_min_rel: f64,
    /// Standard deviation of slow disturbance accelerations (gusts: force /
    /// mass, m/s^2) added to the innovation variance in the step detector
    /// only, so that its sensitivity does not grow without bound with the
    /// sample rate and a quiet IMU (the noise the filter averages is white,
    /// gusts are not).
    pub disturbance_accel_std_mps2: f64,
    /// Correlation time of those disturbances (s).
    pub disturbance_time_s: f64,
    /// Fit the disturbance to the flight: the IMU innovations' spectral
    /// density at zero frequency (what a correlated disturbance adds to an
    /// average of samples) is estimated from block means of
    /// `disturbance_block_s`, averaged over this time (s), and used where
    /// larger than the configured model (`disturbance_accel_std_mps2`,
    /// `disturbance_time_s`). Turbulence whose samples are correlated (a
    /// 41 ms correlation time at 100 Hz) then widens the step tests by what
    /// it really is, instead of raising a "mass step" every few seconds.
    /// 0 = the configured model only.
    pub disturbance_fit_time_s: f64,
    /// Block length of that fit (s): several correlation times of the
    /// turbulence, a fraction of the time a step test may take.
    pub disturbance_block_s: f64,
    /// CUSUM alarm threshold (log-likelihood ratio, dimensionless). Larger
    /// means fewer false re-convergences and a slower reaction.
    pub step_threshold: f64,
    /// Jump test beside the CUSUM: an alarm when the mean innovation of the
    /// last `jump_samples` IMU samples exceeds this many of its standard
    /// deviations, the gust counted as a bias that does not average out over
    /// so short a window (sigma), so a large step is found in a few samples
    /// even where the gust model makes the CUSUM slow. 0 disables it.
    pub jump_sigma: f64,
    /// Window of the jump test (IMU samples).
    pub jump_samples: usize,
    /// Longest history used to re-estimate after a step (s).
    pub step_lookback_s: f64,
    /// Persistence before a step is believed (s): after an alarm the
    /// re-fit waits until this much flight since the change is in, so a
    /// burst of turbulence (tens of ms of lost thrust) is judged on what
    /// followed it, not on itself. 0 = re-fit at the alarm. At most
    /// `step_lookback_s`.
    pub step_confirm_s: f64,
    /// A re-fitted step is believed only if it is also this many of its own
    /// standard deviations (the least squares' under the fitted
    /// disturbance) from the estimate: a second of turbulent flight has a
    /// spread of its own. 0 = the size test (`step_min_rel` / 2) alone.
    pub step_significance_sigma: f64,
    /// Persistence before a step to a *heavier* vehicle is believed (s);
    /// 0 = `step_confirm_s`. The rotors' inflow loss is one-sided (a
    /// downdraft or a climb through the air costs thrust, an updraft gives
    /// none back), so the air can make a vehicle look heavier for seconds,
    /// never lighter: a lighter vehicle is believed after `step_confirm_s`,
    /// a heavier one only once it has outlasted such a loss. At most
    /// `step_lookback_s`.
    pub step_confirm_increase_s: f64,
    /// Significance of a step to a heavier vehicle (sigma, as
    /// `step_significance_sigma`, over its `step_confirm_increase_s`);
    /// 0 = `step_significance_sigma`. The tail of the one-sided loss is
    /// heavier than the Gaussian the fitted density stands for.
    pub step_significance_increase_sigma: f64,
    /// A heavier step not believed at `step_confirm_increase_s` is re-fitted
    /// once more this long (s) after its change, on all the flight since,
    /// before it is dropped: a small payload stands out of the air's
    /// loss only over a longer window. 0 = no second re-fit. At most
    /// `step_lookback_s`.
    pub step_reconfirm_increase_s: f64,
    /// A step that is undone (back to within `step_min_rel / 2` of the
    /// estimate before it) within this time (s) was a transient force (a
    /// gust): the estimate before it is restored. 0 disables.
    pub transient_max_s: f64,
    /// Linear drag along the thrust axis / vertical, as acceleration per
    /// velocity (1/s); 0 = ignore drag.
    pub drag_per_s: f64,
    /// Below this commanded thrust (normalised) the motors may be saturated
    /// low: samples are skipped.
    pub thrust_min_norm: f64,
    /// Above this commanded thrust (normalised) the motors may be saturated
    /// high: samples are skipped.
    pub thrust_max_norm: f64,
    /// Samples at a larger tilt (deg) are skipped.
    pub max_tilt_deg: f64,
    /// Fuse the velocity-difference measurement in addition to the IMU (it is
    /// always used when no specific force is given).
    pub fuse_velocity: bool,
    /// Window of the velocity-difference measurement (s).
    pub velocity_window_s: f64,
    /// A gap between updates longer than this (s) restarts the timing state.
    pub max_dt_s: f64,
    /// Lower bound of the estimated mass as a fraction of the nominal mass.
    pub mass_ratio_min: f64,
    /// Upper bound of the estimated mass as a fraction of the nominal mass.
    pub mass_ratio_max: f64,
    /// Re-open the covariance (to `hover_thrust_prior_std`) on every take-off.
    pub reset_on_takeoff: bool,
}

impl Default for MassEstimatorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            hover_thrust_prior_std: 0.1,
            hover_thrust_process_noise: 0.0003,
            accel_noise_std_mps2: 1.0,
            accel_noise_min_mps2: 0.05,
            accel_noise_max_mps2: 5.0,
            noise_adapt_time_s: 5.0,
            gate_sigma: 3.0,
            step_min_rel: 0.15,
            disturbance_accel_std_mps2: 0.2,
            disturbance_time_s: 1.0,
            disturbance_fit_time_s: 0.0,
            disturbance_block_s: 0.5,
            step_threshold: 8.0,
            jump_sigma: 5.0,
            jump_samples: 4,
            step_lookback_s: 3.0,
            step_confirm_s: 0.0,
            step_significance_sigma: 0.0,
            step_confirm_increase_s: 0.0,
            step_significance_increase_sigma: 0.0,
            step_reconfirm_increase_s: 0.0,
            transient_max_s: 3.0,
            drag_per_s: 0.0,
            thrust_min_norm: 0.05,
            thrust_max_norm: 0.95,
            max_tilt_deg: 45.0,
            fuse_velocity: true,
            velocity_window_s: 0.1,
            max_dt_s: 0.25,
            mass_ratio_min: 0.5,
            mass_ratio_max: 2.0,
            reset_on_takeoff: true,
        }
    }
}

/// `x` in `range` (`unit` for the message), else the key and Range's reason.
fn check(range: Range, key: &'static str, x: f64, unit: &str) -> Result<(), MassConfigError> {
    range.check(key, x, unit).map_err(|e| MassConfigError {
        key,
        reason: e.reason,
    })
}

/// A relation between two keys (not a range of one number).
fn relate(ok: bool, key: &'static str, reason: impl Into<String>) -> Result<(), MassConfigError> {
    if ok {
        Ok(())
    } else {
        Err(MassConfigError {
            key,
            reason: reason.into(),
        })
    }
}

impl MassEstimatorConfig {
    /// Refuse values that would make the filter meaningless, naming the key.
    pub fn validate(&self) -> Result<(), MassConfigError> {
        let unit = Range::closed(0.0, 1.0);
        let hour = Range::closed(0.0, 3600.0);
        check(
            Range::positive().below(1.0),
            "hover_thrust_prior_std",
            self.hover_thrust_prior_std,
            "",
        )?;
        check(
            unit,
            "hover_thrust_process_noise",
            self.hover_thrust_process_noise,
            "",
        )?;
        check(
            Range::positive().at_most(100.0),
            "accel_noise_min_mps2",
            self.accel_noise_min_mps2,
            "m/s^2",
        )?;
        check(
            Range::positive().at_most(100.0),
            "accel_noise_max_mps2",
            self.accel_noise_max_mps2,
            "m/s^2",
        )?;
        relate(
            self.accel_noise_max_mps2 >= self.accel_noise_min_mps2,
            "accel_noise_max_mps2",
            format!(
                "must be at least accel_noise_min_mps2 = {} m/s^2, got {}",
                self.accel_noise_min_mps2, self.accel_noise_max_mps2
            ),
        )?;
        relate(
            self.accel_noise_std_mps2 >= self.accel_noise_min_mps2
                && self.accel_noise_std_mps2 <= self.accel_noise_max_mps2,
            "accel_noise_std_mps2",
            format!(
                "must lie in [accel_noise_min_mps2, accel_noise_max_mps2] = [{}, {}] m/s^2, got {}",
                self.accel_noise_min_mps2, self.accel_noise_max_mps2, self.accel_noise_std_mps2
            ),
        )?;
        check(hour, "noise_adapt_time_s", self.noise_adapt_time_s, "s")?;
        check(
            Range::closed(1.0, 1000.0),
            "gate_sigma",
            self.gate_sigma,
            "",
        )?;
        check(
            Range::positive().below(0.5),
            "step_min_rel",
            self.step_min_rel,
            "",
        )?;
        check(
            Range::closed(0.0, 100.0),
            "disturbance_accel_std_mps2",
            self.disturbance_accel_std_mps2,
            "m/s^2",
        )?;
        check(
            Range::positive().at_most(3600.0),
            "disturbance_time_s",
            self.disturbance_time_s,
            "s",
        )?;
        check(
            hour,
            "disturbance_fit_time_s",
            self.disturbance_fit_time_s,
            "s",
        )?;
        check(
            Range::closed(0.05, 10.0),
            "disturbance_block_s",
            self.disturbance_block_s,
            "s",
        )?;
        check(
            Range::positive().at_most(1e6),
            "step_threshold",
            self.step_threshold,
            "",
        )?;
        // 0 = off.
        check(
            Range::closed(0.0, 1000.0),
            "jump_sigma",
            self.jump_sigma,
            "",
        )?;
        irl_range::check_count("jump_samples", self.jump_samples, 1, 50).map_err(|e| {
            MassConfigError {
                key: "jump_samples",
                reason: e.reason,
            }
        })?;
        check(
            Range::positive().at_most(30.0),
            "step_lookback_s",
            self.step_lookback_s,
            "s",
        )?;
        check(hour, "transient_max_s", self.transient_max_s, "s")?;
        check(
            Range::closed(0.0, 100.0),
            "step_significance_sigma",
            self.step_significance_sigma,
            "",
        )?;
        check(
            Range::closed(0.0, self.step_lookback_s),
            "step_confirm_s",
            self.step_confirm_s,
            "s",
        )?;
        check(
            Range::closed(0.0, self.step_lookback_s),
            "step_confirm_increase_s",
            self.step_confirm_increase_s,
            "s",
        )?;
        check(
            Range::closed(0.0, self.step_lookback_s),
            "step_reconfirm_increase_s",
            self.step_reconfirm_increase_s,
            "s",
        )?;
        check(
            Range::closed(0.0, 100.0),
            "step_significance_increase_sigma",
            self.step_significance_increase_sigma,
            "",
        )?;
        check(
            Range::closed(0.0, 100.0),
            "drag_per_s",
            self.drag_per_s,
            "1/s",
        )?;
        check(
            Range::at_least(0.0).below(1.0),
            "thrust_min_norm",
            self.thrust_min_norm,
            "",
        )?;
        check(
            Range::positive().at_most(1.0),
            "thrust_max_norm",
            self.thrust_max_norm,
            "",
        )?;
        relate(
            self.thrust_max_norm > self.thrust_min_norm,
            "thrust_max_norm",
            format!(
                "must exceed thrust_min_norm = {}, got {}",
                self.thrust_min_norm, self.thrust_max_norm
            ),
        )?;
        check(
            Range::positive().below(90.0),
            "max_tilt_deg",
            self.max_tilt_deg,
            "deg",
        )?;
        check(
            Range::positive().at_most(2.0),
            "velocity_window_s",
            self.velocity_window_s,
            "s",
        )?;
        check(
            Range::positive().at_most(60.0),
            "max_dt_s",
            self.max_dt_s,
            "s",
        )?;
        check(
            Range::positive().below(1.0),
            "mass_ratio_min",
            self.mass_ratio_min,
            "",
        )?;
        check(
            Range::above(1.0).at_most(10.0),
            "mass_ratio_max",
            self.mass_ratio_max,
            "",
        )
    }
}

/// Bad arguments to [`MassEstimator::new`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MassEstimatorError {
    /// The configuration failed [`MassEstimatorConfig::validate`].
    #[error(transparent)]
    Config(#[from] MassConfigError),
    /// A physical parameter is out of range.
    #[error("mass estimator: {name} must be {expected}, got {value}")]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// The valid range (`> 0`, `in (0, 1)`).
        expected: String,
        /// The value given.
        value: f64,
    },
}

/// Why a sample did not update the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SkipReason {
    /// The estimator is disabled in the configuration.
    Disabled,
    /// On the ground: nothing is estimated.
    NotAirborne,
    /// An input was NaN or infinite (the sample is dropped and counted).
    NonFinite,
    /// First sample, time going backwards, or a gap longer than `max_dt_s`.
    TimeGap,
    /// Tilt above `max_tilt_deg`.
    Tilt,
    /// Commanded thrust outside `[thrust_min_norm, thrust_max_norm]`.
    ThrustSaturated,
    /// Velocity fallback: the difference window is still filling.
    Accumulating,
}

/// What happened to a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum SampleStatus {
    /// The sample updated the estimate.
    Used,
    /// The innovation exceeded `gate_sigma`: rejected as an outlier (it still
    /// fed the step detector).
    Gated,
    /// No measurement update this time.
    Skipped(SkipReason),
}

/// Which measurement produced the innovation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeasurementSource {
    /// IMU specific force along the thrust axis.
    Imu,
    /// Differentiated vertical velocity.
    Velocity,
}

/// Result of one [`MassEstimator::update`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MassUpdate {
    /// Vehicle time of the sample (us).
    pub time_us: u64,
    /// Estimated mass (kg), to use in (12).
    pub mass_kg: f64,
    /// One-sigma uncertainty of `mass_kg` (kg).
    pub std_kg: f64,
    /// Estimated hover thrust for the actual mass (normalised, 0..1).
    pub hover_thrust_norm: f64,
    /// One-sigma uncertainty of `hover_thrust_norm`.
    pub hover_thrust_std: f64,
    /// Measurement innovation (m/s^2); 0 when no measurement was formed.
    pub innovation_mps2: f64,
    /// Innovation normalised by its predicted standard deviation (signed,
    /// dimensionless); 0 when no measurement was formed.
    pub innovation_test: f64,
    /// The adapted measurement noise of the source used (m/s^2).
    pub accel_noise_std_mps2: f64,
    /// CUSUM statistic for a mass increase (log-likelihood ratio).
    pub cusum_increase: f64,
    /// CUSUM statistic for a mass decrease (log-likelihood ratio).
    pub cusum_decrease: f64,
    /// A step was detected on this sample and the estimate was re-initialised.
    pub step_detected: bool,
    /// Measurement source of this sample, if one was formed.
    pub source: Option<MeasurementSource>,
    /// What happened to the sample.
    pub status: SampleStatus,
}

/// Counters for diagnostics (telemetry, tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MassEstimatorStats {
    /// Samples that updated the state.
    pub used: u64,
    /// Samples rejected by the gate.
    pub gated: u64,
    /// Samples with non-finite inputs (dropped).
    pub non_finite: u64,
    /// Steps detected (re-initialisations).
    pub steps: u64,
    /// CUSUM alarms whose re-estimate was within `step_min_rel / 2` of the
    /// current estimate (no re-initialisation).
    pub steps_rejected: u64,
    /// Steps undone within `transient_max_s` (gusts): estimate restored.
    pub transients: u64,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Sample {
    time_us: u64,
    /// Start of the interval the measurement covers (a velocity window).
    start_us: u64,
    h: f64,
    y: f64,
    r: f64,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct VelocityWindow {
    v_up_start_mps: f64,
    dt_s: f64,
    h_int: f64,
    v_up_int: f64,
}

impl VelocityWindow {
    /// An empty window starting at the current sample.
    fn starting_at(v_up_start_mps: f64) -> Self {
        Self {
            v_up_start_mps,
            dt_s: 0.0,
            h_int: 0.0,
            v_up_int: 0.0,
        }
    }
}

/// Blocks of the disturbance fit before a step is believed (with
/// `disturbance_fit_time_s` on): 2 s at the default 0.5 s block.
const FIT_BLOCKS_BEFORE_STEPS: u32 = 4;

/// Online mass / hover-thrust estimator. Serde so that a checkpoint keeps it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MassEstimator {
    cfg: MassEstimatorConfig,
    /// The vehicle's thrust response (`controller.vehicle.thrust`): its lag
    /// between the thrust acting and the thrust produced.
    thrust: ThrustResponse,
    nominal_mass_kg: f64,
    nominal_hover_thrust_norm: f64,
    gravity_mps2: f64,
    /// State: inverse hover thrust.
    x: f64,
    /// Its variance.
    p: f64,
    /// Adapted measurement variance, IMU source ((m/s^2)^2).
    r_imu: f64,
    /// Adapted measurement variance, velocity source ((m/s^2)^2).
    r_vel: f64,
    last_time_us: Option<u64>,
    motor_thrust_norm: Option<f64>,
    was_airborne: bool,
    ever_used: bool,
    vel_window: Option<VelocityWindow>,
    cusum_inc: f64,
    cusum_dec: f64,
    /// Time of the last sample at which each CUSUM was zero.
    cusum_inc_zero_us: u64,
    cusum_dec_zero_us: u64,
    history: VecDeque<Sample>,
    /// The last `jump_samples` IMU innovations (time_us, m/s^2).
    #[serde(default)]
    recent_imu_nu: VecDeque<(u64, f64)>,
    /// Change time of the last step re-initialisation (the split).
    #[serde(default)]
    step_change_us: Option<u64>,
    /// State before the last step re-initialisation: (x, p, time_us).
    pre_step: Option<(f64, f64, u64)>,
    /// The fitted disturbance: the IMU innovations' spectral density at
    /// zero frequency, (m/s^2)^2 s (None: no block yet).
    #[serde(default)]
    disturbance_psd: Option<f64>,
    /// The open block of that fit: (sum of innovation x span, span s).
    #[serde(default)]
    psd_block: (f64, f64),
    /// Blocks the fit has taken in (steps are believed from
    /// [`FIT_BLOCKS_BEFORE_STEPS`] on).
    #[serde(default)]
    psd_blocks: u32,
    /// An alarm waiting for `step_confirm_s` of flight since its change
    /// time (that time, us).
    #[serde(default)]
    alarm_since_us: Option<u64>,
    /// That alarm is for a heavier vehicle (its persistence is
    /// `step_confirm_increase_s`).
    #[serde(default)]
    alarm_increase: bool,
    /// That alarm was re-fitted once and not believed; it waits for
    /// `step_reconfirm_increase_s`.
    #[serde(default)]
    alarm_retest: bool,
    stats: MassEstimatorStats,
    last: MassUpdate,
}

impl MassEstimator {
    /// A new estimator whose prior is the nominal mass.
    ///
    /// `hover_thrust_norm` is the normalised thrust that holds `nominal_mass_kg`
    /// (PX4's `MPC_THR_HOVER`), `gravity_mps2` the local gravity; `thrust`
    /// the vehicle's thrust response, whose lag the estimator models (the
    /// caller feeds it the thrust acting after the response's delay).
    pub fn new(
        cfg: &MassEstimatorConfig,
        thrust: &ThrustResponse,
        nominal_mass_kg: f64,
        hover_thrust_norm: f64,
        gravity_mps2: f64,
    ) -> Result<Self, MassEstimatorError> {
        cfg.validate()?;
        let param = |name, range: Range, value: f64| {
            if range.contains(value) {
                Ok(())
            } else {
                Err(MassEstimatorError::Parameter {
                    name,
                    expected: range.to_string(),
                    value,
                })
            }
        };
        param("nominal_mass_kg", Range::positive(), nominal_mass_kg)?;
        param(
            "hover_thrust_norm",
            Range::positive().below(1.0),
            hover_thrust_norm,
        )?;
        param("gravity_mps2", Range::positive(), gravity_mps2)?;
        let mut est = Self {
            cfg: cfg.clone(),
            thrust: *thrust,
            nominal_mass_kg,
            nominal_hover_thrust_norm: hover_thrust_norm,
            gravity_mps2,
            x: 1.0 / hover_thrust_norm,
            p: 0.0,
            r_imu: cfg.accel_noise_std_mps2.powi(2),
            r_vel: cfg.accel_noise_std_mps2.powi(2),
            last_time_us: None,
            motor_thrust_norm: None,
            was_airborne: false,
            ever_used: false,
            vel_window: None,
            step_change_us: None,
            cusum_inc: 0.0,
            cusum_dec: 0.0,
            cusum_inc_zero_us: 0,
            cusum_dec_zero_us: 0,
            history: VecDeque::new(),
            recent_imu_nu: VecDeque::new(),
            pre_step: None,
            disturbance_psd: None,
            psd_block: (0.0, 0.0),
            psd_blocks: 0,
            alarm_since_us: None,
            alarm_increase: false,
            alarm_retest: false,
            stats: MassEstimatorStats::default(),
            last: MassUpdate {
                time_us: 0,
                mass_kg: nominal_mass_kg,
                std_kg: 0.0,
                hover_thrust_norm,
                hover_thrust_std: 0.0,
                innovation_mps2: 0.0,
                innovation_test: 0.0,
                accel_noise_std_mps2: cfg.accel_noise_std_mps2,
                cusum_increase: 0.0,
                cusum_decrease: 0.0,
                step_detected: false,
                source: None,
                status: SampleStatus::Skipped(SkipReason::NotAirborne),
            },
        };
        est.p = est.prior_var_x();
        est.last = est.report(0, None, 0.0, 0.0, false, est.last.status);
        Ok(est)
    }

    /// The nominal (configured) mass (kg).
    pub fn nominal_mass_kg(&self) -> f64 {
        self.nominal_mass_kg
    }

    /// The hover thrust that holds the nominal mass (normalised).
    pub fn nominal_hover_thrust_norm(&self) -> f64 {
        self.nominal_hover_thrust_norm
    }

    /// The latest result (also before the first update).
    pub fn last(&self) -> &MassUpdate {
        &self.last
    }

    /// Diagnostic counters.
    pub fn stats(&self) -> MassEstimatorStats {
        self.stats
    }

    /// The vehicle reported its hover thrust for the nominal mass (e.g.
    /// `MPC_THR_HOVER`). Changes the thrust model; before the first used
    /// sample it also moves the prior there. Out-of-range values are ignored
    /// (returns false).
    pub fn set_nominal_hover_thrust_norm(&mut self, hover_thrust_norm: f64) -> bool {
        if !Range::positive().below(1.0).contains(hover_thrust_norm) {
            return false;
        }
        if !self.ever_used {
            self.nominal_hover_thrust_norm = hover_thrust_norm;
            self.x = 1.0 / hover_thrust_norm;
            self.p = self.prior_var_x();
        } else {
            // The state is the physical hover thrust: keep it, only the mass
            // conversion (hover thrust of the nominal mass) changes.
            self.nominal_hover_thrust_norm = hover_thrust_norm;
            self.x = self.x.clamp(self.x_min(), self.x_max());
        }
        self.last = self.report(self.last.time_us, None, 0.0, 0.0, false, self.last.status);
        true
    }

    fn prior_var_x(&self) -> f64 {
        // x = 1/T: sigma_x = sigma_T / T^2.
        let t = 1.0 / self.x;
        (self.cfg.hover_thrust_prior_std / (t * t)).powi(2)
    }

    fn ht_bounds(&self) -> (f64, f64) {
        let lo = (self.nominal_hover_thrust_norm * self.cfg.mass_ratio_min).max(1e-3);
        let hi = (self.nominal_hover_thrust_norm * self.cfg.mass_ratio_max)
            .min(self.cfg.thrust_max_norm);
        (lo, hi.max(lo))
    }

    fn x_min(&self) -> f64 {
        1.0 / self.ht_bounds().1
    }

    fn x_max(&self) -> f64 {
        1.0 / self.ht_bounds().0
    }

    fn report(
        &self,
        time_us: u64,
        source: Option<MeasurementSource>,
        innovation_mps2: f64,
        innovation_test: f64,
        step_detected: bool,
        status: SampleStatus,
    ) -> MassUpdate {
        let ht = 1.0 / self.x;
        let ht_std = self.p.max(0.0).sqrt() * ht * ht;
        let scale = self.nominal_mass_kg / self.nominal_hover_thrust_norm;
        let r = match source {
            Some(MeasurementSource::Velocity) => self.r_vel,
            _ => self.r_imu,
        };
        MassUpdate {
            time_us,
            mass_kg: ht * scale,
            std_kg: ht_std * scale,
            hover_thrust_norm: ht,
            hover_thrust_std: ht_std,
            innovation_mps2,
            innovation_test,
            accel_noise_std_mps2: r.sqrt(),
            cusum_increase: self.cusum_inc,
            cusum_decrease: self.cusum_dec,
            step_detected,
            source,
            status,
        }
    }

    fn skip(&mut self, time_us: u64, reason: SkipReason) -> MassUpdate {
        self.last = self.report(
            time_us,
            None,
            0.0,
            0.0,
            false,
            SampleStatus::Skipped(reason),
        );
        self.last
    }

    fn reset_detector(&mut self, time_us: u64) {
        self.cusum_inc = 0.0;
        self.cusum_dec = 0.0;
        self.cusum_inc_zero_us = time_us;
        self.cusum_dec_zero_us = time_us;
        self.history.clear();
        self.recent_imu_nu.clear();
        self.alarm_since_us = None;
    }

    /// One state update; call once per vehicle state.
    ///
    /// * `time_us`: vehicle time of the state (us, monotonic).
    /// * `thrust_norm_applied`: the normalised collective thrust the vehicle
    ///   has been commanded since the previous update (the last setpoint
    ///   sent, held until now).
    /// * `q_ned_frd`: attitude, FRD body -> NED.
    /// * `specific_force_frd_mps2`: IMU specific force in FRD (m/s^2; about
    ///   (0, 0, -g) in hover), or `None` to use the velocity fallback.
    /// * `vel_ned_mps`: velocity in NED (m/s).
    /// * `airborne`: false on the ground (nothing is estimated then).
    pub fn update(
        &mut self,
        time_us: u64,
        thrust_norm_applied: f64,
        q_ned_frd: UnitQuaternion<f64>,
        specific_force_frd_mps2: Option<Vector3<f64>>,
        vel_ned_mps: Vector3<f64>,
        airborne: bool,
    ) -> MassUpdate {
        if !self.cfg.enabled {
            return self.skip(time_us, SkipReason::Disabled);
        }
        if !Self::inputs_finite(
            thrust_norm_applied,
            &q_ned_frd,
            &specific_force_frd_mps2,
            &vel_ned_mps,
        ) {
            self.stats.non_finite += 1;
            // Drop the sample, keep timing: the next good sample sees a longer dt.
            return self.skip(time_us, SkipReason::NonFinite);
        }

        // Timing and the motor-lag model of the thrust actually produced.
        let dt_s = match self.last_time_us {
            Some(t0) if time_us > t0 => (time_us - t0) as f64 * 1e-6,
            _ => f64::INFINITY,
        };
        self.last_time_us = Some(time_us);
        if dt_s > self.cfg.max_dt_s {
            self.motor_thrust_norm = Some(thrust_norm_applied);
            self.vel_window = None;
            self.was_airborne = airborne;
            return self.skip(time_us, SkipReason::TimeGap);
        }
        let (motor_now, motor_avg) = self.motor_lag(thrust_norm_applied, dt_s);

        // Random walk of the hover thrust, mapped to x = 1/T (sigma_x = sigma_T x^2).
        let q_x = (self.cfg.hover_thrust_process_noise * self.x * self.x).powi(2);
        self.p += q_x * dt_s;

        if let Some(skipped) = self.ground_or_takeoff(time_us, airborne) {
            return skipped;
        }
        let thrust_axis_ned = q_ned_frd.transform_vector(&(-Vector3::z()));
        // Up component of the thrust axis = cos(tilt).
        let cos_tilt = -thrust_axis_ned.z;
        if let Some(skipped) = self.outside_envelope(time_us, cos_tilt, thrust_norm_applied) {
            return skipped;
        }

        let g = self.gravity_mps2;
        let c = self.cfg.drag_per_s;
        let v_up = -vel_ned_mps.z;
        // IMU: every sample. Velocity difference: one per window, fused in
        // addition to the IMU (`fuse_velocity`) or alone when there is no IMU.
        let imu = specific_force_frd_mps2.map(|f_frd| {
            Self::imu_measurement(&q_ned_frd, &f_frd, g * cos_tilt * motor_now, c * v_up, dt_s)
        });
        let vel = if imu.is_none() || self.cfg.fuse_velocity {
            self.velocity_window(v_up, g * cos_tilt * motor_avg, dt_s)
        } else {
            self.vel_window = None;
            None
        };
        let out = self.fuse(time_us, imu, vel, v_up);
        match out {
            Some(u) => {
                self.last = u;
                u
            }
            None => self.skip(time_us, SkipReason::Accumulating),
        }
    }

    /// The IMU's measurement (source, h, y, span): `h` the thrust model's
    /// vertical acceleration per unit x = 1/T, `y` the measured up specific
    /// force plus the drag `drag_up` (both m/s^2).
    fn imu_measurement(
        q_ned_frd: &UnitQuaternion<f64>,
        f_frd: &Vector3<f64>,
        h: f64,
        drag_up: f64,
        dt_s: f64,
    ) -> (MeasurementSource, f64, f64, f64) {
        // Vertical (up) component of the specific force in NED.
        let f_up = -q_ned_frd.transform_vector(f_frd).z;
        (MeasurementSource::Imu, h, f_up + drag_up, dt_s)
    }

    /// Every input finite (the specific force may be absent).
    fn inputs_finite(
        thrust_norm: f64,
        q_ned_frd: &UnitQuaternion<f64>,
        specific_force_frd_mps2: &Option<Vector3<f64>>,
        vel_ned_mps: &Vector3<f64>,
    ) -> bool {
        let sf_ok = specific_force_frd_mps2.is_none_or(|f| f.iter().all(|c| c.is_finite()));
        let q_ok = q_ned_frd.coords.iter().all(|c| c.is_finite());
        thrust_norm.is_finite() && sf_ok && q_ok && vel_ned_mps.iter().all(|c| c.is_finite())
    }

    /// On the ground nothing is estimated (the skip); at take-off the
    /// detector restarts and, with `reset_on_takeoff`, the variance opens.
    fn ground_or_takeoff(&mut self, time_us: u64, airborne: bool) -> Option<MassUpdate> {
        if !airborne {
            self.was_airborne = false;
            self.vel_window = None;
            self.reset_detector(time_us);
            return Some(self.skip(time_us, SkipReason::NotAirborne));
        }
        if !self.was_airborne {
            self.was_airborne = true;
            if self.cfg.reset_on_takeoff {
                self.p = self.p.max(self.prior_var_x());
            }
            self.reset_detector(time_us);
        }
        None
    }

    /// Too tilted, or the thrust at a limit: the thrust model does not hold
    /// (the skip).
    fn outside_envelope(
        &mut self,
        time_us: u64,
        cos_tilt: f64,
        thrust_norm: f64,
    ) -> Option<MassUpdate> {
        let reason = if cos_tilt < self.cfg.max_tilt_deg.to_radians().cos() {
            SkipReason::Tilt
        } else if thrust_norm < self.cfg.thrust_min_norm || thrust_norm > self.cfg.thrust_max_norm {
            SkipReason::ThrustSaturated
        } else {
            return None;
        };
        self.vel_window = None;
        Some(self.skip(time_us, reason))
    }

    /// The motor-lag model: the thrust produced now and averaged over the
    /// last `dt_s`, from the thrust applied (the vehicle's thrust response).
    fn motor_lag(&mut self, thrust_norm_applied: f64, dt_s: f64) -> (f64, f64) {
        let prev = self.motor_thrust_norm.unwrap_or(thrust_norm_applied);
        let (now, avg) = self.thrust.lag(prev, thrust_norm_applied, dt_s);
        self.motor_thrust_norm = Some(now);
        (now, avg)
    }

    /// One sample into the velocity-difference window (`h_rate` = g cos(tilt)
    /// times the mean motor thrust over `dt_s`); a measurement when the
    /// window is full, which then restarts here.
    fn velocity_window(
        &mut self,
        v_up: f64,
        h_rate: f64,
        dt_s: f64,
    ) -> Option<(MeasurementSource, f64, f64, f64)> {
        let g = self.gravity_mps2;
        let c = self.cfg.drag_per_s;
        let Some(w) = self.vel_window.as_mut() else {
            // This sample starts the window; integrate from here on.
            self.vel_window = Some(VelocityWindow::starting_at(v_up));
            return None;
        };
        w.dt_s += dt_s;
        w.h_int += h_rate * dt_s;
        w.v_up_int += v_up * dt_s;
        if w.dt_s + 1e-9 < self.cfg.velocity_window_s {
            return None;
        }
        let y = (v_up - w.v_up_start_mps) / w.dt_s + g + c * w.v_up_int / w.dt_s;
        let h = w.h_int / w.dt_s;
        let span_s = w.dt_s;
        *w = VelocityWindow::starting_at(v_up);
        Some((MeasurementSource::Velocity, h, y, span_s))
    }

    /// The measurement updates of this sample (IMU, then the velocity
    /// window), reported as one update; a velocity window that began before
    /// a step just detected is dropped (or restarted, if still open).
    fn fuse(
        &mut self,
        time_us: u64,
        imu: Option<(MeasurementSource, f64, f64, f64)>,
        vel: Option<(MeasurementSource, f64, f64, f64)>,
        v_up: f64,
    ) -> Option<MassUpdate> {
        let mut out: Option<MassUpdate> = None;
        let n_sources = if imu.is_some() && self.cfg.fuse_velocity {
            2
        } else {
            1
        };
        // The estimate re-fitted at a step holds post-step samples only; a
        // velocity window that began before the change would pull it back
        // towards the old mass (measured: 6-8 % off, then held there by the
        // gate for seconds). Such a window is dropped, or restarted if open.
        let before_change = |u: Option<MassUpdate>, start_us: u64, tau: Option<u64>| {
            u.is_some_and(|u| u.step_detected) && tau.is_some_and(|tau| start_us < tau)
        };
        for (source, h, y, span_s) in [imu, vel].into_iter().flatten() {
            let start_us = time_us.saturating_sub((span_s * 1e6).round() as u64);
            if source == MeasurementSource::Velocity
                && before_change(out, start_us, self.step_change_us)
            {
                break;
            }
            let u = self.measurement_update(time_us, span_s, source, h, y, n_sources);
            out = Some(match out {
                // Report the IMU sample, but keep a step seen by either.
                Some(first) => MassUpdate {
                    mass_kg: u.mass_kg,
                    std_kg: u.std_kg,
                    hover_thrust_norm: u.hover_thrust_norm,
                    hover_thrust_std: u.hover_thrust_std,
                    cusum_increase: u.cusum_increase,
                    cusum_decrease: u.cusum_decrease,
                    step_detected: first.step_detected || u.step_detected,
                    ..first
                },
                None => u,
            });
        }
        let tau = self.step_change_us;
        if let Some(w) = self.vel_window.as_mut() {
            let start_us = time_us.saturating_sub((w.dt_s * 1e6).round() as u64);
            if before_change(out, start_us, tau) {
                *w = VelocityWindow::starting_at(v_up);
            }
        }
        out
    }

    /// Sums (sum h y / r, sum h^2 / r) over the samples after the most
    /// likely change time: the generalised-likelihood-ratio split of the
    /// history into "old state" before and one unknown new state after,
    /// `argmax_tau (sum_{k > tau} h nu / r)^2 / sum_{k > tau} h^2 / r` with
    /// innovations `nu` against the current estimate. The CUSUM's last-zero
    /// time (`since_us`) tends to be early for large steps, and each
    /// pre-step sample left in would bias the new estimate.
    fn post_change_sums(&self, since_us: u64) -> (f64, f64, u64) {
        // Candidate change times: every sample time in the history, and the
        // CUSUM's. A sample is "after" a change at tau only if the interval it
        // covers starts at or after tau (a velocity window straddling the
        // step would bias the new estimate). O(n^2) on a few hundred samples,
        // only when the CUSUM fires.
        let sums = |tau_us: u64| {
            let (mut a, mut b, mut shy, mut shh) = (0.0, 0.0, 0.0, 0.0);
            for smp in self.history.iter().filter(|s| s.start_us >= tau_us) {
                let nu = smp.y - smp.h * self.x;
                a += smp.h * nu / smp.r;
                b += smp.h * smp.h / smp.r;
                shy += smp.h * smp.y / smp.r;
                shh += smp.h * smp.h / smp.r;
            }
            let j = if b > 0.0 { a * a / b } else { 0.0 };
            (j, shy, shh)
        };
        let (mut best_j, mut shy, mut shh) = sums(since_us);
        let mut tau_us = since_us;
        for smp in &self.history {
            let (j, y, h) = sums(smp.time_us);
            if j > best_j {
                (best_j, shy, shh, tau_us) = (j, y, h, smp.time_us);
            }
        }
        (shy, shh, tau_us)
    }

    fn measurement_update(
        &mut self,
        time_us: u64,
        span_s: f64,
        source: MeasurementSource,
        h: f64,
        y: f64,
        n_sources: usize,
    ) -> MassUpdate {
        let r = match source {
            MeasurementSource::Imu => self.r_imu,
            MeasurementSource::Velocity => self.r_vel,
        };
        // `span_s`: the span of time this measurement covers.
        let start_us = match source {
            MeasurementSource::Imu => time_us,
            MeasurementSource::Velocity => time_us.saturating_sub((span_s * 1e6).round() as u64),
        };
        // Gusts: a correlated disturbance of variance sd2 and correlation
        // time tau looks, to a filter averaging samples of span dt, like white
        // noise of variance sd2 * 2 tau / dt. Both sources see the same gust,
        // so with two sources each carries it twice (counted once overall).
        let sd2 = self.cfg.disturbance_accel_std_mps2.powi(2);
        let r_model = sd2 * 2.0 * self.cfg.disturbance_time_s / span_s;
        // The fitted density holds the white noise too: only what it adds
        // beyond r counts as disturbance.
        let r_fit = self.disturbance_psd.map_or(0.0, |psd| psd / span_s - r);
        let r_dist = r_model.max(r_fit) * n_sources as f64;
        let nu = y - h * self.x;
        // Innovation variance (for the gate and the reported test) and the
        // white-equivalent one (for the gain and the step detector).
        let s = h * h * self.p + r + sd2;
        let s_kf = h * h * self.p + r + r_dist;
        let z = nu / s.sqrt();

        self.update_cusum(time_us, h, nu, s_kf);
        self.remember(Sample {
            time_us,
            start_us,
            h,
            y,
            r: r + r_dist,
        });
        // Jump test (IMU only: a velocity window is already an average).
        if source == MeasurementSource::Imu {
            self.fit_disturbance(nu, span_s, r);
        }
        // The mean of the jump test's samples: white noise averages down,
        // a correlated disturbance only once it spans its correlation time
        // (never more than one sample's variance).
        let n_jump = self.cfg.jump_samples as f64;
        let var_mean = (r / n_jump + sd2).max(
            self.disturbance_psd
                .map_or(0.0, |psd| (psd / (n_jump * span_s)).min(r + sd2)),
        );
        let jump_since_us = (source == MeasurementSource::Imu && self.cfg.jump_sigma > 0.0)
            .then(|| self.jump_test(time_us, h, nu, var_mean))
            .flatten();
        let mut step_detected = false;
        let fitted =
            self.cfg.disturbance_fit_time_s <= 0.0 || self.psd_blocks >= FIT_BLOCKS_BEFORE_STEPS;
        if let Some((since_us, increase)) = self.alarm(jump_since_us) {
            if fitted {
                if self.alarm_since_us.is_none() {
                    self.alarm_since_us = Some(since_us);
                    self.alarm_increase = increase;
                    self.alarm_retest = false;
                }
            } else {
                // The air is not known yet (the first seconds after the
                // take-over): the filter converges on its own, no step.
                self.reset_detector(time_us);
            }
        }
        let confirm_increase_s =
            self.increase_or(self.cfg.step_confirm_increase_s, self.cfg.step_confirm_s);
        let confirm_s = match (self.alarm_increase, self.alarm_retest) {
            (true, true) => self.cfg.step_reconfirm_increase_s,
            (true, false) => confirm_increase_s,
            (false, _) => self.cfg.step_confirm_s,
        };
        let confirm_us = (confirm_s * 1e6) as u64;
        if let Some(since_us) = self
            .alarm_since_us
            .filter(|&since| time_us >= since.saturating_add(confirm_us))
        {
            // A heavier step gets its second, longer re-fit if it has one.
            let retest = self.alarm_increase
                && !self.alarm_retest
                && self.cfg.step_reconfirm_increase_s > confirm_increase_s;
            self.alarm_since_us = None;
            step_detected = self.refit_after_alarm(time_us, since_us, retest);
            if step_detected {
                self.ever_used = true;
                self.last = self.report(time_us, Some(source), nu, z, true, SampleStatus::Used);
                return self.last;
            }
        }

        let status = if z.abs() > self.cfg.gate_sigma {
            self.stats.gated += 1;
            SampleStatus::Gated
        } else {
            let k = self.p * h / s_kf;
            self.x = (self.x + k * nu).clamp(self.x_min(), self.x_max());
            self.p = ((1.0 - k * h) * self.p).max(1e-12);
            self.stats.used += 1;
            self.ever_used = true;
            SampleStatus::Used
        };
        self.adapt_noise(source, span_s, h, nu, s);
        self.last = self.report(time_us, Some(source), nu, z, step_detected, status);
        self.last
    }

    /// Two-sided CUSUM on the normalised innovation for a relative
    /// hover-thrust step of +-d: x -> x/(1+d) gives an innovation mean
    /// h x (1/(1+d) - 1) (negative: mass up).
    fn update_cusum(&mut self, time_us: u64, h: f64, nu: f64, s_kf: f64) {
        let d = self.cfg.step_min_rel;
        let sd = s_kf.sqrt();
        let mu_inc = h * self.x * (1.0 - 1.0 / (1.0 + d)) / sd; // magnitude, sign -
        let mu_dec = h * self.x * (1.0 / (1.0 - d) - 1.0) / sd; // magnitude, sign +
        let zc = (nu / sd).clamp(-5.0, 5.0);
        self.cusum_inc = (self.cusum_inc + mu_inc * (-zc - 0.5 * mu_inc)).max(0.0);
        self.cusum_dec = (self.cusum_dec + mu_dec * (zc - 0.5 * mu_dec)).max(0.0);
        if self.cusum_inc == 0.0 {
            self.cusum_inc_zero_us = time_us;
        }
        if self.cusum_dec == 0.0 {
            self.cusum_dec_zero_us = time_us;
        }
    }

    /// Keeps the measurement for a re-fit after a step (`step_lookback_s`).
    fn remember(&mut self, sample: Sample) {
        let time_us = sample.time_us;
        self.history.push_back(sample);
        let lookback_us = (self.cfg.step_lookback_s * 1e6) as u64;
        while self
            .history
            .front()
            .is_some_and(|s| s.time_us + lookback_us < time_us)
        {
            self.history.pop_front();
        }
    }

    /// The IMU jump test: the mean innovation of the last `jump_samples`
    /// beyond `jump_sigma`; the time of the window's start if it fires.
    fn jump_test(&mut self, time_us: u64, h: f64, nu: f64, var_mean: f64) -> Option<(u64, bool)> {
        let n = self.cfg.jump_samples;
        self.recent_imu_nu.push_back((time_us, nu));
        while self.recent_imu_nu.len() > n {
            self.recent_imu_nu.pop_front();
        }
        if self.recent_imu_nu.len() != n {
            return None;
        }
        let mean = self.recent_imu_nu.iter().map(|x| x.1).sum::<f64>() / n as f64;
        let sd_mean = (var_mean + h * h * self.p).sqrt();
        // Only steps the re-fit would accept (more than step_min_rel
        // / 2), seen in each of the newest half of the window, so a
        // single outlier (a bump, a glitch) cannot raise it.
        let big = 0.5 * self.cfg.step_min_rel * (h * self.x).abs();
        let consistent = self
            .recent_imu_nu
            .iter()
            .rev()
            .take(n.div_ceil(2))
            .all(|x| x.1 * mean.signum() > big);
        if consistent && mean.abs() > big && mean.abs() > self.cfg.jump_sigma * sd_mean {
            // Less acceleration than the thrust makes: heavier.
            self.recent_imu_nu.front().map(|x| (x.0, mean < 0.0))
        } else {
            None
        }
    }

    /// A step alarm (the jump test, else either CUSUM): since when, and
    /// whether it is for a heavier vehicle (the jump test's innovations
    /// negative, or the increase CUSUM).
    fn alarm(&self, jump_since_us: Option<(u64, bool)>) -> Option<(u64, bool)> {
        if let Some(a) = jump_since_us {
            Some(a)
        } else if self.cusum_inc > self.cfg.step_threshold {
            Some((self.cusum_inc_zero_us, true))
        } else if self.cusum_dec > self.cfg.step_threshold {
            Some((self.cusum_dec_zero_us, false))
        } else {
            None
        }
    }

    /// The heavier-vehicle setting `increase` where set (non-zero), else
    /// the symmetric one.
    fn increase_or(&self, increase: f64, symmetric: f64) -> f64 {
        if increase > 0.0 {
            increase
        } else {
            symmetric
        }
    }

    /// After an alarm: least squares on the samples since `since_us`; a
    /// return to the value before the last step is a transient (a gust), a
    /// change of more than half `step_min_rel` is a step. True on a step.
    /// The detector restarts either way.
    /// With `retest`, a step not believed now is kept pending (the history
    /// kept) for its re-fit at `step_reconfirm_increase_s`.
    fn refit_after_alarm(&mut self, time_us: u64, since_us: u64, retest: bool) -> bool {
        let d = self.cfg.step_min_rel;
        let mut step_detected = false;
        let (shy, shh, tau_us) = self.post_change_sums(since_us);
        if shh > 0.0 {
            let x_ls = (shy / shh).clamp(self.x_min(), self.x_max());
            let tmax_us = (self.cfg.transient_max_s * 1e6) as u64;
            let undone = self.pre_step.filter(|&(xb, _, t0)| {
                time_us <= t0 + tmax_us && ((x_ls - xb) / xb).abs() < 0.5 * d
            });
            if let Some((xb, pb, t0)) = undone {
                // Back to where it was before the last "step": a gust.
                let q_x = (self.cfg.hover_thrust_process_noise * xb * xb).powi(2);
                self.x = xb;
                self.p = pb + q_x * (time_us - t0) as f64 * 1e-6;
                self.pre_step = None;
                self.stats.transients += 1;
            } else if ((x_ls - self.x) / self.x).abs() > 0.5 * d
                && (x_ls - self.x).abs() > self.significance(x_ls) * shh.recip().sqrt()
            {
                self.pre_step = Some((self.x, self.p, time_us));
                self.x = x_ls;
                // Variance with the gust-equivalent noise included.
                self.p = 1.0 / shh;
                self.step_change_us = Some(tau_us);
                step_detected = true;
                self.stats.steps += 1;
                tracing::debug!(
                    time_us,
                    hover_thrust = 1.0 / self.x,
                    "mass estimator: step detected"
                );
            } else if retest {
                self.alarm_since_us = Some(since_us);
                self.alarm_retest = true;
                return false;
            } else {
                self.stats.steps_rejected += 1;
            }
        }
        self.reset_detector(time_us);
        step_detected
    }

    /// The significance a re-fit `x_ls` must have: heavier (a smaller
    /// inverse hover thrust) is what the air can mimic.
    fn significance(&self, x_ls: f64) -> f64 {
        if x_ls < self.x {
            self.increase_or(
                self.cfg.step_significance_increase_sigma,
                self.cfg.step_significance_sigma,
            )
        } else {
            self.cfg.step_significance_sigma
        }
    }

    /// One IMU innovation into the disturbance fit: block means of
    /// `disturbance_block_s`, their square times the block length averaged
    /// over `disturbance_fit_time_s` (the batch-means estimate of the
    /// spectral density at zero). A block while a step test is half way to
    /// its alarm is left out, and each is clipped at 25 times the estimate,
    /// so that a real step cannot teach the fit that steps are noise.
    fn fit_disturbance(&mut self, nu: f64, span_s: f64, r: f64) {
        let fit_s = self.cfg.disturbance_fit_time_s;
        if fit_s <= 0.0 {
            return;
        }
        let (sum, span) = &mut self.psd_block;
        *sum += nu * span_s;
        *span += span_s;
        if *span < self.cfg.disturbance_block_s {
            return;
        }
        let (mean, block_s) = (*sum / *span, *span);
        self.psd_block = (0.0, 0.0);
        let testing = self.cusum_inc.max(self.cusum_dec) > 0.5 * self.cfg.step_threshold;
        let sd2 = self.cfg.disturbance_accel_std_mps2.powi(2);
        let model = sd2 * 2.0 * self.cfg.disturbance_time_s + r * span_s;
        let psd = self.disturbance_psd.unwrap_or(model);
        if testing {
            return;
        }
        let sample = mean * mean * block_s;
        self.psd_blocks = self.psd_blocks.saturating_add(1);
        // The first blocks are averaged plainly (the configured model may be
        // far off); then an exponential average, each block clipped.
        let n = self.psd_blocks as f64;
        let alpha = (block_s / fit_s).max(1.0 / n).min(1.0);
        let sample = if n <= FIT_BLOCKS_BEFORE_STEPS as f64 {
            sample
        } else {
            sample.min(25.0 * psd)
        };
        self.disturbance_psd = Some(psd + alpha * (sample - psd));
    }

    /// Adapts the measurement noise of `source` from the innovation
    /// variance, each sample clipped at the gate so a step cannot blow it
    /// up. `s`: the innovation variance.
    fn adapt_noise(&mut self, source: MeasurementSource, span_s: f64, h: f64, nu: f64, s: f64) {
        if self.cfg.noise_adapt_time_s <= 0.0 {
            return;
        }
        let r = match source {
            MeasurementSource::Imu => self.r_imu,
            MeasurementSource::Velocity => self.r_vel,
        };
        let sd2 = self.cfg.disturbance_accel_std_mps2.powi(2);
        let alpha = (span_s / self.cfg.noise_adapt_time_s).min(1.0);
        let nu2 = (nu * nu).min(self.cfg.gate_sigma.powi(2) * s);
        let target = (nu2 - h * h * self.p - sd2).max(0.0);
        let (lo, hi) = (
            self.cfg.accel_noise_min_mps2.powi(2),
            self.cfg.accel_noise_max_mps2.powi(2),
        );
        let r_new = (r + alpha * (target - r)).clamp(lo, hi);
        match source {
            MeasurementSource::Imu => self.r_imu = r_new,
            MeasurementSource::Velocity => self.r_vel = r_new,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Motors with the common 50 ms lag, no delay.
    const MOTOR: ThrustResponse = ThrustResponse {
        delay_s: 0.0,
        time_constant_s: 0.05,
    };
    /// Thrust that follows the command at once.
    const INSTANT: ThrustResponse = ThrustResponse {
        delay_s: 0.0,
        time_constant_s: 0.0,
    };

    /// The `k`-th 100 Hz sample of a level hover at `thrust_norm`, the IMU
    /// reading `f_up_mps2` of specific force up, at rest.
    fn hover_at_100hz(
        est: &mut MassEstimator,
        k: u64,
        thrust_norm: f64,
        f_up_mps2: f64,
    ) -> MassUpdate {
        est.update(
            k * 10_000,
            thrust_norm,
            level(),
            Some(Vector3::new(0.0, 0.0, -f_up_mps2)),
            Vector3::zeros(),
            true,
        )
    }

    /// A standard normal sample (Box-Muller).
    fn gauss(rng: &mut impl rand::Rng) -> f64 {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn level() -> UnitQuaternion<f64> {
        UnitQuaternion::identity()
    }

    #[test]
    fn default_config_is_valid_and_bad_keys_are_named() {
        MassEstimatorConfig::default().validate().unwrap();
        let cfg = MassEstimatorConfig {
            gate_sigma: 0.5,
            ..Default::default()
        };
        let err = cfg.validate().unwrap_err();
        assert_eq!(err.key, "gate_sigma");
        assert!(err
            .to_string()
            .contains("controller.mass_estimator.gate_sigma"));
        let cfg = MassEstimatorConfig {
            accel_noise_max_mps2: 0.01,
            ..Default::default()
        };
        assert_eq!(cfg.validate().unwrap_err().key, "accel_noise_max_mps2");
        let cfg = MassEstimatorConfig {
            step_threshold: f64::NAN,
            ..Default::default()
        };
        assert_eq!(cfg.validate().unwrap_err().key, "step_threshold");
        let yaml = "gate_sigma: 3.5\nbogus: 1\n";
        assert!(serde_yaml::from_str::<MassEstimatorConfig>(yaml).is_err());
        let yaml = "gate_sigma: 3.5\n";
        let cfg: MassEstimatorConfig = serde_yaml::from_str(yaml).unwrap();
        assert_eq!(cfg.gate_sigma, 3.5);
        assert_eq!(
            cfg.step_threshold,
            MassEstimatorConfig::default().step_threshold
        );
    }

    #[test]
    fn bad_parameters_are_refused() {
        let cfg = MassEstimatorConfig::default();
        assert!(MassEstimator::new(&cfg, &MOTOR, 0.0, 0.5, 9.81).is_err());
        assert!(MassEstimator::new(&cfg, &MOTOR, 1.0, 1.2, 9.81).is_err());
        assert!(MassEstimator::new(&cfg, &MOTOR, 1.0, 0.5, f64::NAN).is_err());
    }

    /// Noise-free: a heavier vehicle hovering at its own hover thrust. The
    /// estimate must converge to the true mass (sign of the model matters).
    #[test]
    fn converges_on_exact_hover_measurements() {
        let cfg = MassEstimatorConfig::default();
        let (m0, th0, g) = (1.0, 0.5, 9.81);
        let mut est = MassEstimator::new(&cfg, &MOTOR, m0, th0, g).unwrap();
        let m_true = 1.2;
        let thrust = th0 * m_true / m0; // hover thrust of the true mass
        let mut u = *est.last();
        for k in 0..500u64 {
            // Specific force of a hovering vehicle: thrust/m along -z = g.
            u = est.update(
                k * 10_000,
                thrust,
                level(),
                Some(Vector3::new(0.0, 0.0, -g)),
                Vector3::zeros(),
                true,
            );
        }
        assert!((u.mass_kg - m_true).abs() < 0.002 * m_true, "{u:?}");
        assert!((u.hover_thrust_norm - thrust).abs() < 1e-3);
    }

    /// Tilted hover at 30 deg: IMU path is tilt-independent; velocity path
    /// must account for cos(tilt) (vehicle accelerating horizontally only).
    #[test]
    fn tilt_is_accounted_for_in_both_paths() {
        let cfg = MassEstimatorConfig {
            ..Default::default()
        };
        let (m0, th0, g) = (1.0, 0.5, 9.81);
        let tilt = 30f64.to_radians();
        let q = UnitQuaternion::from_euler_angles(tilt, 0.0, 0.0);
        // Level flight at a tilt: vertical thrust = weight, thrust = weight / cos.
        let thrust = th0 / tilt.cos();
        let f_frd = Vector3::new(0.0, 0.0, -g / tilt.cos());
        let mut imu = MassEstimator::new(&cfg, &INSTANT, m0, th0, g).unwrap();
        let mut vel = MassEstimator::new(&cfg, &INSTANT, m0, th0, g).unwrap();
        let (mut a, mut b) = (*imu.last(), *vel.last());
        for k in 0..1000u64 {
            a = imu.update(k * 10_000, thrust, q, Some(f_frd), Vector3::zeros(), true);
            b = vel.update(k * 10_000, thrust, q, None, Vector3::zeros(), true);
        }
        assert!((a.mass_kg - m0).abs() < 0.002, "imu {a:?}");
        assert!((b.mass_kg - m0).abs() < 0.002, "vel {b:?}");
        // A sign error in the tilt (treating cos as 1) would give 1/cos = 15 % off.
    }

    /// Hovering while leaning into a horizontal wind: the drag is
    /// horizontal, so the specific force is (0, 0, -g) in NED although the
    /// thrust is W / cos(tilt). The estimate must stay unbiased (a thrust-axis
    /// projection would read g cos(tilt) of thrust per mass: 3.6 % off at 11 deg).
    #[test]
    fn horizontal_wind_drag_does_not_bias_the_imu_path() {
        let cfg = MassEstimatorConfig {
            fuse_velocity: false,
            ..Default::default()
        };
        let (m0, th0, g) = (1.121, 0.5, 9.81);
        let tilt = 11f64.to_radians();
        let q = UnitQuaternion::from_euler_angles(0.0, -tilt, 0.3);
        let thrust = th0 / tilt.cos();
        let f_frd = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, -g));
        let mut est = MassEstimator::new(&cfg, &MOTOR, m0, th0, g).unwrap();
        let mut u = *est.last();
        for k in 0..2000u64 {
            u = est.update(k * 10_000, thrust, q, Some(f_frd), Vector3::zeros(), true);
        }
        assert!(((u.mass_kg - m0) / m0).abs() < 0.002, "{u:?}");
    }

    /// A noise-free +30 % step at every phase of the 0.1 s velocity window:
    /// once the step is found, the re-fitted estimate must stay on the new
    /// mass. A velocity window that began before the step, fused after the
    /// re-fit, pulled it 6-8 % back towards the old mass (the slow altitude
    /// recovery after a payload step, docs/payload.md).
    #[test]
    fn a_velocity_window_straddling_a_step_does_not_pull_the_refit_back() {
        let cfg = MassEstimatorConfig {
            disturbance_accel_std_mps2: 0.05,
            ..Default::default()
        };
        let (m0, th0, g, dt) = (1.0, 0.5, 9.81, 0.01);
        let f_n = m0 * g; // the thrust th0 holds m0
        for phase in 0..10u64 {
            let mut est = MassEstimator::new(&cfg, &INSTANT, m0, th0, g).unwrap();
            let k_step = 300 + phase;
            let (mut v_up, mut found, mut worst) = (0.0, None, 0.0f64);
            for k in 0..500u64 {
                let m = if k >= k_step { 1.3 * m0 } else { m0 };
                if k > 0 {
                    v_up += (f_n / m - g) * dt;
                }
                let u = est.update(
                    k * 10_000,
                    th0,
                    level(),
                    Some(Vector3::new(0.0, 0.0, -f_n / m)),
                    Vector3::new(0.0, 0.0, -v_up),
                    true,
                );
                if u.step_detected && found.is_none() {
                    found = Some(k);
                }
                if found.is_some() {
                    worst = worst.max((u.mass_kg / m - 1.0).abs());
                }
            }
            let k = found.unwrap_or_else(|| panic!("phase {phase}: step not found"));
            assert!(
                k <= k_step + 10,
                "phase {phase}: found {} samples late",
                k - k_step
            );
            assert!(
                worst < 0.002,
                "phase {phase}: {:.2} % off after the re-fit",
                worst * 100.0
            );
        }
    }

    /// Under a gust model that makes the CUSUM slow (0.2 m/s^2, as in
    /// `config/realistic.yaml`), the jump test finds a +30 % step in a few
    /// samples; a single 12 m/s^2 outlier does not raise it.
    #[test]
    fn the_jump_test_finds_a_large_step_fast_and_ignores_one_outlier() {
        use rand::SeedableRng;
        let fly = |jump_sigma: f64, outlier: bool| {
            let cfg = MassEstimatorConfig {
                disturbance_accel_std_mps2: 0.2,
                fuse_velocity: false,
                jump_sigma,
                ..Default::default()
            };
            let (m0, th0, g, k_step) = (1.0, 0.5, 9.81, 600u64);
            let mut est = MassEstimator::new(&cfg, &INSTANT, m0, th0, g).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            let mut found = None;
            for k in 0..1000u64 {
                let m = if !outlier && k >= k_step {
                    1.3 * m0
                } else {
                    m0
                };
                // 0.3 m/s^2 of IMU noise.
                let noise = 0.3 * gauss(&mut rng);
                let bump = if outlier && k == k_step { 12.0 } else { 0.0 };
                let f_up = m0 * g / m + noise + bump;
                let u = hover_at_100hz(&mut est, k, th0, f_up);
                if u.step_detected && found.is_none() {
                    found = Some(k - k_step);
                }
            }
            (found, est.stats().steps)
        };
        let (with_jump, _) = fly(5.0, false);
        let (cusum_only, _) = fly(0.0, false);
        eprintln!("found after {with_jump:?} samples, CUSUM alone {cusum_only:?}");
        assert!(with_jump.is_some_and(|k| k <= 4), "{with_jump:?}");
        assert!(cusum_only.is_some_and(|k| k >= 10), "{cusum_only:?}");
        assert_eq!(
            fly(5.0, true).1,
            0,
            "an outlier re-initialised the estimate"
        );
    }

    /// A checkpoint (serde) restores the estimator: the restored copy gives
    /// the same estimates as the original on the same data.
    #[test]
    fn checkpoint_round_trip_continues_identically() {
        let cfg = MassEstimatorConfig::default();
        let mut est = MassEstimator::new(&cfg, &MOTOR, 1.0, 0.5, 9.81).unwrap();
        let sample = |k: u64| {
            let thrust = 0.6 + 0.05 * (k as f64 * 0.1).sin();
            let f = Vector3::new(
                0.0,
                0.0,
                -9.81 * thrust / 0.6 + 0.3 * (k as f64 * 1.7).sin(),
            );
            (
                k * 20_000,
                thrust,
                f,
                Vector3::new(0.0, 0.0, 0.01 * (k as f64 * 0.3).cos()),
            )
        };
        for k in 0..300 {
            let (t, th, f, v) = sample(k);
            est.update(t, th, level(), Some(f), v, true);
        }
        let json = serde_json::to_string(&est).unwrap();
        let mut restored: MassEstimator = serde_json::from_str(&json).unwrap();
        for k in 300..600 {
            let (t, th, f, v) = sample(k);
            let a = est.update(t, th, level(), Some(f), v, true);
            let b = restored.update(t, th, level(), Some(f), v, true);
            assert!(
                (a.mass_kg - b.mass_kg).abs() < 1e-9 * a.mass_kg,
                "{a:?} {b:?}"
            );
            assert_eq!(a.status, b.status);
        }
        // The data says hover thrust 0.6 for a nominal 0.5: 1.2 kg.
        assert!((est.last().mass_kg - 1.2).abs() < 0.02, "{:?}", est.last());
    }

    #[test]
    fn nothing_is_estimated_on_the_ground_and_nan_is_dropped() {
        let cfg = MassEstimatorConfig::default();
        let mut est = MassEstimator::new(&cfg, &MOTOR, 1.0, 0.5, 9.81).unwrap();
        for k in 0..100u64 {
            let u = est.update(
                k * 10_000,
                0.0,
                level(),
                Some(Vector3::new(0.0, 0.0, -9.81)),
                Vector3::zeros(),
                false,
            );
            assert_eq!(u.mass_kg, 1.0);
        }
        let u = est.update(1_000_000, f64::NAN, level(), None, Vector3::zeros(), true);
        assert_eq!(u.status, SampleStatus::Skipped(SkipReason::NonFinite));
        assert!(u.mass_kg.is_finite());
        assert_eq!(est.stats().non_finite, 1);
    }

    /// Turbulence as ArduPilot makes it, seen by the accelerometer: a
    /// vertical acceleration of 2 m/s^2 standard deviation with its 41 ms
    /// correlation time (0.785 from one 100 Hz sample to the next), at
    /// constant mass for 120 s, then (second run) a 20 % payload at 60 s.
    /// Accelerometer only (harsher than the SITL flights of
    /// `tests/outdoor_air.rs`, where the payload is found in 1.2 s). Fitted
    /// to the flight and believed after 1 s, the estimate raises at most 2
    /// false steps in 8 x 120 s (1 measured) and finds every payload within
    /// 7 s (6.1 s measured); with the
    /// configured gust model alone (the samples taken as independent) the
    /// same air raises at least four times as many (43 measured).
    #[test]
    fn fitted_turbulence_raises_few_steps_and_a_payload_is_still_found() {
        use rand::SeedableRng;
        let outdoor = MassEstimatorConfig {
            fuse_velocity: false,
            disturbance_fit_time_s: 20.0,
            step_confirm_s: 1.0,
            step_min_rel: 0.2,
            step_threshold: 12.0,
            jump_sigma: 0.0,
            // The significance test (4 sigma in the vehicle configs) is
            // left out: in this harsher, accelerometer-only air it slows
            // the payload to 11 s; tests/outdoor_air.rs flies it.
            ..Default::default()
        };
        let unfitted = MassEstimatorConfig {
            disturbance_fit_time_s: 0.0,
            step_confirm_s: 0.0,
            ..outdoor.clone()
        };
        let fly = |cfg: &MassEstimatorConfig, payload: bool, seed: u64| {
            let (m0, th0, g) = (1.0, 0.5, 9.81);
            let mut est = MassEstimator::new(cfg, &INSTANT, m0, th0, g).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let rho = (-0.01f64 / 0.041_25).exp();
            let mut gust = 0.0;
            let mut steps = Vec::new();
            for k in 0..12_000u64 {
                let n = gauss(&mut rng);
                gust = rho * gust + 2.0 * (1.0 - rho * rho).sqrt() * n;
                let m = if payload && k >= 6_000 { 1.2 * m0 } else { m0 };
                let f_up = m0 * g / m + gust;
                let u = hover_at_100hz(&mut est, k, th0, f_up);
                if u.step_detected {
                    steps.push((k as f64 * 0.01, u.mass_kg));
                }
            }
            (steps, est.last().mass_kg)
        };
        let (mut fitted_steps, mut unfitted_steps, mut slowest_s) = (0, 0, 0.0f64);
        for seed in 1..=8 {
            let (steps, m_end) = fly(&outdoor, false, seed);
            fitted_steps += steps.len();
            assert!((m_end - 1.0).abs() < 0.03, "seed {seed}: {m_end}");
            unfitted_steps += fly(&unfitted, false, seed).0.len();
            let (steps, m_end) = fly(&outdoor, true, seed);
            let found = steps
                .iter()
                .find(|s| s.0 >= 60.0)
                .unwrap_or_else(|| panic!("seed {seed}: payload not found: {steps:?}"));
            slowest_s = slowest_s.max(found.0 - 60.0);
            assert!((m_end - 1.2).abs() < 0.04, "seed {seed}: {m_end}");
        }
        eprintln!(
            "8 x 120 s: {fitted_steps} false steps fitted, {unfitted_steps} unfitted; \
             the payload found within {slowest_s:.2} s"
        );
        assert!(fitted_steps <= 2, "{fitted_steps} false steps");
        assert!(
            unfitted_steps >= 4 * fitted_steps.max(1),
            "{unfitted_steps}"
        );
        assert!(slowest_s <= 7.0, "{slowest_s}");
    }

    #[test]
    fn heavier_step_keys_are_checked() {
        // The default step_lookback_s is 3 s.
        let bad = [
            (
                MassEstimatorConfig {
                    step_confirm_increase_s: 4.0,
                    ..Default::default()
                },
                "step_confirm_increase_s",
            ),
            (
                MassEstimatorConfig {
                    step_reconfirm_increase_s: 3.5,
                    ..Default::default()
                },
                "step_reconfirm_increase_s",
            ),
            (
                MassEstimatorConfig {
                    step_significance_increase_sigma: -1.0,
                    ..Default::default()
                },
                "step_significance_increase_sigma",
            ),
        ];
        for (cfg, key) in bad {
            assert_eq!(cfg.validate().unwrap_err().key, key);
        }
    }

    /// The rotors' one-sided inflow loss (`sitl/src/plant.rs`,
    /// `inflow_thrust_factor`): a downdraft w > 0 through discs of induced
    /// velocity v_h costs the fraction w / (2 v_h) of the thrust, an
    /// updraft gives none back, so ArduPilot's turbulence (2 m/s, 41 ms)
    /// makes the vehicle look 8 % heavier on average, and more for a second
    /// or two now and then, never lighter. Accelerometer only, 100 Hz, the
    /// outdoor settings of `config/px4.yaml`. The heavier-step persistence
    /// (2 s at 7 sigma, again at 4 s) raises no step in 16 x 120 s of that
    /// air at constant mass, where the symmetric test (1 s at 4 sigma both
    /// ways) raises several; and a 30 % payload is still found within 3 s,
    /// a 20 % one within 5 s, and a lighter vehicle (-23 %) within 1.5 s.
    #[test]
    fn one_sided_inflow_loss_raises_no_heavier_step_and_payloads_are_found() {
        use rand::SeedableRng;
        let outdoor = MassEstimatorConfig {
            fuse_velocity: false,
            disturbance_fit_time_s: 20.0,
            step_confirm_s: 1.0,
            step_min_rel: 0.2,
            step_threshold: 12.0,
            jump_sigma: 0.0,
            step_significance_sigma: 4.0,
            step_confirm_increase_s: 2.0,
            step_significance_increase_sigma: 7.0,
            step_reconfirm_increase_s: 4.0,
            step_lookback_s: 5.0,
            ..Default::default()
        };
        let symmetric = MassEstimatorConfig {
            step_confirm_increase_s: 0.0,
            step_significance_increase_sigma: 0.0,
            step_reconfirm_increase_s: 0.0,
            ..outdoor.clone()
        };
        // Steps (time s, mass kg) of 120 s in the air, the mass x `scale`
        // from 60 s on.
        let fly = |cfg: &MassEstimatorConfig, scale: f64, seed: u64| {
            let (m0, th0, g) = (1.0, 0.5, 9.81);
            // Induced velocity in the hover (1.3 kg on 0.2 m^2 of disc).
            let v_h = 5.0;
            let mut est = MassEstimator::new(cfg, &INSTANT, m0, th0, g).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let rho = (-0.01f64 / 0.041_25).exp();
            let mut w = 0.0;
            let mut steps = Vec::new();
            for k in 0..12_000u64 {
                w = rho * w + 2.0 * (1.0 - rho * rho).sqrt() * gauss(&mut rng);
                let m = if k >= 6_000 { scale * m0 } else { m0 };
                let loss = (w.max(0.0) / (2.0 * v_h)).min(1.0);
                let f_up = m0 * g / m * (1.0 - loss) + 0.5 * gauss(&mut rng);
                if hover_at_100hz(&mut est, k, th0, f_up).step_detected {
                    steps.push((k as f64 * 0.01, est.last().mass_kg));
                }
            }
            steps
        };
        let (mut outdoor_steps, mut symmetric_steps) = (0, 0);
        for seed in 1..=16 {
            outdoor_steps += fly(&outdoor, 1.0, seed).len();
            symmetric_steps += fly(&symmetric, 1.0, seed).len();
        }
        let mut found = [0.0f64; 3];
        for seed in 1..=4 {
            for (slowest, scale) in found.iter_mut().zip([1.3, 1.2, 0.77]) {
                let steps = fly(&outdoor, scale, seed);
                let first = steps
                    .iter()
                    .find(|s| s.0 >= 60.0)
                    .unwrap_or_else(|| panic!("seed {seed}: x{scale} not found: {steps:?}"));
                assert!(steps.iter().all(|s| s.0 >= 60.0), "{steps:?}");
                *slowest = slowest.max(first.0 - 60.0);
            }
        }
        eprintln!(
            "16 x 120 s at constant mass: {outdoor_steps} steps, {symmetric_steps} with the symmetric test; \
             +30 % found within {:.2} s, +20 % within {:.2} s, -23 % within {:.2} s",
            found[0], found[1], found[2]
        );
        assert_eq!(outdoor_steps, 0);
        assert!(symmetric_steps >= 3, "{symmetric_steps}");
        assert!(found[0] <= 3.0, "{found:?}");
        assert!(found[1] <= 5.0, "{found:?}");
        assert!(found[2] <= 1.5, "{found:?}");
    }
}
