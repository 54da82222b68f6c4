//! Scenario files: the vehicle, its actuators, the air around it, sensor
//! noise, the link, and timed events, read from YAML.
//!
//! Every section is optional and defaults to the paper's ideal case, so a
//! scenario only states what it changes. Unknown keys are refused
//! (`deny_unknown_fields`) and every number is checked by [`Scenario::validate`]
//! through `irl_range::Range`, whose errors name the key path and the reason.

use irl_range::{Range, RangeError};
use serde::Deserialize;
use std::path::Path;

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("scenario YAML: {0}")]
    Yaml(#[from] serde_yaml::Error),
    #[error("scenario key `{key}`: {reason}")]
    Invalid { key: String, reason: String },
}

impl From<RangeError> for ScenarioError {
    fn from(e: RangeError) -> Self {
        ScenarioError::Invalid {
            key: e.key,
            reason: e.reason,
        }
    }
}

fn invalid(key: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.into(),
        reason: reason.into(),
    }
}

/// A complete simulation setup.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Free text shown in logs.
    pub name: String,
    pub vehicle: VehicleConfig,
    pub motors: MotorConfig,
    pub aero: AeroConfig,
    pub wind: WindConfig,
    pub noise: NoiseConfig,
    pub attitude_control: AttitudeControlConfig,
    pub position_control: PositionControlConfig,
    pub physics: PhysicsConfig,
    pub initial: InitialConfig,
    pub px4: Px4Config,
    /// Geodetic origin of the local NED frame (for GLOBAL_POSITION_INT / HOME_POSITION).
    pub home: HomeConfig,
    /// Faults applied to every link from the start.
    pub link_faults: LinkFaults,
    /// Changes at given simulation times.
    pub events: Vec<Event>,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "default".into(),
            vehicle: VehicleConfig::default(),
            motors: MotorConfig::default(),
            aero: AeroConfig::default(),
            wind: WindConfig::default(),
            noise: NoiseConfig::default(),
            attitude_control: AttitudeControlConfig::default(),
            position_control: PositionControlConfig::default(),
            physics: PhysicsConfig::default(),
            initial: InitialConfig::default(),
            px4: Px4Config::default(),
            home: HomeConfig::default(),
            link_faults: LinkFaults::default(),
            events: Vec::new(),
        }
    }
}

/// Rigid-body parameters of equations (1)-(4).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Nominal mass m, kg (payload events change the true mass, not this).
    pub mass_kg: f64,
    /// Principal moments of inertia J = diag(Jxx, Jyy, Jzz) in the FRD body frame, kg m^2.
    pub inertia_diag_kgm2: [f64; 3],
    /// Total thrust of all rotors at full command, N. Thrust model:
    /// `thrust_n = max_thrust_n * ((1 - f) u + f u^2)` with `u = thrust_norm`
    /// and `f = thrust_curve_factor` (linear by default, as PX4 SIH).
    pub max_thrust_n: f64,
    /// f above, 0..1, like PX4's THR_MDL_FAC (0 = linear, 1 = quadratic).
    pub thrust_curve_factor: f64,
    /// Per-axis limit of the body torque the rotors can make, FRD, N m (none = unlimited).
    pub max_torque_nm: Option<[f64; 3]>,
    /// Gravity g, m/s^2 (the paper uses 9.8).
    pub gravity_mps2: f64,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            mass_kg: 1.121,
            inertia_diag_kgm2: [0.01, 0.0082, 0.0148],
            max_thrust_n: 22.0,
            thrust_curve_factor: 0.0,
            max_torque_nm: None,
            gravity_mps2: 9.8,
        }
    }
}

impl VehicleConfig {
    /// The thrust model: normalised command (0..1) -> newtons.
    pub fn thrust_n(&self, thrust_norm: f64) -> f64 {
        let u = thrust_norm.clamp(0.0, 1.0);
        let f = self.thrust_curve_factor;
        self.max_thrust_n * ((1.0 - f) * u + f * u * u)
    }

    /// Its inverse: the normalised command that produces `thrust_n`.
    pub fn thrust_norm_for(&self, thrust_n: f64) -> f64 {
        let y = (thrust_n / self.max_thrust_n).clamp(0.0, 1.0);
        let f = self.thrust_curve_factor;
        if f < 1e-12 {
            return y;
        }
        // f u^2 + (1 - f) u - y = 0, positive root
        let b = 1.0 - f;
        ((-b + (b * b + 4.0 * f * y).sqrt()) / (2.0 * f)).clamp(0.0, 1.0)
    }
}

/// How the rotors follow the commanded thrust and torque.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum MotorModel {
    /// Thrust and torque equal the command instantly.
    #[default]
    Ideal,
    /// First-order lag with `time_constant_s` on thrust and on torque.
    FirstOrder,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MotorConfig {
    pub model: MotorModel,
    /// Lag time constant for `first_order`, s (PX4 SIH: 0.05).
    pub time_constant_s: f64,
}

impl Default for MotorConfig {
    fn default() -> Self {
        MotorConfig {
            model: MotorModel::Ideal,
            time_constant_s: 0.05,
        }
    }
}

/// Aerodynamic damping.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct AeroConfig {
    /// Linear drag on the air-relative velocity, N per m/s: F = -c (v - v_wind).
    pub drag_n_per_mps: f64,
    /// Angular damping, N m per rad/s: tau = -c omega.
    pub angular_damping_nm_per_radps: f64,
    /// Total rotor disc area, m^2: air flowing into the discs (a climb
    /// through the air, a downdraft) costs thrust as in ArduPilot's SITL
    /// motor model (`plant::inflow_thrust_factor`). 0 = no such loss.
    pub prop_disc_area_m2: f64,
}

/// Wind: a constant part plus first-order Gauss-Markov gusts, plus
/// ArduPilot's turbulence.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    /// Mean wind velocity in NED, m/s (the air moves this way).
    pub constant_ned_mps: [f64; 3],
    pub gusts: GustConfig,
    /// Turbulence as ArduCopter's SITL makes it for `SIM_WIND_TURB` (m/s,
    /// 0 = off): a vertical and a horizontal air velocity, each first-order
    /// (standard deviation this value, correlation time
    /// [`TURBULENCE_TIME_S`]), the horizontal one in a direction drawn
    /// afresh every physics step.
    pub turbulence_mps: f64,
    /// How the constant wind varies with height above the ground, as
    /// ArduCopter's SITL has it (`SIM_WIND_T`, `SIM_WIND_T_ALT`,
    /// `SIM_WIND_T_COEF`); gusts and turbulence are not scaled.
    pub profile: WindProfile,
    /// Dryden turbulence (MIL-F-8785C low altitude, [`crate::dryden`]);
    /// absent = off. Independent of `turbulence_mps`: both may be set.
    pub dryden: Option<DrydenConfig>,
}

/// The Dryden model's parameters: the wind at 20 ft (6.096 m) sets the
/// intensities, the height above ground the scale lengths.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DrydenConfig {
    /// W20, the wind speed at 20 ft (6.096 m), m/s: `sigma_w = 0.1 W20`.
    /// Give this or `intensity`. 0 = no turbulence.
    pub wind_at_6m_mps: Option<f64>,
    /// MIL-F-8785C's low-altitude W20 for light (15 kt), moderate (30 kt)
    /// or severe (45 kt) turbulence. Give this or `wind_at_6m_mps`.
    pub intensity: Option<DrydenIntensity>,
    /// Heights below this are taken as this, m (the standard's form starts
    /// at 10 ft; the scale lengths would go to zero at the ground).
    pub floor_height_m: f64,
    /// The airspeed V of the frozen field is never below this, m/s: a
    /// vehicle at rest in calm air would otherwise see a field that never
    /// changes (time scales L/V going to infinity).
    pub min_airspeed_mps: f64,
}

impl Default for DrydenConfig {
    fn default() -> Self {
        DrydenConfig {
            wind_at_6m_mps: None,
            intensity: None,
            floor_height_m: crate::dryden::LOW_ALTITUDE_MIN_M,
            min_airspeed_mps: 1.0,
        }
    }
}

impl DrydenConfig {
    /// W20, m/s: the explicit value or the intensity's.
    pub fn wind_at_6m_mps(&self) -> f64 {
        match (self.wind_at_6m_mps, self.intensity) {
            (Some(w), _) => w,
            (None, Some(i)) => i.wind_at_6m_mps(),
            (None, None) => 0.0,
        }
    }
}

/// MIL-F-8785C's low-altitude turbulence levels.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum DrydenIntensity {
    /// W20 15 kt (7.7 m/s).
    Light,
    /// W20 30 kt (15.4 m/s).
    Moderate,
    /// W20 45 kt (23.2 m/s).
    Severe,
}

impl DrydenIntensity {
    /// W20, m/s.
    pub fn wind_at_6m_mps(self) -> f64 {
        let kt = match self {
            DrydenIntensity::Light => 15.0,
            DrydenIntensity::Moderate => 30.0,
            DrydenIntensity::Severe => 45.0,
        };
        kt * crate::dryden::KNOT_MPS
    }
}

/// The constant wind against height (ArduPilot's `SIM_WIND_T`).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum WindProfile {
    /// The same at every height (`SIM_WIND_T` 1).
    #[default]
    Uniform,
    /// Below `full_altitude_m` the speed is `sqrt(h / full_altitude_m)`
    /// of the full speed (`SIM_WIND_T` 0, ArduPilot's default, 60 m).
    SquareRoot {
        /// Height of the full speed, m (`SIM_WIND_T_ALT`).
        full_altitude_m: f64,
    },
    /// The speed changes by `coef_mps_per_m` per metre from
    /// `full_altitude_m`, never below zero (`SIM_WIND_T` 2).
    Linear {
        /// Height of the full speed, m (`SIM_WIND_T_ALT`).
        full_altitude_m: f64,
        /// Change per metre of height, (m/s)/m (`SIM_WIND_T_COEF`).
        coef_mps_per_m: f64,
    },
}

impl WindProfile {
    /// The speed of a `full_mps` wind at `height_m` above the ground.
    pub fn speed_at(&self, full_mps: f64, height_m: f64) -> f64 {
        match *self {
            WindProfile::Uniform => full_mps,
            WindProfile::SquareRoot { full_altitude_m } if height_m < full_altitude_m => {
                full_mps * (height_m.max(0.0) / full_altitude_m).sqrt()
            }
            WindProfile::SquareRoot { .. } => full_mps,
            WindProfile::Linear {
                full_altitude_m,
                coef_mps_per_m,
            } => (full_mps + (height_m - full_altitude_m) * coef_mps_per_m).max(0.0),
        }
    }
}

/// Correlation time of ArduPilot's turbulence: its filter coefficient 0.98
/// per step of its 1200 Hz physics, -1 / (1200 ln 0.98) s.
pub const TURBULENCE_TIME_S: f64 = 0.041_25;

/// Gusts: per NED axis an Ornstein-Uhlenbeck process (Dryden-like, first order).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GustConfig {
    /// Standard deviation of the gust velocity per NED axis, m/s (0 = off).
    pub sigma_ned_mps: [f64; 3],
    /// Correlation time of the gusts, s.
    pub time_constant_s: f64,
}

impl Default for GustConfig {
    fn default() -> Self {
        GustConfig {
            sigma_ned_mps: [0.0; 3],
            time_constant_s: 2.0,
        }
    }
}

/// White Gaussian noise (standard deviations) on every published state, and
/// a constant velocity-estimate offset.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Position, m, per NED axis.
    pub position_m: f64,
    /// Velocity, m/s, per NED axis.
    pub velocity_mps: f64,
    /// Attitude, rad, a small rotation per body axis.
    pub attitude_rad: f64,
    /// Body rates (gyro), rad/s, per axis.
    pub rate_radps: f64,
    /// Specific force (accelerometer), m/s^2, per axis.
    pub accel_mps2: f64,
    /// Constant offset of the published velocity against the rate of the
    /// published position, NED m/s: PX4's EKF2 on SIH reports velocities
    /// 0.05-0.3 m/s away from the rate of its own position estimate.
    pub velocity_offset_ned_mps: [f64; 3],
}

/// The vehicle's inner loop: the paper's quaternion attitude controller (46)-(51).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudeControlConfig {
    /// Proportional gain on the error quaternion's vector part, N m (paper: 4).
    pub kp: f64,
    /// Derivative gain on the body-rate error, N m per rad/s (paper: 0.5).
    pub kd: f64,
}

impl Default for AttitudeControlConfig {
    fn default() -> Self {
        AttitudeControlConfig { kp: 4.0, kd: 0.5 }
    }
}

/// The SITL's own position controller (hold, take-off, land, failsafe).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PositionControlConfig {
    /// Position error -> velocity setpoint, 1/s.
    pub pos_gain_per_s: f64,
    /// Velocity error -> acceleration, 1/s.
    pub vel_gain_per_s: f64,
    /// Integral of the vertical velocity error -> acceleration, 1/s^2.
    pub vel_z_integral_per_s2: f64,
    /// Integral of the horizontal velocity error -> acceleration, 1/s^2 (rejects steady wind).
    pub vel_xy_integral_per_s2: f64,
    /// Horizontal speed limit, m/s.
    pub max_speed_xy_mps: f64,
    /// Climb rate limit, m/s (PX4 MPC_Z_VEL_MAX_UP).
    pub max_climb_mps: f64,
    /// Descent rate limit, m/s (PX4 MPC_Z_VEL_MAX_DN).
    pub max_descent_mps: f64,
    /// Tilt limit, rad.
    pub max_tilt_rad: f64,
    /// Take-off altitude above home when NAV_TAKEOFF gives none, m (PX4 MIS_TAKEOFF_ALT).
    pub takeoff_alt_m: f64,
    /// Landing descent rate, m/s (PX4 MPC_LAND_SPEED).
    pub land_speed_mps: f64,
}

impl Default for PositionControlConfig {
    fn default() -> Self {
        PositionControlConfig {
            pos_gain_per_s: 1.0,
            vel_gain_per_s: 2.0,
            vel_z_integral_per_s2: 0.5,
            vel_xy_integral_per_s2: 0.4,
            max_speed_xy_mps: 5.0,
            max_climb_mps: 3.0,
            max_descent_mps: 1.5,
            max_tilt_rad: 0.6,
            takeoff_alt_m: 2.5,
            land_speed_mps: 0.7,
        }
    }
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Fixed RK4 step rate, Hz. Commands are held constant over a step.
    pub rate_hz: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig { rate_hz: 1000.0 }
    }
}

/// Where and how the flight starts.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct InitialConfig {
    /// Start flying (armed, level, attitude target preset to hover thrust)
    /// instead of disarmed on the ground.
    pub airborne: bool,
    /// Start position in NED, m. Down must be <= 0 (the ground is down = 0).
    pub position_ned_m: [f64; 3],
    /// Start heading, rad, clockwise from north.
    pub yaw_rad: f64,
}

/// PX4 behaviour and the parameters a companion can read.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Px4Config {
    /// MAV_SYS_ID.
    pub system_id: u8,
    /// COM_OF_LOSS_T: offboard setpoint loss timeout, s.
    pub com_of_loss_t_s: f64,
    /// COM_OBL_RC_ACT: action on offboard loss (0 position, 1 altitude, 4 land, 5 hold; others hold).
    pub com_obl_rc_act: i32,
    /// COM_DISARM_LAND: auto-disarm after landing, s.
    pub com_disarm_land_s: f64,
    /// COM_DISARM_PRFLT: auto-disarm when armed but never taken off, s.
    pub com_disarm_prflt_s: f64,
}

impl Default for Px4Config {
    fn default() -> Self {
        Px4Config {
            system_id: 1,
            com_of_loss_t_s: 1.0,
            com_obl_rc_act: 0,
            com_disarm_land_s: 2.0,
            com_disarm_prflt_s: 10.0,
        }
    }
}

/// Where local NED (0, 0, 0) is on the earth (PX4 SITL's default: Zurich).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HomeConfig {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
}

impl Default for HomeConfig {
    fn default() -> Self {
        HomeConfig {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        }
    }
}

/// Link impairments, applied to frames the SITL sends (loss also to frames it receives).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LinkFaults {
    /// Probability that a frame is dropped, 0..1.
    pub loss: f64,
    /// Fixed delay of outgoing frames, ms of simulation time.
    pub delay_ms: f64,
    /// Extra uniform random delay 0..jitter_ms, ms of simulation time.
    pub jitter_ms: f64,
    /// Probability that an outgoing frame is sent twice, 0..1.
    pub duplicate: f64,
}

impl LinkFaults {
    /// True when the link is perfect.
    pub fn is_clean(&self) -> bool {
        self.loss == 0.0 && self.delay_ms == 0.0 && self.jitter_ms == 0.0 && self.duplicate == 0.0
    }
}

/// A change at simulation time `at_s`. Give at least one change.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Event {
    /// Simulation time since boot, s.
    pub at_s: f64,
    /// New true mass, kg.
    pub mass_kg: Option<f64>,
    /// New true mass as a multiple of the nominal `vehicle.mass_kg`.
    pub mass_scale: Option<f64>,
    /// New constant wind, NED m/s.
    pub wind_ned_mps: Option<[f64; 3]>,
    /// New gust process.
    pub gusts: Option<GustConfig>,
    /// New turbulence (`wind.turbulence_mps`), m/s.
    pub turbulence_mps: Option<f64>,
    /// New Dryden turbulence (`wind.dryden`; `wind_at_6m_mps: 0` stops it).
    pub dryden: Option<DrydenConfig>,
    /// New link faults.
    pub link_faults: Option<LinkFaults>,
    /// Which link (0-based, in `--link` order) `link_faults` applies to; all when absent.
    pub link: Option<usize>,
}

impl Scenario {
    /// Parse and validate YAML text.
    pub fn from_yaml_str(text: &str) -> Result<Scenario, ScenarioError> {
        let scenario: Scenario = serde_yaml::from_str(text)?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Read, parse and validate a scenario file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_yaml_str(&text)
    }

    /// Normalised thrust that balances the nominal weight: PX4's MPC_THR_HOVER.
    pub fn hover_thrust_norm(&self) -> f64 {
        self.vehicle
            .thrust_norm_for(self.vehicle.mass_kg * self.vehicle.gravity_mps2)
    }

    /// Check every number; the error names the key.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let v = &self.vehicle;
        positive("vehicle.mass_kg", v.mass_kg)?;
        for (i, j) in v.inertia_diag_kgm2.iter().enumerate() {
            positive(&format!("vehicle.inertia_diag_kgm2[{i}]"), *j)?;
        }
        let [a, b, c] = v.inertia_diag_kgm2;
        if a + b < c || b + c < a || a + c < b {
            return Err(invalid(
                "vehicle.inertia_diag_kgm2",
                "violates the triangle inequality of a rigid body",
            ));
        }
        positive("vehicle.max_thrust_n", v.max_thrust_n)?;
        positive("vehicle.gravity_mps2", v.gravity_mps2)?;
        Range::closed(0.0, 1.0).check("vehicle.thrust_curve_factor", v.thrust_curve_factor, "")?;
        if let Some(t) = v.max_torque_nm {
            for (i, x) in t.iter().enumerate() {
                positive(&format!("vehicle.max_torque_nm[{i}]"), *x)?;
            }
        }
        if v.mass_kg * v.gravity_mps2 >= v.max_thrust_n {
            return Err(invalid(
                "vehicle.max_thrust_n",
                format!(
                    "{} N cannot lift {} kg (weight {:.2} N)",
                    v.max_thrust_n,
                    v.mass_kg,
                    v.mass_kg * v.gravity_mps2
                ),
            ));
        }
        if self.motors.model == MotorModel::FirstOrder {
            positive("motors.time_constant_s", self.motors.time_constant_s)?;
        }
        non_negative("aero.drag_n_per_mps", self.aero.drag_n_per_mps)?;
        non_negative("aero.prop_disc_area_m2", self.aero.prop_disc_area_m2)?;
        non_negative("wind.turbulence_mps", self.wind.turbulence_mps)?;
        match self.wind.profile {
            WindProfile::Uniform => {}
            WindProfile::SquareRoot { full_altitude_m } => {
                positive("wind.profile.full_altitude_m", full_altitude_m)?
            }
            WindProfile::Linear {
                full_altitude_m,
                coef_mps_per_m,
            } => {
                non_negative("wind.profile.full_altitude_m", full_altitude_m)?;
                Range::finite().check("wind.profile.coef_mps_per_m", coef_mps_per_m, "(m/s)/m")?;
            }
        }
        non_negative(
            "aero.angular_damping_nm_per_radps",
            self.aero.angular_damping_nm_per_radps,
        )?;
        finite3("wind.constant_ned_mps", self.wind.constant_ned_mps)?;
        check_gusts("wind.gusts", &self.wind.gusts)?;
        if let Some(d) = &self.wind.dryden {
            check_dryden("wind.dryden", d)?;
        }
        let n = &self.noise;
        non_negative("noise.position_m", n.position_m)?;
        non_negative("noise.velocity_mps", n.velocity_mps)?;
        non_negative("noise.attitude_rad", n.attitude_rad)?;
        non_negative("noise.rate_radps", n.rate_radps)?;
        non_negative("noise.accel_mps2", n.accel_mps2)?;
        finite3("noise.velocity_offset_ned_mps", n.velocity_offset_ned_mps)?;
        positive("attitude_control.kp", self.attitude_control.kp)?;
        positive("attitude_control.kd", self.attitude_control.kd)?;
        let p = &self.position_control;
        positive("position_control.pos_gain_per_s", p.pos_gain_per_s)?;
        positive("position_control.vel_gain_per_s", p.vel_gain_per_s)?;
        non_negative(
            "position_control.vel_z_integral_per_s2",
            p.vel_z_integral_per_s2,
        )?;
        non_negative(
            "position_control.vel_xy_integral_per_s2",
            p.vel_xy_integral_per_s2,
        )?;
        positive("position_control.max_speed_xy_mps", p.max_speed_xy_mps)?;
        positive("position_control.max_climb_mps", p.max_climb_mps)?;
        positive("position_control.max_descent_mps", p.max_descent_mps)?;
        Range::positive().below(1.5).check(
            "position_control.max_tilt_rad",
            p.max_tilt_rad,
            "rad",
        )?;
        positive("position_control.takeoff_alt_m", p.takeoff_alt_m)?;
        positive("position_control.land_speed_mps", p.land_speed_mps)?;
        let hz = self.physics.rate_hz;
        Range::closed(50.0, 100_000.0).check("physics.rate_hz", hz, "Hz")?;
        if (1e6 / hz).fract() != 0.0 {
            return Err(invalid(
                "physics.rate_hz",
                format!("the step 1/{hz} s must be a whole number of microseconds"),
            ));
        }
        finite3("initial.position_ned_m", self.initial.position_ned_m)?;
        if self.initial.position_ned_m[2] > 0.0 {
            return Err(invalid(
                "initial.position_ned_m",
                "down must be <= 0: the ground is at down = 0",
            ));
        }
        if self.initial.airborne && self.initial.position_ned_m[2] >= 0.0 {
            return Err(invalid(
                "initial.airborne",
                "an airborne start needs initial.position_ned_m down < 0",
            ));
        }
        Range::finite().check("initial.yaw_rad", self.initial.yaw_rad, "rad")?;
        let x = &self.px4;
        // 0 is the broadcast id.
        irl_range::check_count("px4.system_id", x.system_id.into(), 1, 255)?;
        positive("px4.com_of_loss_t_s", x.com_of_loss_t_s)?;
        // The values PX4 accepts.
        Range::closed(0.0, 7.0).check("px4.com_obl_rc_act", x.com_obl_rc_act.into(), "")?;
        positive("px4.com_disarm_land_s", x.com_disarm_land_s)?;
        positive("px4.com_disarm_prflt_s", x.com_disarm_prflt_s)?;
        Range::above(-85.0)
            .below(85.0)
            .check("home.lat_deg", self.home.lat_deg, "deg")?;
        Range::abs_at_most(180.0).check("home.lon_deg", self.home.lon_deg, "deg")?;
        Range::finite().check("home.alt_m", self.home.alt_m, "m")?;
        check_faults("link_faults", &self.link_faults)?;
        for (i, e) in self.events.iter().enumerate() {
            let k = format!("events[{i}]");
            non_negative(&format!("{k}.at_s"), e.at_s)?;
            if let Some(m) = e.mass_kg {
                positive(&format!("{k}.mass_kg"), m)?;
            }
            if let Some(s) = e.mass_scale {
                positive(&format!("{k}.mass_scale"), s)?;
            }
            if e.mass_kg.is_some() && e.mass_scale.is_some() {
                return Err(invalid(k, "give mass_kg or mass_scale, not both"));
            }
            let mass = e
                .mass_kg
                .or(e.mass_scale.map(|s| s * v.mass_kg))
                .unwrap_or(0.0);
            if mass * v.gravity_mps2 >= v.max_thrust_n {
                return Err(invalid(
                    format!("{k}.mass"),
                    format!("{mass} kg is too heavy for vehicle.max_thrust_n"),
                ));
            }
            if let Some(w) = e.wind_ned_mps {
                finite3(&format!("{k}.wind_ned_mps"), w)?;
            }
            if let Some(g) = &e.gusts {
                check_gusts(&format!("{k}.gusts"), g)?;
            }
            if let Some(t) = e.turbulence_mps {
                non_negative(&format!("{k}.turbulence_mps"), t)?;
            }
            if let Some(d) = &e.dryden {
                check_dryden(&format!("{k}.dryden"), d)?;
            }
            if let Some(f) = &e.link_faults {
                check_faults(&format!("{k}.link_faults"), f)?;
            }
            if e.link.is_some() && e.link_faults.is_none() {
                return Err(invalid(
                    format!("{k}.link"),
                    "only meaningful with link_faults",
                ));
            }
            if e.mass_kg.is_none()
                && e.mass_scale.is_none()
                && e.wind_ned_mps.is_none()
                && e.gusts.is_none()
                && e.turbulence_mps.is_none()
                && e.dryden.is_none()
                && e.link_faults.is_none()
            {
                return Err(invalid(k, "an event must change something"));
            }
        }
        Ok(())
    }
}

// Shorthands over [`Range`]: every number of a scenario is checked by it.

fn positive(key: &str, x: f64) -> Result<(), ScenarioError> {
    Ok(Range::positive().check(key, x, "")?)
}

fn non_negative(key: &str, x: f64) -> Result<(), ScenarioError> {
    Ok(Range::non_negative().check(key, x, "")?)
}

/// Each component finite; the key is the vector's.
fn finite3(key: &str, x: [f64; 3]) -> Result<(), ScenarioError> {
    for v in x {
        Range::finite().check(key, v, "")?;
    }
    Ok(())
}

fn probability(key: &str, x: f64) -> Result<(), ScenarioError> {
    Ok(Range::closed(0.0, 1.0).check(key, x, "")?)
}

fn check_gusts(key: &str, g: &GustConfig) -> Result<(), ScenarioError> {
    for (i, s) in g.sigma_ned_mps.iter().enumerate() {
        non_negative(&format!("{key}.sigma_ned_mps[{i}]"), *s)?;
    }
    positive(&format!("{key}.time_constant_s"), g.time_constant_s)
}

fn check_dryden(key: &str, d: &DrydenConfig) -> Result<(), ScenarioError> {
    match (d.wind_at_6m_mps, d.intensity) {
        (Some(_), Some(_)) => {
            return Err(invalid(key, "give wind_at_6m_mps or intensity, not both"))
        }
        (None, None) => return Err(invalid(key, "give wind_at_6m_mps or intensity")),
        (Some(w), None) => {
            Range::non_negative().check(&format!("{key}.wind_at_6m_mps"), w, "m/s")?
        }
        (None, Some(_)) => {}
    }
    Range::positive()
        .at_most(crate::dryden::LOW_ALTITUDE_MAX_M)
        .check(&format!("{key}.floor_height_m"), d.floor_height_m, "m")?;
    Ok(Range::positive().check(
        &format!("{key}.min_airspeed_mps"),
        d.min_airspeed_mps,
        "m/s",
    )?)
}

fn check_faults(key: &str, f: &LinkFaults) -> Result<(), ScenarioError> {
    probability(&format!("{key}.loss"), f.loss)?;
    probability(&format!("{key}.duplicate"), f.duplicate)?;
    non_negative(&format!("{key}.delay_ms"), f.delay_ms)?;
    non_negative(&format!("{key}.jitter_ms"), f.jitter_ms)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_paper_vehicle() {
        let s = Scenario::from_yaml_str("{}").unwrap();
        assert_eq!(s.vehicle.mass_kg, 1.121);
        assert_eq!(s.vehicle.inertia_diag_kgm2, [0.01, 0.0082, 0.0148]);
        assert_eq!(s.attitude_control.kp, 4.0);
        assert_eq!(s.attitude_control.kd, 0.5);
        assert_eq!(s.physics.rate_hz, 1000.0);
    }

    #[test]
    fn unknown_key_is_refused_with_its_name() {
        let e = Scenario::from_yaml_str("vehicle:\n  mass: 1.0\n").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("unknown field `mass`"), "{msg}");
    }

    #[test]
    fn invalid_values_name_the_key() {
        let cases = [
            ("vehicle:\n  mass_kg: -1\n", "vehicle.mass_kg"),
            ("vehicle:\n  max_thrust_n: 5\n", "vehicle.max_thrust_n"),
            ("link_faults:\n  loss: 1.5\n", "link_faults.loss"),
            ("events:\n  - at_s: 1\n", "events[0]"),
            (
                "events:\n  - at_s: 1\n    mass_scale: .nan\n",
                "events[0].mass_scale",
            ),
            ("physics:\n  rate_hz: 333\n", "physics.rate_hz"),
            (
                "initial:\n  airborne: true\n  position_ned_m: [0, 0, 0]\n",
                "initial.airborne",
            ),
            (
                "motors:\n  model: first_order\n  time_constant_s: 0\n",
                "motors.time_constant_s",
            ),
        ];
        for (yaml, key) in cases {
            match Scenario::from_yaml_str(yaml) {
                Err(ScenarioError::Invalid { key: k, .. }) => assert_eq!(k, key, "{yaml}"),
                other => panic!("{yaml}: expected Invalid({key}), got {other:?}"),
            }
        }
    }

    #[test]
    fn a_bad_value_is_refused_by_range_with_its_key_path() {
        let cases = [
            (
                "link_faults:\n  loss: 1.5\n",
                Range::closed(0.0, 1.0).check("link_faults.loss", 1.5, ""),
            ),
            (
                "home:\n  lat_deg: 90\n",
                Range::above(-85.0)
                    .below(85.0)
                    .check("home.lat_deg", 90.0, "deg"),
            ),
            (
                "events:\n  - at_s: -2\n    mass_scale: 1.1\n",
                Range::non_negative().check("events[0].at_s", -2.0, ""),
            ),
            (
                "wind:\n  gusts:\n    time_constant_s: 0\n",
                Range::positive().check("wind.gusts.time_constant_s", 0.0, ""),
            ),
        ];
        for (yaml, expected) in cases {
            let expected = expected.unwrap_err();
            match Scenario::from_yaml_str(yaml) {
                Err(ScenarioError::Invalid { key, reason }) => {
                    assert_eq!((key, reason), (expected.key, expected.reason), "{yaml}")
                }
                other => panic!("{yaml}: expected Invalid, got {other:?}"),
            }
        }
        let e = Scenario::from_yaml_str("physics:\n  rate_hz: 10\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "scenario key `physics.rate_hz`: must be a finite number in [50, 100000] Hz, got 10"
        );
    }

    #[test]
    fn bundled_scenarios_load() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "yaml") {
                Scenario::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 1);
    }
}
