//! The `link.signing:` section: MAVLink 2 message signing on both links.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use irl_core::config::ConfigError;

/// `link.signing:` MAVLink 2 signing (<https://mavlink.io/en/guide/message_signing.html>)
/// on the vehicle link and the ground-station link, with one secret key, as
/// ArduPilot, MAVProxy and QGroundControl use it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningConfig {
    /// File holding the 32-byte secret key as 64 hex digits. It must be
    /// readable by the service user only (mode 0600 or 0400): the daemon
    /// refuses to start otherwise.
    pub key_file: PathBuf,
    /// Link id in the signatures the daemon sends on the vehicle link.
    #[serde(default = "default_vehicle_link_id")]
    pub vehicle_link_id: u8,
    /// Link id in the signatures the daemon sends on the ground-station link.
    #[serde(default = "default_gcs_link_id")]
    pub gcs_link_id: u8,
    /// Also accept unsigned frames (counted): only while migrating a
    /// vehicle to signing. Wrongly signed frames are always refused.
    #[serde(default)]
    pub allow_unsigned: bool,
    /// File in `records.dir` that keeps the signing clock's lease across
    /// restarts, so no timestamp is ever reused even if the system clock
    /// starts behind (a companion computer without a real-time clock).
    #[serde(default = "default_timestamp_file")]
    pub timestamp_file: String,
}

fn default_vehicle_link_id() -> u8 {
    1
}

fn default_gcs_link_id() -> u8 {
    2
}

fn default_timestamp_file() -> String {
    "signing-timestamp".into()
}

impl SigningConfig {
    /// Checks the values; `p` is the key path of this section.
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        let bad = |k: &str, reason: String| ConfigError::Invalid {
            key: format!("{p}.{k}"),
            reason,
        };
        if self.key_file.as_os_str().is_empty() {
            return Err(bad("key_file", "must not be empty".into()));
        }
        if self.vehicle_link_id == self.gcs_link_id {
            return Err(bad(
                "gcs_link_id",
                format!(
                    "must differ from vehicle_link_id ({}): each link signs as its own stream",
                    self.vehicle_link_id
                ),
            ));
        }
        let name = self.timestamp_file.as_str();
        if name.is_empty() || name.contains('/') || name.contains('\0') || name.starts_with('.') {
            return Err(bad(
                "timestamp_file",
                format!("must be a plain file name inside records.dir, got `{name}`"),
            ));
        }
        Ok(())
    }
}
