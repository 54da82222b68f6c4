//! Payload changes (Remark 4): the glue between the mass estimator
//! (`mass.rs`), the change detector (`change_detect.rs`) and the learning
//! core. Pure and clock-free: time is in the vehicle state.
//!
//! When the mass used in (12) changes:
//! - a step found by the estimator (larger than `STEP_APPLY_REL`) reaches
//!   (12) at once (announced), or the vehicle sags;
//! - otherwise the mass follows the estimate (outside `FOLLOW_BAND_REL`)
//!   in every phase, learning included, so that no gravity bias is left for
//!   the position loop to hold: 1% of mass is ~10 cm of altitude offset at
//!   the learned gain of 1 N/m. The total-force regression (m v~' from the
//!   measured state) takes the mass of each sample, so a settling estimate
//!   does not corrupt it (measured: re-learned actor within 0.003%).
//!
//! A change confirmed by the detector sets the mass to the settled estimate
//! and starts re-learning (`Controller::request_relearn`: the learned policy
//! becomes the behaviour policy, data cleared, probing on). The data of the
//! re-learning start after the confirmation (`confirm_s` after the step),
//! when the estimate has settled, so no pre-change or transient sample
//! reaches the regression. At the next switch the record of that
//! re-learning is completed with the new weights and the closed-form
//! optimum for the estimated mass.

use serde::{Deserialize, Serialize};

use crate::change_detect::{ChangeSource, MassChangeConfig, MassChangeDetector, MassChangeEvent};
use crate::controller::Controller;
use crate::mass::{MassEstimator, MassEstimatorConfig, MassUpdate};
use crate::state::VehicleState;

/// A step of the estimate at least this large (relative to the mass in
/// (12)) reaches (12) at once, even while learning.
pub const STEP_APPLY_REL: f64 = 0.05;
/// Outside learning, the mass in (12) follows the estimate when they differ
/// by more than this (relative): below it the estimate's own noise.
pub const FOLLOW_BAND_REL: f64 = 0.001;
/// The estimate must be this certain (std / mass) to be used at all.
pub const USE_MAX_STD_REL: f64 = 0.05;

/// Something the shell should announce (STATUSTEXT) and log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PayloadEvent {
    /// The estimator found a step; the new mass is in (12) now.
    MassStep { time_us: u64, mass_kg: f64 },
    /// The detector confirmed a change; re-learning started.
    ChangeDetected {
        time_us: u64,
        mass_kg: f64,
        rel_change: f64,
        /// Which test fired: the mass estimate or the Bellman residual.
        source: ChangeSource,
    },
    /// A re-learned policy was switched in.
    Relearned(RelearnRecord),
}

impl PayloadEvent {
    /// One line for STATUSTEXT (without the `IRL: ` prefix).
    pub fn text(&self) -> String {
        match self {
            PayloadEvent::MassStep { mass_kg, .. } => {
                format!("mass step, {mass_kg:.3} kg in use")
            }
            PayloadEvent::ChangeDetected {
                mass_kg,
                rel_change,
                source,
                ..
            } => format!(
                "mass change {:+.0}% ({}): {mass_kg:.3} kg, re-learning",
                rel_change * 100.0,
                match source {
                    ChangeSource::MassEstimate => "estimate",
                    ChangeSource::BellmanResidual => "Bellman residual",
                }
            ),
            PayloadEvent::Relearned(r) => format!(
                "re-learned for {:.3} kg, actor {:.2}% from optimum",
                r.mass_kg,
                r.actor_max_rel_error() * 100.0
            ),
        }
    }
}

/// One re-learning, as `summary.json` `relearn[]` records it. Times are
/// vehicle time (s since boot, as in `flight.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelearnRecord {
    /// When the change was confirmed and re-learning started.
    pub detected_at_s: f64,
    /// When the re-learned policy was switched in (None: not yet).
    pub switched_at_s: Option<f64>,
    /// The mass estimate the policy was learned for, kg.
    pub mass_kg: f64,
    /// Relative change against the previous reference mass.
    pub rel_change: f64,
    /// Which test started it: `mass_estimate` or `bellman_residual`.
    pub trigger: ChangeSource,
    /// Learned actor per ENU axis (5 weights each), at the switch.
    pub actor: Vec<[f64; 5]>,
    /// Learned critic (9), at the switch.
    pub critic: Vec<f64>,
    /// Closed-form optimum for `mass_kg` (`lqr.rs`).
    pub optimal_actor: Vec<[f64; 5]>,
    /// Closed-form optimal critic for `mass_kg`.
    pub optimal_critic: Vec<f64>,
}

impl RelearnRecord {
    /// Largest relative error of the linear actor weights (0 before the switch).
    pub fn actor_max_rel_error(&self) -> f64 {
        let mut e = 0.0f64;
        for (a, o) in self.actor.iter().zip(&self.optimal_actor) {
            for k in 0..2 {
                e = e.max((a[k] / o[k] - 1.0).abs());
            }
        }
        e
    }

    /// Largest relative error of the critic weights.
    pub fn critic_max_rel_error(&self) -> f64 {
        self.critic
            .iter()
            .zip(&self.optimal_critic)
            .map(|(c, o)| (c / o - 1.0).abs())
            .fold(0.0, f64::max)
    }
}

/// Estimator + detector + the re-learning bookkeeping.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PayloadMonitor {
    est: MassEstimator,
    /// `thrust_delay_s`, us.
    delay_us: u64,
    /// Thrusts sent (stamp of the state answered, thrust), oldest first.
    sent: std::collections::VecDeque<(u64, f64)>,
    det: Option<MassChangeDetector>,
    last: Option<MassUpdate>,
    pending: Option<RelearnRecord>,
    records: Vec<RelearnRecord>,
}

impl PayloadMonitor {
    /// `None` when `est_cfg.enabled` is false (nominal mass throughout).
    pub fn new(
        est_cfg: &MassEstimatorConfig,
        change_cfg: &MassChangeConfig,
        nominal_mass_kg: f64,
        hover_thrust_norm: f64,
        gravity_mps2: f64,
    ) -> Result<Option<Self>, String> {
        if !est_cfg.enabled {
            return Ok(None);
        }
        let est = MassEstimator::new(est_cfg, nominal_mass_kg, hover_thrust_norm, gravity_mps2)
            .map_err(|e| e.to_string())?;
        let det = if change_cfg.enabled {
            Some(MassChangeDetector::new(change_cfg).map_err(|e| e.to_string())?)
        } else {
            None
        };
        Ok(Some(Self {
            est,
            delay_us: (est_cfg.thrust_delay_s * 1e6).round() as u64,
            sent: std::collections::VecDeque::new(),
            det,
            last: None,
            pending: None,
            records: Vec::new(),
        }))
    }

    /// The vehicle reported its hover thrust (MPC_THR_HOVER) at nominal mass.
    pub fn set_nominal_hover_thrust_norm(&mut self, x: f64) {
        self.est.set_nominal_hover_thrust_norm(x);
    }

    /// The last estimator output.
    pub fn last_update(&self) -> Option<&MassUpdate> {
        self.last.as_ref()
    }

    /// Completed re-learnings, then the one in progress (if any).
    pub fn relearn_records(&self) -> Vec<RelearnRecord> {
        self.records
            .iter()
            .cloned()
            .chain(self.pending.clone())
            .collect()
    }

    /// A setpoint with `thrust_norm` was sent in answer to the state stamped
    /// `state_time_us`.
    pub fn on_thrust_sent(&mut self, state_time_us: u64, thrust_norm: f64) {
        self.sent.push_back((state_time_us, thrust_norm));
    }

    /// The thrust acting just before `time_us`: the last one sent whose
    /// effect (`thrust_delay_s` after its state) began before `time_us`.
    /// Older entries are dropped.
    fn thrust_acting_before(&mut self, time_us: u64) -> Option<f64> {
        let acts = |t: u64| t + self.delay_us < time_us;
        while self.sent.len() >= 2 && acts(self.sent[1].0) {
            self.sent.pop_front();
        }
        self.sent.front().filter(|(t, _)| acts(*t)).map(|x| x.1)
    }

    /// One vehicle state, before `ctl.update(s)`. `fallback_thrust_norm` is
    /// used when no sent thrust has acted yet (the stream's start).
    pub fn update(
        &mut self,
        ctl: &mut Controller,
        s: &VehicleState,
        fallback_thrust_norm: f64,
    ) -> Vec<PayloadEvent> {
        let mut out = Vec::new();
        let thrust_norm_applied = self
            .thrust_acting_before(s.time_us)
            .unwrap_or(fallback_thrust_norm);
        let u = self.est.update(
            s.time_us,
            thrust_norm_applied,
            s.q_ned_frd,
            s.specific_force_frd_mps2,
            s.vel_ned_mps,
            s.airborne,
        );
        self.last = Some(u);
        // Per-sample trace for tuning (RUST_LOG=irl_pilot::payload=trace).
        tracing::trace!(
            time_us = s.time_us,
            thrust_norm_applied,
            mass_kg = u.mass_kg,
            std_kg = u.std_kg,
            step = u.step_detected,
            status = ?u.status,
            mass_in_use_kg = ctl.mass_estimate_kg(),
            "mass estimate"
        );
        self.follow_estimate(ctl, &u, s.time_us, &mut out);
        if let Some(ev) = self.detect_change(ctl, &u) {
            out.push(self.start_relearn(ctl, &ev, s.time_us));
        }
        out
    }

    /// The mass in use in (12) follows a usable estimate: at once beyond
    /// `STEP_APPLY_REL` (a `MassStep`), within `FOLLOW_BAND_REL` not at all.
    fn follow_estimate(
        &mut self,
        ctl: &mut Controller,
        u: &MassUpdate,
        time_us: u64,
        out: &mut Vec<PayloadEvent>,
    ) {
        let used = ctl.mass_estimate_kg();
        // A step has passed the estimator's own tests (CUSUM or jump test,
        // and a re-fit more than step_min_rel / 2 from the old estimate);
        // re-fitted on a few post-step samples its std is large under the
        // gust model, but holding the old mass is worse: every 10 ms of a
        // 30 % error adds ~2 cm/s of sink. It is used on the sample it is found.
        let usable = u.mass_kg.is_finite()
            && u.mass_kg > 0.0
            && (u.std_kg < USE_MAX_STD_REL * u.mass_kg || u.step_detected);
        if usable {
            let rel = (u.mass_kg - used).abs() / used;
            if rel > STEP_APPLY_REL {
                ctl.set_mass_estimate_kg(u.mass_kg);
                out.push(PayloadEvent::MassStep {
                    time_us,
                    mass_kg: u.mass_kg,
                });
            } else if rel > FOLLOW_BAND_REL {
                ctl.set_mass_estimate_kg(u.mass_kg);
            }
        }
    }

    /// A confirmed mass change: from the estimate's detector, else from
    /// Remark 4's monitor (the Bellman residual of the learned weights on
    /// fresh data), which catches what the estimate does not show.
    fn detect_change(&mut self, ctl: &mut Controller, u: &MassUpdate) -> Option<MassChangeEvent> {
        let mut change = self.det.as_mut().and_then(|d| d.update(u));
        if let Some((t_us, residual)) = ctl.take_monitor_residual() {
            if change.is_none() {
                change = self
                    .det
                    .as_mut()
                    .and_then(|d| d.observe_bellman_residual(t_us, residual));
            }
        }
        change
    }

    /// Re-learning for the changed mass: the mass in use, the controller's
    /// re-learning, the pending record; the event to report.
    fn start_relearn(
        &mut self,
        ctl: &mut Controller,
        ev: &MassChangeEvent,
        time_us: u64,
    ) -> PayloadEvent {
        ctl.set_mass_estimate_kg(ev.mass_kg);
        let reason = match ev.source {
            ChangeSource::MassEstimate => {
                format!("mass {:.3} kg ({:+.0}%)", ev.mass_kg, ev.rel_change * 100.0)
            }
            ChangeSource::BellmanResidual => format!(
                "policy no longer optimal (Bellman residual), mass {:.3} kg ({:+.0}%)",
                ev.mass_kg,
                ev.rel_change * 100.0
            ),
        };
        ctl.request_relearn(&reason, time_us);
        self.pending = Some(RelearnRecord {
            detected_at_s: time_us as f64 * 1e-6,
            switched_at_s: None,
            mass_kg: ev.mass_kg,
            rel_change: ev.rel_change,
            trigger: ev.source,
            actor: Vec::new(),
            critic: Vec::new(),
            optimal_actor: Vec::new(),
            optimal_critic: Vec::new(),
        });
        PayloadEvent::ChangeDetected {
            time_us,
            mass_kg: ev.mass_kg,
            rel_change: ev.rel_change,
            source: ev.source,
        }
    }

    /// The controller switched to a learned policy at `time_us`: that
    /// policy was learned for the current mass, which becomes the
    /// detector's reference; a pending re-learning is completed.
    pub fn on_switch(&mut self, ctl: &Controller, time_us: u64) -> Option<PayloadEvent> {
        let m = ctl.mass_estimate_kg();
        if let Some(d) = self.det.as_mut() {
            d.set_reference(m);
        }
        let mut r = self.pending.take()?;
        let w = ctl.telemetry().weights;
        let c = &ctl.config().cost;
        let opt = crate::lqr::ideal_weights(m, c.q_position, c.q_velocity, c.r, c.kappa_n);
        r.switched_at_s = Some(time_us as f64 * 1e-6);
        r.mass_kg = m;
        r.critic = w[..9].to_vec();
        r.actor = (0..3)
            .map(|i| {
                let mut a = [0.0; 5];
                a.copy_from_slice(&w[9 + 5 * i..14 + 5 * i]);
                a
            })
            .collect();
        r.optimal_actor = opt.actor.to_vec();
        r.optimal_critic = opt.critic.to_vec();
        self.records.push(r.clone());
        Some(PayloadEvent::Relearned(r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ControllerConfig;
    use nalgebra::{UnitQuaternion, Vector3};

    fn hover_state(time_us: u64, specific_force_up_mps2: f64) -> VehicleState {
        VehicleState {
            time_us,
            pos_ned_m: Vector3::new(0.0, 0.0, -1.0),
            vel_ned_mps: Vector3::zeros(),
            q_ned_frd: UnitQuaternion::identity(),
            omega_frd_radps: Vector3::zeros(),
            specific_force_frd_mps2: Some(Vector3::new(0.0, 0.0, -specific_force_up_mps2)),
            airborne: true,
        }
    }

    fn monitor(delay_s: f64) -> PayloadMonitor {
        let est = MassEstimatorConfig {
            thrust_delay_s: delay_s,
            motor_time_constant_s: 0.0,
            disturbance_accel_std_mps2: 0.05,
            // The synthetic states below hold the velocity: IMU only.
            fuse_velocity: false,
            ..Default::default()
        };
        PayloadMonitor::new(&est, &MassChangeConfig::default(), 1.121, 0.5, 9.8)
            .unwrap()
            .unwrap()
    }

    #[test]
    fn disabled_estimator_gives_no_monitor() {
        let est = MassEstimatorConfig {
            enabled: false,
            ..Default::default()
        };
        let m = PayloadMonitor::new(&est, &MassChangeConfig::default(), 1.121, 0.5, 9.8);
        assert!(m.unwrap().is_none());
    }

    #[test]
    fn the_thrust_acting_is_the_one_sent_a_delay_earlier() {
        // One 10 ms period of delay (the lockstep SITL): at the state stamped
        // 20 ms the setpoint answering 10 ms has not acted yet.
        let mut m = monitor(0.01);
        for (t, x) in [(0, 0.1), (10_000, 0.2), (20_000, 0.3)] {
            m.on_thrust_sent(t, x);
        }
        assert_eq!(m.thrust_acting_before(20_000), Some(0.1));
        assert_eq!(m.thrust_acting_before(20_001), Some(0.2));
        assert_eq!(m.thrust_acting_before(30_001), Some(0.3));
        // Without delay the last one sent acts.
        let mut m = monitor(0.0);
        m.on_thrust_sent(0, 0.1);
        m.on_thrust_sent(10_000, 0.2);
        assert_eq!(m.thrust_acting_before(10_000), Some(0.1));
        assert_eq!(m.thrust_acting_before(10_001), Some(0.2));
        // Nothing has acted before the first one.
        let mut m = monitor(0.01);
        m.on_thrust_sent(0, 0.1);
        assert_eq!(m.thrust_acting_before(5_000), None);
    }

    /// A step found on a handful of samples has a large std under the gust
    /// model (here 0.2 m/s^2), above USE_MAX_STD_REL; it must still reach
    /// (12) on the sample it is found, not after the std has shrunk.
    #[test]
    fn a_significant_step_is_used_on_the_sample_it_is_found() {
        let est = MassEstimatorConfig {
            motor_time_constant_s: 0.0,
            disturbance_accel_std_mps2: 0.2,
            fuse_velocity: false,
            ..Default::default()
        };
        let mut m = PayloadMonitor::new(&est, &MassChangeConfig::default(), 1.121, 0.5, 9.8)
            .unwrap()
            .unwrap();
        let mut ctl = Controller::new(&ControllerConfig::default()).unwrap();
        let (hover, g, dt) = (0.5, 9.8, 10_000u64);
        let m_new = 1.121 * 1.3;
        let mut found = None;
        for k in 0..2300u64 {
            let t = k * dt;
            let f_up = if k < 2000 { g } else { g / 1.3 };
            m.update(&mut ctl, &hover_state(t, f_up), hover);
            m.on_thrust_sent(t, hover);
            let u = *m.last_update().unwrap();
            if u.step_detected && found.is_none() {
                found = Some((k, u.std_kg / u.mass_kg, ctl.mass_estimate_kg()));
            }
        }
        let (k, std_rel, used) = found.expect("step found");
        assert!(k < 2050, "found at sample {k}");
        assert!(
            std_rel > USE_MAX_STD_REL,
            "std {std_rel}: the case is not exercised"
        );
        assert!(
            (used / m_new - 1.0).abs() < 0.01,
            "in use {used} at the step"
        );
    }

    #[test]
    fn a_payload_step_reaches_12_at_once_and_starts_relearning() {
        let mut ctl = Controller::new(&ControllerConfig::default()).unwrap();
        let mut m = monitor(0.0);
        let (hover, g, dt) = (0.5, 9.8, 10_000u64);
        let mut events = Vec::new();
        // 20 s at nominal mass, then 10 s with 30 % more at the same thrust:
        // the specific force drops to g / 1.3.
        for k in 0..3000u64 {
            let t = k * dt;
            let f_up = if k < 2000 { g } else { g / 1.3 };
            events.extend(m.update(&mut ctl, &hover_state(t, f_up), hover));
            m.on_thrust_sent(t, hover);
            if k == 1999 {
                assert!((ctl.mass_estimate_kg() / 1.121 - 1.0).abs() < 0.005);
                assert!(events.is_empty(), "{events:?}");
            }
        }
        let m_new = 1.121 * 1.3;
        assert!(
            (ctl.mass_estimate_kg() / m_new - 1.0).abs() < 0.01,
            "{}",
            ctl.mass_estimate_kg()
        );
        let step = events.iter().find_map(|e| match e {
            PayloadEvent::MassStep { time_us, .. } => Some(*time_us),
            _ => None,
        });
        let step_us = step.expect("mass step");
        assert!((20_000_000..20_500_000).contains(&step_us), "{step_us}");
        let det: Vec<_> = events
            .iter()
            .filter_map(|e| match e {
                PayloadEvent::ChangeDetected {
                    mass_kg,
                    rel_change,
                    ..
                } => Some((*mass_kg, *rel_change)),
                _ => None,
            })
            .collect();
        assert_eq!(det.len(), 1, "{events:?}");
        assert!(
            (det[0].0 / m_new - 1.0).abs() < 0.02 && det[0].1 > 0.25,
            "{det:?}"
        );
        assert_eq!(ctl.phase(), crate::controller::Phase::Learning);
        // The switch completes the record with the optimum for the estimate.
        let rec = match m.on_switch(&ctl, 40_000_000) {
            Some(PayloadEvent::Relearned(r)) => r,
            e => panic!("{e:?}"),
        };
        assert_eq!(rec.switched_at_s, Some(40.0));
        let k2 = (2.0 * rec.mass_kg + 1.0f64).sqrt() / 10.0;
        assert!((rec.optimal_actor[2][1] - k2).abs() < 1e-12);
        assert_eq!(m.relearn_records().len(), 1);
        assert!(m.on_switch(&ctl, 41_000_000).is_none());
    }
}
