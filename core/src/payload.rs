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
//!   measured state) takes the newest estimate for every sample of the
//!   window (`Controller::take_solve_request`), so a settling estimate does
//!   not corrupt it: with each sample's own mass a 0.8 kg vehicle
//!   configured as 1.0 kg learned its vertical policy 4.8 % off, with the
//!   newest 0.4 %.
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
    /// The first certain estimate of the flight is in (12) now (it differs
    /// from the configured mass by `rel_to_config`): a guessed mass being
    /// corrected, not a payload change.
    MassSettled {
        time_us: u64,
        mass_kg: f64,
        rel_to_config: f64,
    },
    /// The detector confirmed a change; re-learning started.
    ChangeDetected {
        time_us: u64,
        mass_kg: f64,
        rel_change: f64,
        /// Which test fired: the mass estimate or the Bellman residual.
        source: ChangeSource,
        /// The Bellman test's residual and the threshold in force.
        #[serde(default)]
        residual: Option<(f64, f64)>,
    },
    /// A re-learned policy was switched in.
    Relearned(RelearnRecord),
}

/// What started a re-learning, trigger first: "mass +23% (1.379 kg)" when
/// the estimate moved, "policy residual 0.310 over 0.090; mass 1.333 kg
/// (-0% since the switch)" when the learned policy stopped fitting the
/// flight, whatever the estimate did.
pub fn trigger_text(
    source: ChangeSource,
    mass_kg: f64,
    rel_change: f64,
    residual: Option<(f64, f64)>,
) -> String {
    match (source, residual) {
        (ChangeSource::MassEstimate, _) => {
            format!("mass {:+.0}% ({mass_kg:.3} kg)", rel_change * 100.0)
        }
        (ChangeSource::BellmanResidual, Some((r, t))) => format!(
            "policy residual {r:.3} over {t:.3}; mass {mass_kg:.3} kg ({:+.0}% since the switch)",
            rel_change * 100.0
        ),
        (ChangeSource::BellmanResidual, None) => format!(
            "policy residual; mass {mass_kg:.3} kg ({:+.0}% since the switch)",
            rel_change * 100.0
        ),
    }
}

impl PayloadEvent {
    /// One line for STATUSTEXT (without the `IRL: ` prefix).
    pub fn text(&self) -> String {
        match self {
            PayloadEvent::MassStep { mass_kg, .. } => {
                format!("mass step, {mass_kg:.3} kg in use")
            }
            PayloadEvent::MassSettled {
                mass_kg,
                rel_to_config,
                ..
            } => format!(
                "mass estimate {mass_kg:.3} kg ({:+.0}% from the config), in use",
                rel_to_config * 100.0
            ),
            PayloadEvent::ChangeDetected {
                mass_kg,
                rel_change,
                source,
                residual,
                ..
            } => format!(
                "{}, re-learning",
                trigger_text(*source, *mass_kg, *rel_change, *residual)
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

/// What one state asks of the learner: the mass to put in (12), and
/// whether to re-learn (and why).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PayloadStep {
    /// The mass (12) should use from now on, kg (None: keep the one in use).
    pub mass_kg: Option<f64>,
    /// Re-learn for that mass (Remark 4), with the reason to announce.
    pub relearn: Option<String>,
    /// What to announce and log.
    pub events: Vec<PayloadEvent>,
}

/// Estimator + detector + the re-learning bookkeeping. It reads and writes
/// nothing of the controller: [`crate::learner::Learner`] hands it the
/// thrust that acted, the mass in use and the monitor's residual, and
/// applies the [`PayloadStep`] it returns.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PayloadMonitor {
    est: MassEstimator,
    det: Option<MassChangeDetector>,
    last: Option<MassUpdate>,
    pending: Option<RelearnRecord>,
    records: Vec<RelearnRecord>,
    /// A certain estimate has been in (12) this flight: later moves are
    /// steps, the first is the configured mass corrected.
    #[serde(default)]
    settled: bool,
}

impl PayloadMonitor {
    /// `None` when `est_cfg.enabled` is false (nominal mass throughout).
    pub fn new(
        est_cfg: &MassEstimatorConfig,
        change_cfg: &MassChangeConfig,
        vehicle: &crate::config::VehicleConfig,
    ) -> Result<Option<Self>, String> {
        if !est_cfg.enabled {
            return Ok(None);
        }
        let est = MassEstimator::new(
            est_cfg,
            &vehicle.thrust,
            vehicle.mass_kg,
            vehicle.hover_thrust_norm,
            vehicle.gravity_mps2,
        )
        .map_err(|e| e.to_string())?;
        let det = if change_cfg.enabled {
            Some(MassChangeDetector::new(change_cfg).map_err(|e| e.to_string())?)
        } else {
            None
        };
        Ok(Some(Self {
            est,
            det,
            last: None,
            pending: None,
            records: Vec::new(),
            settled: false,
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

    /// One vehicle state, before its control step: `thrust_norm_applied`
    /// acted up to it, `mass_in_use_kg` is in (12), `monitor_residual` is
    /// the learned policy's newest Bellman residual (vehicle time of its
    /// data, us; residual), if one came in.
    pub fn update(
        &mut self,
        s: &VehicleState,
        thrust_norm_applied: f64,
        mass_in_use_kg: f64,
        monitor_residual: Option<(u64, f64)>,
    ) -> PayloadStep {
        let mut step = PayloadStep::default();
        let u = self.est.update(
            s.time_us,
            thrust_norm_applied,
            s.q_ned_frd,
            s.specific_force_frd_mps2,
            s.vel_ned_mps,
            s.airborne,
        );
        self.last = Some(u);
        // Per-sample trace for tuning (RUST_LOG=irl_core::payload=trace).
        tracing::trace!(
            time_us = s.time_us,
            thrust_norm_applied,
            mass_kg = u.mass_kg,
            std_kg = u.std_kg,
            step = u.step_detected,
            status = ?u.status,
            mass_in_use_kg,
            "mass estimate"
        );
        let nominal_kg = self.est.nominal_mass_kg();
        let first = (!self.settled).then_some(nominal_kg);
        step.mass_kg = follow_estimate(&u, mass_in_use_kg, s.time_us, first, &mut step.events);
        self.settled |= step.mass_kg.is_some() || usable(&u);
        if let Some(ev) = self.detect_change(&u, monitor_residual) {
            step.mass_kg = Some(ev.mass_kg);
            step.relearn = Some(self.start_relearn(&ev, s.time_us, &mut step.events));
        }
        step
    }

    /// A confirmed mass change: from the estimate's detector, else from
    /// Remark 4's monitor (the Bellman residual of the learned weights on
    /// fresh data), which catches what the estimate does not show.
    fn detect_change(
        &mut self,
        u: &MassUpdate,
        monitor_residual: Option<(u64, f64)>,
    ) -> Option<MassChangeEvent> {
        let det = self.det.as_mut()?;
        let change = det.update(u);
        match (change, monitor_residual) {
            (None, Some((t_us, residual))) => det.observe_bellman_residual(t_us, residual),
            (change, _) => change,
        }
    }

    /// Re-learning for the changed mass: the pending record, the event to
    /// report; returns the reason.
    fn start_relearn(
        &mut self,
        ev: &MassChangeEvent,
        time_us: u64,
        events: &mut Vec<PayloadEvent>,
    ) -> String {
        let reason = trigger_text(ev.source, ev.mass_kg, ev.rel_change, ev.residual);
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
        events.push(PayloadEvent::ChangeDetected {
            time_us,
            mass_kg: ev.mass_kg,
            rel_change: ev.rel_change,
            source: ev.source,
            residual: ev.residual,
        });
        reason
    }

    /// A learned policy with `weights` (the paper's 24) was switched in at
    /// `time_us`, learned for `mass_kg`: that mass becomes the detector's
    /// reference; a pending re-learning is completed with the closed-form
    /// optimum of `cost` at that mass.
    pub fn on_switch(
        &mut self,
        mass_kg: f64,
        weights: &[f64; 24],
        cost: &crate::config::CostConfig,
        time_us: u64,
    ) -> Option<PayloadEvent> {
        if let Some(d) = self.det.as_mut() {
            d.set_reference(mass_kg);
        }
        let mut r = self.pending.take()?;
        let c = cost;
        let opt = crate::lqr::ideal_weights(mass_kg, c.q_position, c.q_velocity, c.r, c.kappa_n);
        r.switched_at_s = Some(time_us as f64 * 1e-6);
        r.mass_kg = mass_kg;
        r.critic = weights[..9].to_vec();
        r.actor = (0..3)
            .map(|i| {
                let mut a = [0.0; 5];
                a.copy_from_slice(&weights[9 + 5 * i..14 + 5 * i]);
                a
            })
            .collect();
        r.optimal_actor = opt.actor.to_vec();
        r.optimal_critic = opt.critic.to_vec();
        self.records.push(r.clone());
        Some(PayloadEvent::Relearned(r))
    }
}

/// The mass (12) should use after estimate `u`: at once beyond
/// `STEP_APPLY_REL` (a `MassStep` event), beyond `FOLLOW_BAND_REL`
/// quietly, within it not at all (None).
/// Certain enough to be flown with (or a step the estimator's tests passed).
fn usable(u: &MassUpdate) -> bool {
    u.mass_kg.is_finite()
        && u.mass_kg > 0.0
        && (u.std_kg < USE_MAX_STD_REL * u.mass_kg || u.step_detected)
}

/// `first_of_config_kg`: the configured mass while no estimate has been
/// used yet this flight (its correction is told as such, not as a step).
fn follow_estimate(
    u: &MassUpdate,
    used_kg: f64,
    time_us: u64,
    first_of_config_kg: Option<f64>,
    events: &mut Vec<PayloadEvent>,
) -> Option<f64> {
    // A step has passed the estimator's own tests (CUSUM or jump test,
    // and a re-fit more than step_min_rel / 2 from the old estimate);
    // re-fitted on a few post-step samples its std is large under the
    // gust model, but holding the old mass is worse: every 10 ms of a
    // 30 % error adds ~2 cm/s of sink. It is used on the sample it is found.
    if !usable(u) {
        return None;
    }
    let rel = (u.mass_kg - used_kg).abs() / used_kg;
    if rel > STEP_APPLY_REL {
        events.push(match first_of_config_kg {
            Some(config_kg) => PayloadEvent::MassSettled {
                time_us,
                mass_kg: u.mass_kg,
                rel_to_config: u.mass_kg / config_kg - 1.0,
            },
            None => PayloadEvent::MassStep {
                time_us,
                mass_kg: u.mass_kg,
            },
        });
        Some(u.mass_kg)
    } else if rel > FOLLOW_BAND_REL {
        Some(u.mass_kg)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{CostConfig, VehicleConfig};
    use crate::thrust::ThrustResponse;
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

    fn vehicle() -> VehicleConfig {
        VehicleConfig {
            mass_kg: 1.121,
            gravity_mps2: 9.8,
            hover_thrust_norm: 0.5,
            thrust: ThrustResponse::default(),
        }
    }

    fn monitor(gust_std_mps2: f64) -> PayloadMonitor {
        let est = MassEstimatorConfig {
            disturbance_accel_std_mps2: gust_std_mps2,
            // The synthetic states below hold the velocity: IMU only.
            fuse_velocity: false,
            ..Default::default()
        };
        PayloadMonitor::new(&est, &MassChangeConfig::default(), &vehicle())
            .unwrap()
            .unwrap()
    }

    /// Flies `n` hover samples at 100 Hz with 30 % more mass from sample
    /// 2000 on (the specific force drops to g / 1.3 at the same thrust),
    /// applying each step's mass as the learner does; the mass in use after
    /// each sample, and every step.
    fn fly(m: &mut PayloadMonitor, n: u64) -> (Vec<f64>, Vec<PayloadStep>) {
        let (hover, g, dt) = (0.5, 9.8, 10_000u64);
        let mut used = 1.121;
        let (mut masses, mut steps) = (Vec::new(), Vec::new());
        for k in 0..n {
            let f_up = if k < 2000 { g } else { g / 1.3 };
            let step = m.update(&hover_state(k * dt, f_up), hover, used, None);
            if let Some(x) = step.mass_kg {
                used = x;
            }
            masses.push(used);
            steps.push(step);
        }
        (masses, steps)
    }

    #[test]
    fn disabled_estimator_gives_no_monitor() {
        let est = MassEstimatorConfig {
            enabled: false,
            ..Default::default()
        };
        let m = PayloadMonitor::new(&est, &MassChangeConfig::default(), &vehicle());
        assert!(m.unwrap().is_none());
    }

    /// A step found on a handful of samples has a large std under the gust
    /// model (here 0.2 m/s^2), above USE_MAX_STD_REL; it must still reach
    /// (12) on the sample it is found, not after the std has shrunk.
    #[test]
    fn a_significant_step_is_used_on_the_sample_it_is_found() {
        let mut m = monitor(0.2);
        let m_new = 1.121 * 1.3;
        let mut found = None;
        let (hover, g, dt) = (0.5, 9.8, 10_000u64);
        let mut used = 1.121;
        for k in 0..2300u64 {
            let f_up = if k < 2000 { g } else { g / 1.3 };
            let step = m.update(&hover_state(k * dt, f_up), hover, used, None);
            if let Some(x) = step.mass_kg {
                used = x;
            }
            let u = *m.last_update().unwrap();
            if u.step_detected && found.is_none() {
                found = Some((k, u.std_kg / u.mass_kg, used));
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
        let mut m = monitor(0.05);
        let (masses, steps) = fly(&mut m, 3000);
        assert!(
            (masses[1999] / 1.121 - 1.0).abs() < 0.005,
            "{}",
            masses[1999]
        );
        assert!(
            steps[..2000]
                .iter()
                .all(|s| s.events.is_empty() && s.relearn.is_none()),
            "an event before the step"
        );
        let m_new = 1.121 * 1.3;
        let end = *masses.last().unwrap();
        assert!((end / m_new - 1.0).abs() < 0.01, "{end}");
        let events: Vec<_> = steps.iter().flat_map(|s| s.events.clone()).collect();
        let step_us = events
            .iter()
            .find_map(|e| match e {
                PayloadEvent::MassStep { time_us, .. } => Some(*time_us),
                _ => None,
            })
            .expect("mass step");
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
        let relearn: Vec<_> = steps.iter().filter_map(|s| s.relearn.clone()).collect();
        assert_eq!(relearn.len(), 1, "{relearn:?}");
        assert!(relearn[0].contains("+3"), "{}", relearn[0]);
        // The switch completes the record with the optimum for the mass.
        let cost = CostConfig::default();
        let rec = match m.on_switch(det[0].0, &[0.1; 24], &cost, 40_000_000) {
            Some(PayloadEvent::Relearned(r)) => r,
            e => panic!("{e:?}"),
        };
        assert_eq!(rec.switched_at_s, Some(40.0));
        let k2 = (2.0 * rec.mass_kg + 1.0f64).sqrt() / 10.0;
        assert!((rec.optimal_actor[2][1] - k2).abs() < 1e-12);
        assert_eq!(m.relearn_records().len(), 1);
        assert!(m
            .on_switch(det[0].0, &[0.1; 24], &cost, 41_000_000)
            .is_none());
    }

    /// A re-learning is named by its trigger: a mass change by its size,
    /// the Bellman test by its residual and threshold (and what the mass
    /// did), never "mass change +0%".
    #[test]
    fn every_relearning_names_its_trigger() {
        let m = trigger_text(ChangeSource::MassEstimate, 1.345, 0.2, None);
        assert_eq!(m, "mass +20% (1.345 kg)");
        let b = trigger_text(
            ChangeSource::BellmanResidual,
            1.333,
            -0.002,
            Some((0.31, 0.09)),
        );
        assert_eq!(
            b,
            "policy residual 0.310 over 0.090; mass 1.333 kg (-0% since the switch)"
        );
        assert!(!b.starts_with("mass"));
    }
}
