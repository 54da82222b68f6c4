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

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavLandedState, MavMessage, MavModeFlag, MavResult, MavSeverity, MavState, COMMAND_ACK_DATA,
    HEARTBEAT_DATA, PARAM_REQUEST_READ_DATA, PARAM_VALUE_DATA,
};
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, watch};

use crate::config::{Config, ConfigError};
use crate::controller::Controller;
use crate::failsafe::{Action, Failsafe, StateVerdict, Trigger};
use crate::link::profile::{self, Autopilot, HandBack};
use crate::link::rate::RateMeter;
use crate::link::state::StateAssembler;
use crate::link::telemetry::{self, char_array_str};
use crate::link::{
    setpoint, timesync_answer, Link, LinkCounts, LinkError, Received, SequenceTracker,
};
use crate::record::{self, CheckpointFile, FlightLog, FlightRecord, RecordError};
use crate::state::{AttitudeSetpoint, VehicleState};

/// `mission:` section of the daemon configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionConfig {
    /// Arm and take off with the autopilot's own take-off mode before
    /// entering offboard. Off: wait until someone else has it in the air.
    pub arm_and_takeoff: bool,
    /// Take-off altitude above the take-off point (m).
    pub takeoff_altitude_m: f64,
    /// Give up when no vehicle heartbeat is heard for this long at start (s, wall).
    pub vehicle_timeout_s: f64,
    /// Stream setpoints for this long before asking for offboard (s, vehicle
    /// clock; PX4 wants about 1 s of a > 2 Hz stream).
    pub stream_before_offboard_s: f64,
    /// Give up entering offboard after this long (s, wall).
    pub offboard_timeout_s: f64,
    /// Give up waiting for take-off after this long (s, vehicle clock).
    pub takeoff_timeout_s: f64,
    /// Flight under the learning controller, from offboard entry (s, vehicle clock).
    pub duration_s: f64,
    /// Where the vehicle goes at the end of the mission and on shutdown.
    pub hand_back: HandBack,
    /// Hover thrust: `vehicle` reads MPC_THR_HOVER (PX4), `config` uses the
    /// controller's configured value.
    pub hover_thrust: HoverThrustSource,
}

/// Where the hover thrust (the thrust model's anchor) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HoverThrustSource {
    /// The controller configuration.
    Config,
    /// The vehicle's MPC_THR_HOVER parameter (PX4); falls back to config.
    Vehicle,
}

impl Default for MissionConfig {
    fn default() -> Self {
        Self {
            arm_and_takeoff: false,
            takeoff_altitude_m: 2.0,
            vehicle_timeout_s: 30.0,
            stream_before_offboard_s: 1.0,
            offboard_timeout_s: 10.0,
            takeoff_timeout_s: 30.0,
            duration_s: 200.0,
            hand_back: HandBack::Hold,
            hover_thrust: HoverThrustSource::Vehicle,
        }
    }
}

impl MissionConfig {
    /// Checks ranges; `p` is the key path of this section.
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        let pos = |k: &str, x: f64| crate::config::positive(&format!("{p}.{k}"), x);
        pos("takeoff_altitude_m", self.takeoff_altitude_m)?;
        pos("vehicle_timeout_s", self.vehicle_timeout_s)?;
        pos("stream_before_offboard_s", self.stream_before_offboard_s)?;
        pos("offboard_timeout_s", self.offboard_timeout_s)?;
        pos("takeoff_timeout_s", self.takeoff_timeout_s)?;
        pos("duration_s", self.duration_s)?;
        Ok(())
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Outcome {
    /// The mission ran its full duration and the vehicle was handed back.
    Completed,
    /// SIGTERM/SIGINT (or the caller) asked to stop; the vehicle was handed back.
    Shutdown,
    /// A failsafe ended control.
    Failsafe {
        /// Trigger name.
        trigger: String,
    },
    /// The mission could not start (no vehicle, offboard refused...).
    Aborted {
        /// Why.
        reason: String,
    },
}

/// Errors that stop the daemon before or outside the mission.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Records could not be written or the checkpoint read.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The controller refused its configuration or checkpoint.
    #[error("controller: {0}")]
    Controller(String),
}

/// Options of one run.
pub struct RunOptions {
    /// Start from the checkpoint in `records.dir` with the learned policy
    /// under monitoring.
    pub resume: bool,
    /// Set to `true` to stop (hand back, save, flush).
    pub shutdown: watch::Receiver<bool>,
    /// Tell systemd READY / WATCHDOG / STOPPING (only when run by systemd).
    pub sd_notify: bool,
    /// The true mass, for the flight log (in-process SITL only).
    pub truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>,
    /// Lockstep SITL only: run each policy-iteration solve inline, so its
    /// result lands on the state after its request in every run (the
    /// simulator waits for the answer anyway) and a seeded lockstep flight
    /// is the same flight every time. Never on a vehicle: there the solve
    /// stays on a blocking thread, off the control path.
    pub solve_inline: bool,
}

impl RunOptions {
    /// Options with a shutdown channel that is never triggered.
    pub fn new(shutdown: watch::Receiver<bool>) -> Self {
        Self {
            resume: false,
            shutdown,
            sd_notify: false,
            truth_mass_kg: None,
            solve_inline: false,
        }
    }
}

/// Latency of the control path inside the daemon (frame decoded -> setpoint
/// handed to the socket), microseconds.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Samples.
    pub count: u64,
    /// Median, us.
    pub p50_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// Maximum, us.
    pub max_us: f64,
}

/// What a run did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunReport {
    /// How it ended.
    pub outcome: Outcome,
    /// The autopilot found.
    pub autopilot: Option<Autopilot>,
    /// Vehicle time under the learning controller, s.
    pub flight_time_s: f64,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// States dropped as invalid or uninterpretable.
    pub states_dropped: u64,
    /// Measured ODOMETRY rate, Hz (vehicle clock).
    pub state_rate_hz: Option<f64>,
    /// Vehicle-link counters.
    pub link: LinkCounts,
    /// Failsafes that fired.
    pub failsafes: Vec<String>,
    /// Control-path latency inside the daemon.
    pub latency: LatencyStats,
    /// The summary written to `summary.json`.
    pub summary: serde_json::Value,
    /// Path of the checkpoint written at the end.
    pub checkpoint: PathBuf,
}

// ---------------------------------------------------------------------------
// Controller adapter: the one place that knows the core's API beyond the
// interface contract's update().
// ---------------------------------------------------------------------------

mod core_api {
    use super::LearnStatus;
    use crate::controller::{Controller, ControllerEvent, Phase};

    pub use crate::controller::Checkpoint;

    /// Phase names as the checkpoint and the flight log spell them.
    pub fn phase_name(p: Phase) -> &'static str {
        match p {
            Phase::Learning => "learning",
            Phase::Switching => "switching",
            Phase::Learned => "learned",
            Phase::Fallback => "fallback",
            Phase::Behaviour => "behaviour",
        }
    }

    /// The learning status the daemon publishes.
    pub fn status(ctl: &Controller) -> LearnStatus {
        let t = ctl.telemetry();
        LearnStatus {
            phase: phase_name(t.phase).to_string(),
            phase_code: t.phase as u8 as f32,
            iteration: t.iteration as u64,
            bellman_residual: t.bellman_residual,
            cost_rate: t.cost_rate,
            mass_kg: t.mass_estimate_kg,
            weights: t.weights,
        }
    }

    /// One core event, flattened.
    pub struct CoreEvent {
        pub t_s: f64,
        pub kind: String,
        pub text: String,
        pub is_switch: bool,
        /// Worth a STATUSTEXT (phase changes, switches, fallbacks...), not
        /// every solve.
        pub announce: bool,
    }

    fn flatten(e: &ControllerEvent) -> CoreEvent {
        let (time_us, kind, text, announce) = match e {
            ControllerEvent::PhaseChanged { time_us, from, to } => (
                *time_us,
                "phase",
                format!("phase {} -> {}", phase_name(*from), phase_name(*to)),
                true,
            ),
            ControllerEvent::SolveCompleted {
                time_us,
                iterations,
                weight_change,
                residual,
            } => (
                *time_us,
                "solve",
                format!("solve: {iterations} it, dw {weight_change:.1e}, res {residual:.1e}"),
                false,
            ),
            ControllerEvent::SolveFailed { time_us, reason } => (
                *time_us,
                "solve_failed",
                format!("solve failed: {reason}"),
                false,
            ),
            ControllerEvent::Converged { time_us } => (
                *time_us,
                "converged",
                "learning converged".to_string(),
                true,
            ),
            ControllerEvent::GateRejected { time_us, reason } => (
                *time_us,
                "gate_rejected",
                format!("gate refused: {reason}"),
                true,
            ),
            ControllerEvent::Switched { time_us } => (
                *time_us,
                "switch",
                "switched to learned policy".to_string(),
                true,
            ),
            ControllerEvent::Fallback { time_us, error_m } => (
                *time_us,
                "fallback",
                format!("fallback to behaviour, err {error_m:.2} m"),
                true,
            ),
            ControllerEvent::Relearn { time_us, reason } => {
                (*time_us, "relearn", format!("re-learning: {reason}"), true)
            }
            ControllerEvent::LearningWindowExhausted { time_us } => (
                *time_us,
                "window_exhausted",
                "learning window exhausted".to_string(),
                true,
            ),
            ControllerEvent::InvalidState { time_us } => (
                *time_us,
                "invalid_state",
                "controller refused a state".to_string(),
                false,
            ),
        };
        CoreEvent {
            t_s: time_us as f64 * 1e-6,
            kind: kind.to_string(),
            text,
            is_switch: matches!(e, ControllerEvent::Switched { .. }),
            announce,
        }
    }

    pub fn drain_events(ctl: &mut Controller) -> Vec<CoreEvent> {
        ctl.drain_events().iter().map(flatten).collect()
    }

    /// Position tracking error of the last update, m.
    pub fn tracking_error_m(ctl: &Controller) -> f64 {
        ctl.telemetry().position_error_m
    }
}

/// Learning status, published for telemetry and records.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnStatus {
    /// Phase name.
    pub phase: String,
    /// Phase as a number (for NAMED_VALUE_FLOAT).
    pub phase_code: f32,
    /// Policy iteration count.
    pub iteration: u64,
    /// Bellman residual of the last solve.
    pub bellman_residual: f64,
    /// Cost rate (integrand of (14)).
    pub cost_rate: f64,
    /// Mass estimate, kg.
    pub mass_kg: f64,
    /// The 24 weights in the paper's order.
    pub weights: [f64; 24],
}

// ---------------------------------------------------------------------------
// Messages between tasks
// ---------------------------------------------------------------------------

/// What the control task sends on each state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ControlMode {
    /// No setpoints.
    Idle,
    /// Level hover setpoints (before offboard: PX4 needs the stream).
    Hold,
    /// The learning controller flies.
    Fly,
    /// A hand-back mode command is on its way: level hold setpoints keep
    /// the stream alive until the autopilot confirms the mode (or a
    /// timeout), so its own offboard-loss failsafe never decides first.
    HandingBack,
    /// No setpoints ever again (handed back or lost).
    Stopped,
}

enum ControlCmd {
    Mode(ControlMode),
    HoverThrust(f64),
    Checkpoint(String),
}

/// What the control task tells the mission.
#[derive(Debug, Clone)]
enum VehicleEvent {
    Heartbeat(HEARTBEAT_DATA),
    Ack(COMMAND_ACK_DATA),
    Param(PARAM_VALUE_DATA),
    Failsafe(Trigger),
    LinkClosed(String),
}

/// Published by the control task after every state.
#[derive(Debug, Clone, Default)]
struct ControlStatus {
    vehicle: Option<(u8, u8, Autopilot)>,
    last_state: Option<VehicleState>,
    state_rate_hz: Option<f64>,
    landed: Option<MavLandedState>,
    hold_since_us: Option<u64>,
    fly_since_us: Option<u64>,
    flight_time_s: f64,
    setpoints_sent: u64,
    states_dropped: u64,
    learn: LearnStatus,
    switched_at_s: Option<f64>,
    failsafes: Vec<String>,
}

enum WriterMsg {
    Record(FlightRecord),
    Checkpoint(PathBuf, Vec<u8>),
    Flush(std::sync::mpsc::Sender<Result<(), String>>),
}

/// The writer thread: flight log lines and checkpoint files.
fn spawn_writer(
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
            for m in rx {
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
            if let Some(l) = log.as_mut() {
                let _ = l.flush();
            }
        })
        .map_err(|e| RecordError::Io {
            path: "writer thread".into(),
            source: e,
        })?;
    Ok((tx, h))
}

fn flush_writer(tx: &std::sync::mpsc::Sender<WriterMsg>) -> Result<(), String> {
    let (dtx, drx) = std::sync::mpsc::channel();
    tx.send(WriterMsg::Flush(dtx)).map_err(|e| e.to_string())?;
    drx.recv_timeout(Duration::from_secs(10))
        .map_err(|e| e.to_string())?
}

// ---------------------------------------------------------------------------
// The control task
// ---------------------------------------------------------------------------

/// Percentile summary of latency samples.
fn latency_stats(samples: &mut [f32]) -> LatencyStats {
    if samples.is_empty() {
        return LatencyStats::default();
    }
    samples.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| samples[((samples.len() - 1) as f64 * f).round() as usize] as f64;
    LatencyStats {
        count: samples.len() as u64,
        p50_us: q(0.5),
        p99_us: q(0.99),
        max_us: *samples.last().unwrap() as f64,
    }
}

struct ControlTask {
    cfg: Arc<Config>,
    link: Link,
    ctl: Controller,
    assembler: StateAssembler,
    failsafe: Failsafe,
    mode: ControlMode,
    vehicle: Option<(u8, u8, Autopilot)>,
    seq: SequenceTracker,
    rate: RateMeter,
    hover_thrust_norm: f64,
    events: mpsc::UnboundedSender<VehicleEvent>,
    texts: mpsc::UnboundedSender<(MavSeverity, String)>,
    status: watch::Sender<ControlStatus>,
    st: ControlStatus,
    writer: std::sync::mpsc::Sender<WriterMsg>,
    solve_tx: mpsc::UnboundedSender<crate::controller::SolveResult>,
    solving: bool,
    wall0: Instant,
    next_log_us: u64,
    next_learn_log_us: u64,
    truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>,
    /// See [`RunOptions::solve_inline`].
    solve_inline: bool,
    watchdog: Option<Duration>,
    last_watchdog: Instant,
    latency_us: Vec<f32>,
    checkpoint_path: PathBuf,
    learning_stopped: bool,
    /// Latest interval between two states, us (vehicle clock).
    period_us: Option<u64>,
    /// The last two normalised thrusts sent (older, newer).
    thrust_sent: [f64; 2],
    /// Online mass estimation, change detection and re-learning (Remark 4).
    payload: Option<crate::payload::PayloadMonitor>,
    /// Integral of the cost rate and time, per phase (for summary.json).
    cost_by_phase: std::collections::BTreeMap<String, (f64, f64)>,
    last_fly_us: Option<u64>,
}

impl ControlTask {
    fn reference_ned_m(&self, s: &VehicleState) -> [f64; 3] {
        crate::frames::ned_from_enu(&self.ctl.reference_at(s.time_us).pos_enu_m).into()
    }

    fn now_s(&self) -> f64 {
        self.wall0.elapsed().as_secs_f64()
    }

    fn announce(&self, severity: MavSeverity, text: String) {
        tracing::info!(%text, "statustext");
        let t_s = self
            .st
            .last_state
            .map(|s| s.time_us as f64 * 1e-6)
            .unwrap_or(0.0);
        let _ = self.writer.send(WriterMsg::Record(FlightRecord::Event {
            t_s,
            kind: "statustext".into(),
            text: text.clone(),
        }));
        let _ = self.texts.send((severity, text));
    }

    fn feed_watchdog(&mut self) {
        if let Some(period) = self.watchdog {
            if self.last_watchdog.elapsed() >= period / 3 {
                let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
                self.last_watchdog = Instant::now();
            }
        }
    }

    fn checkpoint_bytes(&self, reason: &str) -> Vec<u8> {
        let ck = CheckpointFile {
            version: 1,
            reason: reason.into(),
            vehicle_time_s: self
                .st
                .last_state
                .map(|s| s.time_us as f64 * 1e-6)
                .unwrap_or(0.0),
            weights: self.st.learn.weights.to_vec(),
            controller: self.ctl.checkpoint(),
        };
        serde_json::to_vec_pretty(&ck).unwrap_or_default()
    }

    fn save_checkpoint(&self, reason: &str) {
        let bytes = self.checkpoint_bytes(reason);
        let _ = self
            .writer
            .send(WriterMsg::Checkpoint(self.checkpoint_path.clone(), bytes));
    }

    fn fire(&mut self, t: Trigger) {
        self.announce(MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
        self.st.failsafes.push(t.name().to_string());
        for a in t.actions(self.failsafe.config()) {
            match a {
                Action::StopLearning => self.learning_stopped = true,
                Action::FallBackToBehaviour => {
                    // The configured behaviour policy, no probing, no learning.
                    let b = &self.cfg.controller.behaviour;
                    let now_us = self.st.last_state.map(|s| s.time_us).unwrap_or(0);
                    self.ctl.set_fixed_policy(
                        crate::supervisor::BehaviourPolicy::Linear {
                            k_position: b.k_position_n_per_m,
                            k_velocity: b.k_velocity_n_per_mps,
                        },
                        now_us,
                    );
                }
                Action::HandBack(_) if matches!(t, Trigger::TrackingErrorSevere { .. }) => {
                    // States are valid: keep the stream (level hold) while
                    // the mission commands the hand-back mode; it stops the
                    // stream once the mode is confirmed.
                    self.mode = ControlMode::HandingBack;
                }
                Action::HandBack(_) | Action::StopSetpoints => {
                    // No valid state to answer (stale / invalid) or the
                    // vehicle is no longer ours: no setpoint leaves from
                    // here any more; the mission commands the hand-back mode.
                    self.mode = ControlMode::Stopped;
                }
            }
        }
        self.save_checkpoint(&format!("failsafe:{}", t.name()));
        let _ = self.events.send(VehicleEvent::Failsafe(t));
        let _ = self.status.send(self.st.clone());
    }

    fn on_command(&mut self, c: ControlCmd) {
        match c {
            ControlCmd::Mode(m) => {
                if self.mode == ControlMode::Stopped {
                    return; // terminal
                }
                if self.mode == ControlMode::HandingBack && m != ControlMode::Stopped {
                    return; // only the end of the hand-back leaves it
                }
                if m == ControlMode::Hold || m == ControlMode::Fly {
                    self.failsafe.arm_stale_check(self.now_s());
                }
                self.mode = m;
            }
            ControlCmd::HoverThrust(x) => {
                if let Some(m) = self.payload.as_mut() {
                    m.set_nominal_hover_thrust_norm(x);
                }
                self.hover_thrust_norm = x;
                self.ctl.set_hover_thrust_norm(x);
            }
            ControlCmd::Checkpoint(reason) => self.save_checkpoint(&reason),
        }
    }

    /// Chooses the vehicle from the first autopilot heartbeat (or the
    /// configured system id).
    fn accept_vehicle(&mut self, sysid: u8, compid: u8, hb: &HEARTBEAT_DATA) {
        if self.vehicle.is_some() {
            return;
        }
        let want = self.cfg.link.vehicle_sysid;
        if want != 0 && sysid != want {
            return;
        }
        if compid != self.cfg.link.vehicle_compid {
            return;
        }
        if let Some(ap) = Autopilot::detect(hb) {
            tracing::info!(sysid, compid, autopilot = ?ap, "vehicle found");
            self.vehicle = Some((sysid, compid, ap));
            self.st.vehicle = self.vehicle;
        }
    }

    async fn on_message(&mut self, h: mavlink::MavHeader, m: MavMessage, t_recv: Instant) {
        // mavlink 0.21 carries the system id as u32: an id that does not fit
        // a byte is nobody we talk to (clamping it would make it 255, a GCS).
        let Ok(sysid) = u8::try_from(h.system_id) else {
            self.link
                .stats
                .wrong_sysid
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            return;
        };
        let compid = h.component_id;
        if let MavMessage::HEARTBEAT(hb) = &m {
            self.accept_vehicle(sysid, compid, hb);
        }
        let Some((vs, vc, profile)) = self.vehicle else {
            return;
        };
        if sysid != vs {
            self.link
                .stats
                .wrong_sysid
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            return;
        }
        // State and commands only from the autopilot component: a VIO or
        // mocap companion on the same system also sends ODOMETRY (to PX4).
        if compid != vc {
            return;
        }
        let gaps = self.seq.record(h.sequence);
        if gaps > 0 {
            self.link
                .stats
                .sequence_gaps
                .fetch_add(gaps, std::sync::atomic::Ordering::Relaxed);
        }
        match m {
            MavMessage::ODOMETRY(o) => self.on_odometry(&o, profile, (vs, vc), t_recv).await,
            MavMessage::HIGHRES_IMU(i) => self.assembler.on_highres_imu(&i),
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.assembler.on_extended_sys_state(&e);
                self.st.landed = Some(e.landed_state);
            }
            MavMessage::TIMESYNC(t) => {
                let now_ns = self.wall0.elapsed().as_nanos() as i64 + 1;
                if let Some(a) = timesync_answer(&t, now_ns, (vs, vc)) {
                    self.link.send(vs, &a).await;
                }
            }
            MavMessage::HEARTBEAT(hb) => {
                let _ = self.events.send(VehicleEvent::Heartbeat(hb));
            }
            MavMessage::COMMAND_ACK(a) => {
                let _ = self.events.send(VehicleEvent::Ack(a));
            }
            MavMessage::PARAM_VALUE(p) => {
                let _ = self.events.send(VehicleEvent::Param(p));
            }
            MavMessage::STATUSTEXT(s) => {
                tracing::info!(text = %char_array_str(&s.text[..]), "vehicle says");
            }
            _ => {}
        }
    }

    async fn on_odometry(
        &mut self,
        o: &mavlink::dialects::common::ODOMETRY_DATA,
        profile: Autopilot,
        target: (u8, u8),
        t_recv: Instant,
    ) {
        let assume_airborne = matches!(self.mode, ControlMode::Fly | ControlMode::HandingBack);
        let s = match self.assembler.on_odometry(o, assume_airborne) {
            Ok(s) => s,
            Err(e) => {
                self.st.states_dropped += 1;
                tracing::debug!(error = %e, "odometry dropped");
                return;
            }
        };
        let now_s = self.now_s();
        match self.failsafe.check_state(&s, now_s) {
            StateVerdict::Valid => {}
            StateVerdict::Drop(reason) => {
                self.st.states_dropped += 1;
                tracing::debug!(%reason, "state dropped");
                return;
            }
            StateVerdict::Trigger(t) => {
                self.st.states_dropped += 1;
                if self.mode == ControlMode::Fly || self.mode == ControlMode::Hold {
                    self.fire(t);
                }
                return;
            }
        }
        if let Some(prev) = self.st.last_state {
            let dt = s.time_us.saturating_sub(prev.time_us);
            if dt > 0 && dt <= 50_000 {
                self.period_us = Some(dt);
            }
        }
        self.rate.record(s.time_us);
        self.st.last_state = Some(s);
        self.st.state_rate_hz = self.rate.rate_hz();

        let sp: Option<AttitudeSetpoint> = match self.mode {
            ControlMode::Idle | ControlMode::Stopped => None,
            ControlMode::Hold | ControlMode::HandingBack => {
                if self.mode == ControlMode::Hold {
                    self.st.hold_since_us.get_or_insert(s.time_us);
                }
                let yaw = s.q_ned_frd.euler_angles().2;
                Some(setpoint::hold_setpoint(
                    (s.time_us / 1000) as u32,
                    yaw,
                    self.hover_thrust_norm,
                ))
            }
            ControlMode::Fly => {
                let t0 = *self.st.fly_since_us.get_or_insert(s.time_us);
                self.st.flight_time_s = (s.time_us.saturating_sub(t0)) as f64 * 1e-6;
                self.update_mass(&s);
                let mut sp = self.ctl.update(&s);
                sp.time_boot_ms = (s.time_us / 1000) as u32;
                Some(sp)
            }
        };
        if let Some(sp) = sp {
            let msg = setpoint::set_attitude_target(&sp, profile, target);
            if self.link.send(target.0, &msg).await {
                self.st.setpoints_sent += 1;
            }
            self.thrust_sent = [self.thrust_sent[1], sp.thrust_norm];
            if let Some(p) = self.payload.as_mut() {
                p.on_thrust_sent(s.time_us, sp.thrust_norm);
            }
            self.latency_us
                .push(t_recv.elapsed().as_secs_f64() as f32 * 1e6);
            if self.mode == ControlMode::Fly {
                self.after_update(&s, sp.thrust_norm);
            }
        }
        self.feed_watchdog();
        let _ = self.status.send(self.st.clone());
    }

    /// Mass estimate from the thrust that acted before this state (the sent
    /// thrusts delayed by `thrust_delay_s`) and the IMU; the mass in (12)
    /// and re-learning follow it (`payload.rs`).
    fn update_mass(&mut self, s: &VehicleState) {
        let Some(p) = self.payload.as_mut() else {
            return;
        };
        for ev in p.update(&mut self.ctl, s, self.thrust_sent[1]) {
            self.payload_event(s.time_us, &ev);
        }
    }

    fn payload_event(&mut self, time_us: u64, ev: &crate::payload::PayloadEvent) {
        let text = ev.text();
        let _ = self.writer.send(WriterMsg::Record(FlightRecord::Event {
            t_s: time_us as f64 * 1e-6,
            kind: ev.kind().into(),
            text: text.clone(),
        }));
        self.announce(MavSeverity::MAV_SEVERITY_NOTICE, format!("IRL: {text}"));
    }

    /// Learning bookkeeping after a control update: solve hand-off, events,
    /// failsafe checks on the learner and tracking, records.
    fn after_update(&mut self, s: &VehicleState, thrust_norm: f64) {
        if !self.solving && !self.learning_stopped {
            if let Some(req) = self.ctl.take_solve_request() {
                if self.solve_inline {
                    self.ctl.apply_solve(req.solve());
                } else {
                    self.solving = true;
                    let tx = self.solve_tx.clone();
                    tokio::task::spawn_blocking(move || {
                        let _ = tx.send(req.solve());
                    });
                }
            }
        }
        for e in core_api::drain_events(&mut self.ctl) {
            let _ = self.writer.send(WriterMsg::Record(FlightRecord::Event {
                t_s: e.t_s,
                kind: e.kind.clone(),
                text: e.text.clone(),
            }));
            if e.announce {
                self.announce(MavSeverity::MAV_SEVERITY_INFO, format!("IRL: {}", e.text));
            }
            if e.is_switch {
                self.st.switched_at_s.get_or_insert(e.t_s);
                // The policy now flying was learned for the current estimate.
                let t_us = (e.t_s * 1e6).round() as u64;
                if let Some(ev) = self
                    .payload
                    .as_mut()
                    .and_then(|p| p.on_switch(&self.ctl, t_us))
                {
                    self.payload_event(t_us, &ev);
                }
                self.st.learn = core_api::status(&self.ctl);
                self.save_checkpoint("switch");
            }
        }
        self.st.learn = core_api::status(&self.ctl);
        if let Some(prev) = self.last_fly_us {
            let dt = s.time_us.saturating_sub(prev) as f64 * 1e-6;
            if dt < 0.5 && self.st.learn.cost_rate.is_finite() {
                let e = self
                    .cost_by_phase
                    .entry(self.st.learn.phase.clone())
                    .or_insert((0.0, 0.0));
                e.0 += self.st.learn.cost_rate * dt;
                e.1 += dt;
            }
        }
        self.last_fly_us = Some(s.time_us);
        let w = self.st.learn.weights;
        if let Some(t) = self.failsafe.check_learner(&w) {
            self.fire(t);
        }
        let err = core_api::tracking_error_m(&self.ctl);
        if let Some(t) = self.failsafe.check_tracking(err) {
            self.fire(t);
        }
        if s.time_us >= self.next_log_us {
            self.next_log_us = s.time_us + (1e6 / self.cfg.records.log_rate_hz) as u64;
            let _ = self.writer.send(WriterMsg::Record(FlightRecord::State {
                t_s: s.time_us as f64 * 1e-6,
                pos_ned_m: s.pos_ned_m.into(),
                vel_ned_mps: s.vel_ned_mps.into(),
                ref_ned_m: Some(self.reference_ned_m(s)),
                thrust_norm,
                phase: self.st.learn.phase.clone(),
            }));
        }
        if s.time_us >= self.next_learn_log_us {
            self.next_learn_log_us = s.time_us + 200_000;
            let l = &self.st.learn;
            let _ = self.writer.send(WriterMsg::Record(FlightRecord::Learning {
                t_s: s.time_us as f64 * 1e-6,
                phase: l.phase.clone(),
                iteration: l.iteration,
                bellman_residual: l.bellman_residual,
                cost_rate: l.cost_rate,
                mass_kg: l.mass_kg,
                estimated_mass_kg: self
                    .payload
                    .as_ref()
                    .and_then(|p| p.last_update())
                    .map(|u| u.mass_kg),
                true_mass_kg: self.truth_mass_kg.as_ref().map(|f| f()),
                weights: l.weights.to_vec(),
            }));
        }
    }

    async fn run(
        mut self,
        mut cmds: mpsc::UnboundedReceiver<ControlCmd>,
        mut solved: mpsc::UnboundedReceiver<crate::controller::SolveResult>,
    ) -> (
        Controller,
        LatencyStats,
        std::collections::BTreeMap<String, (f64, f64)>,
        Vec<crate::payload::RelearnRecord>,
    ) {
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            tokio::select! {
                biased;
                r = self.link.recv() => match r {
                    Ok(Received::Message(h, m)) => {
                        let t = Instant::now();
                        self.on_message(h, m, t).await;
                    }
                    Ok(Received::Malformed) => {}
                    Err(e) => {
                        let _ = self.events.send(VehicleEvent::LinkClosed(e.to_string()));
                        break;
                    }
                },
                r = solved.recv() => if let Some(r) = r {
                    self.ctl.apply_solve(r);
                    self.solving = false;
                },
                c = cmds.recv() => match c {
                    Some(c) => self.on_command(c),
                    None => break,
                },
                _ = tick.tick() => {
                    self.feed_watchdog();
                    if matches!(self.mode, ControlMode::Fly | ControlMode::Hold) {
                        if let Some(t) = self.failsafe.check_stale(self.now_s()) {
                            self.fire(t);
                        }
                    }
                }
            }
            // Also on every iteration, not only on the tick: with frames
            // always buffered (a flood, a fast link) the biased recv branch
            // wins every time and the tick would never run.
            self.feed_watchdog();
            if matches!(self.mode, ControlMode::Fly | ControlMode::Hold) {
                if let Some(t) = self.failsafe.check_stale(self.now_s()) {
                    self.fire(t);
                }
            }
        }
        // Final checkpoint with everything learned so far.
        self.save_checkpoint("shutdown");
        let _ = self.status.send(self.st.clone());
        let lat = latency_stats(&mut self.latency_us);
        let relearn = self
            .payload
            .as_ref()
            .map(|p| p.relearn_records())
            .unwrap_or_default();
        (self.ctl, lat, self.cost_by_phase, relearn)
    }
}

// ---------------------------------------------------------------------------
// Telemetry task
// ---------------------------------------------------------------------------

async fn telemetry_task(
    links: Vec<Link>,
    rate_hz: f64,
    default_sysid: u8,
    status: watch::Receiver<ControlStatus>,
    mut texts: mpsc::UnboundedReceiver<(MavSeverity, String)>,
) {
    let mut hb = tokio::time::interval(Duration::from_secs(1));
    let mut tele = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
    tele.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let sysid = |s: &ControlStatus| s.vehicle.map(|v| v.0).unwrap_or(default_sysid);
    loop {
        tokio::select! {
            _ = hb.tick() => {
                let st = status.borrow().clone();
                let msg = telemetry::heartbeat(MavState::MAV_STATE_ACTIVE);
                for l in &links {
                    l.send(sysid(&st), &msg).await;
                }
            }
            _ = tele.tick() => {
                let st = status.borrow().clone();
                if st.fly_since_us.is_none() {
                    continue;
                }
                let t_us = st.last_state.map(|s| s.time_us).unwrap_or(0);
                let t_ms = (t_us / 1000) as u32;
                let l = &st.learn;
                let msgs = [
                    telemetry::named_value(t_ms, "irl_phase", l.phase_code),
                    telemetry::named_value(t_ms, "irl_iter", l.iteration as f32),
                    telemetry::named_value(t_ms, "irl_resid", l.bellman_residual as f32),
                    telemetry::named_value(t_ms, "irl_cost", l.cost_rate as f32),
                    telemetry::named_value(t_ms, "irl_mass", l.mass_kg as f32),
                    telemetry::weights_array(t_us, &l.weights),
                ];
                for link in &links {
                    for m in &msgs {
                        link.send(sysid(&st), m).await;
                    }
                }
            }
            t = texts.recv() => match t {
                Some((sev, text)) => {
                    let st = status.borrow().clone();
                    let msg = telemetry::statustext(sev, &text);
                    for l in &links {
                        l.send(sysid(&st), &msg).await;
                    }
                }
                None => break,
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Mission
// ---------------------------------------------------------------------------

/// How long to wait for the first landed state (EXTENDED_SYS_STATE, asked
/// at 5 Hz) before giving up (wall clock).
const LANDED_STATE_TIMEOUT: Duration = Duration::from_secs(3);

/// How long the setpoint stream runs on after a hand-back ACK while waiting
/// for a heartbeat in the new mode (wall clock).
const HAND_BACK_CONFIRM_TIMEOUT: Duration = Duration::from_secs(2);

/// True when a COMMAND_ACK answers our `cmd`: same command, and addressed to
/// us (we send as the vehicle's system id, component 191). Behind a router
/// the vehicle also acks the GCS's commands; 0 = an autopilot that does not
/// fill the MAVLink 2 extension fields.
fn ack_answers(
    a: &COMMAND_ACK_DATA,
    cmd: &mavlink::dialects::common::COMMAND_LONG_DATA,
    our_sysid: u8,
) -> bool {
    a.command == cmd.command
        && (a.target_system == 0 || a.target_system == our_sysid)
        && (a.target_component == 0 || a.target_component == telemetry::COMPANION_COMPONENT_ID)
}

struct Mission {
    cfg: Arc<Config>,
    link: Link,
    cmds: mpsc::UnboundedSender<ControlCmd>,
    events: mpsc::UnboundedReceiver<VehicleEvent>,
    status: watch::Receiver<ControlStatus>,
    texts: mpsc::UnboundedSender<(MavSeverity, String)>,
    shutdown: watch::Receiver<bool>,
    last_hb: Option<(Instant, HEARTBEAT_DATA)>,
    resumed: bool,
}

impl Mission {
    fn say(&self, sev: MavSeverity, text: impl Into<String>) {
        let text = text.into();
        tracing::info!(%text, "mission");
        let _ = self.texts.send((sev, text));
    }

    fn vehicle(&self) -> (u8, u8, Autopilot) {
        self.status.borrow().vehicle.expect("vehicle known")
    }

    /// Waits for the next vehicle event, a shutdown, or the timeout.
    async fn next_event(&mut self, timeout: Duration) -> Result<Option<VehicleEvent>, Outcome> {
        let shut = self.shutdown.clone();
        if *shut.borrow() {
            return Err(Outcome::Shutdown);
        }
        let mut shut = shut;
        tokio::select! {
            e = self.events.recv() => match e {
                Some(VehicleEvent::Heartbeat(hb)) => {
                    self.last_hb = Some((Instant::now(), hb.clone()));
                    Ok(Some(VehicleEvent::Heartbeat(hb)))
                }
                // Only a trigger that ends control ends the mission; a
                // fallback (tracking error, learner divergence) keeps flying
                // the behaviour policy.
                Some(VehicleEvent::Failsafe(t)) if t.ends_control(&self.cfg.failsafe) => {
                    Err(Outcome::Failsafe { trigger: t.name().into() })
                }
                Some(VehicleEvent::Failsafe(t)) => {
                    tracing::warn!(trigger = t.name(), "failsafe: flying on with the behaviour policy");
                    Ok(Some(VehicleEvent::Failsafe(t)))
                }
                Some(VehicleEvent::LinkClosed(r)) => Err(Outcome::Aborted { reason: r }),
                Some(e) => Ok(Some(e)),
                None => Err(Outcome::Aborted { reason: "control task ended".into() }),
            },
            _ = shut.changed() => Err(Outcome::Shutdown),
            _ = tokio::time::sleep(timeout) => Ok(None),
        }
    }

    /// Sends a command and waits for its ACK, retrying; returns the result.
    async fn command(
        &mut self,
        cmd: mavlink::dialects::common::COMMAND_LONG_DATA,
        attempts: u32,
    ) -> Result<Option<MavResult>, Outcome> {
        let (vs, _, _) = self.vehicle();
        for _ in 0..attempts {
            self.link
                .send(vs, &MavMessage::COMMAND_LONG(cmd.clone()))
                .await;
            let deadline = Instant::now() + Duration::from_millis(500);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                if let Some(VehicleEvent::Ack(a)) = self.next_event(left).await? {
                    if ack_answers(&a, &cmd, vs) && a.result != MavResult::MAV_RESULT_IN_PROGRESS {
                        return Ok(Some(a.result));
                    }
                }
            }
        }
        Ok(None)
    }

    /// Waits until `pred` holds on the control status, checking every 20 ms.
    async fn wait_status(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&ControlStatus, Option<&HEARTBEAT_DATA>) -> bool,
    ) -> Result<bool, Outcome> {
        let deadline = Instant::now() + timeout;
        loop {
            {
                let st = self.status.borrow();
                if pred(&st, self.last_hb.as_ref().map(|h| &h.1)) {
                    return Ok(true);
                }
            }
            let Some(left) = deadline.checked_duration_since(Instant::now()) else {
                return Ok(false);
            };
            self.next_event(left.min(Duration::from_millis(20))).await?;
        }
    }

    async fn run(&mut self) -> Outcome {
        match self.fly().await {
            Ok(o) | Err(o) => o,
        }
    }

    async fn fly(&mut self) -> Result<Outcome, Outcome> {
        let cfg = self.cfg.clone();
        // 1. The vehicle.
        let found = self
            .wait_status(
                Duration::from_secs_f64(cfg.mission.vehicle_timeout_s),
                |s, _| s.vehicle.is_some(),
            )
            .await?;
        if !found {
            return Ok(Outcome::Aborted {
                reason: "no autopilot heartbeat".into(),
            });
        }
        let (vs, vc, ap) = self.vehicle();
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("IRL: found {ap:?} sys {vs}, requesting streams"),
        );
        // 2. Streams.
        let rate = cfg.link.stream_rate_hz;
        for (id, hz) in [(331u32, rate), (105, rate), (245, 5.0)] {
            let c = profile::message_interval_command((vs, vc), id, hz);
            match self.command(c, 3).await? {
                Some(MavResult::MAV_RESULT_ACCEPTED) => {}
                r => {
                    tracing::warn!(message_id = id, result = ?r, "SET_MESSAGE_INTERVAL not accepted")
                }
            }
        }
        // 3. ArduPilot must take thrust as thrust (GUID_OPTIONS bit 3),
        //    or the outer loop's thrust would be read as a climb-rate stick.
        if ap == Autopilot::Ardupilot {
            let bit = profile::ardupilot::GUID_OPTIONS_THRUST_AS_THRUST;
            match self.read_param("GUID_OPTIONS").await? {
                Some(v) if (v as u32) & bit != 0 => {}
                Some(v) => {
                    self.say(
                        MavSeverity::MAV_SEVERITY_ERROR,
                        "IRL: set GUID_OPTIONS bit 3 (8): thrust as thrust",
                    );
                    return Ok(Outcome::Aborted {
                        reason: format!("GUID_OPTIONS = {v}: bit 3 (value 8) must be set"),
                    });
                }
                None => {
                    return Ok(Outcome::Aborted {
                        reason: "GUID_OPTIONS could not be read".into(),
                    })
                }
            }
        }
        // 4. Hover thrust: PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER.
        if cfg.mission.hover_thrust == HoverThrustSource::Vehicle {
            let name = match ap {
                Autopilot::Px4 => "MPC_THR_HOVER",
                Autopilot::Ardupilot => "MOT_THST_HOVER",
            };
            match self.read_param(name).await? {
                Some(x) if x > 0.05 && x < 0.95 => {
                    let _ = self.cmds.send(ControlCmd::HoverThrust(x as f64));
                    self.say(
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("IRL: {name} {x:.3}"),
                    );
                }
                r => {
                    tracing::warn!(param = name, value = ?r, "hover thrust not usable; using the configured value")
                }
            }
        }
        // 4. State flowing at the rate we asked for.
        let ok = self
            .wait_status(Duration::from_secs(5), |s, _| s.state_rate_hz.is_some())
            .await?;
        if !ok {
            return Ok(Outcome::Aborted {
                reason: "no ODOMETRY stream".into(),
            });
        }
        let got = self.status.borrow().state_rate_hz.unwrap_or(0.0);
        if got < rate * cfg.link.min_rate_fraction {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                format!("IRL: state at {got:.0} Hz, asked {rate:.0}"),
            );
        }
        // The landed state decides whether the vehicle is airborne; without
        // it (EXTENDED_SYS_STATE refused or rate-limited) a vehicle on the
        // ground would look airborne and the daemon would learn on ground data.
        let have_landed = self
            .wait_status(LANDED_STATE_TIMEOUT, |s, _| s.landed.is_some())
            .await?;
        if !have_landed {
            self.say(
                MavSeverity::MAV_SEVERITY_ERROR,
                "IRL: no landed state (EXTENDED_SYS_STATE)",
            );
            return Ok(Outcome::Aborted {
                reason: "no landed state (EXTENDED_SYS_STATE) from the vehicle".into(),
            });
        }
        // 5. Setpoint stream (level hover) and, optionally, take-off.
        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Hold));
        if cfg.mission.arm_and_takeoff {
            self.arm_and_takeoff(ap, (vs, vc)).await?;
        } else {
            let airborne = self
                .wait_status(
                    Duration::from_secs_f64(cfg.mission.takeoff_timeout_s),
                    |s, _| s.landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR),
                )
                .await?;
            if !airborne {
                return Ok(Outcome::Aborted {
                    reason: "vehicle on the ground and arm_and_takeoff is off".into(),
                });
            }
        }
        // 6. Offboard handshake.
        let need = cfg.mission.stream_before_offboard_s;
        let streamed = self
            .wait_status(Duration::from_secs(30), |s, _| {
                match (s.hold_since_us, s.last_state) {
                    (Some(t0), Some(st)) => (st.time_us.saturating_sub(t0)) as f64 * 1e-6 >= need,
                    _ => false,
                }
            })
            .await?;
        if !streamed {
            return Ok(Outcome::Aborted {
                reason: format!(
                    "setpoint stream did not run {need:.1} s (vehicle clock) within 30 s"
                ),
            });
        }
        let offboard = ap.offboard_custom_mode();
        let deadline = Instant::now() + Duration::from_secs_f64(cfg.mission.offboard_timeout_s);
        let mut accepted = false;
        while Instant::now() < deadline {
            let r = self
                .command(ap.set_mode_command((vs, vc), offboard), 1)
                .await?;
            match r {
                Some(MavResult::MAV_RESULT_ACCEPTED) => {
                    accepted = true;
                    break;
                }
                r => {
                    tracing::info!(result = ?r, "offboard refused, retrying");
                    self.next_event(Duration::from_millis(300)).await?;
                }
            }
        }
        if !accepted {
            return Ok(Outcome::Aborted {
                reason: format!("{} refused", ap.offboard_name()),
            });
        }
        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Fly));
        self.say(
            MavSeverity::MAV_SEVERITY_NOTICE,
            format!(
                "IRL: {} accepted, {}",
                ap.offboard_name(),
                if self.resumed {
                    "resumed learned policy"
                } else {
                    "learning"
                }
            ),
        );
        // Confirm by heartbeat.
        let in_mode = self
            .wait_status(Duration::from_secs(3), |_, hb| {
                hb.is_some_and(|h| ap.is_offboard(h))
            })
            .await?;
        if !in_mode {
            tracing::warn!("no heartbeat in offboard mode after ACK");
        }
        // 7. Fly.
        let duration = cfg.mission.duration_s;
        let hb_timeout = Duration::from_secs_f64(cfg.link.heartbeat_timeout_s);
        loop {
            if self.status.borrow().flight_time_s >= duration {
                self.say(
                    MavSeverity::MAV_SEVERITY_NOTICE,
                    "IRL: mission complete, hand back",
                );
                return Ok(Outcome::Completed);
            }
            match self.next_event(Duration::from_millis(50)).await? {
                Some(VehicleEvent::Heartbeat(hb)) => {
                    if !ap.is_offboard(&hb) {
                        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Stopped));
                        let t = Trigger::OffboardLost;
                        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
                        let _ = self
                            .cmds
                            .send(ControlCmd::Checkpoint("offboard_lost".into()));
                        return Err(Outcome::Failsafe {
                            trigger: t.name().into(),
                        });
                    }
                }
                _ => {
                    if self
                        .last_hb
                        .as_ref()
                        .is_some_and(|(t, _)| t.elapsed() > hb_timeout)
                    {
                        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Stopped));
                        let t = Trigger::VehicleLost;
                        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
                        return Err(Outcome::Failsafe {
                            trigger: t.name().into(),
                        });
                    }
                }
            }
        }
    }

    async fn arm_and_takeoff(&mut self, ap: Autopilot, target: (u8, u8)) -> Result<(), Outcome> {
        let cfg = self.cfg.clone();
        let armed = |hb: Option<&HEARTBEAT_DATA>| {
            hb.is_some_and(|h| {
                h.base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
            })
        };
        let airborne = self.status.borrow().landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
        if airborne && armed(self.last_hb.as_ref().map(|h| &h.1)) {
            return Ok(());
        }
        self.say(MavSeverity::MAV_SEVERITY_INFO, "IRL: arming");
        let r = self.command(profile::arm_command(target, true), 5).await?;
        if r != Some(MavResult::MAV_RESULT_ACCEPTED) {
            return Err(Outcome::Aborted {
                reason: format!("arm refused: {r:?}"),
            });
        }
        let z0 = self
            .status
            .borrow()
            .last_state
            .map(|s| s.pos_ned_m.z)
            .unwrap_or(0.0);
        let alt = cfg.mission.takeoff_altitude_m;
        // PX4 reads NAV_TAKEOFF's altitude as AMSL: the relative altitude
        // goes to MIS_TAKEOFF_ALT first and param7 is NaN.
        if let Some(param) = ap.takeoff_altitude_param() {
            if !self.set_param(param, alt as f32).await? {
                return Err(Outcome::Aborted {
                    reason: format!("{param} could not be set to {alt:.1} m"),
                });
            }
        }
        let r = self
            .command(ap.takeoff_command(target, alt as f32), 5)
            .await?;
        if r != Some(MavResult::MAV_RESULT_ACCEPTED) {
            return Err(Outcome::Aborted {
                reason: format!("take-off refused: {r:?}"),
            });
        }
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("IRL: taking off to {alt:.1} m"),
        );
        // Reached: 90% of the altitude (vehicle time limit via the wall clock
        // fallback of 2x the configured timeout).
        let t_start = self
            .status
            .borrow()
            .last_state
            .map(|s| s.time_us)
            .unwrap_or(0);
        let timeout_s = cfg.mission.takeoff_timeout_s;
        let ok = self
            .wait_status(
                Duration::from_secs_f64(timeout_s * 2.0 + 5.0),
                |s, _| match s.last_state {
                    Some(st) => {
                        let climbed = z0 - st.pos_ned_m.z;
                        climbed >= 0.9 * alt && st.vel_ned_mps.norm() < 0.3
                            || (st.time_us.saturating_sub(t_start)) as f64 * 1e-6 > timeout_s
                    }
                    None => false,
                },
            )
            .await?;
        let climbed = z0
            - self
                .status
                .borrow()
                .last_state
                .map(|s| s.pos_ned_m.z)
                .unwrap_or(z0);
        if !ok || climbed < 0.9 * alt {
            return Err(Outcome::Aborted {
                reason: format!("take-off did not reach {alt:.1} m (climbed {climbed:.2} m)"),
            });
        }
        Ok(())
    }

    async fn read_param(&mut self, name: &str) -> Result<Option<f32>, Outcome> {
        let (vs, vc, _) = self.vehicle();
        let mut id = [0u8; 16];
        id[..name.len()].copy_from_slice(name.as_bytes());
        let req = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: vs,
            target_component: vc,
            param_id: id.into(),
        });
        for _ in 0..3 {
            self.link.send(vs, &req).await;
            let deadline = Instant::now() + Duration::from_millis(500);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                if let Some(VehicleEvent::Param(p)) = self.next_event(left).await? {
                    if char_array_str(&p.param_id[..]) == name {
                        return Ok(Some(p.param_value));
                    }
                }
            }
        }
        Ok(None)
    }

    /// Sets a REAL32 parameter; true once the vehicle echoes the new value.
    async fn set_param(&mut self, name: &str, value: f32) -> Result<bool, Outcome> {
        let (vs, vc, _) = self.vehicle();
        let msg = MavMessage::PARAM_SET(profile::param_set_real32((vs, vc), name, value));
        for _ in 0..3 {
            self.link.send(vs, &msg).await;
            let deadline = Instant::now() + Duration::from_millis(500);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                if let Some(VehicleEvent::Param(p)) = self.next_event(left).await? {
                    if char_array_str(&p.param_id[..]) == name {
                        return Ok((p.param_value - value).abs() <= 1e-3 * value.abs().max(1.0));
                    }
                }
            }
        }
        Ok(false)
    }

    /// Commands the hand-back mode (while the setpoint stream still runs, so
    /// the vehicle never sees a stream loss first), then stops setpoints.
    async fn hand_back(&mut self, to: HandBack) -> bool {
        let Some((vs, vc, ap)) = self.status.borrow().vehicle else {
            return false;
        };
        let mode = ap.hand_back_custom_mode(to);
        let cmd = ap.set_mode_command((vs, vc), mode);
        // Ignore shutdown while handing back: this is the shutdown path.
        let (_tx, rx) = watch::channel(false);
        let saved = std::mem::replace(&mut self.shutdown, rx);
        let r = self.command(cmd, 5).await;
        let ok = matches!(r, Ok(Some(MavResult::MAV_RESULT_ACCEPTED)));
        // The stream runs on until a heartbeat confirms the mode (PX4 acks
        // before it switches), then stops.
        let confirmed = ok
            && self
                .wait_status(HAND_BACK_CONFIRM_TIMEOUT, |_, hb| {
                    hb.is_some_and(|h| ap.is_mode(h, mode))
                })
                .await
                .unwrap_or(false);
        self.shutdown = saved;
        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Stopped));
        if ok && !confirmed {
            tracing::warn!(?to, "hand-back acked but no heartbeat in the mode");
        }
        self.say(
            if ok {
                MavSeverity::MAV_SEVERITY_NOTICE
            } else {
                MavSeverity::MAV_SEVERITY_ERROR
            },
            format!(
                "IRL: hand back to {to:?} {}",
                if ok { "accepted" } else { "NOT acked" }
            ),
        );
        ok
    }
}

// ---------------------------------------------------------------------------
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

/// `summary.json`: the keys of `compare` (learned, optimal, cost) plus the
/// flight's own (outcome, flight time, failsafes). Flight costs are the mean
/// cost rate (integrand of (14)) per phase; `optimal` and `px4_default`
/// cannot be flown in the same flight and are null here (`compare` and the
/// demo fill them).
fn summary_json(
    cfg: &Config,
    ctl: &Controller,
    st: &ControlStatus,
    outcome: &Outcome,
    cost_by_phase: &std::collections::BTreeMap<String, (f64, f64)>,
) -> serde_json::Value {
    let status = core_api::status(ctl);
    let w = status.weights;
    let actor: Vec<Vec<f64>> = (0..3).map(|i| w[9 + 5 * i..14 + 5 * i].to_vec()).collect();
    let c = &cfg.controller;
    let opt = crate::lqr::ideal_weights(
        c.vehicle.mass_kg,
        c.cost.q_position,
        c.cost.q_velocity,
        c.cost.r,
        c.cost.kappa_n,
    );
    let mean = |p: &str| {
        cost_by_phase
            .get(p)
            .filter(|(_, t)| *t > 0.0)
            .map(|(c, t)| c / t)
    };
    let sup = ctl.supervisor();
    serde_json::json!({
        "learned": {
            "actor": actor,
            "critic": w[..9].to_vec(),
            "converged_at_s": sup.converged_at_s(),
            "switched_at_s": sup.switched_at_s(),
            "iterations": ctl.telemetry().iteration,
            "phase": status.phase,
        },
        "optimal": {
            "actor": opt.actor.iter().map(|a| a.to_vec()).collect::<Vec<_>>(),
            "critic": opt.critic.to_vec(),
        },
        "cost": {
            "behaviour": mean("learning"),
            "learned": mean("learned"),
            "optimal": serde_json::Value::Null,
            "px4_default": serde_json::Value::Null,
            "unit": "mean cost rate over the phase in flight, 1/s",
        },
        "flight": {
            "outcome": outcome,
            "flight_time_s": st.flight_time_s,
            "setpoints_sent": st.setpoints_sent,
            "states_dropped": st.states_dropped,
            "state_rate_hz": st.state_rate_hz,
            "mass_estimate_kg": status.mass_kg,
            "failsafes": st.failsafes,
        },
    })
}

/// `summary.json` `relearn[]`: one entry per confirmed mass change (vehicle
/// time, s since boot), with the weights at the switch and the closed-form
/// optimum for the estimated mass.
fn relearn_json(recs: &[crate::payload::RelearnRecord]) -> serde_json::Value {
    recs.iter()
        .map(|r| {
            let done = r.switched_at_s.is_some();
            serde_json::json!({
                "detected_at_s": r.detected_at_s,
                "switched_at_s": r.switched_at_s,
                "mass_kg": r.mass_kg,
                "rel_change": r.rel_change,
                "actor": r.actor,
                "critic": r.critic,
                "optimal": {"actor": r.optimal_actor, "critic": r.optimal_critic},
                "actor_max_rel_error": done.then(|| r.actor_max_rel_error()),
                "critic_max_rel_error": done.then(|| r.critic_max_rel_error()),
            })
        })
        .collect()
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
    use super::*;

    #[test]
    fn latency_percentiles() {
        let mut v: Vec<f32> = (1..=100).map(|x| x as f32).collect();
        let s = latency_stats(&mut v);
        assert_eq!(s.count, 100);
        assert_eq!(s.p50_us, 51.0);
        assert_eq!(s.p99_us, 99.0);
        assert_eq!(s.max_us, 100.0);
    }

    /// Review finding 11: an ACK of the same command meant for a GCS (or
    /// another companion) behind a router is not ours.
    #[test]
    fn acks_for_other_components_are_not_ours() {
        let cmd = profile::Autopilot::Px4.set_mode_command((1, 1), 0);
        let ack = |sys: u8, comp: u8| COMMAND_ACK_DATA {
            command: cmd.command,
            result: MavResult::MAV_RESULT_ACCEPTED,
            target_system: sys,
            target_component: comp,
            ..Default::default()
        };
        assert!(ack_answers(&ack(1, 191), &cmd, 1));
        assert!(ack_answers(&ack(0, 0), &cmd, 1), "no extension fields");
        assert!(!ack_answers(&ack(255, 190), &cmd, 1), "the GCS's ack");
        assert!(!ack_answers(&ack(1, 197), &cmd, 1), "another companion's");
        assert!(!ack_answers(&ack(2, 191), &cmd, 1));
        let other = COMMAND_ACK_DATA {
            command: mavlink::dialects::common::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            ..ack(1, 191)
        };
        assert!(!ack_answers(&other, &cmd, 1));
    }

    #[test]
    fn mission_config_names_bad_keys() {
        let m = MissionConfig {
            duration_s: -1.0,
            ..Default::default()
        };
        let e = m.validate("mission").unwrap_err().to_string();
        assert!(e.contains("mission.duration_s"), "{e}");
    }
}
