//! The application's configuration file: the core's `controller:` section
//! (crate `irl-core`) composed with the daemon's own sections (`link`,
//! `mission`, `failsafe`, `records`), each defined beside the code it
//! configures. Unknown keys are refused, and `validate` names the key path
//! and the reason for any value it refuses.

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use irl_core::config::*;

mod failsafe;
mod link;
mod mission;
pub mod plan;
mod records;
mod setpoints;
mod signing;
mod text;

pub use failsafe::FailsafeConfig;
pub use link::{check_url, BodyRatesConfig, LinkConfig, StateSourceConfig};
pub use mission::{Engage, HandBack, HoverThrustSource, MissionConfig};
pub use records::RecordsConfig;
pub use setpoints::{GeofenceConfig, SetpointLink, SetpointSource};
pub use signing::SigningConfig;
pub use text::{MAX_CONFIG_BYTES, MAX_FLOW_COLLECTIONS, MAX_FLOW_DEPTH};

/// The whole configuration file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The learning outer-loop controller.
    #[serde(default)]
    pub controller: ControllerConfig,
    /// Daemon: the vehicle and ground-station links.
    #[serde(default)]
    pub link: LinkConfig,
    /// Daemon: the flight sequence.
    #[serde(default)]
    pub mission: MissionConfig,
    /// Daemon: failsafe limits and actions.
    #[serde(default)]
    pub failsafe: FailsafeConfig,
    /// Daemon: flight log, summary and checkpoint.
    #[serde(default)]
    pub records: RecordsConfig,
}

impl Config {
    /// Parse and validate a YAML document. Refused before parsing: more
    /// than [`MAX_CONFIG_BYTES`], no key at all (empty, comments only),
    /// flow collections nested deeper than [`MAX_FLOW_DEPTH`].
    pub fn from_yaml_str(text: &str) -> Result<Self, ConfigError> {
        text::check_text(text)?;
        let cfg: Config =
            serde_yaml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read, parse and validate a YAML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        use std::io::Read;
        let path = path.as_ref();
        let io = |source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        };
        // Never read more than the cap (a device or a huge file).
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .map_err(io)?
            .take(MAX_CONFIG_BYTES as u64 + 1)
            .read_to_end(&mut bytes)
            .map_err(io)?;
        if bytes.len() > MAX_CONFIG_BYTES {
            return Err(ConfigError::Parse(format!(
                "the file has more than the {MAX_CONFIG_BYTES} bytes a configuration may have"
            )));
        }
        let text = String::from_utf8(bytes).map_err(|e| {
            ConfigError::Parse(format!(
                "not UTF-8 text (byte {})",
                e.utf8_error().valid_up_to()
            ))
        })?;
        Self::from_yaml_str(&text)
    }

    /// Check every section; the first refused value is reported.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.controller.validate("controller")?;
        if let ReferenceConfig::Plan { file, .. } = &self.controller.reference {
            plan::load(file).map_err(|reason| ConfigError::Invalid {
                key: "controller.reference.file".into(),
                reason,
            })?;
        }
        self.link.validate("link")?;
        self.mission.validate("mission")?;
        self.failsafe.validate("failsafe")?;
        self.records.validate("records")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_document_gives_paper_defaults() {
        let cfg = Config::from_yaml_str("{}").unwrap();
        assert_eq!(cfg.controller.vehicle.mass_kg, 1.121);
        assert_eq!(cfg.controller.cost.kappa_n, 10.0);
        assert_eq!(cfg.controller.learner.interval_s, 0.1);
    }

    #[test]
    fn unknown_key_is_refused_with_its_name() {
        let err = Config::from_yaml_str("controller:\n  cost:\n    kapa_n: 3\n").unwrap_err();
        assert!(err.to_string().contains("kapa_n"), "{err}");
    }

    #[test]
    fn bad_value_names_key_path_and_reason() {
        let err = Config::from_yaml_str("controller:\n  cost:\n    r: -1\n").unwrap_err();
        let s = err.to_string();
        assert!(
            s.contains("controller.cost.r") && s.contains("in (0, "),
            "{s}"
        );
        let err = Config::from_yaml_str("controller:\n  cost:\n    kappa_n: 12\n").unwrap_err();
        assert!(err.to_string().contains("controller.cost.kappa_n"), "{err}");
        let err =
            Config::from_yaml_str("controller:\n  outer_loop:\n    observer:\n      delta_s: 20\n")
                .unwrap_err();
        assert!(err.to_string().contains("observer.delta_s"), "{err}");
    }

    #[test]
    fn reference_variants_parse_and_refuse_unknown_fields() {
        let cfg = Config::from_yaml_str(
            "controller:\n  reference:\n    kind: hover\n    position_enu_m: [1, 2, 3]\n    anchor: absolute\n",
        )
        .unwrap();
        assert!(matches!(
            cfg.controller.reference,
            ReferenceConfig::Hover {
                anchor: Anchor::Absolute,
                ..
            }
        ));
        let err = Config::from_yaml_str(
            "controller:\n  reference:\n    kind: hover\n    position_enu_m: [1, 2, 3]\n    anchor: absolute\n    speed: 3\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("speed"), "{err}");
        let err = Config::from_yaml_str(
            "controller:\n  reference:\n    kind: waypoints\n    points_enu_m: []\n    max_speed_mps: 1\n    max_accel_mps2: 1\n    dwell_s: 0\n    anchor: start\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("reference.points_enu_m"), "{err}");
    }
}
