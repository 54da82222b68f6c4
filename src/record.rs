//! Flight records: the JSONL flight log, `summary.json`, and the learned-
//! weights checkpoint, written atomically (temp file, fsync, rename, fsync of
//! the directory) so that a crash or `kill -9` at any instant leaves either
//! the previous checkpoint or the new one, never a torn file.
//!
//! `--resume` reads the checkpoint through [`prepare_resume`]: every field
//! is validated (a refused one is named by its path), and a checkpoint that
//! is refused, or whose learned policy is not flown, is moved aside to
//! `<name>.rejected-<UTC time>` before the run can overwrite it. Temp files
//! of killed runs are removed at start ([`remove_stale_temp_files`]).
//!
//! [`mcap_log`]: the same records as `flight.mcap`, for Foxglove and
//! PlotJuggler.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use crate::config::RecordsConfig;

pub mod mcap_log;
pub use mcap_log::McapLog;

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
#[serde(deny_unknown_fields)]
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

/// Largest checkpoint file read, bytes (one is about 4 kB).
pub const MAX_CHECKPOINT_BYTES: u64 = 1 << 20;

/// Loads a checkpoint (at most [`MAX_CHECKPOINT_BYTES`]); a decoding error
/// names the JSON path where it happened (`controller.learned.critic[3]`).
pub fn load_checkpoint<T: DeserializeOwned>(path: &Path) -> Result<CheckpointFile<T>, RecordError> {
    use std::io::Read;
    let corrupt = |reason: String| RecordError::Corrupt {
        path: path.display().to_string(),
        reason,
    };
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|f| f.take(MAX_CHECKPOINT_BYTES + 1).read_to_end(&mut bytes))
        .map_err(io_err(path))?;
    if bytes.len() as u64 > MAX_CHECKPOINT_BYTES {
        return Err(corrupt(format!("larger than {MAX_CHECKPOINT_BYTES} bytes")));
    }
    serde_json::from_slice(&bytes).map_err(|e| {
        let at = json_path_at(&bytes, e.line(), e.column());
        corrupt(if at.is_empty() {
            e.to_string()
        } else {
            format!("at `{at}`: {e}")
        })
    })
}

/// The JSON path (`a.b[2].c`) of the value being read at `line`:`column`
/// (1-based, as serde_json reports them) of `text`, from the text before it.
fn json_path_at(text: &[u8], line: usize, column: usize) -> String {
    enum Frame {
        Object(Option<String>),
        Array(usize),
    }
    let mut offset = 0;
    for _ in 1..line {
        match text[offset..].iter().position(|b| *b == b'\n') {
            Some(n) => offset += n + 1,
            None => break,
        }
    }
    let end = (offset + column).min(text.len());
    let mut stack: Vec<Frame> = Vec::new();
    let mut i = 0;
    let mut expect_key = false;
    while i < end {
        match text[i] {
            b'"' => {
                let start = i + 1;
                i += 1;
                while i < text.len() && text[i] != b'"' {
                    if text[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                if expect_key {
                    if let Some(Frame::Object(k)) = stack.last_mut() {
                        *k = Some(String::from_utf8_lossy(&text[start..i.min(text.len())]).into());
                    }
                    expect_key = false;
                }
            }
            b'{' => {
                stack.push(Frame::Object(None));
                expect_key = true;
            }
            b'[' => stack.push(Frame::Array(0)),
            b'}' | b']' => {
                stack.pop();
            }
            b',' => match stack.last_mut() {
                Some(Frame::Array(n)) => *n += 1,
                Some(Frame::Object(k)) => {
                    *k = None;
                    expect_key = true;
                }
                None => {}
            },
            _ => {}
        }
        i += 1;
    }
    let mut out = String::new();
    for f in &stack {
        match f {
            Frame::Object(Some(k)) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Frame::Object(None) => {}
            Frame::Array(n) => out.push_str(&format!("[{n}]")),
        }
    }
    out
}

/// The daemon's checkpoint file.
pub type DaemonCheckpoint = CheckpointFile<crate::controller::Checkpoint>;

/// Refuses a checkpoint file no healthy run of `cfg` can have written,
/// naming the field by its path in the file: the envelope (`version`,
/// `reason`, `vehicle_time_s`, the 24 `weights`, each finite and at most
/// `failsafe.max_weight_abs`) and the controller's checkpoint
/// ([`crate::controller::Checkpoint::validate`]).
pub fn validate_checkpoint(
    ck: &DaemonCheckpoint,
    cfg: &crate::config::Config,
) -> Result<(), crate::controller::CheckpointInvalid> {
    use crate::config::Range;
    use crate::controller::CheckpointInvalid;
    let refuse = |field: &str, reason: String| {
        Err(CheckpointInvalid {
            field: field.into(),
            reason,
        })
    };
    if ck.version != 1 {
        return refuse("version", format!("is {}, this build reads 1", ck.version));
    }
    // Logged and shown: a short word (`switch`, `failsafe:tracking_error`).
    if ck.reason.is_empty()
        || ck.reason.len() > 64
        || !ck
            .reason
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"_:-.".contains(&b))
    {
        return refuse(
            "reason",
            format!(
                "must be 1-64 characters of [A-Za-z0-9_:.-], got {:?}",
                ck.reason.chars().take(80).collect::<String>()
            ),
        );
    }
    let t = ck.vehicle_time_s;
    // Vehicle time since boot: a year is far beyond any flight.
    Range::closed(0.0, 3.2e7).check("vehicle_time_s", t, "s")?;
    if ck.weights.len() != 24 {
        return refuse(
            "weights",
            format!("must hold 24 weights, got {}", ck.weights.len()),
        );
    }
    // The learner-divergence bound `failsafe.max_weight_abs`.
    let max = cfg.failsafe.max_weight_abs;
    for (i, w) in ck.weights.iter().enumerate() {
        Range::abs_at_most(max).check(&format!("weights[{i}]"), *w, "")?;
    }
    ck.controller
        .validate(&cfg.controller, max)
        .map_err(|e| CheckpointInvalid {
            field: format!("controller.{}", e.field),
            reason: e.reason,
        })
}

/// What `--resume` starts from.
#[derive(Debug)]
pub enum Resume {
    /// No checkpoint file: a fresh start.
    Missing,
    /// A valid checkpoint. `refused` says why its learned policy is not
    /// flown ([`crate::controller::Controller::resume_refusal`]); the file
    /// was then moved aside to `aside`, so that the run does not overwrite it.
    Valid {
        /// The checkpoint.
        checkpoint: Box<DaemonCheckpoint>,
        /// Why its learned policy is not flown.
        refused: Option<String>,
        /// Where the file went, when it was moved aside.
        aside: Option<PathBuf>,
    },
    /// Unreadable, corrupt or refused by [`validate_checkpoint`]: moved
    /// aside to `aside`; nothing in it is used (a fresh start).
    Rejected {
        /// The field (`controller.mass_estimate_kg`), when one is to blame.
        field: Option<String>,
        /// Why, with the field.
        reason: String,
        /// Where the file went.
        aside: PathBuf,
    },
}

/// Reads and validates the checkpoint at `path` for `--resume`, moving it
/// aside when it is refused or its learned policy will not fly. An error
/// only when a refused file cannot be moved aside (the run must then not
/// start: it would overwrite the file).
pub fn prepare_resume(cfg: &crate::config::Config, path: &Path) -> Result<Resume, RecordError> {
    let (field, reason) = match load_checkpoint::<crate::controller::Checkpoint>(path) {
        Err(RecordError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Resume::Missing)
        }
        Err(e) => (None, e.to_string()),
        Ok(ck) => match validate_checkpoint(&ck, cfg) {
            Err(e) => (
                Some(e.field.clone()),
                format!("{}: field {e}", path.display()),
            ),
            Ok(()) => {
                let refused =
                    crate::controller::Controller::resume_refusal(&cfg.controller, &ck.controller);
                let aside = match refused {
                    Some(_) => Some(move_aside(path)?),
                    None => None,
                };
                return Ok(Resume::Valid {
                    checkpoint: Box::new(ck),
                    refused,
                    aside,
                });
            }
        },
    };
    let aside = move_aside(path)?;
    Ok(Resume::Rejected {
        field,
        reason,
        aside,
    })
}

/// Renames `path` to `<path>.rejected-<UTC time>` (`-2`, `-3` ... when
/// taken): never over an existing file. Returns the new path.
pub fn move_aside(path: &Path) -> Result<PathBuf, RecordError> {
    let stamp = utc_stamp(std::time::SystemTime::now());
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    rename_no_clobber(path, |suffix| format!("{name}.rejected-{stamp}{suffix}"))
}

/// Renames `path` to the first free name of `name(suffix)` in its
/// directory, suffix `""`, `"-2"`, `"-3"` ...: never over an existing file.
fn rename_no_clobber(path: &Path, name: impl Fn(&str) -> String) -> Result<PathBuf, RecordError> {
    for n in 1..1000 {
        let suffix = if n == 1 {
            String::new()
        } else {
            format!("-{n}")
        };
        let to = path.with_file_name(name(&suffix));
        // hard_link fails if `to` exists: no race can overwrite a file.
        match std::fs::hard_link(path, &to) {
            Ok(()) => {
                std::fs::remove_file(path).map_err(io_err(path))?;
                sync_dir(path);
                return Ok(to);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            // No hard links here (vfat): a rename, after checking.
            Err(_) if !to.exists() => {
                std::fs::rename(path, &to).map_err(io_err(path))?;
                sync_dir(path);
                return Ok(to);
            }
            Err(e) => return Err(io_err(&to)(e)),
        }
    }
    Err(io_err(path)(std::io::Error::other(
        "no free name to move the file aside",
    )))
}

fn sync_dir(path: &Path) {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

/// `YYYYMMDDTHHMMSSZ` of a system time (UTC, no time-zone database).
pub fn utc_stamp(t: std::time::SystemTime) -> String {
    let secs = t
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Removes the temp files [`write_atomic`] leaves behind when a run is
/// killed between creating and renaming them (`.<name>.tmp-<pid>` in `dir`,
/// for each of `names`), except this process's own. Returns what was removed.
pub fn remove_stale_temp_files(dir: &Path, names: &[&str]) -> Vec<PathBuf> {
    let own = std::process::id().to_string();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let stale = names.iter().any(|n| {
            file.strip_prefix(&format!(".{n}.tmp-")).is_some_and(|pid| {
                !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) && pid != own
            })
        });
        let is_file = e.file_type().is_ok_and(|t| t.is_file());
        if stale && is_file && std::fs::remove_file(e.path()).is_ok() {
            removed.push(e.path());
        }
    }
    removed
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
    /// The learning window started again (the mass moved while learning).
    WindowRestarted,
    /// The learning window ran out.
    WindowExhausted,
    /// Learning is tried again after a window ran out.
    LearningRetried,
    /// The controller refused a state.
    InvalidState,
    /// The mass estimator found a step; the new mass is in (12).
    MassStep,
    /// The first settled mass estimate of the flight is in (12).
    MassSettled,
    /// A mass change was confirmed; re-learning started.
    MassChange,
    /// A re-learned policy was switched in.
    Relearned,
    /// The reference changed hands: the user's setpoints followed, held
    /// (the stream stopped), resumed.
    Reference,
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
        /// Offset of the vehicle's velocity estimate against the rate of its
        /// position estimate, NED m/s (None: not estimated).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        velocity_offset_ned_mps: Option<[f64; 3]>,
    },
    /// A batch solve whose weights the learner took, iteration by
    /// iteration (the weights figure per policy iteration, paper Fig. 4).
    /// One per taken solve, off the control path; about 3 kB each at the
    /// paper's 4-5 iterations (3 in the paper demo's flight of 1.9 MB).
    Solve {
        /// Vehicle time the result was taken, s since boot.
        t_s: f64,
        /// Learning episode (the supervisor's generation: a new one after
        /// re-learning or a restarted learning window).
        episode: u64,
        /// The mass in (12) the data were flown at, kg.
        mass_kg: f64,
        /// From the solve's initial actor (iterate 0, no critic) to its
        /// weights ([`crate::irl::Iterate`]).
        iterates: Vec<crate::irl::Iterate>,
        /// The closed-form optimum for `mass_kg` and the configured cost.
        optimal: crate::irl::Weights,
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
