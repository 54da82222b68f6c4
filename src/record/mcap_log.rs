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

mod channels;
mod mapping;

pub use channels::{phase_code, Topic, OPTIONAL, PHASES};
pub use mapping::{log_time_ns, messages};

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use super::{io_err, rename_no_clobber, utc_stamp, FlightRecord, RecordError};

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
