//! Learning bookkeeping: mass estimate, solve hand-off, core events, checkpoints, records.

use mavlink::dialects::common::MavSeverity;

use crate::record::{CheckpointFile, FlightRecord};
use crate::state::VehicleState;

use crate::daemon::control::ControlTask;
use crate::daemon::core_api;
use crate::daemon::writer::WriterMsg;

impl ControlTask {
    pub(super) fn checkpoint_bytes(&self, reason: &str) -> Vec<u8> {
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

    pub(super) fn save_checkpoint(&self, reason: &str) {
        let bytes = self.checkpoint_bytes(reason);
        let _ = self
            .writer
            .send(WriterMsg::Checkpoint(self.checkpoint_path.clone(), bytes));
    }

    /// Mass estimate from the thrust that acted before this state (the sent
    /// thrusts delayed by `thrust_delay_s`) and the IMU; the mass in (12)
    /// and re-learning follow it (`payload.rs`).
    pub(super) fn update_mass(&mut self, s: &VehicleState) {
        let Some(p) = self.payload.as_mut() else {
            return;
        };
        for ev in p.update(&mut self.ctl, s, self.thrust_sent[1]) {
            self.payload_event(s.time_us, &ev);
        }
    }

    pub(super) fn payload_event(&mut self, time_us: u64, ev: &crate::payload::PayloadEvent) {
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
    pub(super) fn after_update(&mut self, s: &VehicleState, thrust_norm: f64) {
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
}
