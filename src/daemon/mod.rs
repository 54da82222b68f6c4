//! The companion daemon: tokio tasks around the pure controller.
//!
//! # Tasks
//! - **control** (one task, the only one that touches the controller): reads
//!   the vehicle link, assembles the state, runs the failsafe checks, calls
//!   `Controller::update` and sends one SET_ATTITUDE_TARGET per state, stamped
//!   with that state's `time_boot_ms`. A setpoint is only ever sent in answer
//!   to a fresh, valid state. The policy-iteration solve runs on a blocking
//!   thread and comes back through a channel. It feeds the systemd watchdog.
//! - **mission**: the flight sequence (wait for the vehicle, streams, hover
//!   thrust, optional arm + take-off, setpoint stream, offboard handshake, fly,
//!   hand back) driven by heartbeats and COMMAND_ACKs the control task forwards.
//! - **telemetry**: HEARTBEAT at 1 Hz, NAMED_VALUE_FLOAT and `irl_w` at
//!   `link.telemetry_rate_hz`, STATUSTEXT as events happen, on the vehicle link
//!   and the optional GCS link.
//! - **writer** (a thread): the JSONL flight log and atomic checkpoints, so no
//!   file I/O sits on the control path.
//!
//! Time: control and learning use the vehicle's clock (the state's
//! `time_usec`); only the stale-state watchdog, retries and telemetry pacing
//! use the wall clock.

mod control;
mod core_api;
mod messages;
mod mission;
mod options;
mod summary;
mod telemetry;
mod writer;

pub use crate::config::{HoverThrustSource, MissionConfig};
pub use messages::LearnStatus;
pub use options::{DaemonError, LatencyStats, Outcome, RunOptions, RunReport};

use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::MavSeverity;
use tokio::sync::{mpsc, watch};

use crate::config::Config;
use crate::controller::Controller;
use crate::failsafe::Failsafe;
use crate::link::rate::RateMeter;
use crate::link::state::StateAssembler;
use crate::link::{Link, SequenceTracker};
use crate::record::{self, CheckpointFile, FlightRecord, RecordError};

use crate::daemon::control::ControlTask;
use crate::daemon::messages::{ControlMode, ControlStatus};
use crate::daemon::mission::Mission;
use crate::daemon::summary::{relearn_json, summary_json};
use crate::daemon::telemetry::telemetry_task;
use crate::daemon::writer::{flush_writer, spawn_writer, WriterMsg};

// Entry point
// ---------------------------------------------------------------------------

/// Runs the daemon until the mission ends, a failsafe ends control, or
/// `opts.shutdown` turns true. Always hands the vehicle back (when it had
/// it), writes the checkpoint and the summary, and flushes the log.
pub async fn run(cfg: Config, opts: RunOptions) -> Result<RunReport, DaemonError> {
    let cfg = Arc::new(cfg);
    let link = Link::open(&cfg.link.url).await?;
    let gcs = match &cfg.link.gcs_url {
        Some(u) => Some(Link::open(u).await?),
        None => None,
    };
    std::fs::create_dir_all(&cfg.records.dir).map_err(|source| RecordError::Io {
        path: cfg.records.dir.display().to_string(),
        source,
    })?;
    let checkpoint_path = cfg.records.checkpoint_path();
    let resume = opts.resume
        && {
            let exists = checkpoint_path.exists();
            if !exists {
                tracing::warn!(path = %checkpoint_path.display(), "--resume: no checkpoint, starting fresh");
            }
            exists
        };
    let mut resume_refused = None;
    let ctl = if resume {
        let ck: CheckpointFile<core_api::Checkpoint> = record::load_checkpoint(&checkpoint_path)?;
        tracing::info!(reason = %ck.reason, t_s = ck.vehicle_time_s, "resuming from checkpoint");
        resume_refused = Controller::resume_refusal(&cfg.controller, &ck.controller);
        if let Some(why) = &resume_refused {
            tracing::warn!(%why, "--resume: not flying the checkpoint's learned policy");
        }
        Controller::resume(&cfg.controller, &ck.controller)
            .map_err(|e| DaemonError::Controller(e.to_string()))?
    } else {
        Controller::new(&cfg.controller).map_err(|e| DaemonError::Controller(e.to_string()))?
    };
    let (writer, writer_thread) = spawn_writer(
        cfg.records
            .flight_log
            .then(|| cfg.records.flight_log_path()),
    )?;
    let _ = writer.send(WriterMsg::Record(FlightRecord::Event {
        t_s: 0.0,
        kind: "start".into(),
        text: format!(
            "irl-pilot {} on {}{}",
            env!("CARGO_PKG_VERSION"),
            cfg.link.url,
            if resume { " (resume)" } else { "" }
        ),
    }));

    let mut watchdog = None;
    if opts.sd_notify {
        let mut usec = 0u64;
        if sd_notify::watchdog_enabled(false, &mut usec) {
            watchdog = Some(Duration::from_micros(usec));
        }
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    }

    let (cmd_tx, cmd_rx) = mpsc::unbounded_channel();
    let (ev_tx, ev_rx) = mpsc::unbounded_channel();
    let (text_tx, text_rx) = mpsc::unbounded_channel();
    let (solve_tx, solve_rx) = mpsc::unbounded_channel();
    let (status_tx, status_rx) = watch::channel(ControlStatus::default());

    let st = ControlStatus {
        learn: core_api::status(&ctl),
        ..Default::default()
    };
    let hover = cfg.controller.vehicle.hover_thrust_norm;
    let control = ControlTask {
        cfg: cfg.clone(),
        link: link.clone(),
        ctl,
        assembler: StateAssembler::new(),
        failsafe: Failsafe::new(cfg.failsafe.clone()),
        mode: ControlMode::Idle,
        vehicle: None,
        seq: SequenceTracker::default(),
        rate: RateMeter::new(1.0),
        hover_thrust_norm: hover,
        events: ev_tx,
        texts: text_tx.clone(),
        status: status_tx,
        st,
        writer: writer.clone(),
        solve_tx,
        solving: false,
        wall0: Instant::now(),
        next_log_us: 0,
        next_learn_log_us: 0,
        truth_mass_kg: opts.truth_mass_kg.clone(),
        solve_inline: opts.solve_inline,
        watchdog,
        last_watchdog: Instant::now(),
        latency_us: Vec::with_capacity(1 << 16),
        checkpoint_path: checkpoint_path.clone(),
        learning_stopped: false,
        period_us: None,
        thrust_sent: [hover; 2],
        payload: crate::payload::PayloadMonitor::new(
            &cfg.controller.mass_estimator,
            &cfg.controller.mass_change,
            cfg.controller.vehicle.mass_kg,
            hover,
            cfg.controller.vehicle.gravity_mps2,
        )
        .map_err(DaemonError::Controller)?,
        cost_by_phase: Default::default(),
        last_fly_us: None,
    };
    let control = tokio::spawn(control.run(cmd_rx, solve_rx));

    let mut links = vec![link.clone()];
    if let Some(g) = &gcs {
        links.push(g.clone());
        // Drain the GCS link (a udpin GCS link learns its peer by reading).
        let g = g.clone();
        tokio::spawn(async move { while g.recv().await.is_ok() {} });
    }
    let default_sysid = if cfg.link.vehicle_sysid == 0 {
        1
    } else {
        cfg.link.vehicle_sysid
    };
    let tele = tokio::spawn(telemetry_task(
        links,
        cfg.link.telemetry_rate_hz,
        default_sysid,
        status_rx.clone(),
        text_rx,
    ));

    let mut mission = Mission {
        cfg: cfg.clone(),
        link: link.clone(),
        cmds: cmd_tx.clone(),
        events: ev_rx,
        status: status_rx.clone(),
        texts: text_tx.clone(),
        shutdown: opts.shutdown.clone(),
        last_hb: None,
        resumed: resume && resume_refused.is_none(),
    };
    if resume_refused.is_some() {
        let _ = text_tx.send((
            MavSeverity::MAV_SEVERITY_WARNING,
            "IRL: checkpoint policy refused, learning".into(),
        ));
    }
    let outcome = mission.run().await;
    tracing::info!(?outcome, "mission ended");

    // Hand back unless the vehicle is no longer ours to command.
    let had_control = status_rx.borrow().hold_since_us.is_some();
    let lost = matches!(&outcome, Outcome::Failsafe { trigger } if trigger == "offboard_lost" || trigger == "vehicle_lost");
    if had_control && !lost {
        let to = match &outcome {
            Outcome::Failsafe { .. } => cfg.failsafe.hand_back,
            _ => cfg.mission.hand_back,
        };
        mission.hand_back(to).await;
    }
    if opts.sd_notify {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    }
    // Let the last STATUSTEXTs go out, then stop the tasks.
    tokio::time::sleep(Duration::from_millis(50)).await;
    drop(cmd_tx);
    drop(mission);
    let (ctl, latency, cost_by_phase, relearn) = control
        .await
        .map_err(|e| DaemonError::Controller(format!("control task: {e}")))?;
    drop(text_tx);
    tele.abort();

    let st = status_rx.borrow().clone();
    let mut summary = summary_json(&cfg, &ctl, &st, &outcome, &cost_by_phase);
    summary["flight"]["control_latency_us"] = serde_json::to_value(latency).unwrap_or_default();
    summary["relearn"] = relearn_json(&relearn);
    record::write_atomic(
        &cfg.records.summary_path(),
        serde_json::to_string_pretty(&summary)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    let _ = writer.send(WriterMsg::Record(FlightRecord::Event {
        t_s: st
            .last_state
            .map(|s| s.time_us as f64 * 1e-6)
            .unwrap_or(0.0),
        kind: "end".into(),
        text: format!("{outcome:?}"),
    }));
    let flushed = flush_writer(&writer);
    drop(writer);
    let _ = writer_thread.join();
    if let Err(e) = flushed {
        return Err(DaemonError::Record(RecordError::Io {
            path: cfg.records.dir.display().to_string(),
            source: std::io::Error::other(e),
        }));
    }
    Ok(RunReport {
        outcome,
        autopilot: st.vehicle.map(|v| v.2),
        flight_time_s: st.flight_time_s,
        setpoints_sent: st.setpoints_sent,
        states_dropped: st.states_dropped,
        state_rate_hz: st.state_rate_hz,
        link: link.stats.snapshot(),
        failsafes: st.failsafes.clone(),
        latency,
        summary,
        checkpoint: checkpoint_path,
    })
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
