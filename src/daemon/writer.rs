//! The records writer thread: flight log lines and checkpoint files, off the control path.

use std::path::PathBuf;
use std::time::Duration;

use crate::record::{self, FlightLog, FlightRecord, RecordError};

pub(super) enum WriterMsg {
    Record(FlightRecord),
    Checkpoint(PathBuf, Vec<u8>),
    Flush(std::sync::mpsc::Sender<Result<(), String>>),
}

/// The writer thread: flight log lines and checkpoint files.
pub(super) fn spawn_writer(
    log_path: Option<PathBuf>,
) -> Result<
    (
        std::sync::mpsc::Sender<WriterMsg>,
        std::thread::JoinHandle<()>,
    ),
    RecordError,
> {
    let mut log = match log_path {
        Some(p) => Some(FlightLog::open(&p)?),
        None => None,
    };
    let (tx, rx) = std::sync::mpsc::channel::<WriterMsg>();
    let h = std::thread::Builder::new()
        .name("irl-writer".into())
        .spawn(move || {
            let mut errors = Vec::new();
            // Whatever has queued up is written, then flushed: a crash (or a
            // SIGKILL) loses at most the lines still in the channel.
            while let Ok(first) = rx.recv() {
                let mut next = Some(first);
                while let Some(m) = next {
                    handle(m, &mut log, &mut errors);
                    next = rx.try_recv().ok();
                }
                if let Some(l) = log.as_mut() {
                    if let Err(e) = l.flush() {
                        errors.push(e.to_string());
                    }
                }
            }
        })
        .map_err(|e| RecordError::Io {
            path: "writer thread".into(),
            source: e,
        })?;
    Ok((tx, h))
}

fn handle(m: WriterMsg, log: &mut Option<FlightLog>, errors: &mut Vec<String>) {
    match m {
        WriterMsg::Record(r) => {
            if let Some(l) = log.as_mut() {
                if let Err(e) = l.write(&r) {
                    errors.push(e.to_string());
                }
            }
        }
        WriterMsg::Checkpoint(p, bytes) => {
            if let Err(e) = record::write_atomic(&p, &bytes) {
                tracing::error!(error = %e, "checkpoint write failed");
                errors.push(e.to_string());
            }
        }
        WriterMsg::Flush(done) => {
            let r = match log.as_mut() {
                Some(l) => l.flush().map_err(|e| e.to_string()),
                None => Ok(()),
            };
            let r = match (r, errors.is_empty()) {
                (Err(e), _) => Err(e),
                (Ok(()), true) => Ok(()),
                (Ok(()), false) => Err(errors.join("; ")),
            };
            let _ = done.send(r);
        }
    }
}

pub(super) fn flush_writer(tx: &std::sync::mpsc::Sender<WriterMsg>) -> Result<(), String> {
    let (dtx, drx) = std::sync::mpsc::channel();
    tx.send(WriterMsg::Flush(dtx)).map_err(|e| e.to_string())?;
    drx.recv_timeout(Duration::from_secs(10))
        .map_err(|e| e.to_string())?
}
