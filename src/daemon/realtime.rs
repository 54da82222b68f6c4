//! Scheduling for the threads on the control path: SCHED_FIFO (else nice
//! -10) and a PM QoS request, set up the same way for the daemon's control
//! thread and for `bench`'s floor probe, so that the two are comparable.

/// Asks for SCHED_FIFO at `priority` for the calling thread (Linux: a
/// thread is a task with its own policy), else nice -10; says what it got.
pub(super) fn raise_priority(priority: u8) -> &'static str {
    if priority == 0 {
        return "ordinary (link.realtime_priority 0)";
    }
    #[cfg(target_os = "linux")]
    // SAFETY: plain syscalls on the calling thread, with a valid sched_param.
    unsafe {
        let p = libc::sched_param {
            sched_priority: priority as libc::c_int,
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0 {
            return "SCHED_FIFO";
        }
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        if libc::setpriority(libc::PRIO_PROCESS, tid, -10) == 0 {
            return "nice -10 (SCHED_FIFO refused)";
        }
    }
    "ordinary (SCHED_FIFO and nice -10 refused)"
}

/// A PM QoS request, cyclictest's technique: while the returned file is
/// open, no CPU enters an idle state that takes longer than `us` to leave,
/// so the wake-ups of a setpoint's send (the peer's CPU, ours after a wait)
/// do not pay for a deep idle exit (on a VM: a halted vCPU).
pub(super) fn hold_cpu_latency(us: u32) -> std::io::Result<std::fs::File> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    f.write_all(&(us as i32).to_ne_bytes())?;
    Ok(f)
}

/// The calling thread set up for the control path: its priority raised
/// and, when asked, the PM QoS request held (until the returned file is
/// dropped). Logs what it got.
pub(super) fn control_path_thread(
    priority: u8,
    cpu_dma_latency_us: Option<u32>,
) -> Option<std::fs::File> {
    let got = raise_priority(priority);
    tracing::info!(thread = ?std::thread::current().name(), scheduling = got, "control-path thread");
    cpu_dma_latency_us.and_then(|us| match hold_cpu_latency(us) {
        Ok(f) => {
            tracing::info!(us, "cpu_dma_latency held");
            Some(f)
        }
        Err(e) => {
            tracing::warn!(us, error = %e, "cpu_dma_latency refused; idle states as the kernel chooses");
            None
        }
    })
}
