//! What the pilot makes of the learner's work after each control update:
//! the learner's events told (records, STATUSTEXT), its solves handed to
//! the shell and the taken ones' iterates logged, the learner and tracking failsafes, the cost per phase and the
//! flight-log records; checkpoints and the summary.

use std::collections::BTreeMap;
use std::sync::Arc;

use mavlink::dialects::common::MavSeverity;

use crate::learner::{Learner, LearnerEvent};
use crate::payload::PayloadEvent;
use crate::record::{CheckpointFile, EventKind, FlightRecord};
use crate::state::VehicleState;
use crate::supervisor::Phase;

use super::control::Control;
use super::events::tell;
use super::out::{Out, Output};
use super::status::LearnStatus;
use super::Outcome;

/// The learning status the pilot publishes.
pub(crate) fn learn_status(learner: &Learner) -> LearnStatus {
    let t = learner.telemetry();
    LearnStatus {
        phase: t.phase,
        iteration: t.iteration as u64,
        bellman_residual: t.bellman_residual,
        cost_rate: t.cost_rate,
        mass_kg: t.mass_estimate_kg,
        weights: t.weights,
        estimated_mass_kg: learner.mass_update().map(|u| u.mass_kg),
        position_error_m: t.position_error_m,
        reference_ned: learner.reference().takes_targets().then(|| {
            let r = learner.reference_at(t.time_us);
            let ned = |v: &nalgebra::Vector3<f64>| crate::frames::ned_from_enu(v).into();
            [ned(&r.pos_enu_m), ned(&r.vel_enu_mps), ned(&r.acc_enu_mps2)]
        }),
    }
}

/// Time integrals over one phase of the flight.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct PhaseSums {
    /// Integral of the cost rate (the integrand of (14)).
    pub cost: f64,
    /// Integral of the squared 3-D position error, m^2 s.
    pub error_m2_s: f64,
    /// Time in the phase, s.
    pub time_s: f64,
}

/// Record schedules and per-phase sums.
pub(crate) struct Learning {
    next_log_us: u64,
    next_learn_log_us: u64,
    truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>,
    /// Integrals of the cost rate and the squared tracking error, and the
    /// time, per phase (for summary.json).
    by_phase: BTreeMap<Phase, PhaseSums>,
    last_fly_us: Option<u64>,
}

impl Learning {
    pub(crate) fn new(truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>) -> Self {
        Self {
            next_log_us: 0,
            next_learn_log_us: 0,
            truth_mass_kg,
            by_phase: BTreeMap::new(),
            last_fly_us: None,
        }
    }
}

impl Control {
    /// Tells the learner's events of a step (after its setpoint has left):
    /// solves go to the shell, the rest to the records and STATUSTEXT.
    pub(super) fn tell_learner_events(&mut self, events: Vec<LearnerEvent>, out: &mut Out) {
        for e in events {
            match e {
                LearnerEvent::Solve(req) => out.push(Output::Solve(req)),
                LearnerEvent::Payload(ev) => {
                    let t_us = match &ev {
                        PayloadEvent::MassStep { time_us, .. }
                        | PayloadEvent::MassSettled { time_us, .. }
                        | PayloadEvent::ChangeDetected { time_us, .. } => *time_us,
                        PayloadEvent::Relearned(r) => r
                            .switched_at_s
                            .map(|t| (t * 1e6).round() as u64)
                            .unwrap_or_default(),
                    };
                    self.payload_event(t_us, &ev, out);
                }
                LearnerEvent::Controller(c) => self.tell_core_event(&c, out),
                LearnerEvent::Solved(t) => out.push(Output::Record(FlightRecord::Solve {
                    t_s: t.time_us as f64 * 1e-6,
                    episode: t.episode,
                    mass_kg: t.mass_kg,
                    iterates: t.iterates,
                    optimal: t.optimal,
                })),
            }
        }
    }

    fn payload_event(&self, time_us: u64, ev: &PayloadEvent, out: &mut Out) {
        let text = ev.text();
        let kind = match ev {
            PayloadEvent::MassStep { .. } => EventKind::MassStep,
            PayloadEvent::MassSettled { .. } => EventKind::MassSettled,
            PayloadEvent::ChangeDetected { .. } => EventKind::MassChange,
            PayloadEvent::Relearned(_) => EventKind::Relearned,
        };
        let t_s = time_us as f64 * 1e-6;
        out.record(t_s, kind, text.clone());
        out.announce(
            t_s,
            MavSeverity::MAV_SEVERITY_NOTICE,
            format!("IRL: {text}"),
        );
    }

    /// After a control update in flight (the setpoint has left).
    pub(super) fn after_update(&mut self, s: &VehicleState, thrust_norm: f64, out: &mut Out) {
        self.st.learn = learn_status(&self.learner);
        if let Some(prev) = self.learning.last_fly_us {
            let dt = s.time_us.saturating_sub(prev) as f64 * 1e-6;
            let err_m = self.learner.telemetry().position_error_m;
            if dt < 0.5 && self.st.learn.cost_rate.is_finite() && err_m.is_finite() {
                let e = self
                    .learning
                    .by_phase
                    .entry(self.st.learn.phase)
                    .or_default();
                e.cost += self.st.learn.cost_rate * dt;
                e.error_m2_s += err_m * err_m * dt;
                e.time_s += dt;
            }
        }
        self.learning.last_fly_us = Some(s.time_us);
        let w = self.st.learn.weights;
        if let Some(t) = self.failsafe.check_learner(&w) {
            self.fire(t, out);
        }
        let err = self.learner.telemetry().position_error_m;
        if let Some(t) = self.failsafe.check_tracking(err) {
            self.fire(t, out);
        }
        self.log_records(s, thrust_norm, out);
    }

    fn tell_core_event(&mut self, e: &crate::controller::ControllerEvent, out: &mut Out) {
        let told = tell(e);
        let t_s = told.time_us as f64 * 1e-6;
        out.record(t_s, told.kind, told.text.clone());
        if told.announce {
            out.announce(
                t_s,
                MavSeverity::MAV_SEVERITY_INFO,
                format!("IRL: {}", told.text),
            );
        }
        if told.kind == EventKind::Switch {
            self.st.switched_at_s.get_or_insert(t_s);
            self.st.learn = learn_status(&self.learner);
            self.save_checkpoint("switch", out);
        }
    }

    fn log_records(&mut self, s: &VehicleState, thrust_norm: f64, out: &mut Out) {
        let t_s = s.time_us as f64 * 1e-6;
        if s.time_us >= self.learning.next_log_us {
            self.learning.next_log_us = s.time_us + (1e6 / self.cfg.records.log_rate_hz) as u64;
            let r = self.learner.reference_at(s.time_us);
            out.push(Output::Record(FlightRecord::State {
                t_s,
                pos_ned_m: s.pos_ned_m.into(),
                vel_ned_mps: s.vel_ned_mps.into(),
                ref_ned_m: Some(crate::frames::ned_from_enu(&r.pos_enu_m).into()),
                thrust_norm,
                phase: self.st.learn.phase,
            }));
        }
        if s.time_us >= self.learning.next_learn_log_us {
            self.learning.next_learn_log_us = s.time_us + 200_000;
            let l = &self.st.learn;
            out.push(Output::Record(FlightRecord::Learning {
                t_s,
                phase: l.phase,
                iteration: l.iteration,
                bellman_residual: l.bellman_residual,
                cost_rate: l.cost_rate,
                mass_kg: l.mass_kg,
                estimated_mass_kg: l.estimated_mass_kg,
                true_mass_kg: self.learning.truth_mass_kg.as_ref().map(|f| f()),
                weights: l.weights.to_vec(),
                velocity_offset_ned_mps: self
                    .learner
                    .controller()
                    .velocity_offset_enu_mps()
                    .map(|c| crate::frames::ned_from_enu(&c).into()),
            }));
        }
    }

    /// Queues the checkpoint (everything learned so far) for the writer.
    pub(crate) fn save_checkpoint(&self, reason: &str, out: &mut Out) {
        let ck = CheckpointFile {
            version: 1,
            reason: reason.into(),
            vehicle_time_s: self.st.vehicle_time_s(),
            weights: self.st.learn.weights.to_vec(),
            controller: self.learner.checkpoint(),
        };
        out.push(Output::Checkpoint(
            serde_json::to_vec_pretty(&ck).unwrap_or_default(),
        ));
    }

    /// `summary.json` of this run.
    pub(crate) fn summary(&self, outcome: &Outcome) -> serde_json::Value {
        let relearn = self.learner.relearn_records();
        let mut s = super::summary::summary_json(
            &self.cfg,
            &self.learner,
            &self.st,
            outcome,
            &self.learning.by_phase,
        );
        s["relearn"] = super::summary::relearn_json(&relearn);
        s
    }
}
