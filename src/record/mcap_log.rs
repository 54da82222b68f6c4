//! `flight.mcap`: the flight log as an MCAP file with typed channels, for
//! the field's tools (Foxglove, PlotJuggler, the `mcap` CLI and libraries).
//!
//! Every [`FlightRecord`] of `flight.jsonl` is written here too, split over
//! the channels of [`Topic`] (`/irl/state`, `/irl/reference`, ...), each a
//! JSON message with a `jsonschema` schema whose field names carry their
//! unit as the JSON log's do (`pos_ned_m`, `vel_ned_mps`). A message's log
//! and publish times are the record's vehicle time (`t_s`, in ns); `t_s`
//! itself is in the message, to the bit.
//!
//! Written by the records writer thread, never the control thread. Within
//! the JSON log's one-second bound of loss: the chunks are buffered in
//! memory and written whole when [`McapLog::flush`] closes one (the writer
//! does so once the oldest record in it has waited 0.5 s, see
//! `daemon/writer.rs`), then fsynced, so a SIGKILL or a power cut leaves a file whose
//! chunks up to the last flush read back with a streaming reader; only a
//! clean [`McapLog::finish`] writes the summary and footer (the index).
//! MCAP cannot be appended to, so [`McapLog::create`] moves an existing file
//! aside (`flight-<UTC time it was last written>.mcap`) and starts a new one.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use serde::Serialize;
use serde_json::{json, Value};

use super::{io_err, rename_no_clobber, utc_stamp, EventKind, FlightRecord, RecordError};
use crate::supervisor::Phase;

/// A channel of `flight.mcap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Vehicle position and velocity of each logged state.
    State,
    /// The reference the controller tracked at that state (when flying one).
    Reference,
    /// The thrust setpoint that answered the state.
    Setpoint,
    /// The supervisor phase at each state.
    Phase,
    /// Learning telemetry: iteration, Bellman residual, cost rate.
    Learning,
    /// The 24 weights.
    Weights,
    /// Mass in use, estimate, truth.
    Mass,
    /// Mission, controller and failsafe events.
    Events,
}

impl Topic {
    /// Every channel, in [`Topic::index`] order.
    pub const ALL: [Topic; 8] = [
        Topic::State,
        Topic::Reference,
        Topic::Setpoint,
        Topic::Phase,
        Topic::Learning,
        Topic::Weights,
        Topic::Mass,
        Topic::Events,
    ];

    /// Position in [`Topic::ALL`]; an exhaustive match, so that a new
    /// channel cannot be left out of the table without the compiler saying so.
    pub fn index(self) -> usize {
        match self {
            Topic::State => 0,
            Topic::Reference => 1,
            Topic::Setpoint => 2,
            Topic::Phase => 3,
            Topic::Learning => 4,
            Topic::Weights => 5,
            Topic::Mass => 6,
            Topic::Events => 7,
        }
    }

    /// The topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::State => "/irl/state",
            Topic::Reference => "/irl/reference",
            Topic::Setpoint => "/irl/setpoint",
            Topic::Phase => "/irl/phase",
            Topic::Learning => "/irl/learning",
            Topic::Weights => "/irl/weights",
            Topic::Mass => "/irl/mass",
            Topic::Events => "/irl/events",
        }
    }

    /// The schema's name (what Foxglove shows as the message type).
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::State => "irl_pilot.State",
            Topic::Reference => "irl_pilot.Reference",
            Topic::Setpoint => "irl_pilot.Setpoint",
            Topic::Phase => "irl_pilot.Phase",
            Topic::Learning => "irl_pilot.Learning",
            Topic::Weights => "irl_pilot.Weights",
            Topic::Mass => "irl_pilot.Mass",
            Topic::Events => "irl_pilot.Event",
        }
    }

    /// The JSON Schema of the channel's messages: every field with its
    /// type, required but for [`OPTIONAL`], nothing else allowed. Only the
    /// subset Foxglove's JSON Schema reader takes: one `type` per field
    /// (it refuses `["number", "null"]`, and with it the whole channel),
    /// arrays of one item type, `oneOf` of numeric constants.
    pub fn schema(self) -> Value {
        let t = (
            "t_s",
            number("vehicle time, s since boot (the message's log time, in ns)"),
        );
        let phase = (
            "phase",
            json!({"type": "string", "enum": PHASES.map(phase_name),
                   "description": "supervisor phase"}),
        );
        // `oneOf` of numeric constants: Foxglove shows the phase's name
        // beside the number.
        let phase_code = (
            "phase_code",
            json!({"type": "integer",
                   "oneOf": PHASES.map(|p| json!({"const": phase_code(p), "title": phase_name(p)})),
                   "description": "the phase as a number, to plot"}),
        );
        let props: Vec<(&str, Value)> = match self {
            Topic::State => vec![
                t,
                ("pos_ned_m", vec3("position, local NED, m")),
                ("vel_ned_mps", vec3("velocity, local NED, m/s")),
            ],
            Topic::Reference => vec![t, ("ref_ned_m", vec3("reference position, local NED, m"))],
            Topic::Setpoint => vec![
                t,
                ("thrust_norm", number("commanded normalised thrust, 0-1")),
            ],
            Topic::Phase => vec![t, phase, phase_code],
            Topic::Learning => vec![
                t,
                phase,
                phase_code,
                (
                    "iteration",
                    json!({"type": "integer", "minimum": 0, "description": "policy iteration count"}),
                ),
                (
                    "bellman_residual",
                    number("Bellman residual of the last solve (null before the first: NaN)"),
                ),
                ("cost_rate", number("cost rate, the integrand of (14)")),
                (
                    "velocity_offset_ned_mps",
                    vec3(
                        "offset of the velocity estimate against the rate of the position \
                         estimate, NED, m/s (absent: not estimated)",
                    ),
                ),
            ],
            Topic::Weights => vec![
                t,
                (
                    "weights",
                    json!({"type": "array", "items": {"type": "number"}, "minItems": 24,
                           "maxItems": 24,
                           "description": "the 24 weights in the paper's order: actor x, y, z \
                                           (5 each), then the 9 critic weights"}),
                ),
            ],
            Topic::Mass => vec![
                t,
                ("mass_kg", number("mass used in (12), kg")),
                (
                    "estimated_mass_kg",
                    number("the mass estimator's estimate, kg (absent: estimator off)"),
                ),
                (
                    "true_mass_kg",
                    number("true mass, kg (in-process SITL only; absent otherwise)"),
                ),
            ],
            Topic::Events => vec![
                t,
                (
                    "kind",
                    json!({"type": "string", "description": "what happened (snake_case)"}),
                ),
                (
                    "text",
                    json!({"type": "string", "description": "human-readable text (also sent as STATUSTEXT)"}),
                ),
            ],
        };
        let required: Vec<&str> = props
            .iter()
            .map(|(k, _)| *k)
            .filter(|k| !OPTIONAL.contains(k))
            .collect();
        let properties: serde_json::Map<String, Value> =
            props.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.schema_name(),
            "type": "object",
            "properties": properties,
            "required": required,
            "additionalProperties": false,
        })
    }
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn vec3(description: &str) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
           "description": description})
}

/// Fields left out of a message when the JSON log has them null or
/// absent (an `Option` that is `None`): never a JSON null, which
/// Foxglove's schema types cannot say.
pub const OPTIONAL: [&str; 3] = [
    "velocity_offset_ned_mps",
    "estimated_mass_kg",
    "true_mass_kg",
];

/// Every phase, in [`phase_code`] order.
pub const PHASES: [Phase; 5] = [
    Phase::Learning,
    Phase::Switching,
    Phase::Learned,
    Phase::Fallback,
    Phase::Behaviour,
];

/// The phase as a number a plot can draw (PlotJuggler plots no strings).
pub fn phase_code(p: Phase) -> u8 {
    match p {
        Phase::Learning => 0,
        Phase::Switching => 1,
        Phase::Learned => 2,
        Phase::Fallback => 3,
        Phase::Behaviour => 4,
    }
}

fn phase_name(p: Phase) -> String {
    serde_json::to_value(p)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

#[derive(Serialize)]
struct StateMsg<'a> {
    t_s: f64,
    pos_ned_m: &'a [f64; 3],
    vel_ned_mps: &'a [f64; 3],
}

#[derive(Serialize)]
struct ReferenceMsg<'a> {
    t_s: f64,
    ref_ned_m: &'a [f64; 3],
}

#[derive(Serialize)]
struct SetpointMsg {
    t_s: f64,
    thrust_norm: f64,
}

#[derive(Serialize)]
struct PhaseMsg {
    t_s: f64,
    phase: Phase,
    phase_code: u8,
}

#[derive(Serialize)]
struct LearningMsg<'a> {
    t_s: f64,
    phase: Phase,
    phase_code: u8,
    iteration: u64,
    bellman_residual: f64,
    cost_rate: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    velocity_offset_ned_mps: &'a Option<[f64; 3]>,
}

#[derive(Serialize)]
struct WeightsMsg<'a> {
    t_s: f64,
    weights: &'a [f64],
}

#[derive(Serialize)]
struct MassMsg {
    t_s: f64,
    mass_kg: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    estimated_mass_kg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    true_mass_kg: Option<f64>,
}

#[derive(Serialize)]
struct EventMsg<'a> {
    t_s: f64,
    kind: EventKind,
    text: &'a str,
}

/// The messages one record becomes: its vehicle time, and a JSON message
/// per channel. An exhaustive match with no catch-all: a new
/// [`FlightRecord`] variant does not compile until it is mapped here.
pub fn messages(r: &FlightRecord) -> (f64, Vec<(Topic, Vec<u8>)>) {
    fn enc<T: Serialize>(topic: Topic, m: &T) -> (Topic, Vec<u8>) {
        // Plain structs of numbers and strings: serde_json cannot fail on
        // them (a non-finite number becomes null, as in flight.jsonl).
        (topic, serde_json::to_vec(m).unwrap_or_default())
    }
    match r {
        FlightRecord::State {
            t_s,
            pos_ned_m,
            vel_ned_mps,
            ref_ned_m,
            thrust_norm,
            phase,
        } => {
            let t_s = *t_s;
            let mut out = vec![enc(
                Topic::State,
                &StateMsg {
                    t_s,
                    pos_ned_m,
                    vel_ned_mps,
                },
            )];
            if let Some(ref_ned_m) = ref_ned_m {
                out.push(enc(Topic::Reference, &ReferenceMsg { t_s, ref_ned_m }));
            }
            out.push(enc(
                Topic::Setpoint,
                &SetpointMsg {
                    t_s,
                    thrust_norm: *thrust_norm,
                },
            ));
            out.push(enc(
                Topic::Phase,
                &PhaseMsg {
                    t_s,
                    phase: *phase,
                    phase_code: phase_code(*phase),
                },
            ));
            (t_s, out)
        }
        FlightRecord::Learning {
            t_s,
            phase,
            iteration,
            bellman_residual,
            cost_rate,
            mass_kg,
            estimated_mass_kg,
            true_mass_kg,
            weights,
            velocity_offset_ned_mps,
        } => {
            let t_s = *t_s;
            let out = vec![
                enc(
                    Topic::Learning,
                    &LearningMsg {
                        t_s,
                        phase: *phase,
                        phase_code: phase_code(*phase),
                        iteration: *iteration,
                        bellman_residual: *bellman_residual,
                        cost_rate: *cost_rate,
                        velocity_offset_ned_mps,
                    },
                ),
                enc(Topic::Weights, &WeightsMsg { t_s, weights }),
                enc(
                    Topic::Mass,
                    &MassMsg {
                        t_s,
                        mass_kg: *mass_kg,
                        estimated_mass_kg: *estimated_mass_kg,
                        true_mass_kg: *true_mass_kg,
                    },
                ),
            ];
            (t_s, out)
        }
        FlightRecord::Event { t_s, kind, text } => (
            *t_s,
            vec![enc(
                Topic::Events,
                &EventMsg {
                    t_s: *t_s,
                    kind: *kind,
                    text,
                },
            )],
        ),
    }
}

/// A vehicle time in s as MCAP's ns (negative or non-finite: 0).
pub fn log_time_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

/// The MCAP flight log.
pub struct McapLog {
    path: PathBuf,
    out: mcap::Writer<BufWriter<File>>,
    /// The same open file, for fsync (the writer owns the buffered one).
    file: File,
    channels: [u16; Topic::ALL.len()],
    sequence: [u32; Topic::ALL.len()],
    /// Wall time of the oldest message not yet in a closed chunk.
    open_since: Option<Instant>,
    messages: u64,
}

impl McapLog {
    /// Starts a new file at `path` with every channel and its schema, on
    /// disk before the first message. An existing file (the last run's,
    /// finished or torn) is first renamed to
    /// `flight-<YYYYMMDDTHHMMSSZ>.mcap` (the UTC time it was last written,
    /// `-2`, `-3` when taken), returned as the second value.
    pub fn create(path: &Path) -> Result<(Self, Option<PathBuf>), RecordError> {
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).map_err(io_err(d))?;
        }
        let aside = match std::fs::metadata(path) {
            Ok(m) => Some(move_aside_stamped(path, m.modified().ok())?),
            Err(_) => None,
        };
        let file = File::create(path).map_err(io_err(path))?;
        let sync = file.try_clone().map_err(io_err(path))?;
        let mcap_err = |e: mcap::McapError| RecordError::Io {
            path: path.display().to_string(),
            source: std::io::Error::other(e),
        };
        // Chunks buffered in memory and written whole (no seeking back into
        // a half-written one): the file on disk is always a valid MCAP up
        // to its last closed chunk, which a stream reader reads after a kill.
        let mut out = mcap::WriteOptions::new()
            .compression(None)
            .disable_seeking(true)
            .library(concat!("irl-pilot ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(64 * 1024, file))
            .map_err(mcap_err)?;
        let mut channels = [0u16; Topic::ALL.len()];
        for topic in Topic::ALL {
            let schema = serde_json::to_vec(&topic.schema()).unwrap_or_default();
            let sid = out
                .add_schema(topic.schema_name(), "jsonschema", &schema)
                .map_err(mcap_err)?;
            channels[topic.index()] = out
                .add_channel(sid, topic.name(), "json", &BTreeMap::new())
                .map_err(mcap_err)?;
        }
        out.write_metadata(&mcap::records::Metadata {
            name: "irl-pilot".into(),
            metadata: BTreeMap::from([
                ("version".into(), env!("CARGO_PKG_VERSION").into()),
                ("started_utc".into(), utc_stamp(SystemTime::now())),
                (
                    "time".into(),
                    "log and publish time: vehicle time since boot, ns".into(),
                ),
            ]),
        })
        .map_err(mcap_err)?;
        let mut log = Self {
            path: path.to_path_buf(),
            out,
            file: sync,
            channels,
            sequence: [0; Topic::ALL.len()],
            open_since: None,
            messages: 0,
        };
        log.open_since = Some(Instant::now());
        log.flush()?;
        Ok((log, aside))
    }

    fn err(&self) -> impl FnOnce(mcap::McapError) -> RecordError + '_ {
        move |e| RecordError::Io {
            path: self.path.display().to_string(),
            source: std::io::Error::other(e),
        }
    }

    /// Adds one record's messages to the open chunk (in memory until
    /// [`Self::flush`]).
    pub fn write(&mut self, r: &FlightRecord) -> Result<(), RecordError> {
        let (t_s, msgs) = messages(r);
        let t = log_time_ns(t_s);
        for (topic, data) in msgs {
            let i = topic.index();
            let header = mcap::records::MessageHeader {
                channel_id: self.channels[i],
                sequence: self.sequence[i],
                log_time: t,
                publish_time: t,
            };
            self.sequence[i] = self.sequence[i].wrapping_add(1);
            let path = &self.path;
            self.out
                .write_to_known_channel(&header, &data)
                .map_err(|e| RecordError::Io {
                    path: path.display().to_string(),
                    source: std::io::Error::other(e),
                })?;
            self.messages += 1;
        }
        self.open_since.get_or_insert_with(Instant::now);
        Ok(())
    }

    /// Wall time since the oldest message not yet on disk was written
    /// (`None`: everything is).
    pub fn unflushed_for(&self) -> Option<std::time::Duration> {
        self.open_since.map(|t| t.elapsed())
    }

    /// Messages written since create.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Closes the open chunk, hands it to the OS and fsyncs. Nothing to do
    /// when no message came since the last flush.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if self.open_since.is_none() {
            return Ok(());
        }
        self.out.flush().map_err(self.err())?;
        self.open_since = None;
        self.file.sync_data().map_err(io_err(&self.path))
    }

    /// The last chunk, the summary and the footer (the index a seeking
    /// reader uses), fsynced.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.out.finish().map_err(self.err())?;
        use std::io::Write;
        let path = self.path.clone();
        let mut inner = self.out.into_inner();
        inner.flush().map_err(io_err(&path))?;
        self.file.sync_all().map_err(io_err(&path))
    }
}

/// Renames `path` (`flight.mcap`) to `flight-<stamp of modified>.mcap`.
fn move_aside_stamped(path: &Path, modified: Option<SystemTime>) -> Result<PathBuf, RecordError> {
    let stamp = utc_stamp(modified.unwrap_or_else(SystemTime::now));
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|s| format!(".{}", s.to_string_lossy()))
        .unwrap_or_default();
    rename_no_clobber(path, |suffix| format!("{stem}-{stamp}{suffix}{ext}"))
}

#[cfg(test)]
mod tests;
