//! `mission.geofence` and `mission.setpoint_sources`: what the daemon does
//! with someone else's setpoints (`controller.reference.kind: external`).

use serde::{Deserialize, Serialize};

use irl_core::config::ConfigError;

/// The geofence every user target is clamped to: a cylinder around the
/// take-over point and an altitude band above the local origin (where the
/// autopilot's local frame starts: the arming point for PX4 and ArduPilot).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeofenceConfig {
    /// Radius of the cylinder around the take-over point, m.
    pub radius_m: f64,
    /// Lowest target, m above the local origin.
    pub min_altitude_m: f64,
    /// Highest target, m above the local origin.
    pub max_altitude_m: f64,
}

impl Default for GeofenceConfig {
    fn default() -> Self {
        Self {
            radius_m: 50.0,
            min_altitude_m: 0.5,
            max_altitude_m: 30.0,
        }
    }
}

/// The link a setpoint arrived on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SetpointLink {
    /// `link.gcs_url`.
    Gcs,
    /// `link.url` (a router between the daemon, the autopilot and others).
    Vehicle,
}

/// Who may send setpoints: a link, and on it one system or any.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetpointSource {
    /// The link.
    pub link: SetpointLink,
    /// The sender's system id; absent: any on that link.
    #[serde(default)]
    pub system_id: Option<u8>,
}

impl SetpointSource {
    /// Whether a setpoint from `system_id` on `link` is this source's.
    pub fn admits(&self, link: SetpointLink, system_id: u8) -> bool {
        self.link == link && self.system_id.is_none_or(|s| s == system_id)
    }
}

/// The default sources: anyone on the ground-station link (sign it with
/// `link.signing` to make that someone you); none on the vehicle link.
pub fn default_sources() -> Vec<SetpointSource> {
    vec![SetpointSource {
        link: SetpointLink::Gcs,
        system_id: None,
    }]
}

impl GeofenceConfig {
    /// Checks ranges; `p` is the key path of this section.
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        irl_core::config::positive_max(&format!("{p}.radius_m"), self.radius_m, 10_000.0, "m")?;
        irl_core::config::positive_max(
            &format!("{p}.max_altitude_m"),
            self.max_altitude_m,
            500.0,
            "m",
        )?;
        if !(self.min_altitude_m.is_finite() && self.min_altitude_m < self.max_altitude_m) {
            return Err(ConfigError::Invalid {
                key: format!("{p}.min_altitude_m"),
                reason: format!(
                    "must be below max_altitude_m ({}), got {}",
                    self.max_altitude_m, self.min_altitude_m
                ),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fence_upside_down_is_refused_with_its_key() {
        let g = GeofenceConfig {
            min_altitude_m: 40.0,
            ..Default::default()
        };
        let e = g.validate("mission.geofence").unwrap_err().to_string();
        assert!(e.contains("mission.geofence.min_altitude_m"), "{e}");
    }

    #[test]
    fn sources_admit_their_link_and_system() {
        let any_gcs = default_sources()[0];
        assert!(any_gcs.admits(SetpointLink::Gcs, 255));
        assert!(!any_gcs.admits(SetpointLink::Vehicle, 255));
        let one: SetpointSource = serde_yaml::from_str("{link: vehicle, system_id: 42}").unwrap();
        assert!(one.admits(SetpointLink::Vehicle, 42));
        assert!(!one.admits(SetpointLink::Vehicle, 43));
    }
}
