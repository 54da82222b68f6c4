//! The solver thread: policy-iteration solves (1-2 ms each) off the control
//! thread, at a lower scheduling priority (nice +10) so that a solve never
//! delays a setpoint even on a single busy core.

use std::sync::mpsc as std_mpsc;

use tokio::sync::mpsc;

use crate::controller::{SolveRequest, SolveResult};

type Job = (SolveRequest, mpsc::UnboundedSender<SolveResult>);

/// A handle to the solver thread (started on the first solve).
pub(super) struct Solver {
    tx: Option<std_mpsc::Sender<Job>>,
}

impl Solver {
    pub(super) fn new() -> Self {
        Self { tx: None }
    }

    /// Queues a solve; its result comes back on `reply`.
    pub(super) fn submit(&mut self, req: SolveRequest, reply: mpsc::UnboundedSender<SolveResult>) {
        if self.tx.is_none() {
            self.tx = spawn().ok();
        }
        match &self.tx {
            Some(tx) => {
                if let Err(std_mpsc::SendError((req, reply))) = tx.send((req, reply)) {
                    let _ = reply.send(req.solve());
                }
            }
            // No thread could be started: solve here rather than never.
            None => {
                let _ = reply.send(req.solve());
            }
        }
    }
}

fn spawn() -> std::io::Result<std_mpsc::Sender<Job>> {
    let (tx, rx) = std_mpsc::channel::<Job>();
    std::thread::Builder::new()
        .name("irl-solver".into())
        .spawn(move || {
            lower_priority();
            for (req, reply) in rx {
                let _ = reply.send(req.solve());
            }
        })?;
    Ok(tx)
}

/// nice +10 for this thread only (Linux: a thread is a task with its own
/// nice value); elsewhere, or if refused, the default priority.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: plain syscalls on the calling thread's own id, no memory.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        if libc::setpriority(libc::PRIO_PROCESS, tid, 10) != 0 {
            tracing::debug!("solver thread keeps the default priority");
        }
    }
}
