//! The `failsafe:` section: stale-state, invalid-state and tracking limits, hand-back actions.

use serde::{Deserialize, Serialize};

use irl_core::config::ConfigError;

use super::mission::HandBack;

/// `failsafe:` section of the daemon configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailsafeConfig {
    /// Hand back when no valid state arrived for this long (s, wall clock).
    /// PX4's own offboard-loss timeout COM_OF_LOSS_T defaults to 1 s.
    pub state_timeout_s: f64,
    /// Hand back after this many invalid states in a row.
    pub max_invalid_states: u32,
    /// A position component beyond this is invalid (m, local NED).
    pub max_abs_position_m: f64,
    /// A speed beyond this is invalid (m/s).
    pub max_speed_mps: f64,
    /// A body rate component beyond this is invalid (rad/s).
    pub max_rate_radps: f64,
    /// A tilt (body z from vertical) beyond this is invalid (deg).
    pub max_tilt_deg: f64,
    /// Fall back to the behaviour policy beyond this tracking error (m).
    pub tracking_fallback_m: f64,
    /// Hand the vehicle back beyond this tracking error (m).
    pub tracking_hand_back_m: f64,
    /// The learner has diverged when a weight exceeds this magnitude.
    pub max_weight_abs: f64,
    /// Where the vehicle goes on a hand-back failsafe.
    pub hand_back: HandBack,
}

impl Default for FailsafeConfig {
    fn default() -> Self {
        Self {
            state_timeout_s: 0.5,
            max_invalid_states: 5,
            max_abs_position_m: 1000.0,
            max_speed_mps: 20.0,
            max_rate_radps: 10.0,
            max_tilt_deg: 70.0,
            tracking_fallback_m: 2.5,
            tracking_hand_back_m: 5.0,
            max_weight_abs: 100.0,
            hand_back: HandBack::Hold,
        }
    }
}

impl FailsafeConfig {
    /// Checks ranges; `p` is the key path of this section.
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        use irl_core::config::limits;
        let within = |k: &str, x: f64, max: f64, unit: &str| {
            irl_core::config::positive_max(&format!("{p}.{k}"), x, max, unit)
        };
        // PX4's own offboard-loss timeout COM_OF_LOSS_T stops at 60 s.
        within("state_timeout_s", self.state_timeout_s, 60.0, "s")?;
        within(
            "max_abs_position_m",
            self.max_abs_position_m,
            limits::MAX_DISTANCE_M,
            "m",
        )?;
        within(
            "max_speed_mps",
            self.max_speed_mps,
            limits::MAX_SPEED_MPS,
            "m/s",
        )?;
        // A 2000 deg/s gyro saturates at 35 rad/s.
        within("max_rate_radps", self.max_rate_radps, 50.0, "rad/s")?;
        irl_core::config::Range::positive().below(90.0).check(
            &format!("{p}.max_tilt_deg"),
            self.max_tilt_deg,
            "deg",
        )?;
        within(
            "tracking_fallback_m",
            self.tracking_fallback_m,
            limits::MAX_DISTANCE_M,
            "m",
        )?;
        within(
            "tracking_hand_back_m",
            self.tracking_hand_back_m,
            limits::MAX_DISTANCE_M,
            "m",
        )?;
        within("max_weight_abs", self.max_weight_abs, 1e6, "")?;
        irl_core::config::count(
            &format!("{p}.max_invalid_states"),
            self.max_invalid_states as usize,
            1,
            limits::MAX_CONSECUTIVE,
        )?;
        if self.tracking_hand_back_m <= self.tracking_fallback_m {
            return Err(ConfigError::Invalid {
                key: format!("{p}.tracking_hand_back_m"),
                reason: format!(
                    "must exceed tracking_fallback_m = {} m, got {}",
                    self.tracking_fallback_m, self.tracking_hand_back_m
                ),
            });
        }
        Ok(())
    }
}
