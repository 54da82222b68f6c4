//! The control task, the only one that owns the controller. This file: its
//! state, the commands from the mission and the main loop.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::MavSeverity;
use tokio::sync::{mpsc, watch};

use crate::config::Config;
use crate::controller::Controller;
use crate::failsafe::Failsafe;
use crate::link::profile::Autopilot;
use crate::link::rate::RateMeter;
use crate::link::state::StateAssembler;
use crate::link::{Link, Received, SequenceTracker};
use crate::record::FlightRecord;
use crate::state::VehicleState;

use crate::daemon::messages::{ControlCmd, ControlMode, ControlStatus, VehicleEvent};
use crate::daemon::options::LatencyStats;
use crate::daemon::writer::WriterMsg;

mod failsafe_actions;
mod learning;
mod routing;
mod step;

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

/// The control task's state; see the module docs of [`crate::daemon`].
pub(super) struct ControlTask {
    pub(super) cfg: Arc<Config>,
    pub(super) link: Link,
    pub(super) ctl: Controller,
    pub(super) assembler: StateAssembler,
    pub(super) failsafe: Failsafe,
    pub(super) mode: ControlMode,
    pub(super) vehicle: Option<(u8, u8, Autopilot)>,
    pub(super) seq: SequenceTracker,
    pub(super) rate: RateMeter,
    pub(super) hover_thrust_norm: f64,
    pub(super) events: mpsc::UnboundedSender<VehicleEvent>,
    pub(super) texts: mpsc::UnboundedSender<(MavSeverity, String)>,
    pub(super) status: watch::Sender<ControlStatus>,
    pub(super) st: ControlStatus,
    pub(super) writer: std::sync::mpsc::Sender<WriterMsg>,
    pub(super) solve_tx: mpsc::UnboundedSender<crate::controller::SolveResult>,
    pub(super) solving: bool,
    pub(super) wall0: Instant,
    pub(super) next_log_us: u64,
    pub(super) next_learn_log_us: u64,
    pub(super) truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>,
    /// See [`RunOptions::solve_inline`].
    pub(super) solve_inline: bool,
    pub(super) watchdog: Option<Duration>,
    pub(super) last_watchdog: Instant,
    pub(super) latency_us: Vec<f32>,
    pub(super) checkpoint_path: PathBuf,
    pub(super) learning_stopped: bool,
    /// Latest interval between two states, us (vehicle clock).
    pub(super) period_us: Option<u64>,
    /// The last two normalised thrusts sent (older, newer).
    pub(super) thrust_sent: [f64; 2],
    /// Online mass estimation, change detection and re-learning (Remark 4).
    pub(super) payload: Option<crate::payload::PayloadMonitor>,
    /// Integral of the cost rate and time, per phase (for summary.json).
    pub(super) cost_by_phase: std::collections::BTreeMap<String, (f64, f64)>,
    pub(super) last_fly_us: Option<u64>,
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

    pub(super) async fn run(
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
}
