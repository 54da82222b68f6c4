//! The `records:` section: flight logs (JSONL, MCAP), summary and checkpoint paths.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use irl_core::config::ConfigError;

/// `records:` section of the daemon configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordsConfig {
    /// Directory for the flight log, summary and checkpoint (created if
    /// missing). Under systemd: `/var/lib/irl-pilot` (StateDirectory).
    pub dir: PathBuf,
    /// Write the JSONL flight log.
    pub flight_log: bool,
    /// Write `flight.mcap` too (the same records on typed channels, for
    /// Foxglove and PlotJuggler); a run moves the last run's file aside.
    pub mcap: bool,
    /// State samples per second in the flight log (vehicle clock, Hz).
    pub log_rate_hz: f64,
    /// Checkpoint file name inside `dir`.
    pub checkpoint_file: String,
}

impl Default for RecordsConfig {
    fn default() -> Self {
        Self {
            dir: PathBuf::from("irl-out"),
            flight_log: true,
            mcap: true,
            log_rate_hz: 20.0,
            checkpoint_file: "checkpoint.json".into(),
        }
    }
}

impl RecordsConfig {
    /// Checks ranges; `p` is the key path of this section.
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        if self.dir.as_os_str().is_empty() {
            return Err(ConfigError::Invalid {
                key: format!("{p}.dir"),
                reason: "must not be empty".into(),
            });
        }
        irl_core::config::positive_max(
            &format!("{p}.log_rate_hz"),
            self.log_rate_hz,
            1000.0,
            "Hz",
        )?;
        let name = self.checkpoint_file.as_str();
        if name.is_empty()
            || name.len() > 200
            || name.contains('/')
            || name.contains('\0')
            || name.starts_with('.')
            || ["flight.jsonl", "flight.mcap", "summary.json"].contains(&name)
        {
            return Err(ConfigError::Invalid {
                key: format!("{p}.checkpoint_file"),
                reason: format!(
                    "must be a plain file name of at most 200 bytes, not starting with `.` \
                     and not flight.jsonl, flight.mcap or summary.json, got {name:?}"
                ),
            });
        }
        Ok(())
    }

    /// Path of the checkpoint.
    pub fn checkpoint_path(&self) -> PathBuf {
        self.dir.join(&self.checkpoint_file)
    }
    /// Path of the flight log.
    pub fn flight_log_path(&self) -> PathBuf {
        self.dir.join("flight.jsonl")
    }
    /// Path of the MCAP flight log.
    pub fn mcap_path(&self) -> PathBuf {
        self.dir.join("flight.mcap")
    }
    /// Path of the summary.
    pub fn summary_path(&self) -> PathBuf {
        self.dir.join("summary.json")
    }
}
