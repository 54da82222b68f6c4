//! The records writer thread: flight log lines and checkpoint files, off the control path.

use std::path::PathBuf;
use std::time::Duration;

use crate::record::{self, FlightLog, FlightRecord, RecordError};

pub(super) enum WriterMsg {
    Record(FlightRecord),
    Checkpoint(PathBuf, Vec<u8>),
    Flush(std::sync::mpsc::Sender<Result<(), String>>),
}

/// How often the writer wakes to write the flight-log lines queued since
/// its last round. Lines do not wake it (a wake-up per line is a futex and
/// a scheduler round trip, twenty times a second, for nothing urgent);
/// checkpoints, flushes and the close do, at once.
const DRAIN_PERIOD: Duration = Duration::from_millis(100);

/// The control thread's end of the writer thread.
#[derive(Clone)]
pub(super) struct Writer {
    tx: std::sync::mpsc::Sender<WriterMsg>,
    thread: std::thread::Thread,
}

impl Writer {
    /// A flight-log line: queued, written within [`DRAIN_PERIOD`].
    pub(super) fn record(&self, r: FlightRecord) {
        let _ = self.tx.send(WriterMsg::Record(r));
    }

    /// A checkpoint: queued and the writer woken, so that it is on disk
    /// (atomically, with every line queued before it) right away.
    pub(super) fn checkpoint(&self, path: PathBuf, bytes: Vec<u8>) {
        let _ = self.tx.send(WriterMsg::Checkpoint(path, bytes));
        self.thread.unpark();
    }

    /// Everything queued so far written and flushed; the first write error
    /// of the run, if any.
    pub(super) fn flush(&self) -> Result<(), String> {
        let (dtx, drx) = std::sync::mpsc::channel();
        self.tx
            .send(WriterMsg::Flush(dtx))
            .map_err(|e| e.to_string())?;
        self.thread.unpark();
        drx.recv_timeout(Duration::from_secs(10))
            .map_err(|e| e.to_string())?
    }
}

/// The writer thread: flight log lines and checkpoint files.
pub(super) fn spawn_writer(
    log_path: Option<PathBuf>,
) -> Result<(Writer, std::thread::JoinHandle<()>), RecordError> {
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
            // SIGKILL) loses at most the lines of the last DRAIN_PERIOD.
            loop {
                std::thread::park_timeout(DRAIN_PERIOD);
                let mut wrote = false;
                let closed = loop {
                    match rx.try_recv() {
                        Ok(m) => {
                            handle(m, &mut log, &mut errors);
                            wrote = true;
                        }
                        Err(std::sync::mpsc::TryRecvError::Empty) => break false,
                        Err(std::sync::mpsc::TryRecvError::Disconnected) => break true,
                    }
                };
                if wrote {
                    if let Some(l) = log.as_mut() {
                        if let Err(e) = l.flush() {
                            errors.push(e.to_string());
                        }
                    }
                }
                if closed {
                    return;
                }
            }
        })
        .map_err(|e| RecordError::Io {
            path: "writer thread".into(),
            source: e,
        })?;
    let writer = Writer {
        tx,
        thread: h.thread().clone(),
    };
    Ok((writer, h))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{read_flight_log, EventKind};

    fn event(i: usize) -> FlightRecord {
        FlightRecord::Event {
            t_s: i as f64,
            kind: EventKind::Statustext,
            text: format!("line {i}"),
        }
    }

    fn texts(path: &std::path::Path) -> Vec<String> {
        read_flight_log(path)
            .unwrap()
            .into_iter()
            .filter_map(|r| match r {
                FlightRecord::Event { text, .. } => Some(text),
                _ => None,
            })
            .collect()
    }

    /// Lines and checkpoints in the order sent: a flush (which wakes the
    /// writer) returns with every line before it on disk, a checkpoint
    /// before it written whole.
    #[test]
    fn flush_writes_everything_queued_before_it_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("flight.jsonl");
        let ck = dir.path().join("checkpoint.json");
        let (w, h) = spawn_writer(Some(log.clone())).unwrap();
        for i in 0..50 {
            w.record(event(i));
        }
        w.checkpoint(ck.clone(), b"{\"weights\": 1}".to_vec());
        w.flush().unwrap();
        let want: Vec<String> = (0..50).map(|i| format!("line {i}")).collect();
        assert_eq!(texts(&log), want);
        assert_eq!(std::fs::read(&ck).unwrap(), b"{\"weights\": 1}");
        drop(w);
        h.thread().unpark();
        h.join().unwrap();
    }

    /// The close: with the last sender gone and the thread woken, the lines
    /// queued since the last round are written before it ends.
    #[test]
    fn close_drains_the_queue() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("flight.jsonl");
        let (w, h) = spawn_writer(Some(log.clone())).unwrap();
        for i in 0..20 {
            w.record(event(i));
        }
        drop(w);
        h.thread().unpark();
        h.join().unwrap();
        assert_eq!(texts(&log).len(), 20);
    }
}
