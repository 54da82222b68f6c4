//! Flight records: the JSONL flight log, `summary.json`, and the learned-
//! weights checkpoint, written atomically (temp file, fsync, rename, fsync of
//! the directory) so that a crash or `kill -9` at any instant leaves either
//! the previous checkpoint or the new one, never a torn file.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use crate::config::RecordsConfig;

/// Errors writing or reading records.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file exists but does not hold a checkpoint.
    #[error("{path}: not a valid checkpoint: {reason}")]
    Corrupt {
        /// The file.
        path: String,
        /// The decoder's message.
        reason: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a temp file in the same directory,
/// fsync, rename over the target, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RecordError> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    {
        let mut f = File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io_err(path))?;
    // Make the rename itself durable.
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// The checkpoint file: the controller's own checkpoint plus where it came from.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointFile<T> {
    /// Format version.
    pub version: u32,
    /// Why it was written (`switch`, `shutdown`, `relearn`, ...).
    pub reason: String,
    /// Vehicle time of the write, s since boot.
    pub vehicle_time_s: f64,
    /// The 24 weights at the time of writing, for humans and tools.
    pub weights: Vec<f64>,
    /// The controller checkpoint (`Controller::checkpoint()`).
    pub controller: T,
}

/// Saves a checkpoint atomically.
pub fn save_checkpoint<T: Serialize>(
    path: &Path,
    ck: &CheckpointFile<T>,
) -> Result<(), RecordError> {
    let bytes = serde_json::to_vec_pretty(ck).map_err(|e| RecordError::Corrupt {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    write_atomic(path, &bytes)
}

/// Loads a checkpoint.
pub fn load_checkpoint<T: DeserializeOwned>(path: &Path) -> Result<CheckpointFile<T>, RecordError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    serde_json::from_slice(&bytes).map_err(|e| RecordError::Corrupt {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// What a flight-log event records; spelled in snake_case in the JSON
/// (`"kind": "switch"`), typed everywhere before that.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The daemon started.
    Start,
    /// The run ended (the text is the outcome).
    End,
    /// A STATUSTEXT the daemon sent.
    Statustext,
    /// Supervisor phase change.
    Phase,
    /// A policy-iteration solve finished.
    Solve,
    /// A solve failed (too little data, ill-conditioned).
    SolveFailed,
    /// The learner converged.
    Converged,
    /// The safety gate refused a learned policy.
    GateRejected,
    /// The learned policy was switched in.
    Switch,
    /// Back to the behaviour policy (tracking error).
    Fallback,
    /// Re-learning started.
    Relearn,
    /// The learning window ran out.
    WindowExhausted,
    /// The controller refused a state.
    InvalidState,
    /// The mass estimator found a step; the new mass is in (12).
    MassStep,
    /// A mass change was confirmed; re-learning started.
    MassChange,
    /// A re-learned policy was switched in.
    Relearned,
}

/// One line of the flight log.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum FlightRecord {
    /// A state and the setpoint that answered it.
    State {
        /// Vehicle time, s since boot.
        t_s: f64,
        /// Position, local NED, m.
        pos_ned_m: [f64; 3],
        /// Velocity, local NED, m/s.
        vel_ned_mps: [f64; 3],
        /// Reference position, local NED, m (when flying the reference).
        ref_ned_m: Option<[f64; 3]>,
        /// Commanded normalised thrust.
        thrust_norm: f64,
        /// Controller phase name.
        phase: crate::supervisor::Phase,
    },
    /// Learning telemetry.
    Learning {
        /// Vehicle time, s since boot.
        t_s: f64,
        /// Phase name.
        phase: crate::supervisor::Phase,
        /// Policy iteration count.
        iteration: u64,
        /// Bellman residual of the last solve.
        bellman_residual: f64,
        /// Cost rate (integrand of (14)).
        cost_rate: f64,
        /// Mass used in (12), kg.
        mass_kg: f64,
        /// The mass estimator's current estimate, kg (None: estimator off).
        #[serde(default)]
        estimated_mass_kg: Option<f64>,
        /// True mass (when the SITL is in-process), kg.
        true_mass_kg: Option<f64>,
        /// The 24 weights in the paper's order.
        weights: Vec<f64>,
    },
    /// A mission, controller or failsafe event.
    Event {
        /// Vehicle time, s since boot.
        t_s: f64,
        /// What happened.
        kind: EventKind,
        /// Human-readable text (also sent as STATUSTEXT).
        text: String,
    },
}

/// Buffered JSONL writer; flushed on drop and by `flush`.
pub struct FlightLog {
    path: PathBuf,
    out: BufWriter<File>,
    lines: u64,
}

impl FlightLog {
    /// Opens (appending: a resumed flight continues the same log).
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(io_err(d))?;
        }
        let f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(io_err(path))?;
        let mut out = BufWriter::with_capacity(64 * 1024, f);
        // A crash can leave a torn last line: end it so the next record
        // starts on a line of its own.
        if ends_without_newline(path) {
            out.write_all(b"\n").map_err(io_err(path))?;
        }
        Ok(Self {
            path: path.to_path_buf(),
            out,
            lines: 0,
        })
    }

    /// Appends one record.
    pub fn write(&mut self, r: &FlightRecord) -> Result<(), RecordError> {
        serde_json::to_writer(&mut self.out, r).map_err(|e| RecordError::Io {
            path: self.path.display().to_string(),
            source: std::io::Error::other(e),
        })?;
        self.out.write_all(b"\n").map_err(io_err(&self.path))?;
        self.lines += 1;
        Ok(())
    }

    /// Lines written since open.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// Flushes to the OS and fsyncs.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush().map_err(io_err(&self.path))?;
        self.out.get_ref().sync_data().map_err(io_err(&self.path))
    }
}

fn ends_without_newline(path: &Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = File::open(path) else {
        return false;
    };
    let mut last = [0u8; 1];
    f.seek(SeekFrom::End(-1)).is_ok() && f.read_exact(&mut last).is_ok() && last[0] != b'\n'
}

/// Reads a JSONL flight log (skipping a torn last line after a crash).
pub fn read_flight_log(path: &Path) -> Result<Vec<FlightRecord>, RecordError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Fake {
        w: Vec<f64>,
    }

    #[test]
    fn checkpoint_round_trips_and_replaces_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ck.json");
        let ck = CheckpointFile {
            version: 1,
            reason: "switch".into(),
            vehicle_time_s: 12.5,
            weights: vec![0.1, 0.18],
            controller: Fake { w: vec![1.0, 2.0] },
        };
        save_checkpoint(&p, &ck).unwrap();
        let mut ck2 = ck.clone();
        ck2.reason = "shutdown".into();
        ck2.controller.w[0] = 3.0;
        save_checkpoint(&p, &ck2).unwrap();
        let back: CheckpointFile<Fake> = load_checkpoint(&p).unwrap();
        assert_eq!(back.reason, "shutdown");
        assert_eq!(back.controller, ck2.controller);
        // No temp file left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec!["ck.json".to_string()]);
    }

    #[test]
    fn a_torn_checkpoint_is_refused_with_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ck.json");
        std::fs::write(&p, b"{\"version\":1,\"reas").unwrap();
        let e = load_checkpoint::<Fake>(&p).unwrap_err().to_string();
        assert!(
            e.contains("ck.json") && e.contains("not a valid checkpoint"),
            "{e}"
        );
    }

    #[test]
    fn flight_log_appends_and_survives_a_torn_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.jsonl");
        {
            let mut log = FlightLog::open(&p).unwrap();
            log.write(&FlightRecord::Event {
                t_s: 1.0,
                kind: EventKind::Statustext,
                text: "hello".into(),
            })
            .unwrap();
            log.flush().unwrap();
        }
        {
            let mut f = OpenOptions::new().append(true).open(&p).unwrap();
            f.write_all(b"{\"type\":\"state\",\"t_s\":").unwrap();
        }
        let mut log = FlightLog::open(&p).unwrap();
        log.write(&FlightRecord::Event {
            t_s: 2.0,
            kind: EventKind::Statustext,
            text: "again".into(),
        })
        .unwrap();
        log.flush().unwrap();
        let recs = read_flight_log(&p).unwrap();
        assert_eq!(recs.len(), 2, "only the torn line is lost");
    }

    #[test]
    fn records_config_refuses_bad_values_with_key() {
        let c = RecordsConfig {
            log_rate_hz: 0.0,
            ..Default::default()
        };
        let e = c.validate("records").unwrap_err().to_string();
        assert!(e.contains("records.log_rate_hz"), "{e}");
    }
}
