//! Which policy flies: the behaviour policy with probing while learning, a
//! blended switch to the learned policy once learning has converged and the
//! safety gate passes, the learned policy with monitoring afterwards, and a
//! fallback to the behaviour policy when the tracking error exceeds a bound.
//! Re-learning (Remark 4) makes the current learned policy the behaviour
//! policy and starts over. Pure: time comes in as arguments.

use nalgebra::{Matrix2, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::{ProbingConfig, SupervisorConfig};
use crate::irl::policy::{actor, actor_from_gains, ActorWeights, Weights};
use crate::irl::Solution;

/// Supervisor phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Behaviour policy plus probing; data are collected.
    Learning,
    /// Blending from behaviour (+ probing) to the learned policy.
    Switching,
    /// The learned policy flies; tracking and Bellman residual are monitored.
    Learned,
    /// The tracking error exceeded its bound: behaviour policy, no probing.
    Fallback,
    /// Learning ended without a usable result (window exhausted or gate
    /// refused): behaviour policy, no probing.
    Behaviour,
}

/// The behaviour policy: fixed gains, or (after re-learning) a previously
/// learned actor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BehaviourPolicy {
    /// u_c = -k_position p~ - k_velocity v~.
    Linear {
        /// N/m.
        k_position: f64,
        /// N/(m/s).
        k_velocity: f64,
    },
    /// u_c = -kappa tanh(W^T phi(xi)) with fixed weights.
    Actor {
        /// Actor weights per axis.
        weights: ActorWeights,
    },
}

impl BehaviourPolicy {
    /// u_c of the policy (before saturation), N.
    pub fn control(&self, xi: &[f64; 6], kappa: f64) -> [f64; 3] {
        match self {
            BehaviourPolicy::Linear {
                k_position,
                k_velocity,
            } => [
                -k_position * xi[0] - k_velocity * xi[3],
                -k_position * xi[1] - k_velocity * xi[4],
                -k_position * xi[2] - k_velocity * xi[5],
            ],
            BehaviourPolicy::Actor { weights } => actor(weights, xi, kappa),
        }
    }

    /// The admissible initial policy u^0 of Algorithm 1 in actor form.
    pub fn as_actor(&self, kappa: f64) -> ActorWeights {
        match self {
            BehaviourPolicy::Linear {
                k_position,
                k_velocity,
            } => actor_from_gains(*k_position, *k_velocity, kappa),
            BehaviourPolicy::Actor { weights } => *weights,
        }
    }

    /// Linearised gains (N/m, N/(m/s)) of axis `i`.
    pub fn gains(&self, i: usize, kappa: f64) -> (f64, f64) {
        let a = self.as_actor(kappa);
        (kappa * a[i][0], kappa * a[i][1])
    }
}

/// The probing signal (53): a_i (sin(8t)^2 cos(2t) + sin(20t)^4 cos(7t)), N.
pub fn probing_noise(cfg: &ProbingConfig, t_s: f64) -> [f64; 3] {
    let wave = |t: f64| {
        (8.0 * t).sin().powi(2) * (2.0 * t).cos() + (20.0 * t).sin().powi(4) * (7.0 * t).cos()
    };
    let mut out = [0.0; 3];
    if !cfg.enabled {
        return out;
    }
    let common = wave(t_s);
    for (i, o) in out.iter_mut().enumerate() {
        let w = if cfg.independent_axes {
            wave(t_s + cfg.axis_time_offset_s[i])
        } else {
            common
        };
        *o = cfg.amplitude_n[i] * w;
    }
    out
}

/// Why the safety gate refused a learned policy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GateFailure {
    /// Non-finite weights.
    #[error("non-finite weights")]
    NonFinite,
    /// A linearised gain is not positive.
    #[error("axis {axis}: linearised gains ({k_p:.4}, {k_v:.4}) not positive")]
    GainNotPositive {
        /// Axis.
        axis: usize,
        /// Position gain, N/m.
        k_p: f64,
        /// Velocity gain, N/(m/s).
        k_v: f64,
    },
    /// A linearised gain is too far from the behaviour gain.
    #[error("axis {axis}: gain ratio {ratio:.3} to the behaviour policy outside 1/{max} .. {max}")]
    GainRatio {
        /// Axis.
        axis: usize,
        /// Learned / behaviour.
        ratio: f64,
        /// Allowed ratio.
        max: f64,
    },
    /// The critic is not positive definite.
    #[error("axis {axis}: critic not positive definite")]
    CriticNotPositive {
        /// Axis.
        axis: usize,
    },
    /// The actor is not monotone over the expected error range.
    #[error("axis {axis}: policy not monotone over the expected error range")]
    NotMonotone {
        /// Axis.
        axis: usize,
    },
    /// The Bellman residual of the solve is too large.
    #[error("axis {axis}: relative Bellman residual {residual:.3} exceeds {max}")]
    Residual {
        /// Axis.
        axis: usize,
        /// Relative residual.
        residual: f64,
        /// Limit.
        max: f64,
    },
}

/// The safety gate before a switch.
pub fn safety_gate(
    sol: &Solution,
    behaviour: &BehaviourPolicy,
    cfg: &SupervisorConfig,
    kappa: f64,
) -> Result<(), GateFailure> {
    let w = &sol.weights;
    if !w.is_finite() {
        return Err(GateFailure::NonFinite);
    }
    for axis in 0..3 {
        let a = w.actor[axis];
        gate_gains(axis, &a, behaviour, cfg, kappa)?;
        let c = w.axis(axis);
        let p = Matrix2::new(c[0], 0.5 * c[2], 0.5 * c[2], c[1]);
        if !(p[(0, 0)] > 0.0 && p.determinant() > 0.0) {
            return Err(GateFailure::CriticNotPositive { axis });
        }
        gate_monotone(axis, &a, cfg)?;
        let res = sol.residual_rel[axis];
        if res.is_nan() || res > cfg.residual_max {
            return Err(GateFailure::Residual {
                axis,
                residual: sol.residual_rel[axis],
                max: cfg.residual_max,
            });
        }
    }
    Ok(())
}

/// The safety gate's tests of an actor alone (no critic, no residual): a
/// behaviour policy restored from a checkpoint (a previously learned actor,
/// after re-learning) must have positive linearised gains within
/// `gain_ratio_max` of `reference` (the configured behaviour policy) and be
/// monotone over the expected error range, as it was when it was switched in.
pub fn actor_gate(
    actor: &ActorWeights,
    reference: &BehaviourPolicy,
    cfg: &SupervisorConfig,
    kappa: f64,
) -> Result<(), GateFailure> {
    if !actor.iter().flatten().all(|x| x.is_finite()) {
        return Err(GateFailure::NonFinite);
    }
    for (axis, a) in actor.iter().enumerate() {
        gate_gains(axis, a, reference, cfg, kappa)?;
        gate_monotone(axis, a, cfg)?;
    }
    Ok(())
}

fn gate_gains(
    axis: usize,
    a: &[f64; 5],
    behaviour: &BehaviourPolicy,
    cfg: &SupervisorConfig,
    kappa: f64,
) -> Result<(), GateFailure> {
    let (k_p, k_v) = (kappa * a[0], kappa * a[1]);
    if !(k_p > 0.0 && k_v > 0.0) {
        return Err(GateFailure::GainNotPositive { axis, k_p, k_v });
    }
    let (b_p, b_v) = behaviour.gains(axis, kappa);
    for ratio in [k_p / b_p, k_v / b_v] {
        if ratio > cfg.gain_ratio_max || ratio < 1.0 / cfg.gain_ratio_max {
            return Err(GateFailure::GainRatio {
                axis,
                ratio,
                max: cfg.gain_ratio_max,
            });
        }
    }
    Ok(())
}

fn gate_monotone(axis: usize, a: &[f64; 5], cfg: &SupervisorConfig) -> Result<(), GateFailure> {
    // dD/dp = a0 + 2 a2 p + a3 v and dD/dv = a1 + a3 p + 2 a4 v are affine
    // in (p, v): positive on the box iff positive at its corners.
    let (pm, vm) = (cfg.monotone_range_m, cfg.monotone_range_mps);
    for (p, v) in [(pm, vm), (pm, -vm), (-pm, vm), (-pm, -vm)] {
        let dp = a[0] + 2.0 * a[2] * p + a[3] * v;
        let dv = a[1] + a[3] * p + 2.0 * a[4] * v;
        if !(dp > 0.0 && dv > 0.0) {
            return Err(GateFailure::NotMonotone { axis });
        }
    }
    Ok(())
}

/// Relative change of the 24 weights between two solves.
pub fn weight_change(a: &Weights, b: &Weights) -> f64 {
    let (va, vb) = (a.to_vec24(), b.to_vec24());
    let d: f64 = va
        .iter()
        .zip(vb.iter())
        .map(|(x, y)| (x - y) * (x - y))
        .sum();
    let n: f64 = va.iter().map(|x| x * x).sum();
    (d / n.max(1e-300)).sqrt()
}

/// Blend factor of a switch started at `start_s` lasting `blend_s`:
/// a C1 smoothstep from 0 to 1.
pub fn blend_factor(now_s: f64, start_s: f64, blend_s: f64) -> f64 {
    if blend_s <= 0.0 {
        return 1.0;
    }
    let x = ((now_s - start_s) / blend_s).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Combine behaviour (+ probing) and learned controls with blend factor `alpha`.
pub fn blend(u_b: &Vector3<f64>, u_l: &Vector3<f64>, alpha: f64) -> Vector3<f64> {
    u_b * (1.0 - alpha) + u_l * alpha
}

/// What happened, with the vehicle time it happened at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum ControllerEvent {
    /// The reference changed hands (a re-learning on the learning
    /// manoeuvre, `reference.relearn_on: manoeuvre`).
    ReferenceChanged {
        /// Vehicle time, us.
        time_us: u64,
        /// What it is now.
        text: String,
    },
    /// The supervisor changed phase.
    PhaseChanged {
        /// Vehicle time, us.
        time_us: u64,
        /// Old phase.
        from: Phase,
        /// New phase.
        to: Phase,
    },
    /// A policy-iteration solve finished.
    SolveCompleted {
        /// Vehicle time, us.
        time_us: u64,
        /// Policy iterations.
        iterations: usize,
        /// Relative change of the weights from the previous solve.
        weight_change: f64,
        /// Largest relative Bellman residual over the axes.
        residual: f64,
    },
    /// A solve produced no weights.
    SolveFailed {
        /// Vehicle time, us.
        time_us: u64,
        /// Why.
        reason: String,
    },
    /// Learning has converged.
    Converged {
        /// Vehicle time, us.
        time_us: u64,
    },
    /// The safety gate refused the converged policy.
    GateRejected {
        /// Vehicle time, us.
        time_us: u64,
        /// Why.
        reason: String,
    },
    /// The switch to the learned policy is complete.
    Switched {
        /// Vehicle time, us.
        time_us: u64,
    },
    /// Tracking error exceeded its bound; the behaviour policy flies.
    Fallback {
        /// Vehicle time, us.
        time_us: u64,
        /// Position error norm at the time, m.
        error_m: f64,
    },
    /// Re-learning was requested.
    Relearn {
        /// Vehicle time, us.
        time_us: u64,
        /// Caller's reason.
        reason: String,
    },
    /// The learning window started again from now: its data so far were
    /// of another vehicle (the mass in (12) moved while learning).
    WindowRestarted {
        /// Vehicle time, us.
        time_us: u64,
        /// Caller's reason.
        reason: String,
    },
    /// The learning window ran out before convergence.
    LearningWindowExhausted {
        /// Vehicle time, us.
        time_us: u64,
    },
    /// Learning is tried again (`supervisor.retry_after_s` after a window
    /// ran out), with a fresh window and probing.
    LearningRetried {
        /// Vehicle time, us.
        time_us: u64,
        /// Seconds since the window ran out.
        after_s: f64,
    },
    /// A state with NaN or infinity was refused.
    InvalidState {
        /// Vehicle time, us.
        time_us: u64,
    },
}

/// The supervisor's state, serialisable for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    kappa: f64,
    convergence_tolerance: f64,
    convergence_consecutive: usize,
    phase: Phase,
    behaviour: BehaviourPolicy,
    learned: Option<Weights>,
    last: Option<Solution>,
    stable: usize,
    generation: u64,
    switch_start_s: f64,
    converged_at_s: Option<f64>,
    switched_at_s: Option<f64>,
    solves: usize,
    /// When the last learning window ran out (for `retry_after_s`).
    #[serde(default)]
    exhausted_at_us: Option<u64>,
    #[serde(skip)]
    events: Vec<ControllerEvent>,
}

impl Supervisor {
    /// Start in `Learning` (or `Behaviour` when `learning_enabled` is false).
    pub fn new(
        cfg: SupervisorConfig,
        behaviour: BehaviourPolicy,
        kappa: f64,
        convergence_tolerance: f64,
        convergence_consecutive: usize,
        learning_enabled: bool,
    ) -> Self {
        Self {
            cfg,
            kappa,
            convergence_tolerance,
            convergence_consecutive,
            phase: if learning_enabled {
                Phase::Learning
            } else {
                Phase::Behaviour
            },
            behaviour,
            learned: None,
            last: None,
            stable: 0,
            generation: 0,
            switch_start_s: 0.0,
            converged_at_s: None,
            switched_at_s: None,
            solves: 0,
            exhausted_at_us: None,
            events: Vec::new(),
        }
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The behaviour policy.
    pub fn behaviour(&self) -> &BehaviourPolicy {
        &self.behaviour
    }

    /// The learned weights in use (after a switch), if any.
    pub fn learned(&self) -> Option<&Weights> {
        self.learned.as_ref()
    }

    /// The most recent solve.
    pub fn last_solution(&self) -> Option<&Solution> {
        self.last.as_ref()
    }

    /// Learning generation: bumped by re-learning so stale solves are ignored.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Time learning converged, s of controller time.
    pub fn converged_at_s(&self) -> Option<f64> {
        self.converged_at_s
    }

    /// Time the switch to the learned policy completed, s.
    pub fn switched_at_s(&self) -> Option<f64> {
        self.switched_at_s
    }

    /// Number of successful solves in this generation.
    pub fn solves(&self) -> usize {
        self.solves
    }

    /// True while data should be recorded.
    pub fn collecting(&self) -> bool {
        self.phase == Phase::Learning
    }

    /// Take the events raised since the last call.
    pub fn drain_events(&mut self) -> Vec<ControllerEvent> {
        std::mem::take(&mut self.events)
    }

    /// Record an event raised elsewhere in the controller.
    pub fn push_event(&mut self, e: ControllerEvent) {
        self.events.push(e);
    }

    fn set_phase(&mut self, to: Phase, time_us: u64) {
        if to != self.phase {
            self.events.push(ControllerEvent::PhaseChanged {
                time_us,
                from: self.phase,
                to,
            });
            self.phase = to;
        }
    }

    /// The virtual control for the current phase (before saturation), N.
    /// `probe` is the probing signal, applied only while learning or while
    /// blending out of learning.
    pub fn control(
        &mut self,
        xi: &[f64; 6],
        probe: &[f64; 3],
        now_s: f64,
        now_us: u64,
    ) -> Vector3<f64> {
        let k = self.kappa;
        let ub = Vector3::from(self.behaviour.control(xi, k));
        let pr = Vector3::from(*probe);
        match self.phase {
            Phase::Learning => ub + pr,
            Phase::Fallback | Phase::Behaviour => ub,
            Phase::Learned => {
                // `probe` is the monitoring excitation here (the controller
                // scales it by `probing.monitor_fraction`).
                let w = self.learned.as_ref().expect("learned phase has weights");
                Vector3::from(actor(&w.actor, xi, k)) + pr
            }
            Phase::Switching => {
                let w = self.learned.as_ref().expect("switching phase has weights");
                let ul = Vector3::from(actor(&w.actor, xi, k));
                let a = blend_factor(now_s, self.switch_start_s, self.cfg.switch_blend_s);
                if a >= 1.0 {
                    self.switched_at_s = Some(now_s);
                    self.events
                        .push(ControllerEvent::Switched { time_us: now_us });
                    self.set_phase(Phase::Learned, now_us);
                    ul
                } else {
                    blend(&(ub + pr), &ul, a)
                }
            }
        }
    }

    /// Take a solve outcome. Results of an older generation or arriving
    /// outside `Learning` are ignored (returns false).
    pub fn on_solve(
        &mut self,
        generation: u64,
        outcome: Result<Solution, String>,
        now_s: f64,
        now_us: u64,
    ) -> bool {
        if generation != self.generation || self.phase != Phase::Learning {
            return false;
        }
        let sol = match outcome {
            Ok(s) => s,
            Err(reason) => {
                self.stable = 0;
                self.events.push(ControllerEvent::SolveFailed {
                    time_us: now_us,
                    reason,
                });
                return true;
            }
        };
        self.solves += 1;
        let change = self
            .last
            .as_ref()
            .map(|p| weight_change(&sol.weights, &p.weights))
            .unwrap_or(f64::INFINITY);
        self.events.push(ControllerEvent::SolveCompleted {
            time_us: now_us,
            iterations: sol.iterations,
            weight_change: change,
            residual: sol.residual_rel.iter().cloned().fold(0.0, f64::max),
        });
        if change < self.convergence_tolerance {
            self.stable += 1;
        } else {
            self.stable = 0;
        }
        self.last = Some(sol);
        if self.stable >= self.convergence_consecutive {
            if self.converged_at_s.is_none() {
                self.converged_at_s = Some(now_s);
                self.events
                    .push(ControllerEvent::Converged { time_us: now_us });
            }
            match safety_gate(&sol, &self.behaviour, &self.cfg, self.kappa) {
                Ok(()) => {
                    self.learned = Some(sol.weights);
                    self.switch_start_s = now_s;
                    self.set_phase(Phase::Switching, now_us);
                }
                Err(e) => {
                    // Keep learning: more data may fix it; the window bounds it.
                    self.events.push(ControllerEvent::GateRejected {
                        time_us: now_us,
                        reason: e.to_string(),
                    });
                }
            }
        }
        true
    }

    /// The learning window ran out: fly the behaviour policy (after a
    /// re-learning, the last accepted policy) without probing, and try
    /// again `retry_after_s` later.
    pub fn window_exhausted(&mut self, now_us: u64) {
        if self.phase == Phase::Learning {
            self.events
                .push(ControllerEvent::LearningWindowExhausted { time_us: now_us });
            self.set_phase(Phase::Behaviour, now_us);
            self.exhausted_at_us = Some(now_us);
        }
    }

    /// Is a retry due (`retry_after_s` since a window ran out, still
    /// flying the behaviour policy)? If so, learning starts again with a
    /// fresh window: true, and the caller clears the data buffer.
    pub fn retry_if_due(&mut self, now_us: u64) -> bool {
        let retry_s = self.cfg.retry_after_s;
        let Some(t0) = self.exhausted_at_us else {
            return false;
        };
        if self.phase != Phase::Behaviour || retry_s <= 0.0 {
            return false;
        }
        let after_s = now_us.saturating_sub(t0) as f64 * 1e-6;
        if after_s + 1e-9 < retry_s {
            return false;
        }
        self.exhausted_at_us = None;
        self.events.push(ControllerEvent::LearningRetried {
            time_us: now_us,
            after_s,
        });
        self.new_generation();
        self.set_phase(Phase::Learning, now_us);
        true
    }

    /// Check the tracking error while the learned policy flies.
    pub fn check_tracking(&mut self, error_m: f64, now_us: u64) {
        if matches!(self.phase, Phase::Learned | Phase::Switching)
            && error_m > self.cfg.fallback_error_m
        {
            self.events.push(ControllerEvent::Fallback {
                time_us: now_us,
                error_m,
            });
            self.set_phase(Phase::Fallback, now_us);
        }
    }

    /// Remark 4: make the current learned policy (if any) the behaviour
    /// policy, clear learning state and start Algorithm 1 again with probing.
    /// The caller clears the data buffer. Returns the new generation.
    pub fn request_relearn(&mut self, reason: &str, now_us: u64) -> u64 {
        if let Some(w) = self.learned.take() {
            if matches!(self.phase, Phase::Learned | Phase::Switching) {
                self.behaviour = BehaviourPolicy::Actor { weights: w.actor };
            }
        }
        self.events.push(ControllerEvent::Relearn {
            time_us: now_us,
            reason: reason.to_string(),
        });
        self.new_generation();
        self.switched_at_s = None;
        self.set_phase(Phase::Learning, now_us);
        self.generation
    }

    /// A fresh start of Algorithm 1's data: results still out are of the old
    /// generation and ignored, convergence is counted anew.
    fn new_generation(&mut self) {
        self.generation += 1;
        self.last = None;
        self.stable = 0;
        self.solves = 0;
        self.converged_at_s = None;
    }

    /// While learning: forget the solves so far (a result still out is of
    /// the old data and is ignored) and learn from now on. True if it was
    /// learning. The caller clears the data buffer.
    pub fn restart_window(&mut self, reason: &str, now_us: u64) -> bool {
        if self.phase != Phase::Learning {
            return false;
        }
        self.events.push(ControllerEvent::WindowRestarted {
            time_us: now_us,
            reason: reason.to_string(),
        });
        self.new_generation();
        true
    }

    /// Fly `policy` without learning from now on (phase `Behaviour`).
    pub fn fly_fixed(&mut self, policy: BehaviourPolicy, now_us: u64) {
        self.behaviour = policy;
        self.learned = None;
        self.set_phase(Phase::Behaviour, now_us);
    }

    /// Restore a learned policy (from a checkpoint) and fly it.
    pub fn restore_learned(&mut self, w: Weights, now_us: u64) {
        self.learned = Some(w);
        self.set_phase(Phase::Learned, now_us);
    }

    /// Replace the behaviour policy (from a checkpoint).
    pub fn restore_behaviour(&mut self, b: BehaviourPolicy) {
        self.behaviour = b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqr::ideal_weights;

    fn sol(w: Weights) -> Solution {
        Solution {
            weights: w,
            iterations: 3,
            policy_converged: true,
            residual_rel: [0.01; 3],
            condition: [50.0; 3],
            rows: 100,
        }
    }

    #[test]
    fn gate_accepts_the_optimum_and_refuses_bad_policies() {
        let cfg = SupervisorConfig::default();
        let b = BehaviourPolicy::Linear {
            k_position: 1.0,
            k_velocity: 1.0,
        };
        let good = ideal_weights(1.121, 1.0, 1.0, 1.0, 10.0);
        assert_eq!(safety_gate(&sol(good), &b, &cfg, 10.0), Ok(()));
        let mut neg = good;
        neg.actor[1][1] = -0.01;
        assert!(matches!(
            safety_gate(&sol(neg), &b, &cfg, 10.0),
            Err(GateFailure::GainNotPositive { axis: 1, .. })
        ));
        let mut big = good;
        big.actor[2][0] = 0.5; // K = 5 vs behaviour 1
        assert!(matches!(
            safety_gate(&sol(big), &b, &cfg, 10.0),
            Err(GateFailure::GainRatio { axis: 2, .. })
        ));
        let mut crit = good;
        crit.critic[6] = 10.0; // 2 p12 too large: indefinite
        assert!(matches!(
            safety_gate(&sol(crit), &b, &cfg, 10.0),
            Err(GateFailure::CriticNotPositive { axis: 0 })
        ));
        let mut mono = good;
        mono.actor[0][2] = 0.2; // dD/dp = 0.1 + 0.4 p < 0 at p = -1
        assert!(matches!(
            safety_gate(&sol(mono), &b, &cfg, 10.0),
            Err(GateFailure::NotMonotone { axis: 0 })
        ));
        let mut s = sol(good);
        s.residual_rel[2] = 0.9;
        assert!(matches!(
            safety_gate(&s, &b, &cfg, 10.0),
            Err(GateFailure::Residual { axis: 2, .. })
        ));
    }

    #[test]
    fn probing_matches_equation_53() {
        let cfg = ProbingConfig::default();
        let t: f64 = 0.37;
        let w =
            (8.0 * t).sin().powi(2) * (2.0 * t).cos() + (20.0 * t).sin().powi(4) * (7.0 * t).cos();
        let n = probing_noise(&cfg, t);
        assert!((n[0] - 0.3 * w).abs() < 1e-15 && (n[2] - 0.15 * w).abs() < 1e-15);
        let ind = ProbingConfig {
            independent_axes: true,
            ..cfg
        };
        let m = probing_noise(&ind, t);
        assert!((m[0] - n[0]).abs() < 1e-15 && (m[1] - n[1]).abs() > 1e-6);
    }

    #[test]
    fn blend_is_smooth_and_bounded() {
        assert_eq!(blend_factor(0.0, 0.0, 1.0), 0.0);
        assert_eq!(blend_factor(2.0, 0.0, 1.0), 1.0);
        assert!((blend_factor(0.5, 0.0, 1.0) - 0.5).abs() < 1e-15);
        assert_eq!(blend_factor(0.0, 0.0, 0.0), 1.0);
    }

    /// Bounded time under probing noise: a window that ran out flies the
    /// behaviour policy without probing, and `retry_after_s` later (not
    /// before) learning starts again with a fresh generation, saying so;
    /// with 0 it never does.
    #[test]
    fn an_exhausted_window_is_retried_after_retry_after_s() {
        let b = BehaviourPolicy::Linear {
            k_position: 1.0,
            k_velocity: 1.0,
        };
        for retry in [30.0, 0.0] {
            let cfg = SupervisorConfig {
                retry_after_s: retry,
                ..Default::default()
            };
            let mut sup = Supervisor::new(cfg, b, 10.0, 0.01, 3, true);
            sup.window_exhausted(100_000_000);
            assert_eq!(sup.phase(), Phase::Behaviour);
            let g = sup.generation();
            assert!(!sup.retry_if_due(129_900_000));
            let again = sup.retry_if_due(130_000_000);
            assert_eq!(again, retry > 0.0, "retry {retry}");
            if again {
                assert_eq!(sup.phase(), Phase::Learning);
                assert_eq!(sup.generation(), g + 1);
                assert!(sup.drain_events().iter().any(|e| matches!(
                    e,
                    ControllerEvent::LearningRetried { after_s, .. } if (*after_s - 30.0).abs() < 1e-9
                )));
                // Once: the next window is a window of its own.
                assert!(!sup.retry_if_due(200_000_000));
            } else {
                assert_eq!(sup.phase(), Phase::Behaviour);
            }
        }
    }
}
