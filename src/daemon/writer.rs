//! The records writer thread: flight log lines (`flight.jsonl` and
//! `flight.mcap`) and checkpoint files, off the control path.

use std::path::PathBuf;
use std::time::Duration;

use crate::record::{self, FlightLog, FlightRecord, McapLog, RecordError};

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

/// How long the oldest record of the MCAP log's open chunk (in memory)
/// waits before the chunk is closed, written and fsynced; checked every
/// drain round, so it waits at most this plus a [`DRAIN_PERIOD`], and was
/// queued up to another [`DRAIN_PERIOD`] before: a record is on disk at
/// most ~0.7 s of wall time after the control thread logged it, and a
/// SIGKILL loses at most that much of `flight.mcap`, inside the second the
/// JSON log is held to. A chunk every 0.5 s (about 10 states and 2-3
/// learning records at the default rates) keeps the per-chunk index
/// overhead small. Checkpoints, flushes and the close also close the chunk.
const MCAP_CHUNK_PERIOD: Duration = Duration::from_millis(500);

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

/// The logs the writer writes each record to.
struct Logs {
    jsonl: Option<FlightLog>,
    mcap: Option<McapLog>,
}

impl Logs {
    fn write(&mut self, r: &FlightRecord, errors: &mut Vec<String>) {
        if let Some(l) = self.jsonl.as_mut() {
            if let Err(e) = l.write(r) {
                errors.push(e.to_string());
            }
        }
        if let Some(m) = self.mcap.as_mut() {
            if let Err(e) = m.write(r) {
                self.mcap_failed(e, errors);
            }
        }
    }

    /// The JSON log flushed and fsynced; the MCAP chunk closed and fsynced
    /// when `mcap_now` or it has waited [`MCAP_CHUNK_PERIOD`].
    fn flush(&mut self, mcap_now: bool, errors: &mut Vec<String>) -> Result<(), String> {
        let mut first = Ok(());
        if let Some(l) = self.jsonl.as_mut() {
            if let Err(e) = l.flush() {
                errors.push(e.to_string());
                first = Err(e.to_string());
            }
        }

        match (first, self.flush_mcap(mcap_now, errors)) {
            (Err(e), _) | (Ok(()), Err(e)) => Err(e),
            (Ok(()), Ok(())) => Ok(()),
        }
    }

    /// The MCAP chunk closed and fsynced when `now` or it has waited
    /// [`MCAP_CHUNK_PERIOD`].
    fn flush_mcap(&mut self, now: bool, errors: &mut Vec<String>) -> Result<(), String> {
        let Some(m) = self.mcap.as_mut() else {
            return Ok(());
        };
        let due = m.unflushed_for().is_some_and(|t| t >= MCAP_CHUNK_PERIOD);
        if !(now || due) {
            return Ok(());
        }
        m.flush().map_err(|e| {
            let text = e.to_string();
            self.mcap_failed(e, errors);
            text
        })
    }

    /// An MCAP write failed: the mcap writer refuses everything after a
    /// failure, so the file is given up (once, loudly) and the JSON log
    /// goes on alone.
    fn mcap_failed(&mut self, e: RecordError, errors: &mut Vec<String>) {
        tracing::error!(error = %e, "flight.mcap write failed; the MCAP log stops here");
        errors.push(e.to_string());
        self.mcap = None;
    }

    /// The clean close: the MCAP summary and footer.
    fn close(&mut self, errors: &mut Vec<String>) {
        if let Some(m) = self.mcap.take() {
            if let Err(e) = m.finish() {
                tracing::error!(error = %e, "flight.mcap: summary not written");
                errors.push(e.to_string());
            }
        }
    }
}

/// The writer thread: flight log lines (JSONL, MCAP) and checkpoint files.
pub(super) fn spawn_writer(
    log_path: Option<PathBuf>,
    mcap_path: Option<PathBuf>,
) -> Result<(Writer, std::thread::JoinHandle<()>), RecordError> {
    let jsonl = match log_path {
        Some(p) => Some(FlightLog::open(&p)?),
        None => None,
    };
    let mcap = match mcap_path {
        Some(p) => {
            let (m, aside) = McapLog::create(&p)?;
            if let Some(a) = aside {
                tracing::info!(moved_to = %a.display(), "the last run's flight.mcap was moved aside");
            }
            Some(m)
        }
        None => None,
    };
    let mut logs = Logs { jsonl, mcap };
    let (tx, rx) = std::sync::mpsc::channel::<WriterMsg>();
    let h = std::thread::Builder::new()
        .name("irl-writer".into())
        .spawn(move || {
            let mut errors = Vec::new();
            // Whatever has queued up is written, then flushed: a crash (or a
            // SIGKILL) loses at most the lines of the last DRAIN_PERIOD of
            // flight.jsonl, and of the last MCAP_CHUNK_PERIOD plus that of
            // flight.mcap.
            loop {
                std::thread::park_timeout(DRAIN_PERIOD);
                let mut wrote = false;
                let closed = loop {
                    match rx.try_recv() {
                        Ok(m) => {
                            handle(m, &mut logs, &mut errors);
                            wrote = true;
                        }
                        Err(std::sync::mpsc::TryRecvError::Empty) => break false,
                        Err(std::sync::mpsc::TryRecvError::Disconnected) => break true,
                    }
                };
                // Errors are kept for the next Flush to report.
                if wrote || closed {
                    let _ = logs.flush(closed, &mut errors);
                } else {
                    // A quiet round still closes an MCAP chunk that is due.
                    let _ = logs.flush_mcap(false, &mut errors);
                }
                if closed {
                    logs.close(&mut errors);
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

fn handle(m: WriterMsg, logs: &mut Logs, errors: &mut Vec<String>) {
    match m {
        WriterMsg::Record(r) => logs.write(&r, errors),
        WriterMsg::Checkpoint(p, bytes) => {
            if let Err(e) = record::write_atomic(&p, &bytes) {
                tracing::error!(error = %e, "checkpoint write failed");
                errors.push(e.to_string());
            }
            // The flight logs on disk up to the checkpoint, the MCAP too.
            let _ = logs.flush(true, errors);
        }
        WriterMsg::Flush(done) => {
            let r = logs.flush(true, errors);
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
        let (w, h) = spawn_writer(Some(log.clone()), None).unwrap();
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
        let (w, h) = spawn_writer(Some(log.clone()), None).unwrap();
        for i in 0..20 {
            w.record(event(i));
        }
        drop(w);
        h.thread().unpark();
        h.join().unwrap();
        assert_eq!(texts(&log).len(), 20);
    }

    fn mcap_events(path: &std::path::Path) -> (usize, bool) {
        let bytes = std::fs::read(path).unwrap();
        let mut n = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            match m {
                Ok(m) => {
                    assert_eq!(m.channel.topic, "/irl/events");
                    n += 1;
                }
                Err(_) => return (n, false),
            }
        }
        (n, true)
    }

    /// Lines that nothing flushes reach flight.mcap's disk by themselves
    /// (nominally within MCAP_CHUNK_PERIOD and two drain rounds; the bound
    /// here leaves room for a loaded test machine, tests/mcap_log.rs holds
    /// the real binary to the second), and the close writes the footer.
    #[test]
    fn mcap_chunks_close_by_themselves_and_the_close_finishes_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("flight.jsonl");
        let mcap = dir.path().join("flight.mcap");
        let (w, h) = spawn_writer(Some(log.clone()), Some(mcap.clone())).unwrap();
        for i in 0..20 {
            w.record(event(i));
        }
        let t0 = std::time::Instant::now();
        let bound = MCAP_CHUNK_PERIOD + 10 * DRAIN_PERIOD;
        while mcap_events(&mcap).0 < 20 {
            assert!(t0.elapsed() < bound, "not on disk after {bound:?}");
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(!mcap_events(&mcap).1, "no footer before the close");
        w.record(event(20));
        drop(w);
        h.thread().unpark();
        h.join().unwrap();
        assert_eq!(mcap_events(&mcap), (21, true));
        assert_eq!(texts(&log).len(), 21);
    }
}
