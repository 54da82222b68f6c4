//! The typed configuration tree (YAML). Every key is documented with its unit,
//! unknown keys are refused (`deny_unknown_fields`), and `validate` names the
//! key path and the reason for any value it refuses.
//!
//! This crate owns the `controller:` section and the error type every
//! section reports with; the application's `Config` (crate `irl-pilot`)
//! composes it with the daemon's own sections.

use serde::{Deserialize, Serialize};

/// A configuration value refused, with where and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Io {
        /// The file path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The YAML does not parse into the typed tree (unknown key, wrong type).
    #[error("invalid config: {0}")]
    Parse(String),
    /// A value parses but is not acceptable.
    #[error("invalid config value at `{key}`: {reason}")]
    Invalid {
        /// Dotted key path, e.g. `controller.cost.kappa_n`.
        key: String,
        /// Why it was refused.
        reason: String,
    },
}

pub fn invalid(key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        reason: reason.into(),
    }
}

pub use irl_range::{num, Range, RangeError};

impl From<RangeError> for ConfigError {
    fn from(e: RangeError) -> Self {
        ConfigError::Invalid {
            key: e.key,
            reason: e.reason,
        }
    }
}

// Shorthands over [`Range`] for the common ranges: every check of a
// configured number, in every section, goes through `Range::check`.

/// `key` must be a finite number > 0.
pub fn positive(key: &str, x: f64) -> Result<(), ConfigError> {
    Ok(Range::positive().check(key, x, "")?)
}

/// `key` must be a finite number >= 0.
pub fn non_negative(key: &str, x: f64) -> Result<(), ConfigError> {
    Ok(Range::non_negative().check(key, x, "")?)
}

/// `key` must be finite.
pub fn finite(key: &str, x: f64) -> Result<(), ConfigError> {
    Ok(Range::finite().check(key, x, "")?)
}

/// `key` must be a finite number in (0, max] (unit for the message).
pub fn positive_max(key: &str, x: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
    Ok(Range::positive().at_most(max).check(key, x, unit)?)
}

/// `key` must be a finite number in [0, max] (unit for the message).
pub fn non_negative_max(key: &str, x: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
    Ok(Range::closed(0.0, max).check(key, x, unit)?)
}

/// `key` must be a finite number with |x| <= max (unit for the message).
pub fn abs_max(key: &str, x: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
    Ok(Range::abs_at_most(max).check(key, x, unit)?)
}

/// `key` must be a count in [min, max].
pub fn count(key: &str, n: usize, min: usize, max: usize) -> Result<(), ConfigError> {
    Ok(irl_range::check_count(key, n, min, max)?)
}

pub use crate::limits;

// ---------------------------------------------------------------------------
// controller
// ---------------------------------------------------------------------------

/// The outer-loop controller: plant constants, cost, reference, outer loop,
/// behaviour policy, probing, learner and supervisor.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Vehicle constants used by (12) and the applied-control reconstruction.
    pub vehicle: VehicleConfig,
    /// The cost (14)-(15).
    pub cost: CostConfig,
    /// The desired trajectory p_d(t).
    pub reference: ReferenceConfig,
    /// Thrust/attitude computation (12)-(13), (41) and the observer (42)-(45).
    pub outer_loop: OuterLoopConfig,
    /// The velocity estimate made consistent with the position estimate
    /// (`velocity_offset.rs`).
    pub velocity_offset: VelocityOffsetConfig,
    /// The fixed stabilising behaviour policy u_c = -k_p p~ - k_v v~.
    pub behaviour: BehaviourConfig,
    /// Probing noise (53) added to the behaviour policy while learning.
    pub probing: ProbingConfig,
    /// Algorithm 1: data, regression, solver, convergence.
    pub learner: LearnerConfig,
    /// Safety gate, switching and fallback.
    pub supervisor: SupervisorConfig,
    /// Online mass (hover-thrust) estimator feeding (12) (`mass.rs`).
    pub mass_estimator: crate::mass::MassEstimatorConfig,
    /// Mass-change detector that starts re-learning (`change_detect.rs`).
    pub mass_change: crate::change_detect::MassChangeConfig,
}

impl ControllerConfig {
    /// Validate; `path` is the key path of this section.
    pub fn validate(&self, path: &str) -> Result<(), ConfigError> {
        self.vehicle.validate(&format!("{path}.vehicle"))?;
        self.cost.validate(&format!("{path}.cost"))?;
        let mg = self.vehicle.mass_kg * self.vehicle.gravity_mps2;
        if self.cost.kappa_n >= mg {
            return Err(invalid(
                &format!("{path}.cost.kappa_n"),
                format!(
                    "must be below vehicle.mass_kg * vehicle.gravity_mps2 = {mg:.3} N so that the thrust (12) never vanishes, got {}",
                    self.cost.kappa_n
                ),
            ));
        }
        self.reference.validate(&format!("{path}.reference"))?;
        if let ReferenceConfig::External { limits, .. } | ReferenceConfig::Plan { limits, .. } =
            &self.reference
        {
            limits.validate(
                &format!("{path}.reference.limits"),
                self.vehicle.mass_kg,
                self.cost.kappa_n,
            )?;
        }
        if let ReferenceConfig::External {
            learning: Some(m), ..
        }
        | ReferenceConfig::Plan {
            learning: Some(m), ..
        } = &self.reference
        {
            let k = format!("{path}.reference.learning");
            if matches!(
                **m,
                ReferenceConfig::External { .. } | ReferenceConfig::Plan { .. }
            ) {
                return Err(invalid(
                    &k,
                    "must be a manoeuvre of its own (figure8, circle, hover, waypoints), not external"
                        .to_string(),
                ));
            }
            m.validate(&k)?;
        }
        self.outer_loop.validate(&format!("{path}.outer_loop"))?;
        self.velocity_offset
            .validate(&format!("{path}.velocity_offset"))?;
        self.behaviour.validate(&format!("{path}.behaviour"))?;
        self.probing.validate(&format!("{path}.probing"))?;
        self.learner.validate(&format!("{path}.learner"))?;
        self.supervisor.validate(&format!("{path}.supervisor"))?;
        self.mass_estimator
            .validate()
            .map_err(|e| invalid(&format!("{path}.mass_estimator.{}", e.key), e.reason))?;
        self.mass_change
            .validate()
            .map_err(|e| invalid(&format!("{path}.mass_change.{}", e.key), e.reason))?;
        Ok(())
    }
}

/// `controller.velocity_offset`: the velocity estimate made consistent
/// with the position estimate (`velocity_offset.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VelocityOffsetConfig {
    /// Estimate and remove the offset (off: the velocity is used as sent).
    pub enabled: bool,
    /// Time constant of the offset's low-pass, s: longer is quieter, shorter
    /// follows a changing offset.
    pub time_constant_s: f64,
    /// Largest offset believed per axis, m/s (the estimate is clamped).
    pub max_mps: f64,
    /// A step whose position moved more than this beyond what the velocity
    /// explains is an estimator reset (EKF position reset, GPS jump) and
    /// does not update the offset, m.
    pub reset_step_m: f64,
}

impl Default for VelocityOffsetConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            time_constant_s: 3.0,
            max_mps: 0.5,
            reset_step_m: 0.2,
        }
    }
}

impl VelocityOffsetConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        Range::above(0.1).at_most(600.0).check(
            &format!("{p}.time_constant_s"),
            self.time_constant_s,
            "s",
        )?;
        positive_max(
            &format!("{p}.max_mps"),
            self.max_mps,
            limits::MAX_SPEED_MPS,
            "m/s",
        )?;
        positive_max(
            &format!("{p}.reset_step_m"),
            self.reset_step_m,
            limits::MAX_DISTANCE_M,
            "m",
        )
    }
}

/// Vehicle constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Nominal vehicle mass, kg. The initial value of the mass estimate used
    /// in (12) and in the applied-control reconstruction. Paper: 1.121.
    pub mass_kg: f64,
    /// Gravitational acceleration, m/s^2. Paper: 9.8.
    pub gravity_mps2: f64,
    /// Normalised thrust (0..1) that holds the vehicle at `mass_kg` in hover
    /// (PX4 MPC_THR_HOVER). Replaced at run time by `set_hover_thrust_norm`.
    pub hover_thrust_norm: f64,
    /// How the thrust answers a setpoint (delay, then first-order lag): the
    /// one actuation model of the applied-control reconstruction, the
    /// disturbance observer and the mass estimator.
    pub thrust: crate::thrust::ThrustResponse,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self {
            mass_kg: 1.121,
            gravity_mps2: 9.8,
            hover_thrust_norm: 0.5,
            thrust: crate::thrust::ThrustResponse::default(),
        }
    }
}

impl VehicleConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        positive_max(
            &format!("{p}.mass_kg"),
            self.mass_kg,
            limits::MAX_MASS_KG,
            "kg",
        )?;
        // The Earth's surface gravity, poles to equator and altitude.
        Range::closed(9.7, 9.9).check(&format!("{p}.gravity_mps2"), self.gravity_mps2, "m/s^2")?;
        Range::positive().below(1.0).check(
            &format!("{p}.hover_thrust_norm"),
            self.hover_thrust_norm,
            "",
        )?;
        Ok(self.thrust.validate(&format!("{p}.thrust"))?)
    }
}

/// The cost (14) with Q = diag(q_position I3, q_velocity I3), R = r I3, and
/// the saturation bound kappa of (15).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostConfig {
    /// Weight on squared position error, 1/(m^2 s) in cost units. Paper: 1.
    pub q_position: f64,
    /// Weight on squared velocity error, s/m^2 in cost units. Paper: 1.
    pub q_velocity: f64,
    /// Weight r of R = r I3 on the control integrand (15), per N^2. Paper: 1.
    pub r: f64,
    /// Saturation bound kappa on each component of the virtual control u_c, N.
    /// Must be below m g. Paper: 10.
    pub kappa_n: f64,
}

impl Default for CostConfig {
    fn default() -> Self {
        Self {
            q_position: 1.0,
            q_velocity: 1.0,
            r: 1.0,
            kappa_n: 10.0,
        }
    }
}

impl CostConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        let w = limits::MAX_COST_WEIGHT;
        positive_max(&format!("{p}.q_position"), self.q_position, w, "")?;
        positive_max(&format!("{p}.q_velocity"), self.q_velocity, w, "")?;
        positive_max(&format!("{p}.r"), self.r, w, "")?;
        positive_max(
            &format!("{p}.kappa_n"),
            self.kappa_n,
            limits::MAX_FORCE_N,
            "N",
        )
    }
}

/// Where the reference is placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anchor {
    /// Coordinates are absolute (local ENU origin).
    Absolute,
    /// The whole reference is translated so that p_d(0) is the vehicle's
    /// position at the first update: no initial error, whatever the start.
    Start,
}

/// The desired trajectory. Times are measured from the controller's first
/// update; positions are ENU metres (z up).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceConfig {
    /// The paper's figure-8 (52): p_d = c + [a_x cos(w t), a_y sin(2 w t), 0],
    /// w = 2 pi / period_s. Paper: c = [0, 0, 0.5], a = [1, 1], period 120 s.
    Figure8 {
        /// Centre, ENU m.
        center_enu_m: [f64; 3],
        /// Half-widths along x and y, m.
        amplitude_m: [f64; 2],
        /// Period of the x motion, s.
        period_s: f64,
        /// Absolute or relative to the start position.
        anchor: Anchor,
    },
    /// Hold a point.
    Hover {
        /// The point, ENU m.
        position_enu_m: [f64; 3],
        /// Absolute or relative to the start position.
        anchor: Anchor,
    },
    /// A horizontal circle, counter-clockwise seen from above.
    Circle {
        /// Centre, ENU m.
        center_enu_m: [f64; 3],
        /// Radius, m.
        radius_m: f64,
        /// Time per revolution, s.
        period_s: f64,
        /// Absolute or relative to the start position (p_d(0) = c + [r, 0, 0]).
        anchor: Anchor,
    },
    /// The user's reference: live setpoints (or a plan's waypoints) given
    /// by the shell, through the shaper (`shaper.rs`). The learning
    /// manoeuvre is flown first (`learning_manoeuvre`).
    External {
        /// A setpoint stream that stops this long makes the daemon hold
        /// the point where the reference can stop, s.
        #[serde(default = "default_setpoint_timeout_s")]
        timeout_s: f64,
        /// The shaper's limits; unset ones from the saturation kappa.
        #[serde(default)]
        limits: ShaperLimitsConfig,
        /// The learning manoeuvre flown (with probing) until the learned
        /// policy is switched in; default the paper's figure-8 around the
        /// take-over point.
        #[serde(default)]
        learning: Option<Box<ReferenceConfig>>,
        /// Where a re-learning (Remark 4) flies: on the user's reference
        /// (probing on) or on the learning manoeuvre where the vehicle is.
        #[serde(default)]
        relearn_on: RelearnOn,
    },
    /// A QGroundControl `.plan` flown through the shaper after the learning
    /// manoeuvre (the shell reads the file and gives its waypoints as targets).
    Plan {
        /// The `.plan` file (relative: to the working directory).
        file: std::path::PathBuf,
        /// The shaper's limits; unset ones from the saturation kappa.
        #[serde(default)]
        limits: ShaperLimitsConfig,
        /// The learning manoeuvre flown first (default the paper's figure-8
        /// around the take-over point).
        #[serde(default)]
        learning: Option<Box<ReferenceConfig>>,
        /// Where a re-learning (Remark 4) flies: on the user's reference
        /// (probing on) or on the learning manoeuvre where the vehicle is.
        #[serde(default)]
        relearn_on: RelearnOn,
    },
    /// Straight segments between waypoints with a minimum-jerk (quintic)
    /// profile on each segment: rest to rest, continuous p, v, a.
    Waypoints {
        /// Waypoints, ENU m; the first is the start point.
        points_enu_m: Vec<[f64; 3]>,
        /// Peak speed on a segment, m/s.
        max_speed_mps: f64,
        /// Peak acceleration on a segment, m/s^2.
        max_accel_mps2: f64,
        /// Rest at each waypoint, s.
        dwell_s: f64,
        /// Absolute or relative to the start position.
        anchor: Anchor,
    },
}

/// Where a re-learning flies with a user's reference.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RelearnOn {
    /// On the user's reference, with probing noise: the work goes on.
    #[default]
    UserReference,
    /// On the learning manoeuvre, placed at the reference's position; the
    /// user's reference again once the re-learned policy is switched in.
    Manoeuvre,
}

fn default_setpoint_timeout_s() -> f64 {
    1.0
}

/// The shaper's limits (`shaper.rs`). Unset: the acceleration the
/// saturation leaves for feedback (half of kappa / m per axis), a jerk of
/// twice that per second, 2 m/s horizontal and 1 m/s vertical.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShaperLimitsConfig {
    /// Speed per horizontal axis, m/s.
    pub max_speed_xy_mps: Option<f64>,
    /// Vertical speed, m/s.
    pub max_speed_z_mps: Option<f64>,
    /// Acceleration per axis, m/s^2.
    pub max_accel_mps2: Option<f64>,
    /// Jerk per axis, m/s^3.
    pub max_jerk_mps3: Option<f64>,
}

impl ShaperLimitsConfig {
    fn validate(&self, p: &str, mass_kg: f64, kappa_n: f64) -> Result<(), ConfigError> {
        for (k, v, max, unit) in [
            (
                "max_speed_xy_mps",
                self.max_speed_xy_mps,
                limits::MAX_SPEED_MPS,
                "m/s",
            ),
            (
                "max_speed_z_mps",
                self.max_speed_z_mps,
                limits::MAX_SPEED_MPS,
                "m/s",
            ),
            (
                "max_accel_mps2",
                self.max_accel_mps2,
                limits::MAX_ACCEL_MPS2,
                "m/s^2",
            ),
            ("max_jerk_mps3", self.max_jerk_mps3, 1000.0, "m/s^3"),
        ] {
            if let Some(v) = v {
                positive_max(&format!("{p}.{k}"), v, max, unit)?;
            }
        }
        if let Some(a) = self.max_accel_mps2 {
            let top = kappa_n / mass_kg;
            if a > top {
                return Err(invalid(
                    &format!("{p}.max_accel_mps2"),
                    format!(
                        "must be at most cost.kappa_n / vehicle.mass_kg = {top:.2} m/s^2 (the \
                         saturation: more feed-forward than the policy can give), got {a}"
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        ReferenceConfig::Figure8 {
            center_enu_m: [0.0, 0.0, 0.5],
            amplitude_m: [1.0, 1.0],
            period_s: 120.0,
            anchor: Anchor::Start,
        }
    }
}

impl ReferenceConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        let vec3 = |k: &str, v: &[f64; 3]| -> Result<(), ConfigError> {
            for (i, x) in v.iter().enumerate() {
                abs_max(&format!("{p}.{k}[{i}]"), *x, limits::MAX_DISTANCE_M, "m")?;
            }
            Ok(())
        };
        match self {
            ReferenceConfig::Figure8 {
                center_enu_m,
                amplitude_m,
                period_s,
                ..
            } => {
                vec3("center_enu_m", center_enu_m)?;
                for (i, a) in amplitude_m.iter().enumerate() {
                    non_negative_max(
                        &format!("{p}.amplitude_m[{i}]"),
                        *a,
                        limits::MAX_DISTANCE_M,
                        "m",
                    )?;
                }
                positive_max(
                    &format!("{p}.period_s"),
                    *period_s,
                    limits::MAX_DURATION_S,
                    "s",
                )
            }
            ReferenceConfig::Hover { position_enu_m, .. } => vec3("position_enu_m", position_enu_m),
            // The limits against the vehicle: ControllerConfig::validate.
            ReferenceConfig::Plan { file, .. } if file.as_os_str().is_empty() => Err(invalid(
                &format!("{p}.file"),
                "must name a QGroundControl .plan file".to_string(),
            )),
            ReferenceConfig::Plan { .. } => Ok(()),
            ReferenceConfig::External { timeout_s, .. } => positive_max(
                &format!("{p}.timeout_s"),
                *timeout_s,
                limits::MAX_DURATION_S,
                "s",
            ),
            ReferenceConfig::Circle {
                center_enu_m,
                radius_m,
                period_s,
                ..
            } => {
                vec3("center_enu_m", center_enu_m)?;
                non_negative_max(
                    &format!("{p}.radius_m"),
                    *radius_m,
                    limits::MAX_DISTANCE_M,
                    "m",
                )?;
                positive_max(
                    &format!("{p}.period_s"),
                    *period_s,
                    limits::MAX_DURATION_S,
                    "s",
                )
            }
            ReferenceConfig::Waypoints {
                points_enu_m,
                max_speed_mps,
                max_accel_mps2,
                dwell_s,
                ..
            } => {
                count(
                    &format!("{p}.points_enu_m"),
                    points_enu_m.len(),
                    1,
                    limits::MAX_WAYPOINTS,
                )?;
                for (i, w) in points_enu_m.iter().enumerate() {
                    vec3(&format!("points_enu_m[{i}]"), w)?;
                }
                positive_max(
                    &format!("{p}.max_speed_mps"),
                    *max_speed_mps,
                    limits::MAX_SPEED_MPS,
                    "m/s",
                )?;
                positive_max(
                    &format!("{p}.max_accel_mps2"),
                    *max_accel_mps2,
                    limits::MAX_ACCEL_MPS2,
                    "m/s^2",
                )?;
                non_negative_max(
                    &format!("{p}.dwell_s"),
                    *dwell_s,
                    limits::MAX_DURATION_S,
                    "s",
                )
            }
        }
    }
}

/// How the desired yaw psi_d (free in (13)) is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum YawConfig {
    /// A fixed psi_d of the paper's x-y-z Euler angles, rad (ENU, 0 = nose
    /// east, counter-clockwise seen from above).
    Fixed {
        /// The angle, rad.
        psi_enu_rad: f64,
    },
    /// Hold the heading measured at the first update.
    #[default]
    HoldInitial,
}

/// The high-gain observer (42): delta pi1' = pi2, delta pi2' = -lambda1 pi2 - pi1 + gamma_d.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// delta, s: the observer's time scale (bandwidth 1/delta rad/s). The
    /// paper's "delta = 20" read as 1/20 s; read literally it diverges.
    pub delta_s: f64,
    /// lambda1 (dimensionless): s^2 + lambda1 s + 1 must be Hurwitz (> 0). Paper: 2.
    pub lambda1: f64,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            delta_s: 0.05,
            lambda1: 2.0,
        }
    }
}

/// Outer loop (12)-(13), (41)-(45).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OuterLoopConfig {
    /// Desired yaw.
    pub yaw: YawConfig,
    /// High-gain observer of the desired Euler angles and their rates.
    pub observer: ObserverConfig,
    /// Send the observer's rate estimate as body-rate feed-forward.
    pub body_rate_feed_forward: bool,
    /// External-force observer whose estimate (12) cancels (not in the paper).
    pub disturbance_observer: DisturbanceObserverConfig,
}

/// External-force (drag, wind, mass error) observer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceObserverConfig {
    /// Estimate the external force and cancel it in (12).
    pub enabled: bool,
    /// Observer bandwidth (double pole), rad/s.
    pub bandwidth_radps: f64,
    /// The vertical axis's bandwidth, rad/s (default `bandwidth_radps`): a
    /// downdraft through the rotors costs thrust within a tenth of a second,
    /// faster than wind and drag change the horizontal force.
    pub vertical_bandwidth_radps: Option<f64>,
    /// Largest force estimate applied, N.
    pub max_force_n: f64,
}

impl Default for DisturbanceObserverConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            bandwidth_radps: 5.0,
            vertical_bandwidth_radps: None,
            max_force_n: 3.0,
        }
    }
}

impl Default for OuterLoopConfig {
    fn default() -> Self {
        Self {
            yaw: YawConfig::default(),
            observer: ObserverConfig::default(),
            body_rate_feed_forward: true,
            disturbance_observer: DisturbanceObserverConfig::default(),
        }
    }
}

impl OuterLoopConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        if let YawConfig::Fixed { psi_enu_rad } = self.yaw {
            abs_max(
                &format!("{p}.yaw.psi_enu_rad"),
                psi_enu_rad,
                2.0 * std::f64::consts::PI,
                "rad",
            )?;
        }
        // A time scale in seconds (the paper's 20 means 1/20 s); above 1 s
        // it is too slow for attitude feed-forward.
        positive_max(
            &format!("{p}.observer.delta_s"),
            self.observer.delta_s,
            1.0,
            "s",
        )?;
        positive_max(
            &format!("{p}.observer.lambda1"),
            self.observer.lambda1,
            100.0,
            "",
        )?;
        // Beyond ~pi x the highest state rate a bandwidth means nothing.
        positive_max(
            &format!("{p}.disturbance_observer.bandwidth_radps"),
            self.disturbance_observer.bandwidth_radps,
            1000.0,
            "rad/s",
        )?;
        if let Some(w) = self.disturbance_observer.vertical_bandwidth_radps {
            positive_max(
                &format!("{p}.disturbance_observer.vertical_bandwidth_radps"),
                w,
                1000.0,
                "rad/s",
            )?;
        }
        non_negative_max(
            &format!("{p}.disturbance_observer.max_force_n"),
            self.disturbance_observer.max_force_n,
            limits::MAX_FORCE_N,
            "N",
        )
    }
}

/// The behaviour policy u_c = -k_position p~ - k_velocity v~ (per axis).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BehaviourConfig {
    /// Position gain, N/m. Paper: 1.
    pub k_position_n_per_m: f64,
    /// Velocity gain, N/(m/s). Paper: 1.
    pub k_velocity_n_per_mps: f64,
}

impl Default for BehaviourConfig {
    fn default() -> Self {
        Self {
            k_position_n_per_m: 1.0,
            k_velocity_n_per_mps: 1.0,
        }
    }
}

impl BehaviourConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        positive_max(
            &format!("{p}.k_position_n_per_m"),
            self.k_position_n_per_m,
            limits::MAX_GAIN,
            "N/m",
        )?;
        positive_max(
            &format!("{p}.k_velocity_n_per_mps"),
            self.k_velocity_n_per_mps,
            limits::MAX_GAIN,
            "N/(m/s)",
        )
    }
}

/// Probing noise n(t) = a_i (sin(8t)^2 cos(2t) + sin(20t)^4 cos(7t)) of (53),
/// added to the virtual control while learning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProbingConfig {
    /// Add probing while learning.
    pub enabled: bool,
    /// Amplitude a_i per ENU axis, N on u_c. The paper adds (53) with
    /// [0.15, 0.15, 0.075] to both the position and the velocity feed-forward
    /// of u_c = -p~ - v~, i.e. 2 x (53) on u_c: default [0.3, 0.3, 0.15].
    pub amplitude_n: [f64; 3],
    /// Give each axis its own waveform (time-shifted by
    /// `axis_time_offset_s`) instead of the paper's common waveform.
    pub independent_axes: bool,
    /// Time shift of each axis's waveform when `independent_axes`, s.
    pub axis_time_offset_s: [f64; 3],
    /// Fraction of the probing kept while the learned policy flies (0..1):
    /// the excitation that keeps Remark 4's monitor (the Bellman residual of
    /// the learned weights on fresh data) informative. On-policy data
    /// without it leave the residual undetermined (measured O(1) in steady
    /// flight against 6e-5 with 5 %); 0 turns the monitor's test off in
    /// practice. 5 % costs ~2 mm of tracking on the paper's vehicle.
    pub monitor_fraction: f64,
}

impl Default for ProbingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            amplitude_n: [0.3, 0.3, 0.15],
            independent_axes: false,
            axis_time_offset_s: [0.0, 1.7, 3.1],
            monitor_fraction: 0.05,
        }
    }
}

impl ProbingConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        for i in 0..3 {
            non_negative_max(
                &format!("{p}.amplitude_n[{i}]"),
                self.amplitude_n[i],
                limits::MAX_FORCE_N,
                "N",
            )?;
            abs_max(
                &format!("{p}.axis_time_offset_s[{i}]"),
                self.axis_time_offset_s[i],
                limits::MAX_DURATION_S,
                "s",
            )?;
        }
        non_negative_max(
            &format!("{p}.monitor_fraction"),
            self.monitor_fraction,
            1.0,
            "",
        )
    }
}

/// Which weight-update rule Algorithm 1 uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LearnerMethod {
    /// Batch least squares (SVD) per axis, policy iteration re-solved on the
    /// stored samples (default).
    LeastSquares,
    /// The paper's normalised gradient law (39) on the joint 24-weight vector.
    Gradient,
}

/// What "the applied virtual control" in the regression (36) is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AppliedControl {
    /// u_f Omega(q_measured) e3 - m g e3 - m pdd_d: commanded thrust along the
    /// measured thrust axis (what the attitude loop really achieved
    /// horizontally; vertically it takes the command as applied, so any
    /// actuation delay biases the z regression: 1 ms costs ~4 %, 2 ms fail).
    MeasuredAttitude,
    /// The commanded u_c itself (the paper read literally; fails on the
    /// horizontal axes when the attitude loop cannot follow the probing).
    Commanded,
    /// The total force m v~' acting on the error dynamics, from the measured
    /// position and velocity by integration by parts (no derivative, no
    /// thrust model): drag, wind, gusts and motor lag are all "applied
    /// control", so the regression sees exactly (10). Default: immune to the
    /// delay between a state and the setpoint answering it taking effect.
    TotalForce,
}

/// The paper's gradient law (39): W' = -Gamma Phi (W^T Phi - Y) / (1 + Phi^T Phi)^2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GradientConfig {
    /// Learning rate on the 9 critic weights (Gamma = diag(gamma_critic I9,
    /// gamma_actor I15)), 1/s. Paper: 50.
    pub gamma_critic: f64,
    /// Learning rate on the 15 actor weights, 1/s. Paper: 5.
    pub gamma_actor: f64,
}

impl Default for GradientConfig {
    fn default() -> Self {
        Self {
            gamma_critic: 50.0,
            gamma_actor: 5.0,
        }
    }
}

/// Algorithm 1: data collection, regression, solver, convergence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Weight-update rule.
    pub method: LearnerMethod,
    /// Applied-control reconstruction for the regression.
    pub applied_control: AppliedControl,
    /// Reinforcement interval T of (23), s. Paper: 0.1.
    pub interval_s: f64,
    /// Data needed before the first solve, s of airborne flight.
    pub min_data_s: f64,
    /// Period of policy-iteration solves while learning, s.
    pub solve_every_s: f64,
    /// Maximum learning window, s: learning stops (without a switch if not
    /// converged) after this much airborne data. Paper: 100.
    pub max_window_s: f64,
    /// Largest acceptable condition number of a per-axis regression matrix
    /// (columns scaled to unit norm). Above it the solve is refused.
    pub max_condition: f64,
    /// Policy iterations j per solve, at most.
    pub max_policy_iterations: usize,
    /// Policy iteration stops when the relative change of the weights between
    /// j and j+1 is below this (dimensionless).
    pub policy_tolerance: f64,
    /// Learning has converged when the relative weight change between
    /// successive solves stays below this (dimensionless) ...
    pub convergence_tolerance: f64,
    /// ... for this many consecutive solves.
    pub convergence_consecutive: usize,
    /// Add an intercept column to each per-axis regression: absorbs the
    /// constant offsets that white sensor noise puts into products of the
    /// same sample (e.g. E[v^2] = v^2 + sigma^2).
    pub intercept: bool,
    /// Gains of the gradient law (39).
    pub gradient: GradientConfig,
    /// Offline smoothing of the stored error state before each solve.
    pub smoother: SmootherConfig,
}

/// Rauch-Tung-Striebel smoothing of the stored p~, v~ (inside the solve).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmootherConfig {
    /// Smooth before solving (for noisy state estimates).
    pub enabled: bool,
    /// Position noise of the state estimate (1 sigma), m.
    pub position_noise_m: f64,
    /// Velocity noise of the state estimate (1 sigma), m/s.
    pub velocity_noise_mps: f64,
    /// Spectral density of the unmodelled acceleration's rate, (m/s^3)^2 s.
    pub residual_accel_psd: f64,
}

impl Default for SmootherConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            position_noise_m: 0.01,
            velocity_noise_mps: 0.02,
            residual_accel_psd: 1.0,
        }
    }
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            method: LearnerMethod::LeastSquares,
            applied_control: AppliedControl::TotalForce,
            interval_s: 0.1,
            min_data_s: 3.0,
            solve_every_s: 1.0,
            max_window_s: 100.0,
            max_condition: 1e6,
            max_policy_iterations: 30,
            policy_tolerance: 1e-6,
            convergence_tolerance: 0.005,
            convergence_consecutive: 2,
            intercept: true,
            gradient: GradientConfig::default(),
            smoother: SmootherConfig::default(),
        }
    }
}

impl LearnerConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        let window = limits::MAX_LEARNING_WINDOW_S;
        positive_max(&format!("{p}.interval_s"), self.interval_s, window, "s")?;
        positive_max(&format!("{p}.min_data_s"), self.min_data_s, window, "s")?;
        if self.min_data_s < 10.0 * self.interval_s {
            return Err(invalid(
                &format!("{p}.min_data_s"),
                format!(
                    "must cover at least 10 intervals (10 x interval_s = {} s) for 8 unknowns per axis",
                    10.0 * self.interval_s
                ),
            ));
        }
        positive_max(
            &format!("{p}.solve_every_s"),
            self.solve_every_s,
            window,
            "s",
        )?;
        positive_max(&format!("{p}.max_window_s"), self.max_window_s, window, "s")?;
        if self.max_window_s < self.min_data_s {
            return Err(invalid(
                &format!("{p}.max_window_s"),
                "must be at least min_data_s",
            ));
        }
        // Beyond 1e16 a double cannot tell the columns apart.
        Range::above(1.0).at_most(1e16).check(
            &format!("{p}.max_condition"),
            self.max_condition,
            "",
        )?;
        count(
            &format!("{p}.max_policy_iterations"),
            self.max_policy_iterations,
            1,
            limits::MAX_POLICY_ITERATIONS,
        )?;
        positive_max(
            &format!("{p}.policy_tolerance"),
            self.policy_tolerance,
            1.0,
            "",
        )?;
        positive_max(
            &format!("{p}.convergence_tolerance"),
            self.convergence_tolerance,
            1.0,
            "",
        )?;
        count(
            &format!("{p}.convergence_consecutive"),
            self.convergence_consecutive,
            1,
            limits::MAX_CONSECUTIVE,
        )?;
        let sm = &self.smoother;
        positive_max(
            &format!("{p}.smoother.position_noise_m"),
            sm.position_noise_m,
            100.0,
            "m",
        )?;
        positive_max(
            &format!("{p}.smoother.velocity_noise_mps"),
            sm.velocity_noise_mps,
            limits::MAX_SPEED_MPS,
            "m/s",
        )?;
        positive_max(
            &format!("{p}.smoother.residual_accel_psd"),
            sm.residual_accel_psd,
            1e6,
            "(m/s^3)^2 s",
        )?;
        positive_max(
            &format!("{p}.gradient.gamma_critic"),
            self.gradient.gamma_critic,
            1e6,
            "1/s",
        )?;
        positive_max(
            &format!("{p}.gradient.gamma_actor"),
            self.gradient.gamma_actor,
            1e6,
            "1/s",
        )
    }
}

/// Safety gate, switch and fallback.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// The learned linearised gains (kappa x actor linear weights) must lie
    /// within [behaviour / ratio, behaviour x ratio] per axis (dimensionless, > 1).
    pub gain_ratio_max: f64,
    /// Position-error half-range over which the learned policy must be
    /// monotone, m.
    pub monotone_range_m: f64,
    /// Velocity-error half-range over which the learned policy must be
    /// monotone, m/s.
    pub monotone_range_mps: f64,
    /// Largest acceptable relative RMS Bellman residual of the solve
    /// (dimensionless, RMS(e) / RMS(Y)).
    pub residual_max: f64,
    /// Duration of the blend from behaviour (+ probing) to the learned policy, s.
    pub switch_blend_s: f64,
    /// Fall back to the behaviour policy when the position error exceeds this
    /// while flying the learned policy, m.
    pub fallback_error_m: f64,
    /// Rolling window of learned-phase data on which the learned policy's
    /// Bellman residual is evaluated (telemetry `bellman_residual`), s.
    pub monitor_window_s: f64,
    /// Time under probing noise is bounded by `learner.max_window_s`; once
    /// a window ran out (the gate kept refusing, or nothing converged) the
    /// last accepted policy (or the behaviour policy) flies without
    /// probing, and after this long learning is tried again with a fresh
    /// window, s. 0 = never again this flight.
    pub retry_after_s: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            gain_ratio_max: 4.0,
            monotone_range_m: 1.0,
            monotone_range_mps: 1.0,
            residual_max: 0.2,
            switch_blend_s: 0.5,
            fallback_error_m: 2.0,
            monitor_window_s: 5.0,
            retry_after_s: 0.0,
        }
    }
}

impl SupervisorConfig {
    fn validate(&self, p: &str) -> Result<(), ConfigError> {
        Range::above(1.0).at_most(100.0).check(
            &format!("{p}.gain_ratio_max"),
            self.gain_ratio_max,
            "",
        )?;
        positive_max(
            &format!("{p}.monotone_range_m"),
            self.monotone_range_m,
            limits::MAX_DISTANCE_M,
            "m",
        )?;
        positive_max(
            &format!("{p}.monotone_range_mps"),
            self.monotone_range_mps,
            limits::MAX_SPEED_MPS,
            "m/s",
        )?;
        positive_max(&format!("{p}.residual_max"), self.residual_max, 10.0, "")?;
        non_negative_max(
            &format!("{p}.switch_blend_s"),
            self.switch_blend_s,
            limits::MAX_DURATION_S,
            "s",
        )?;
        positive_max(
            &format!("{p}.fallback_error_m"),
            self.fallback_error_m,
            limits::MAX_DISTANCE_M,
            "m",
        )?;
        positive_max(
            &format!("{p}.monitor_window_s"),
            self.monitor_window_s,
            limits::MAX_LEARNING_WINDOW_S,
            "s",
        )?;
        non_negative_max(
            &format!("{p}.retry_after_s"),
            self.retry_after_s,
            limits::MAX_DURATION_S,
            "s",
        )
    }
}
