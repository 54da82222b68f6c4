//! The companion daemon: the tokio shell around the [`Pilot`].
//!
//! The shell does I/O and nothing else; every decision is the pilot's.
//! - **control thread** (`control_thread`): the vehicle link and the pilot
//!   on an OS thread of their own; each decoded frame, solve result, tick
//!   and the shutdown request goes to the pilot with the wall time, and its
//!   outputs go out at once (the setpoint first).
//! - **solver thread** (`solver`): policy-iteration solves at lower priority.
//! - **writer thread** (`writer`): the flight logs (`flight.jsonl`,
//!   `flight.mcap`) and atomic checkpoints, so no file I/O sits on the
//!   control path.
//! - `realtime`: the control thread's scheduling (SCHED_FIFO, PM QoS);
//!   `floor`: the same thread and link with no pilot, `bench`'s floor.
//! - **ground-station link** (this runtime): the pilot's telemetry, and a
//!   drain of what the GCS sends.
//!
//! [`run`] ends when the pilot has an outcome: the vehicle handed back (or
//! lost), the checkpoint and the summary written, the log flushed.

mod connection;
mod control_thread;
mod floor;
mod options;
mod realtime;
mod signing;
mod solver;
mod writer;

pub use crate::config::{HoverThrustSource, MissionConfig};
pub use crate::pilot::{LearnStatus, Outcome};
pub use connection::{Connection, Link, LinkCounts, LinkError, LinkStats, Received};
pub use floor::{floor_probe, FloorStats};
pub use options::{DaemonError, LatencyStats, RunOptions, RunReport};

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, watch};

use crate::config::Config;
use crate::learner::Learner;
use crate::pilot::{Pilot, PilotOptions};
use crate::record::{self, RecordError};

use control_thread::ControlIo;
use signing::Signing;
use writer::{spawn_writer, Writer};

/// Runs the daemon until the mission ends, a failsafe ends control, or
/// `opts.shutdown` turns true. Always hands the vehicle back (when it had
/// it), writes the checkpoint and the summary, and flushes the log.
pub async fn run(cfg: Config, opts: RunOptions) -> Result<RunReport, DaemonError> {
    let cfg = Arc::new(cfg);
    std::fs::create_dir_all(&cfg.records.dir).map_err(|e| {
        DaemonError::StartRefused(format!("records.dir {}: {e}", cfg.records.dir.display()))
    })?;
    let signing = match &cfg.link.signing {
        Some(s) => Some(Arc::new(Signing::start(s, &cfg.records.dir)?)),
        None => None,
    };
    let gcs = match &cfg.link.gcs_url {
        Some(u) => Some(Link::open_with(u, signing.as_ref().map(|s| s.gcs())).await?),
        None => None,
    };
    let renewal = signing.clone().map(Signing::spawn_renewal);
    let checkpoint_path = cfg.records.checkpoint_path();
    let (learner, popts) = start_learner(&cfg, &opts, &checkpoint_path)?;
    let pilot = Pilot::new(cfg.clone(), learner, popts);
    let (writer, writer_thread) = spawn_writer(
        cfg.records
            .flight_log
            .then(|| cfg.records.flight_log_path()),
        cfg.records.mcap.then(|| cfg.records.mcap_path()),
    )?;

    let watchdog = opts.sd_notify.then(notify_ready).flatten();

    let (gcs_in_tx, gcs_in) = mpsc::unbounded_channel();
    let gcs_in = gcs.is_some().then_some(gcs_in);
    let (gcs_tx, gcs_task) = gcs.map(|g| gcs_link(g, gcs_in_tx)).unzip();

    let io = {
        let writer = writer.clone();
        let checkpoint_path = checkpoint_path.clone();
        let shutdown = opts.shutdown.clone();
        let solve_inline = opts.solve_inline;
        move |link| ControlIo {
            link,
            gcs: gcs_tx,
            gcs_in,
            writer,
            checkpoint_path,
            shutdown,
            solve_inline,
            watchdog,
        }
    };
    let vehicle_signing = signing.as_ref().map(|s| s.vehicle());
    let end = if opts.control_thread {
        control_thread::spawn(
            cfg.link.url.clone(),
            vehicle_signing,
            cfg.link.realtime_priority,
            cfg.link.cpu_dma_latency_us,
            pilot,
            io,
        )
        .map_err(|e| DaemonError::Controller(format!("control thread: {e}")))?
    } else {
        control_thread::spawn_local(cfg.link.url.clone(), vehicle_signing, pilot, io)
    };
    let end = end
        .await
        .map_err(|_| DaemonError::Controller("control thread ended without a report".into()))??;
    if opts.sd_notify {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    }
    if let Some(t) = gcs_task {
        let _ = t.await;
    }
    if let Some(r) = renewal {
        r.abort();
    }

    let report = finish(&cfg, end, checkpoint_path)?;
    close_writer(&cfg, writer, writer_thread)?;
    Ok(report)
}

/// systemd: READY=1, and the watchdog period if the unit has one.
fn notify_ready() -> Option<Duration> {
    let mut usec = 0u64;
    let watchdog =
        sd_notify::watchdog_enabled(false, &mut usec).then(|| Duration::from_micros(usec));
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    watchdog
}

/// The flight log flushed to disk and the writer thread ended.
fn close_writer(
    cfg: &Config,
    writer: Writer,
    thread: std::thread::JoinHandle<()>,
) -> Result<(), DaemonError> {
    let flushed = writer.flush();
    drop(writer);
    // The last sender is gone: woken, it drains, sees the close and ends.
    thread.thread().unpark();
    let _ = thread.join();
    flushed.map_err(|e| {
        DaemonError::Record(RecordError::Io {
            path: cfg.records.dir.display().to_string(),
            source: std::io::Error::other(e),
        })
    })
}

/// The ground-station link's task: the pilot's telemetry and ACKs out;
/// commands and position setpoints in go to the control thread (the pilot
/// answers them), the rest is drained (a udpin GCS link learns its peer by
/// reading).
fn gcs_link(
    g: Link,
    commands: mpsc::UnboundedSender<(mavlink::MavHeader, mavlink::dialects::common::MavMessage)>,
) -> (
    mpsc::UnboundedSender<(u8, mavlink::dialects::common::MavMessage)>,
    tokio::task::JoinHandle<()>,
) {
    let (tx, mut rx) = mpsc::unbounded_channel::<(u8, mavlink::dialects::common::MavMessage)>();
    let rd = g.clone();
    let drain = tokio::spawn(async move {
        while let Ok(r) = rd.recv().await {
            if let Received::Message(h, m) = r {
                if for_pilot(&m) && commands.send((h, m)).is_err() {
                    return;
                }
            }
        }
    });
    let task = tokio::spawn(async move {
        while let Some((sysid, m)) = rx.recv().await {
            g.send(sysid, &m).await;
        }
        drain.abort();
    });
    (tx, task)
}

/// What the ground-station link passes to the pilot: commands and the
/// user's setpoints (`reference.kind: external`), local or global. The
/// rest of a ground station's traffic (heartbeats, parameter requests) is
/// not the daemon's.
fn for_pilot(m: &mavlink::dialects::common::MavMessage) -> bool {
    use mavlink::dialects::common::MavMessage;
    matches!(
        m,
        MavMessage::COMMAND_LONG(_)
            | MavMessage::COMMAND_INT(_)
            | MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
            | MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_)
    )
}

/// `summary.json` with the shell's latency figures, and the run's report.
fn finish(
    cfg: &Config,
    end: control_thread::ControlEnd,
    checkpoint_path: std::path::PathBuf,
) -> Result<RunReport, DaemonError> {
    let pilot = end.report;
    tracing::info!(outcome = ?pilot.outcome, "run ended");
    let latency = end.latency.stats();
    let mut summary = pilot.summary;
    summary["flight"]["control_latency_us"] = serde_json::to_value(latency).unwrap_or_default();
    let link = LinkCounts {
        wrong_sysid: pilot.wrong_sysid,
        sequence_gaps: pilot.sequence_gaps,
        ..end.link
    };
    summary["flight"]["vehicle_link"] = serde_json::to_value(link).unwrap_or_default();
    if link.received == 0 && link.bad_signature + link.unsigned_refused > 0 {
        tracing::error!(
            bad_signature = link.bad_signature,
            unsigned_refused = link.unsigned_refused,
            "signing refused every frame from the vehicle: is link.signing.key_file the key the \
             vehicle was set up with (SETUP_SIGNING), and does the vehicle sign?"
        );
    }
    record::write_atomic(
        &cfg.records.summary_path(),
        serde_json::to_string_pretty(&summary)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    let st = pilot.status;
    Ok(RunReport {
        outcome: pilot.outcome,
        autopilot: st.vehicle.map(|v| v.2),
        flight_time_s: st.flight_time_s,
        setpoints_sent: st.setpoints_sent,
        states_dropped: st.states_dropped,
        state_rate_hz: st.state_rate_hz,
        link,
        failsafes: st.failsafes,
        latency,
        summary,
        checkpoint: checkpoint_path,
    })
}

/// A fresh learner, or the checkpoint's with its learned policy when
/// `--resume` finds one the configuration still accepts. Stale temp files
/// of killed runs are removed first. A checkpoint that is refused (corrupt,
/// a field out of range), or whose learned policy is not flown, is moved
/// aside (never overwritten) and the reason logged and announced; a refused
/// one starts fresh. Refuses to start only when it cannot move it aside.
fn start_learner(
    cfg: &Config,
    opts: &RunOptions,
    checkpoint_path: &std::path::Path,
) -> Result<(Learner, PilotOptions), DaemonError> {
    let mut popts = PilotOptions {
        truth_mass_kg: opts.truth_mass_kg.clone(),
        ..PilotOptions::default()
    };
    for p in record::remove_stale_temp_files(
        &cfg.records.dir,
        &[
            cfg.records.checkpoint_file.as_str(),
            "summary.json",
            cfg.link
                .signing
                .as_ref()
                .map_or("signing-timestamp", |s| s.timestamp_file.as_str()),
        ],
    ) {
        tracing::warn!(path = %p.display(), "removed the temp file of a killed run");
    }
    let fresh =
        || Learner::new(&cfg.controller).map_err(|e| DaemonError::Controller(e.to_string()));
    if !opts.resume {
        return Ok((fresh()?, popts));
    }
    let resume = record::prepare_resume(cfg, checkpoint_path).map_err(|e| {
        DaemonError::StartRefused(format!(
            "--resume: cannot move the refused checkpoint aside: {e}"
        ))
    })?;
    match resume {
        record::Resume::Missing => {
            tracing::warn!(path = %checkpoint_path.display(), "--resume: no checkpoint, starting fresh");
            Ok((fresh()?, popts))
        }
        record::Resume::Rejected {
            field,
            reason,
            aside,
        } => {
            tracing::error!(%reason, moved_to = %aside.display(), "--resume: checkpoint rejected, starting fresh");
            let leaf = field
                .as_deref()
                .map(|f| f.rsplit('.').next().unwrap_or(f))
                .unwrap_or("corrupt");
            let mut text = format!("IRL: checkpoint rejected ({leaf})");
            text.truncate(50);
            popts.resume_refused = Some(format!(
                "checkpoint rejected ({reason}), moved to {}",
                aside.display()
            ));
            popts.resume_statustext = Some(text);
            Ok((fresh()?, popts))
        }
        record::Resume::Valid {
            checkpoint: ck,
            refused,
            aside,
        } => {
            tracing::info!(reason = %ck.reason, t_s = ck.vehicle_time_s, "resuming from checkpoint");
            if let Some(a) = &aside {
                tracing::warn!(moved_to = %a.display(), "--resume: the checkpoint's learned policy is refused; the file is kept aside");
            }
            popts.resumed = true;
            popts.resume_refused = refused;
            let c = Learner::resume(&cfg.controller, &ck.controller)
                .map_err(|e| DaemonError::Controller(e.to_string()))?;
            Ok((c, popts))
        }
    }
}

/// Runs the daemon with SIGTERM/SIGINT wired to a clean shutdown.
pub async fn run_until_signal(cfg: Config, mut opts: RunOptions) -> Result<RunReport, DaemonError> {
    let (tx, rx) = watch::channel(false);
    opts.shutdown = rx;
    tokio::spawn(async move {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(e) => {
                    tracing::error!(error = %e, "cannot install SIGTERM handler");
                    return;
                }
            };
        tokio::select! {
            _ = term.recv() => tracing::info!("SIGTERM"),
            _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT"),
        }
        let _ = tx.send(true);
    });
    run(cfg, opts).await
}

#[cfg(test)]
mod tests {
    use super::for_pilot;
    use mavlink::dialects::common::*;

    #[test]
    fn the_ground_station_link_passes_commands_and_both_setpoint_messages() {
        for m in [
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA::default()),
            MavMessage::COMMAND_INT(COMMAND_INT_DATA::default()),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(Default::default()),
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(Default::default()),
        ] {
            assert!(for_pilot(&m), "{m:?}");
        }
        assert!(!for_pilot(
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
        ));
        assert!(!for_pilot(&MavMessage::PARAM_REQUEST_LIST(
            PARAM_REQUEST_LIST_DATA::default()
        )));
    }
}
