//! The learner: the one façade over everything that learns in flight. It
//! owns the learning controller ([`Controller`]: reference, outer loop,
//! supervisor, sample buffer), the payload monitor (mass estimate, change
//! detection, re-learning after a payload change: Remark 4), the record of
//! the thrusts sent (the one thrust-response model's delay), and the
//! learning gate (open, paused, stopped). Whoever flies it (the daemon's
//! Pilot, `compare`, the benches, the tests) makes the same two calls per
//! state:
//!
//! - [`Learner::control`] on the control path: the mass estimate of the
//!   thrust that acted, then the setpoint. Nothing else.
//! - [`Learner::after`] once the setpoint has left: the step's learning
//!   sample, the monitors, the payload decisions, the solve to run off the
//!   control path, and every event of the step.
//!
//! A `control` whose `after` was skipped is caught up by the next
//! `control` (its events wait for the next `after`), so no sample and no
//! event is lost. Pure and clock-free like the rest of the core.

use serde::{Deserialize, Serialize};

use crate::config::ControllerConfig;
use crate::controller::{
    Checkpoint, Controller, ControllerError, ControllerEvent, SolveRequest, SolveResult, Telemetry,
};
use crate::irl::{Iterate, Weights};
use crate::mass::MassUpdate;
use crate::payload::{PayloadEvent, PayloadMonitor, RelearnRecord};
use crate::reference::RefSample;
use crate::state::{AttitudeSetpoint, VehicleState};
use crate::supervisor::{BehaviourPolicy, Phase};
use crate::thrust::SentThrust;

/// Whether learning may run. While it is not open no solve is asked for
/// and no switch happens; the policy flying flies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gate {
    /// Learning runs.
    Open,
    /// Paused by the ground station (MAV_CMD_USER_3); resumed the same way.
    Paused,
    /// Stopped by a failsafe for the rest of the flight.
    Stopped,
    /// Stopped because the state stream went stale (a cut link): a
    /// re-engagement opens it again (or pauses it, if it was paused).
    StoppedUntilReengaged {
        /// Paused when it stopped, or since.
        paused: bool,
    },
}

/// Something that happened in a step, in order.
#[derive(Debug, Clone)]
pub enum LearnerEvent {
    /// The controller's: phase changes, solves, switches, fallbacks,
    /// re-learning, invalid states.
    Controller(ControllerEvent),
    /// The payload monitor's: a mass step in (12), a change confirmed
    /// (re-learning started), a re-learned policy switched in.
    Payload(PayloadEvent),
    /// A policy-iteration job to run off the control path
    /// ([`SolveRequest::solve`]); hand its result to [`Learner::apply_solve`].
    Solve(Box<SolveRequest>),
    /// A solve's weights were taken: its iterates, with the mass they were
    /// learned at and the closed-form optimum for that mass, for the
    /// records (the weights figure per policy iteration).
    Solved(Box<SolveTrace>),
}

/// What one taken solve learned, iteration by iteration
/// ([`LearnerEvent::Solved`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveTrace {
    /// Vehicle time the result was taken, us.
    pub time_us: u64,
    /// The learning episode (the supervisor's generation: a new one after
    /// re-learning or a restarted learning window).
    pub episode: u64,
    /// The mass in (12) the data were flown at, kg.
    pub mass_kg: f64,
    /// From the solve's initial actor to its weights.
    pub iterates: Vec<Iterate>,
    /// The closed-form optimum for `mass_kg` and the configured cost.
    pub optimal: Weights,
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct Learner {
    ctl: Controller,
    payload: Option<PayloadMonitor>,
    sent: SentThrust,
    gate: Gate,
    /// A solve is out (at most one at a time).
    solving: bool,
    /// The mass estimate stopped (the hand-back was commanded: the thrust
    /// sent may no longer be what acts).
    mass_frozen: bool,
    /// The last thrust sent (the estimator's input before a sent one acts).
    last_thrust_norm: f64,
    /// A `control` whose `after` is still to run.
    after_due: bool,
    /// Events waiting for the next `after`.
    events: Vec<LearnerEvent>,
}

impl Learner {
    /// A learner that starts learning with the configured behaviour policy.
    pub fn new(cfg: &ControllerConfig) -> Result<Self, ControllerError> {
        Self::with_controller(Controller::new(cfg)?)
    }

    /// A learner resumed from a checkpoint ([`Controller::resume`]).
    pub fn resume(cfg: &ControllerConfig, cp: &Checkpoint) -> Result<Self, ControllerError> {
        Self::with_controller(Controller::resume(cfg, cp)?)
    }

    fn with_controller(ctl: Controller) -> Result<Self, ControllerError> {
        let cfg = ctl.config();
        let payload = PayloadMonitor::new(&cfg.mass_estimator, &cfg.mass_change, &cfg.vehicle)
            .map_err(|reason| {
                ControllerError::Config(crate::config::invalid("controller.mass_estimator", reason))
            })?;
        Ok(Self {
            sent: SentThrust::new(&cfg.vehicle.thrust),
            last_thrust_norm: cfg.vehicle.hover_thrust_norm,
            ctl,
            payload,
            gate: Gate::Open,
            solving: false,
            mass_frozen: false,
            after_due: false,
            events: Vec::new(),
        })
    }

    /// One control step, on the control path: the mass estimate from the
    /// thrust that acted before `s` (unless frozen), then the setpoint.
    /// Call [`Learner::after`] once the setpoint has left.
    pub fn control(&mut self, s: &VehicleState) -> AttitudeSetpoint {
        if self.after_due {
            self.bookkeeping();
        }
        if !self.mass_frozen {
            self.estimate_mass(s);
        }
        let sp = self.ctl.control(s);
        self.sent.push(s.time_us, sp.thrust_norm);
        self.last_thrust_norm = sp.thrust_norm;
        self.after_due = true;
        sp
    }

    /// The bookkeeping of the last [`Learner::control`] and every event
    /// since the last call (also those of calls between steps, such as
    /// [`Learner::relearn`]): the sample into the buffer, the tracking
    /// check, the solve to run (while the gate is open and none is out),
    /// the switch's re-learning record.
    pub fn after(&mut self) -> Vec<LearnerEvent> {
        self.bookkeeping();
        std::mem::take(&mut self.events)
    }

    /// A `control` is waiting for its `after`.
    pub fn after_due(&self) -> bool {
        self.after_due
    }

    fn bookkeeping(&mut self) {
        if std::mem::take(&mut self.after_due) {
            self.ctl.learn_pending();
        }
        if self.gate == Gate::Open && !self.solving {
            if let Some(req) = self.ctl.take_solve_request() {
                self.solving = true;
                self.events.push(LearnerEvent::Solve(Box::new(req)));
            }
        }
        for e in self.ctl.drain_events() {
            let switched = match e {
                ControllerEvent::Switched { time_us } => Some(time_us),
                _ => None,
            };
            self.events.push(LearnerEvent::Controller(e));
            if let Some(time_us) = switched {
                // The policy now flying was learned for the mass in use.
                let w = self.ctl.telemetry().weights;
                let m = self.ctl.mass_estimate_kg();
                let cost = self.ctl.config().cost.clone();
                if let Some(ev) = self
                    .payload
                    .as_mut()
                    .and_then(|p| p.on_switch(m, &w, &cost, time_us))
                {
                    self.events.push(LearnerEvent::Payload(ev));
                }
            }
        }
    }

    /// The mass estimate of one state and what follows from it: the mass
    /// in (12), re-learning after a confirmed change.
    fn estimate_mass(&mut self, s: &VehicleState) {
        let Some(p) = self.payload.as_mut() else {
            return;
        };
        let applied = self
            .sent
            .acting_before(s.time_us)
            .unwrap_or(self.last_thrust_norm);
        let residual = self.ctl.take_monitor_residual();
        let step = p.update(s, applied, self.ctl.mass_estimate_kg(), residual);
        if let Some(m) = step.mass_kg {
            self.ctl.set_mass_estimate_kg(m);
        }
        // Learning data of one vehicle only: a step (or the first estimate)
        // in (12) while learning starts the window again from it.
        if let Some(e) = step.events.iter().find(|e| {
            matches!(
                e,
                PayloadEvent::MassStep { .. } | PayloadEvent::MassSettled { .. }
            )
        }) {
            self.ctl.restart_learning_window(&e.text(), s.time_us);
        }
        if let Some(reason) = &step.relearn {
            self.relearn(reason, s.time_us);
        }
        self.events
            .extend(step.events.into_iter().map(LearnerEvent::Payload));
    }

    /// A valid state while the learner does not fly (holding, waiting for
    /// the take-over, handed back): only the velocity-offset filter learns
    /// from it.
    pub fn observe(&mut self, s: &VehicleState) {
        self.ctl.observe_state(s);
    }

    /// A solve asked for with [`LearnerEvent::Solve`] finished.
    /// A taken learning solve is told by a [`LearnerEvent::Solved`] at the
    /// next [`Learner::after`].
    pub fn apply_solve(&mut self, mut r: SolveResult) {
        let iterates = std::mem::take(&mut r.iterates);
        let episode = r.generation;
        if self.ctl.apply_solve(r) {
            let m = self.ctl.mass_estimate_kg();
            let c = &self.ctl.config().cost;
            let optimal = crate::lqr::ideal_weights(m, c.q_position, c.q_velocity, c.r, c.kappa_n);
            self.events.push(LearnerEvent::Solved(Box::new(SolveTrace {
                time_us: self.ctl.telemetry().time_us,
                episode,
                mass_kg: m,
                iterates,
                optimal,
            })));
        }
        self.solving = false;
    }

    /// Re-learn now (Remark 4): the learned policy becomes the behaviour
    /// policy, the data are cleared, probing is on. A solve still out is of
    /// the old data; its result is ignored.
    pub fn relearn(&mut self, reason: &str, now_us: u64) {
        self.ctl.request_relearn(reason, now_us);
    }

    /// The learning gate in force.
    pub fn gate(&self) -> Gate {
        self.gate
    }

    /// Pause (`true`) or resume learning; true when that changed the gate.
    /// A stopped gate stays stopped.
    pub fn pause(&mut self, pause: bool) -> bool {
        let next = match (self.gate, pause) {
            (Gate::Open, true) => Gate::Paused,
            (Gate::Paused, false) => Gate::Open,
            (Gate::StoppedUntilReengaged { paused }, p) if paused != p => {
                Gate::StoppedUntilReengaged { paused: p }
            }
            _ => return false,
        };
        self.gate = next;
        true
    }

    /// A failsafe stops learning: for the rest of the flight, or
    /// (`until_reengaged`) until [`Learner::reengage`].
    pub fn stop(&mut self, until_reengaged: bool) {
        self.gate = match (self.gate, until_reengaged) {
            (Gate::Stopped, _) | (_, false) => Gate::Stopped,
            (Gate::Open, true) => Gate::StoppedUntilReengaged { paused: false },
            (Gate::Paused, true) => Gate::StoppedUntilReengaged { paused: true },
            (g @ Gate::StoppedUntilReengaged { .. }, true) => g,
        };
    }

    /// Control is taken again after a gap (a re-engagement): the reference
    /// continues from where the vehicle is, learning stopped by the stale
    /// stream runs on, the mass estimate runs again.
    pub fn reengage(&mut self) {
        if let Gate::StoppedUntilReengaged { paused } = self.gate {
            self.gate = if paused { Gate::Paused } else { Gate::Open };
        }
        self.ctl.resume_after_gap();
        self.mass_frozen = false;
    }

    /// Fly the configured behaviour policy from now on, without probing or
    /// learning (the tracking failsafe's fallback).
    pub fn fly_behaviour(&mut self, now_us: u64) {
        let b = &self.ctl.config().behaviour;
        let policy = BehaviourPolicy::Linear {
            k_position: b.k_position_n_per_m,
            k_velocity: b.k_velocity_n_per_mps,
        };
        self.ctl.set_fixed_policy(policy, now_us);
    }

    /// Put a known mass in (12), kg (the operator knows the payload; a test
    /// of the learner with the estimator off). With the estimator on, the
    /// mass follows the estimate again from the next state.
    pub fn set_mass_kg(&mut self, mass_kg: f64) {
        self.ctl.set_mass_estimate_kg(mass_kg);
    }

    /// The hand-back mode was commanded: the estimate stops where it is.
    pub fn freeze_mass(&mut self) {
        self.mass_frozen = true;
    }

    /// The vehicle's hover thrust at its nominal mass (MPC_THR_HOVER,
    /// MOT_THST_HOVER), for the thrust model of (12) and of the estimator.
    pub fn set_hover_thrust_norm(&mut self, x: f64) {
        if let Some(p) = self.payload.as_mut() {
            p.set_nominal_hover_thrust_norm(x);
        }
        self.ctl.set_hover_thrust_norm(x);
    }

    /// Hover thrust at the mass in use, 0..1.
    pub fn hover_thrust_norm(&self) -> f64 {
        self.ctl.hover_thrust_norm()
    }

    /// The supervisor's phase.
    pub fn phase(&self) -> Phase {
        self.ctl.phase()
    }

    /// A snapshot for telemetry.
    pub fn telemetry(&self) -> Telemetry {
        self.ctl.telemetry()
    }

    /// What survives a restart.
    pub fn checkpoint(&self) -> Checkpoint {
        self.ctl.checkpoint()
    }

    /// The controller (read-only: the reference, the supervisor, the
    /// buffer, the configuration).
    pub fn controller(&self) -> &Controller {
        &self.ctl
    }

    /// The reference at a vehicle time, ENU.
    pub fn reference_at(&self, time_us: u64) -> RefSample {
        self.ctl.reference_at(time_us)
    }

    /// A user's target (`reference.kind: external`), see
    /// [`Controller::set_reference_target`].
    pub fn set_reference_target(&mut self, target: crate::shaper::Target, time_us: u64) {
        self.ctl.set_reference_target(target, time_us);
    }

    /// The user's yaw, ENU rad ([`Controller::set_yaw_target`]).
    pub fn set_yaw_target(&mut self, psi_enu_rad: f64) {
        self.ctl.set_yaw_target(psi_enu_rad);
    }

    /// The user's yaw rate, ENU rad/s ([`Controller::set_yaw_rate_target`]).
    pub fn set_yaw_rate_target(&mut self, rate_enu_radps: f64) {
        self.ctl.set_yaw_rate_target(rate_enu_radps);
    }

    /// The user's stream stopped: the reference brakes and holds.
    pub fn hold_reference(&mut self) {
        self.ctl.hold_reference();
    }

    /// The reference (whose it is, what it follows).
    pub fn reference(&self) -> &crate::reference::Reference {
        self.ctl.reference()
    }

    /// The estimator's last output (None: disabled, or no state yet).
    pub fn mass_update(&self) -> Option<&MassUpdate> {
        self.payload.as_ref().and_then(|p| p.last_update())
    }

    /// Completed re-learnings after payload changes, then the one in progress.
    pub fn relearn_records(&self) -> Vec<RelearnRecord> {
        self.payload
            .as_ref()
            .map(|p| p.relearn_records())
            .unwrap_or_default()
    }

    /// The controller with everything learned (a pending step's bookkeeping done).
    pub fn into_controller(mut self) -> Controller {
        self.ctl.learn_pending();
        self.ctl
    }
}
