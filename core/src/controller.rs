//! The core: `Controller::update(&VehicleState) -> AttitudeSetpoint`. It
//! composes the reference, the outer loop, the supervisor (behaviour /
//! learned policy) and the learner's data buffer. Pure and clock-free: the
//! vehicle time in the state is the only time. The policy-iteration solve is
//! kept off the control path: `take_solve_request` hands out the data,
//! `SolveRequest::solve` runs anywhere, `apply_solve` brings the result back.
//!
//! Frames: inputs and outputs are NED/FRD; everything inside is the paper's
//! ENU/FLU (thrust along body +z), converted in `frames.rs`.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::{AppliedControl, ControllerConfig, LearnerMethod, Range, YawConfig};
use crate::disturbance::DisturbanceObserver;
use crate::frames;
use crate::irl::cost::stage_cost;
use crate::irl::policy::{ActorWeights, Weights};
use crate::irl::smoother::{smooth, SmootherParams};
use crate::irl::{
    gradient, regression, Iterate, LearnError, LearnParams, Sample, SampleBuffer, Solution,
};
use crate::outer_loop::{self, OuterLoop};
use crate::reference::{RefSample, Reference};
use crate::shaper::Target;
use crate::state::{AttitudeSetpoint, VehicleState};
use crate::supervisor::{probing_noise, BehaviourPolicy, Supervisor};
use crate::velocity_offset::VelocityOffset;

pub use crate::supervisor::{ControllerEvent, Phase};

/// Largest gap between two state samples that still counts as contiguous
/// learning data, s.
const MAX_SAMPLE_GAP_S: f64 = 0.25;
/// A solve request not answered within this much vehicle time is forgotten, s.
const SOLVE_TIMEOUT_S: f64 = 10.0;
/// Checkpoint format version.
const CHECKPOINT_VERSION: u32 = 1;

/// Errors of the core.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A checkpoint cannot be used.
    #[error("checkpoint refused: {0}")]
    Checkpoint(String),
}

/// An external policy for [`Controller::update_with_policy`]:
/// (xi, reference, dt_s) -> u_c (ENU, N).
pub type ExternalPolicy<'a> = dyn FnMut(&[f64; 6], &RefSample, f64) -> Vector3<f64> + 'a;

/// How fast psi_d turns to the user's yaw, rad/s (PX4's MPC_YAWRAUTO_MAX
/// is 45 deg/s; slower here, so that the attitude observer follows).
pub const USER_YAW_RATE_RADPS: f64 = 0.5;

/// A policy-iteration job: owns its data, runs anywhere (`Send`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SolveRequest {
    /// Learning generation it belongs to (stale results are ignored).
    pub generation: u64,
    /// Vehicle time of the request, us.
    pub time_us: u64,
    /// Least squares or the gradient law (39).
    pub method: LearnerMethod,
    /// Regression and iteration parameters.
    pub params: LearnParams,
    /// The admissible initial policy u^0 (the behaviour policy's actor).
    pub initial_actor: ActorWeights,
    /// The raw samples of this learning episode.
    pub samples: Vec<Sample>,
    /// Smooth the samples before solving (None = use them raw).
    pub smoother: Option<SmootherParams>,
    /// Monitoring instead of learning: only evaluate the Bellman residual of
    /// these (learned) weights on the samples.
    pub evaluate: Option<Weights>,
}

/// The result of a [`SolveRequest`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SolveResult {
    /// Generation of the request.
    pub generation: u64,
    /// Vehicle time of the request, us.
    pub time_us: u64,
    /// Seconds of data used.
    pub data_s: f64,
    /// Weights, or why none.
    pub outcome: Result<Solution, LearnError>,
    /// True for a monitoring evaluation (no learning).
    pub evaluation: bool,
    /// The policy-iteration iterates from the request's initial actor to
    /// the weights ([`regression::Iterate`]); the gradient law's start and
    /// end; empty for an evaluation or a failed solve. For the records
    /// (the weights per iteration), not for flying.
    #[serde(default)]
    pub iterates: Vec<Iterate>,
}

impl SolveRequest {
    /// Run Algorithm 1 on the request's data. Pure.
    pub fn solve(mut self) -> SolveResult {
        if let Some(sp) = &self.smoother {
            smooth(&mut self.samples, sp);
        }
        let data_s = match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        };
        let evaluation = self.evaluate.is_some();
        let mut iterates = Vec::new();
        let outcome = match (self.evaluate, self.method) {
            (Some(w), _) => {
                let rows = regression::intervals(&self.samples, self.params.interval_s).len();
                if rows < 8 {
                    Err(LearnError::NotEnoughData { rows, needed: 8 })
                } else {
                    Ok(Solution {
                        weights: w,
                        iterations: 0,
                        policy_converged: true,
                        residual_rel: regression::bellman_residual(&self.samples, &w, &self.params),
                        condition: [f64::NAN; 3],
                        rows,
                    })
                }
            }
            (None, LearnerMethod::LeastSquares) => regression::policy_iteration_traced(
                &self.samples,
                &self.initial_actor,
                &self.params,
            )
            .map(|(sol, trace)| {
                iterates = trace;
                sol
            }),
            (None, LearnerMethod::Gradient) => {
                let sol = gradient::gradient_law(&self.samples, &self.initial_actor, &self.params);
                if let Ok(s) = &sol {
                    iterates = vec![
                        Iterate {
                            actor: self.initial_actor,
                            critic: None,
                        },
                        Iterate {
                            actor: s.weights.actor,
                            critic: Some(s.weights.critic),
                        },
                    ];
                }
                sol
            }
        };
        SolveResult {
            generation: self.generation,
            time_us: self.time_us,
            data_s,
            outcome,
            evaluation,
            iterates,
        }
    }
}

/// A snapshot for the shell's telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Vehicle time of the last update, us.
    pub time_us: u64,
    /// Supervisor phase.
    pub phase: Phase,
    /// Policy iterations of the last solve.
    pub iteration: usize,
    /// Successful solves in this learning generation.
    pub solves: usize,
    /// Relative Bellman residual: of the last solve while learning, of the
    /// on-policy monitor once the learned policy flies.
    pub bellman_residual: f64,
    /// Integrand of (14) at the last update, xi^T Q xi + U(u_c).
    pub cost_rate: f64,
    /// Mass used in (12), kg.
    pub mass_estimate_kg: f64,
    /// Hover thrust at the estimated mass, 0..1.
    pub hover_thrust_norm: f64,
    /// The 24 weights in the paper's order (critic 9, actor x, y, z): the
    /// learned weights once switched, the latest solve while learning.
    pub weights: [f64; 24],
    /// Seconds of learning data in the buffer.
    pub data_s: f64,
    /// Position error norm, m.
    pub position_error_m: f64,
    /// Virtual control u_c of the policy (ENU), N.
    pub u_c_enu_n: [f64; 3],
    /// Virtual control sent to (12): u_c minus the cancelled external-force
    /// estimate, saturated (ENU), N.
    pub u_cmd_enu_n: [f64; 3],
    /// Learning generation (bumped by re-learning).
    pub generation: u64,
}

/// What survives a restart: the policies and the mass estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// Format version.
    pub version: u32,
    /// Phase at the time of the checkpoint.
    pub phase: Phase,
    /// The behaviour policy.
    pub behaviour: BehaviourPolicy,
    /// The learned weights in use, if any.
    pub learned: Option<Weights>,
    /// The latest solve (learned or not yet converged).
    pub last_solution: Option<Solution>,
    /// Mass estimate, kg.
    pub mass_estimate_kg: f64,
    /// Hover thrust at that mass, 0..1.
    pub hover_thrust_norm: f64,
    /// The parameters the policies were learned for (absent in older
    /// checkpoints: then the learned policy is not resumed).
    #[serde(default)]
    pub fingerprint: Option<Fingerprint>,
}

/// The configuration a learned policy depends on: a policy learned for
/// another mass, cost or behaviour policy is not the optimum of this one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fingerprint {
    /// Configured (nominal) mass, kg.
    pub mass_kg: f64,
    /// Cost weights of (14) and the control bound.
    pub q_position: f64,
    /// Velocity weight.
    pub q_velocity: f64,
    /// Control weight.
    pub r: f64,
    /// ||u_c|| bound, N.
    pub kappa_n: f64,
    /// Configured behaviour policy gains, N/m and N/(m/s).
    pub behaviour_gains: [f64; 2],
}

impl Fingerprint {
    /// The fingerprint of a configuration.
    pub fn of(cfg: &ControllerConfig) -> Self {
        Self {
            mass_kg: cfg.vehicle.mass_kg,
            q_position: cfg.cost.q_position,
            q_velocity: cfg.cost.q_velocity,
            r: cfg.cost.r,
            kappa_n: cfg.cost.kappa_n,
            behaviour_gains: [
                cfg.behaviour.k_position_n_per_m,
                cfg.behaviour.k_velocity_n_per_mps,
            ],
        }
    }
}

/// A checkpoint field refused by [`Checkpoint::validate`]: its path inside
/// the checkpoint (e.g. `mass_estimate_kg`, `learned.actor[2][0]`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}`: {reason}")]
pub struct CheckpointInvalid {
    /// Path of the field inside the checkpoint.
    pub field: String,
    /// Why it was refused.
    pub reason: String,
}

impl From<crate::config::RangeError> for CheckpointInvalid {
    fn from(e: crate::config::RangeError) -> Self {
        CheckpointInvalid {
            field: e.key,
            reason: e.reason,
        }
    }
}

fn refuse(field: impl Into<String>, reason: impl Into<String>) -> Result<(), CheckpointInvalid> {
    Err(CheckpointInvalid {
        field: field.into(),
        reason: reason.into(),
    })
}

/// Every weight finite and at most `max_abs` in magnitude.
fn check_weights(field: &str, w: &Weights, max_abs: f64) -> Result<(), CheckpointInvalid> {
    for (i, x) in w.critic.iter().enumerate() {
        check_weight(&format!("{field}.critic[{i}]"), *x, max_abs)?;
    }
    check_actor(&format!("{field}.actor"), &w.actor, max_abs)
}

fn check_actor(field: &str, a: &ActorWeights, max_abs: f64) -> Result<(), CheckpointInvalid> {
    for (i, axis) in a.iter().enumerate() {
        for (k, x) in axis.iter().enumerate() {
            check_weight(&format!("{field}[{i}][{k}]"), *x, max_abs)?;
        }
    }
    Ok(())
}

fn check_weight(field: &str, x: f64, max_abs: f64) -> Result<(), CheckpointInvalid> {
    // `f64::MAX`: only finite (the daemon bounds them, `resume` does not).
    let range = if max_abs < f64::MAX {
        Range::abs_at_most(max_abs)
    } else {
        Range::finite()
    };
    Ok(range.check(field, x, "")?)
}

impl Checkpoint {
    /// Refuses what no healthy run can have written for `cfg`, naming the
    /// field: another format version; a fingerprint that is not a valid
    /// configuration; a mass estimate outside the mass estimator's bounds
    /// (`mass_ratio_min` .. `mass_ratio_max` x the nominal mass the
    /// checkpoint was written for); a hover thrust outside (0, 1), at the
    /// estimate or at the nominal mass; a linear behaviour policy other
    /// than the configured gains it was learned with; an actor behaviour
    /// policy (a learned actor kept by re-learning) that the safety gate's
    /// gain and monotonicity tests refuse against them; any weight (learned,
    /// behaviour, last solve) not finite or above `max_weight_abs` (the
    /// daemon's learner-divergence bound); a last solve with a negative
    /// residual or condition number.
    ///
    /// A valid checkpoint may still have its learned policy refused for
    /// flight ([`Controller::resume_refusal`]): learned for other parameters,
    /// or refused by the full safety gate.
    pub fn validate(
        &self,
        cfg: &ControllerConfig,
        max_weight_abs: f64,
    ) -> Result<(), CheckpointInvalid> {
        use crate::config::limits;
        if self.version != CHECKPOINT_VERSION {
            return refuse(
                "version",
                format!("is {}, this build reads {CHECKPOINT_VERSION}", self.version),
            );
        }
        // The nominal mass, control bound and behaviour gains the contents
        // are relative to: the fingerprint's (when present) else the config's.
        let own = Fingerprint::of(cfg);
        let fp = self.fingerprint.as_ref().unwrap_or(&own);
        if let Some(f) = &self.fingerprint {
            let pos = |k: &str, x: f64, max: f64| {
                Range::positive()
                    .at_most(max)
                    .check(&format!("fingerprint.{k}"), x, "")
            };
            pos("mass_kg", f.mass_kg, limits::MAX_MASS_KG)?;
            pos("q_position", f.q_position, limits::MAX_COST_WEIGHT)?;
            pos("q_velocity", f.q_velocity, limits::MAX_COST_WEIGHT)?;
            pos("r", f.r, limits::MAX_COST_WEIGHT)?;
            pos("kappa_n", f.kappa_n, limits::MAX_FORCE_N)?;
            pos("behaviour_gains[0]", f.behaviour_gains[0], limits::MAX_GAIN)?;
            pos("behaviour_gains[1]", f.behaviour_gains[1], limits::MAX_GAIN)?;
        }
        let m0 = fp.mass_kg;
        let me = &cfg.mass_estimator;
        let (lo, hi) = (me.mass_ratio_min * m0, me.mass_ratio_max * m0);
        let m = self.mass_estimate_kg;
        // The estimator clamps to exactly these bounds: allow rounding.
        let slack = 1e-9 * hi;
        if !Range::closed(lo - slack, hi + slack).contains(m) {
            return refuse(
                "mass_estimate_kg",
                format!(
                    "{} kg is outside the mass estimator's bounds [{lo:.4}, {hi:.4}] kg \
                     (mass_estimator.mass_ratio_min/max {} / {} x the nominal {m0} kg)",
                    crate::config::num(m),
                    me.mass_ratio_min,
                    me.mass_ratio_max
                ),
            );
        }
        let ht = self.hover_thrust_norm;
        let thrust_norm = Range::positive().below(1.0);
        thrust_norm.check("hover_thrust_norm", ht, "")?;
        let ht_nominal = ht * m0 / m;
        if !thrust_norm.contains(ht_nominal) {
            return refuse(
                "hover_thrust_norm",
                format!(
                    "{ht} at {m} kg means {ht_nominal:.4} at the nominal {m0} kg, \
                     which must lie strictly between 0 and 1"
                ),
            );
        }
        let [g_p, g_v] = fp.behaviour_gains;
        match &self.behaviour {
            BehaviourPolicy::Linear {
                k_position,
                k_velocity,
            } => {
                for (k, x, configured, unit) in [
                    ("k_position", *k_position, g_p, "N/m"),
                    ("k_velocity", *k_velocity, g_v, "N/(m/s)"),
                ] {
                    Range::positive().at_most(limits::MAX_GAIN).check(
                        &format!("behaviour.{k}"),
                        x,
                        unit,
                    )?;
                    if (x - configured).abs() > 1e-9 * configured {
                        return refuse(
                            format!("behaviour.{k}"),
                            format!(
                                "{x} {unit} is not the behaviour gain the checkpoint was \
                                 learned with ({configured} {unit})"
                            ),
                        );
                    }
                }
            }
            BehaviourPolicy::Actor { weights } => {
                check_actor("behaviour.weights", weights, max_weight_abs)?;
                let reference = BehaviourPolicy::Linear {
                    k_position: g_p,
                    k_velocity: g_v,
                };
                if let Err(e) =
                    crate::supervisor::actor_gate(weights, &reference, &cfg.supervisor, fp.kappa_n)
                {
                    return refuse("behaviour.weights", format!("safety gate: {e}"));
                }
            }
        }
        if let Some(w) = &self.learned {
            check_weights("learned", w, max_weight_abs)?;
        }
        if let Some(s) = &self.last_solution {
            check_weights("last_solution.weights", &s.weights, max_weight_abs)?;
            for i in 0..3 {
                for (k, x) in [
                    ("residual_rel", s.residual_rel[i]),
                    ("condition", s.condition[i]),
                ] {
                    // NaN: not computed (written as null).
                    if !x.is_nan() {
                        Range::non_negative().check(&format!("last_solution.{k}[{i}]"), x, "")?;
                    }
                }
            }
            if s.iterations > limits::MAX_POLICY_ITERATIONS && s.iterations > s.rows {
                return refuse(
                    "last_solution.iterations",
                    format!(
                        "must be at most {} (or the rows of a gradient solve), got {}",
                        limits::MAX_POLICY_ITERATIONS,
                        s.iterations
                    ),
                );
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy)]
struct LastStep {
    time_us: u64,
    t_s: f64,
    /// Commanded thrust u_f, N.
    thrust_cmd_n: f64,
    /// Estimated actual thrust (with the configured lag), N.
    thrust_est_n: f64,
    u_c: Vector3<f64>,
    u_cmd: Vector3<f64>,
    /// External-force estimate cancelled over the step from this sample, N.
    d_hat_n: Vector3<f64>,
    /// Known net force (thrust - weight) just after this sample, N.
    f_net_right_n: Vector3<f64>,
    recorded: bool,
    setpoint: AttitudeSetpoint,
}

/// What one control step hands to the learning buffer.
#[derive(Debug, Clone, Copy)]
struct StepData {
    t: f64,
    dt: f64,
    time_us: u64,
    airborne: bool,
    external: bool,
    xi: [f64; 6],
    u: Vector3<f64>,
    b3: Vector3<f64>,
    b3_dot: Vector3<f64>,
    thrust_before: f64,
    /// The thrust commanded this step, N.
    thrust_cmd_n: f64,
    u_left_applied: [f64; 3],
    u_right_applied: [f64; 3],
    mass_kg: f64,
    /// The step before this one, as it was when this one was computed (the
    /// learning bookkeeping may run after `last` has moved on).
    prev: Option<LastStep>,
}

/// When the learner's next solve is due (while learning: every
/// `solve_every_s` of new data once `min_data_s` is in; once learned: the
/// monitor's evaluation), and the one that is out (at most one).
#[derive(Debug, Clone, Copy, Default)]
struct SolveSchedule {
    /// A solve is due at the next request.
    due: bool,
    /// Controller time the request went out, s (None: none out).
    in_flight_since_s: Option<f64>,
    /// Seconds of data in the buffer at the last request.
    data_at_last_request_s: f64,
}

/// Remark 4's monitor: the Bellman residual of the learned policy on a
/// rolling window of fresh flight.
#[derive(Debug, Clone, Copy)]
struct Monitor {
    /// Samples of the learned phase are being collected.
    active: bool,
    /// Relative Bellman residual on recent data (NaN: none yet).
    residual: f64,
    /// The last result not yet taken: (request time_us, residual).
    fresh: Option<(u64, f64)>,
    /// Controller time of the last evaluation request, s.
    last_request_s: f64,
}

impl Default for Monitor {
    fn default() -> Self {
        Self {
            active: false,
            residual: f64::NAN,
            fresh: None,
            last_request_s: 0.0,
        }
    }
}

/// The learning outer-loop controller.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    reference: Reference,
    outer: OuterLoop,
    sup: Supervisor,
    buffer: SampleBuffer,
    /// Mass used in (12) and in the applied-control reconstruction, kg. The
    /// configured mass until an estimator feeds `set_mass_estimate_kg`.
    mass_estimate_kg: f64,
    /// Thrust per unit normalised thrust, N (physical: independent of mass).
    newtons_per_norm: f64,
    t0_us: Option<u64>,
    psi_d: f64,
    /// The user's yaw, which psi_d turns toward at [`USER_YAW_RATE_RADPS`]:
    /// a step in psi_d would be a step into the observer (42)-(45), whose
    /// body-rate feed-forward then holds the vehicle short of it.
    psi_target: Option<f64>,
    /// The user's yaw rate, rad/s (ENU): moves `psi_target` on.
    psi_rate: Option<f64>,
    last: Option<LastStep>,
    /// The next update follows a gap in control ([`Controller::resume_after_gap`]).
    gap_pending: bool,
    /// The first update anchors the reference at the vehicle whatever its
    /// `anchor` (a resumed flight: [`Controller::resume`]).
    anchor_here: bool,
    /// When the next solve is due and whether one is out.
    solves: SolveSchedule,
    /// Remark 4's monitor of the learned policy.
    monitor: Monitor,
    cost_rate: f64,
    position_error_m: f64,
    dob: DisturbanceObserver,
    /// The velocity estimate's offset against the position's rate.
    vel_offset: VelocityOffset,
    /// A step whose setpoint [`Controller::control`] has returned and whose
    /// learning bookkeeping ([`Controller::learn_pending`]) is still to do.
    pending: Option<StepData>,
}

impl Controller {
    /// A controller in the `Learning` phase with the configured behaviour policy.
    pub fn new(cfg: &ControllerConfig) -> Result<Self, ControllerError> {
        cfg.validate("controller")?;
        let behaviour = BehaviourPolicy::Linear {
            k_position: cfg.behaviour.k_position_n_per_m,
            k_velocity: cfg.behaviour.k_velocity_n_per_mps,
        };
        let sup = Supervisor::new(
            cfg.supervisor.clone(),
            behaviour,
            cfg.cost.kappa_n,
            cfg.learner.convergence_tolerance,
            cfg.learner.convergence_consecutive,
            true,
        );
        // Room for the whole window at up to 250 Hz.
        let capacity = (cfg.learner.max_window_s * 250.0).ceil() as usize + 16;
        let m = cfg.vehicle.mass_kg;
        Ok(Self {
            reference: Reference::for_controller(cfg),
            outer: OuterLoop::new(
                cfg.outer_loop.observer.delta_s,
                cfg.outer_loop.observer.lambda1,
                cfg.outer_loop.body_rate_feed_forward,
            ),
            sup,
            buffer: SampleBuffer::new(capacity),
            mass_estimate_kg: m,
            newtons_per_norm: m * cfg.vehicle.gravity_mps2 / cfg.vehicle.hover_thrust_norm,
            t0_us: None,
            psi_d: 0.0,
            psi_target: None,
            psi_rate: None,
            last: None,
            gap_pending: false,
            anchor_here: false,
            solves: SolveSchedule::default(),
            cost_rate: 0.0,
            position_error_m: 0.0,
            monitor: Monitor::default(),
            dob: {
                let d = &cfg.outer_loop.disturbance_observer;
                let w = d.bandwidth_radps;
                DisturbanceObserver::per_axis(
                    nalgebra::Vector3::new(w, w, d.vertical_bandwidth_radps.unwrap_or(w)),
                    d.max_force_n,
                )
            },
            vel_offset: VelocityOffset::new(&cfg.velocity_offset),
            pending: None,
            cfg: cfg.clone(),
        })
    }

    /// Restore the policies and the mass estimate from a checkpoint. A
    /// learned policy in use resumes in the `Learned` phase; otherwise
    /// learning starts again from the saved behaviour policy.
    /// The checkpoint must pass [`Checkpoint::validate`] (weights only
    /// checked finite here; the daemon bounds them by its
    /// `failsafe.max_weight_abs`).
    pub fn resume(cfg: &ControllerConfig, cp: &Checkpoint) -> Result<Self, ControllerError> {
        cp.validate(cfg, f64::MAX)
            .map_err(|e| ControllerError::Checkpoint(e.to_string()))?;
        let mut c = Controller::new(cfg)?;
        // The vehicle is wherever the last run left it: a reference metres
        // away would be a step the supervisor falls back from at once
        // (measured with `anchor: absolute`: docs/daemon.md, `records`).
        c.anchor_here = true;
        if cp.fingerprint.as_ref() != Some(&Fingerprint::of(cfg)) {
            // Learned for other parameters: nothing in it is ours; learn afresh.
            return Ok(c);
        }
        c.sup.restore_behaviour(cp.behaviour);
        c.mass_estimate_kg = cp.mass_estimate_kg;
        c.newtons_per_norm = cp.mass_estimate_kg * cfg.vehicle.gravity_mps2 / cp.hover_thrust_norm;
        if let Some(w) = cp.learned {
            if !w.is_finite() {
                return Err(ControllerError::Checkpoint(
                    "learned weights not finite".into(),
                ));
            }
            if matches!(cp.phase, Phase::Learned | Phase::Switching)
                && Self::resume_refusal(cfg, cp).is_none()
            {
                c.sup.restore_learned(w, 0);
                c.sup.drain_events();
            }
        }
        Ok(c)
    }

    /// Why `resume` will not fly the checkpoint's learned policy, if it has
    /// one in use: learned for other parameters (mass, cost, kappa,
    /// behaviour gains: then it starts afresh), or refused by the safety
    /// gate (then it learns again from the saved behaviour policy). The
    /// residual was gated at the switch; it is re-checked when the last
    /// solve is of these weights.
    pub fn resume_refusal(cfg: &ControllerConfig, cp: &Checkpoint) -> Option<String> {
        let w = cp.learned?;
        if !matches!(cp.phase, Phase::Learned | Phase::Switching) {
            return None;
        }
        let fp = Fingerprint::of(cfg);
        match &cp.fingerprint {
            None => return Some("checkpoint has no parameter fingerprint".into()),
            Some(f) if *f != fp => {
                return Some(format!(
                    "learned for other parameters (checkpoint {f:?}, config {fp:?})"
                ))
            }
            Some(_) => {}
        }
        let residual_rel = cp
            .last_solution
            .filter(|s| s.weights == w)
            .map(|s| s.residual_rel)
            .unwrap_or([0.0; 3]);
        let sol = Solution {
            weights: w,
            iterations: 0,
            policy_converged: true,
            residual_rel,
            condition: [1.0; 3],
            rows: 0,
        };
        crate::supervisor::safety_gate(&sol, &cp.behaviour, &cfg.supervisor, cfg.cost.kappa_n)
            .err()
            .map(|e| format!("safety gate: {e:?}"))
    }

    /// Serialisable state worth keeping across a restart.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            version: CHECKPOINT_VERSION,
            phase: self.sup.phase(),
            behaviour: *self.sup.behaviour(),
            learned: self.sup.learned().copied(),
            last_solution: self.sup.last_solution().copied(),
            mass_estimate_kg: self.mass_estimate_kg,
            hover_thrust_norm: self.hover_thrust_norm(),
            fingerprint: Some(Fingerprint::of(&self.cfg)),
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Set the vehicle's hover thrust (PX4 MPC_THR_HOVER, ArduPilot
    /// MOT_THST_HOVER), which is tuned for its nominal mass: the configured
    /// `vehicle.mass_kg`, not the current estimate (after `--resume` or a
    /// payload step the estimate differs, and anchoring to it would scale
    /// the thrust slope by the payload ratio). Fixes the physical
    /// newtons-per-unit-thrust slope.
    pub fn set_hover_thrust_norm(&mut self, hover_thrust_norm: f64) {
        if hover_thrust_norm > 0.0 && hover_thrust_norm < 1.0 {
            self.newtons_per_norm =
                self.cfg.vehicle.mass_kg * self.cfg.vehicle.gravity_mps2 / hover_thrust_norm;
        }
    }

    /// Hover thrust at the current mass estimate, 0..1
    /// (thrust_norm = hover_thrust_norm * u_f / (m_hat g)).
    pub fn hover_thrust_norm(&self) -> f64 {
        self.mass_estimate_kg * self.cfg.vehicle.gravity_mps2 / self.newtons_per_norm
    }

    /// Feed the mass used in (12) and in the applied-control reconstruction
    /// (from the online mass / hover-thrust estimator), kg. Ignored unless
    /// finite and positive.
    pub fn set_mass_estimate_kg(&mut self, mass_kg: f64) {
        if mass_kg.is_finite() && mass_kg > 0.0 {
            self.mass_estimate_kg = mass_kg;
        }
    }

    /// The mass used in (12), kg.
    pub fn mass_estimate_kg(&self) -> f64 {
        self.mass_estimate_kg
    }

    /// Current supervisor phase.
    pub fn phase(&self) -> Phase {
        self.sup.phase()
    }

    /// The supervisor (read-only).
    pub fn supervisor(&self) -> &Supervisor {
        &self.sup
    }

    /// The learning data buffer (read-only).
    pub fn buffer(&self) -> &SampleBuffer {
        &self.buffer
    }

    /// Controller time of a vehicle time, s since the first update.
    pub fn time_s(&self, time_us: u64) -> f64 {
        match self.t0_us {
            Some(t0) => (time_us.saturating_sub(t0)) as f64 * 1e-6,
            None => 0.0,
        }
    }

    /// Remark 4 re-learning: the current learned policy becomes the
    /// behaviour policy, the data are cleared, probing is turned on and
    /// Algorithm 1 runs again (gate and switch included).
    pub fn request_relearn(&mut self, reason: &str, now_us: u64) {
        self.learn_pending();
        let t = self.time_s(now_us);
        let on = self.reference.relearn(t);
        self.sup.request_relearn(reason, now_us);
        // With a user's reference, say which one the re-learning flies.
        let text = match on {
            Some(crate::config::RelearnOn::Manoeuvre) => "re-learning on the learning manoeuvre",
            Some(crate::config::RelearnOn::UserReference) => "re-learning on the user's reference",
            None => "",
        };
        if !text.is_empty() {
            self.sup.push_event(ControllerEvent::ReferenceChanged {
                time_us: now_us,
                text: text.into(),
            });
        }
        self.buffer.clear();
        self.solves = SolveSchedule::default();
        self.monitor = Monitor::default();
        if let Some(l) = self.last.as_mut() {
            l.recorded = false;
        }
    }

    /// Learning data of one vehicle only: while learning, the window starts
    /// again from now (the mass in (12) moved: the samples so far were
    /// flown with another). Nothing happens in another phase.
    pub fn restart_learning_window(&mut self, reason: &str, now_us: u64) {
        if self.sup.restart_window(reason, now_us) {
            self.buffer.clear();
            self.solves = SolveSchedule::default();
            if let Some(l) = self.last.as_mut() {
                l.recorded = false;
            }
        }
    }

    /// Control resumes after a gap (the link was lost and came back, or the
    /// pilot flew the vehicle): the next update continues the reference
    /// where it stopped (its clock does not run during the gap), translated
    /// so that it starts at the vehicle's position, and no learning interval
    /// spans the gap. The policy, the learning phase and the data are kept.
    pub fn resume_after_gap(&mut self) {
        self.gap_pending = true;
    }

    /// Events since the last call (phase changes, solves, switches,
    /// fallbacks, re-learning), each with its vehicle time.
    pub fn drain_events(&mut self) -> Vec<ControllerEvent> {
        self.sup.drain_events()
    }

    /// The regression parameters this controller's solves use.
    pub fn learn_params(&self) -> LearnParams {
        let l = &self.cfg.learner;
        LearnParams {
            kappa_n: self.cfg.cost.kappa_n,
            q_position: self.cfg.cost.q_position,
            q_velocity: self.cfg.cost.q_velocity,
            r: self.cfg.cost.r,
            interval_s: l.interval_s,
            max_condition: l.max_condition,
            max_policy_iterations: l.max_policy_iterations,
            policy_tolerance: l.policy_tolerance,
            min_rows: ((l.min_data_s / l.interval_s).floor() as usize)
                .saturating_sub(1)
                .max(8),
            gamma_critic: l.gradient.gamma_critic,
            gamma_actor: l.gradient.gamma_actor,
            total_force: l.applied_control == AppliedControl::TotalForce,
            intercept: l.intercept,
        }
    }

    /// A solve job when one is due (at most one in flight).
    pub fn take_solve_request(&mut self) -> Option<SolveRequest> {
        let evaluate = match self.sup.phase() {
            Phase::Learning => None,
            // Without excitation the residual is undetermined (O(1) in
            // steady flight): no monitoring then, so no false evidence.
            Phase::Learned if self.monitor.active && self.monitor_excited() => {
                self.sup.learned().copied()
            }
            _ => return None,
        };
        if !self.solves.due || self.solves.in_flight_since_s.is_some() {
            return None;
        }
        if evaluate.is_some() {
            self.monitor.last_request_s = self.last.map(|l| l.t_s).unwrap_or(0.0);
        }
        let last = self.last?;
        self.solves.due = false;
        self.solves.in_flight_since_s = Some(last.t_s);
        self.solves.data_at_last_request_s = self.buffer.span_s();
        let mut samples = self.buffer.samples().to_vec();
        if self.cfg.learner.applied_control == AppliedControl::TotalForce {
            // The total force is the vehicle's mass times v~': its best
            // estimate is the newest, not the one each sample was flown
            // with. After the take-over with a guessed mass the estimate
            // settles over seconds (0.842 -> 0.803 kg for a 0.8 kg vehicle
            // configured as 1.0), and the early samples' forces, scaled by
            // the lagging estimate, bent the vertical policy 4.8 % off.
            // (The observer gives the smoother's force the true net force,
            // so it is divided by this mass too.)
            for s in &mut samples {
                s.mass_kg = self.mass_estimate_kg;
            }
        }
        Some(SolveRequest {
            generation: self.sup.generation(),
            time_us: last.time_us,
            method: self.cfg.learner.method,
            params: self.learn_params(),
            initial_actor: self.sup.behaviour().as_actor(self.cfg.cost.kappa_n),
            samples,
            smoother: self.cfg.learner.smoother.enabled.then_some(SmootherParams {
                position_noise_m: self.cfg.learner.smoother.position_noise_m,
                velocity_noise_mps: self.cfg.learner.smoother.velocity_noise_mps,
                residual_accel_psd: self.cfg.learner.smoother.residual_accel_psd,
            }),
            evaluate,
        })
    }

    /// Bring a solve result back. Stale results are ignored. True when its
    /// weights were taken as this learning episode's newest solve (a
    /// learning solve of the current generation, while learning).
    pub fn apply_solve(&mut self, result: SolveResult) -> bool {
        if result.generation == self.sup.generation() {
            self.solves.in_flight_since_s = None;
        }
        if result.evaluation {
            if result.generation == self.sup.generation() && self.sup.phase() == Phase::Learned {
                if let Ok(sol) = &result.outcome {
                    self.monitor.residual = sol.residual_rel.iter().cloned().fold(0.0, f64::max);
                    self.monitor.fresh = Some((result.time_us, self.monitor.residual));
                }
            }
            return false;
        }
        let (now_us, now_s) = self
            .last
            .map(|l| (l.time_us, l.t_s))
            .unwrap_or((result.time_us, 0.0));
        let solved = result.outcome.is_ok();
        let taken = self.sup.on_solve(
            result.generation,
            result.outcome.map_err(|e| e.to_string()),
            now_s,
            now_us,
        );
        taken && solved
    }

    /// The learned phase flies with monitoring excitation.
    fn monitor_excited(&self) -> bool {
        let p = &self.cfg.probing;
        p.enabled && p.monitor_fraction > 0.0 && p.amplitude_n.iter().any(|a| *a > 0.0)
    }

    /// The monitor's newest result, once: (vehicle time of its data, us;
    /// largest relative Bellman residual over the axes of the learned
    /// weights on the last `monitor_window_s` of flight). For the
    /// change detector's Bellman test (Remark 4).
    pub fn take_monitor_residual(&mut self) -> Option<(u64, f64)> {
        self.monitor.fresh.take()
    }

    /// A snapshot for telemetry.
    pub fn telemetry(&self) -> Telemetry {
        let kappa = self.cfg.cost.kappa_n;
        let weights = match (self.sup.learned(), self.sup.last_solution()) {
            (Some(w), _) => *w,
            (None, Some(s)) => s.weights,
            (None, None) => Weights {
                critic: [0.0; 9],
                actor: self.sup.behaviour().as_actor(kappa),
            },
        };
        let residual = match self.sup.phase() {
            Phase::Learned => self.monitor.residual,
            _ => self
                .sup
                .last_solution()
                .map(|s| s.residual_rel.iter().cloned().fold(0.0, f64::max))
                .unwrap_or(f64::NAN),
        };
        Telemetry {
            time_us: self.last.map(|l| l.time_us).unwrap_or(0),
            phase: self.sup.phase(),
            iteration: self.sup.last_solution().map(|s| s.iterations).unwrap_or(0),
            solves: self.sup.solves(),
            bellman_residual: residual,
            cost_rate: self.cost_rate,
            mass_estimate_kg: self.mass_estimate_kg,
            hover_thrust_norm: self.hover_thrust_norm(),
            weights: weights.to_vec24(),
            data_s: self.buffer.span_s(),
            position_error_m: self.position_error_m,
            u_c_enu_n: self
                .last
                .map(|l| [l.u_c.x, l.u_c.y, l.u_c.z])
                .unwrap_or([0.0; 3]),
            u_cmd_enu_n: self
                .last
                .map(|l| [l.u_cmd.x, l.u_cmd.y, l.u_cmd.z])
                .unwrap_or([0.0; 3]),
            generation: self.sup.generation(),
        }
    }

    /// A valid state while the controller does not fly (hold, waiting for
    /// the take-over): only the velocity-offset filter learns from it, so
    /// the offset is known when control starts.
    pub fn observe_state(&mut self, s: &VehicleState) {
        if s.is_finite() {
            let pos = frames::enu_from_ned(&s.pos_ned_m);
            let vel = frames::enu_from_ned(&s.vel_ned_mps);
            self.vel_offset.correct(s.time_us, &pos, &vel);
        }
    }

    /// The estimated offset of the vehicle's velocity estimate against the
    /// rate of its position estimate (ENU, m/s); None when not estimated
    /// (`velocity_offset.enabled` off).
    pub fn velocity_offset_enu_mps(&self) -> Option<Vector3<f64>> {
        self.vel_offset.offset_mps()
    }

    fn hold_setpoint(&self, time_us: u64) -> AttitudeSetpoint {
        match self.last {
            Some(l) => AttitudeSetpoint {
                time_boot_ms: (time_us / 1000) as u32,
                ..l.setpoint
            },
            None => AttitudeSetpoint {
                time_boot_ms: (time_us / 1000) as u32,
                q_ned_frd: UnitQuaternion::identity(),
                body_rates_frd_radps: Vector3::zeros(),
                thrust_norm: self.hover_thrust_norm(),
            },
        }
    }

    /// One control step: state in (NED/FRD), setpoint out (NED/FRD), and
    /// the step's learning bookkeeping. [`Controller::control`] and
    /// [`Controller::learn_pending`] are the same in two halves.
    pub fn update(&mut self, s: &VehicleState) -> AttitudeSetpoint {
        let sp = self.update_inner(s, None);
        self.learn_pending();
        sp
    }

    /// The setpoint of one control step, alone: the step's sample, the
    /// monitor's window and the tracking check wait for
    /// [`Controller::learn_pending`], so that a caller can send the setpoint
    /// first (the daemon's control path). Call it before anything else asks
    /// the controller about learning; the next step calls it if nobody did.
    pub fn control(&mut self, s: &VehicleState) -> AttitudeSetpoint {
        self.update_inner(s, None)
    }

    /// The learning bookkeeping of the step [`Controller::control`] left:
    /// its sample into the buffer (and a solve scheduled), the tracking
    /// check and the stage cost. Nothing when there is none.
    pub fn learn_pending(&mut self) {
        let Some(d) = self.pending.take() else {
            return;
        };
        let recorded = self.record_sample(&d);
        self.supervise(&d);
        if let Some(l) = self.last.as_mut() {
            l.recorded = recorded;
        }
    }

    /// A control step with an external policy in place of the supervisor's
    /// (used by `compare` to fly the PX4-default cascade through the same
    /// reference, outer loop and frame conversions). No learning data are
    /// recorded. The policy gets (xi, reference, dt) and returns u_c (ENU, N).
    pub fn update_with_policy(
        &mut self,
        s: &VehicleState,
        policy: &mut ExternalPolicy<'_>,
    ) -> AttitudeSetpoint {
        let sp = self.update_inner(s, Some(policy));
        self.learn_pending();
        sp
    }

    /// Fly a fixed policy from now on (no probing, no learning): the
    /// supervisor enters `Behaviour` with `policy` as behaviour policy.
    pub fn set_fixed_policy(&mut self, policy: BehaviourPolicy, now_us: u64) {
        self.sup.fly_fixed(policy, now_us);
        self.solves.due = false;
        self.solves.in_flight_since_s = None;
    }

    /// A user's target (`reference.kind: external`) at vehicle time
    /// `time_us`: followed through the shaper once the learned policy flies,
    /// kept until then.
    pub fn set_reference_target(&mut self, target: Target, time_us: u64) {
        let t = self.time_s(time_us);
        self.reference.set_target(target, t);
    }

    /// The user's yaw (`reference.kind: external`), psi of (13) in ENU
    /// (0 east, counter-clockwise), rad. Taken once the user's reference
    /// flies; before, the configured yaw.
    pub fn set_yaw_target(&mut self, psi_enu_rad: f64) {
        if self.reference.is_user() && psi_enu_rad.is_finite() {
            self.psi_target = Some(psi_enu_rad);
            self.psi_rate = None;
        }
    }

    /// The user's yaw rate (a setpoint without a yaw), ENU rad/s
    /// (counter-clockwise): the yaw target turns at it (at most
    /// [`USER_YAW_RATE_RADPS`]) until a yaw, another rate or a hold.
    pub fn set_yaw_rate_target(&mut self, rate_enu_radps: f64) {
        if self.reference.is_user() && rate_enu_radps.is_finite() {
            let r = rate_enu_radps.clamp(-USER_YAW_RATE_RADPS, USER_YAW_RATE_RADPS);
            self.psi_rate = Some(r);
        }
    }

    /// The user's stream stopped: brake the reference to a stop and hold.
    pub fn hold_reference(&mut self) {
        self.psi_rate = None;
        self.reference.hold();
    }

    /// The reference itself (what it follows, its limits, whose it is).
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The reference at a vehicle time (after the first update fixed its
    /// origin), ENU.
    pub fn reference_at(&self, time_us: u64) -> RefSample {
        self.reference.sample(self.time_s(time_us))
    }

    fn update_inner(
        &mut self,
        s: &VehicleState,
        mut external: Option<&mut ExternalPolicy<'_>>,
    ) -> AttitudeSetpoint {
        // The last step's bookkeeping, if its caller left it.
        self.learn_pending();
        if !s.is_finite() || self.last.map(|l| s.time_us < l.time_us).unwrap_or(false) {
            self.sup
                .push_event(ControllerEvent::InvalidState { time_us: s.time_us });
            return self.hold_setpoint(s.time_us);
        }
        let g = self.cfg.vehicle.gravity_mps2;
        let kappa = self.cfg.cost.kappa_n;
        let m = self.mass_estimate_kg;
        let pos = frames::enu_from_ned(&s.pos_ned_m);
        let vel = self
            .vel_offset
            .correct(s.time_us, &pos, &frames::enu_from_ned(&s.vel_ned_mps));
        let q = frames::q_enu_flu_from_ned_frd(&s.q_ned_frd);
        self.anchor_clock(&pos, &q, s.time_us);
        let t = self.time_s(s.time_us);
        let dt = self.last.map(|l| t - l.t_s).unwrap_or(0.0);
        if let Some(rate) = self.psi_rate {
            self.psi_target = Some(self.psi_target.unwrap_or(self.psi_d) + rate * dt.max(0.0));
        }
        if let Some(target) = self.psi_target {
            let err = (target - self.psi_d + std::f64::consts::PI)
                .rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            let step = USER_YAW_RATE_RADPS * dt.max(0.0);
            self.psi_d += err.clamp(-step, step);
        }
        // `kind: external`: the user's targets once the learned policy flies.
        if self.sup.phase() == Phase::Learned {
            self.reference.hand_over(t);
        }
        self.reference.advance(t);
        let r = self.reference.sample(t);
        let xi = outer_loop::error_state(&pos, &vel, &r);
        let b3 = frames::body_z_in_world(&q);
        // d(b3)/dt = R (omega x e3), omega measured (FLU).
        let omega_flu = frames::flu_from_frd(&s.omega_frd_radps);
        let b3_dot = q * omega_flu.cross(&Vector3::z());

        // The thrust that acted up to now, and the applied control just
        // before this sample.
        let lag = self.cfg.vehicle.thrust.time_constant_s;
        let thrust_before = self.thrust_before(dt, m * g);

        // Policy.
        let probe = self.probe_force(s.airborne, t);
        let u = match external.as_mut() {
            Some(f) => f(&xi, &r, dt),
            None => self.sup.control(&xi, &probe, t, s.time_us),
        };
        let u = outer_loop::saturate(&u, kappa);
        // External-force estimate over the step that just ended, then the
        // command that cancels it (the sum stays within kappa).
        let f_left = b3 * thrust_before - Vector3::new(0.0, 0.0, m * g);
        let (d_prev, d_hat) = self.disturbance(&vel, &f_left, m, dt, external.is_some());
        let u_cmd = outer_loop::saturate(&(u - d_hat), kappa);
        let out = self
            .outer
            .compute(&u_cmd, &r.acc_enu_mps2, self.psi_d, m, g, dt);
        let thrust_after = if lag > 0.0 {
            thrust_before
        } else {
            out.thrust_n
        };
        // The virtual control credited to the policy: what the thrust did,
        // plus the disturbance estimate that was cancelled over that step.
        let recon = |thrust: f64, d: &Vector3<f64>| {
            let u = outer_loop::applied_control(thrust, &b3, &r.acc_enu_mps2, m, g) + d;
            [u.x, u.y, u.z]
        };
        let u_left_applied = recon(thrust_before, &d_prev);
        let u_right_applied = recon(thrust_after, &d_hat);

        let step = StepData {
            t,
            dt,
            time_us: s.time_us,
            airborne: s.airborne,
            external: external.is_some(),
            xi,
            u,
            b3,
            b3_dot,
            thrust_before,
            thrust_cmd_n: out.thrust_n,
            u_left_applied,
            u_right_applied,
            mass_kg: m,
            prev: self.last,
        };
        let sp = self.finish_step(&step, &out, thrust_after, d_hat, u_cmd);
        self.pending = Some(step);
        sp
    }

    /// The setpoint of this step, and what the next step needs of it
    /// (whether it was recorded is set by [`Controller::learn_pending`]).
    fn finish_step(
        &mut self,
        d: &StepData,
        out: &outer_loop::OuterOutput,
        thrust_after: f64,
        d_hat: Vector3<f64>,
        u_cmd: Vector3<f64>,
    ) -> AttitudeSetpoint {
        let g = self.cfg.vehicle.gravity_mps2;
        let sp = AttitudeSetpoint {
            time_boot_ms: (d.time_us / 1000) as u32,
            q_ned_frd: frames::q_ned_frd_from_enu_flu(&out.q_enu_flu),
            body_rates_frd_radps: frames::frd_from_flu(&out.body_rates_flu_radps),
            thrust_norm: (out.thrust_n / self.newtons_per_norm).clamp(0.0, 1.0),
        };
        self.last = Some(LastStep {
            time_us: d.time_us,
            t_s: d.t,
            thrust_cmd_n: out.thrust_n,
            thrust_est_n: d.thrust_before,
            u_c: d.u,
            d_hat_n: d_hat,
            u_cmd,
            f_net_right_n: d.b3 * thrust_after - Vector3::new(0.0, 0.0, d.mass_kg * g),
            recorded: false,
            setpoint: sp,
        });
        sp
    }

    /// The controller's clock and the reference's anchor: at the first
    /// state (anchored at the vehicle, or where configured), and after a gap
    /// in control (the reference's clock stops over it and moves to the
    /// vehicle; no interval spans it).
    fn anchor_clock(&mut self, pos: &Vector3<f64>, q: &UnitQuaternion<f64>, time_us: u64) {
        let gap = std::mem::take(&mut self.gap_pending);
        if let (true, Some(t0), Some(l)) = (gap, self.t0_us, self.last.as_mut()) {
            // The reference's clock stops over the gap: this update is at
            // the time of the last one (dt = 0), not recorded as contiguous.
            self.t0_us = Some(t0 + time_us.saturating_sub(l.time_us));
            l.recorded = false;
            let t_now = self.time_s(time_us);
            self.reference.anchor_at_time(pos, t_now);
        }
        if self.t0_us.is_none() {
            self.t0_us = Some(time_us);
            if std::mem::take(&mut self.anchor_here) {
                self.reference.anchor_at_time(pos, 0.0);
            } else {
                self.reference.anchor_at(pos);
            }
            self.psi_d = match self.cfg.outer_loop.yaw {
                YawConfig::Fixed { psi_enu_rad } => psi_enu_rad,
                YawConfig::HoldInitial => outer_loop::psi_xyz(q),
            };
        }
    }

    /// The thrust that acted up to now (N): the last command through the
    /// configured lag, or `hover_n` before the first step.
    fn thrust_before(&self, dt: f64, hover_n: f64) -> f64 {
        match self.last {
            Some(l) => {
                self.cfg
                    .vehicle
                    .thrust
                    .lag(l.thrust_est_n, l.thrust_cmd_n, dt)
                    .0
            }
            None => hover_n,
        }
    }

    /// The probing force of this step (N): none on the ground, a little
    /// while the learned policy flies (Remark 4's monitor), full while learning.
    fn probe_force(&self, airborne: bool, t: f64) -> [f64; 3] {
        if !airborne {
            [0.0; 3]
        } else if self.sup.phase() == Phase::Learned {
            // Remark 4's monitor: a little excitation keeps the Bellman
            // residual of the learned weights determined.
            probing_noise(&self.cfg.probing, t).map(|p| p * self.cfg.probing.monitor_fraction)
        } else {
            probing_noise(&self.cfg.probing, t)
        }
    }

    /// The external-force estimate over the step that just ended, and the
    /// one to cancel now (N): `(previous, now)`. Not cancelled under an
    /// external policy (evaluation flights).
    fn disturbance(
        &mut self,
        vel: &Vector3<f64>,
        f_left: &Vector3<f64>,
        m: f64,
        dt: f64,
        external: bool,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let d_prev = self.last.map(|l| l.d_hat_n).unwrap_or_else(Vector3::zeros);
        let d_hat = if self.cfg.outer_loop.disturbance_observer.enabled {
            let f_right = self.last.map(|l| l.f_net_right_n).unwrap_or(*f_left);
            self.dob.step(vel, &(0.5 * (f_left + f_right)), m, dt);
            if external {
                Vector3::zeros()
            } else {
                self.dob.estimate_n()
            }
        } else {
            Vector3::zeros()
        };
        (d_prev, d_hat)
    }

    /// This step's sample into the learning buffer (while learning, or the
    /// monitor's rolling window once the learned policy flies), and whether
    /// a solve is due; returns whether it was recorded.
    fn record_sample(&mut self, d: &StepData) -> bool {
        let t = d.t;
        // Monitoring (Remark 4): once the learned policy flies, keep a rolling
        // window of samples for the Bellman-residual evaluation.
        if self.sup.phase() == Phase::Learned && !self.monitor.active && !d.external {
            self.buffer.clear();
            self.monitor.active = true;
            self.monitor.last_request_s = t;
        }
        let monitor = self.monitor.active && self.sup.phase() == Phase::Learned;
        let recorded = (self.sup.collecting() || monitor) && d.airborne && !d.external;
        if recorded {
            let (u_left, u_right, du_left, du_right) = self.applied_control(d);
            let contiguous = d.prev.map(|l| l.recorded).unwrap_or(false)
                && d.dt > 0.0
                && d.dt <= MAX_SAMPLE_GAP_S;
            self.buffer.push(Sample {
                t_s: t,
                xi: d.xi,
                u_left_n: u_left,
                u_right_n: u_right,
                du_left_nps: du_left,
                du_right_nps: du_right,
                mass_kg: d.mass_kg,
                contiguous,
            });
            self.schedule_solve(monitor, t, d.time_us);
        }
        if let Some(since) = self.solves.in_flight_since_s {
            if t - since > SOLVE_TIMEOUT_S {
                self.solves.in_flight_since_s = None;
            }
        }
        recorded
    }

    /// The applied control at the interval's two ends and its time
    /// derivative there (`learner.applied_control`): the force the thrust
    /// model says acted, or the commanded virtual control.
    fn applied_control(&self, d: &StepData) -> ([f64; 3], [f64; 3], [f64; 3], [f64; 3]) {
        let lag = self.cfg.vehicle.thrust.time_constant_s;
        match self.cfg.learner.applied_control {
            AppliedControl::MeasuredAttitude | AppliedControl::TotalForce => {
                let after = if lag > 0.0 {
                    d.thrust_before
                } else {
                    d.thrust_cmd_n
                };
                // du/dt = f' b3 + f b3' (f' from the lag model; the
                // reference jerk is neglected).
                let (fdot_l, fdot_r) = match d.prev {
                    Some(l) if lag > 0.0 => (
                        (l.thrust_cmd_n - d.thrust_before) / lag,
                        (d.thrust_cmd_n - d.thrust_before) / lag,
                    ),
                    _ => (0.0, 0.0),
                };
                let dl = d.b3 * fdot_l + d.b3_dot * d.thrust_before;
                let dr = d.b3 * fdot_r + d.b3_dot * after;
                (
                    d.u_left_applied,
                    d.u_right_applied,
                    [dl.x, dl.y, dl.z],
                    [dr.x, dr.y, dr.z],
                )
            }
            AppliedControl::Commanded => {
                let u = d.u;
                let prev = d.prev.map(|l| l.u_c).unwrap_or(u);
                (
                    [prev.x, prev.y, prev.z],
                    [u.x, u.y, u.z],
                    [0.0; 3],
                    [0.0; 3],
                )
            }
        }
    }

    /// After a sample: the monitor's window trimmed and its solve every
    /// `solve_every_s`; while learning, a solve once `min_data_s` and every
    /// `solve_every_s` of new data, or the window exhausted.
    fn schedule_solve(&mut self, monitor: bool, t: f64, time_us: u64) {
        let span = self.buffer.span_s();
        let l = &self.cfg.learner;
        if monitor {
            let w = self.cfg.supervisor.monitor_window_s;
            self.buffer.keep_last_s(w);
            if self.buffer.span_s() >= 0.8 * w
                && t - self.monitor.last_request_s >= l.solve_every_s - 1e-9
            {
                self.solves.due = true;
            }
        } else if span >= l.max_window_s || self.buffer.len() >= self.buffer_capacity() {
            self.sup.window_exhausted(time_us);
        } else if span >= l.min_data_s
            && span - self.solves.data_at_last_request_s >= l.solve_every_s - 1e-9
        {
            self.solves.due = true;
        }
    }

    /// The tracking check and the stage cost of this step, for the
    /// supervisor and the telemetry.
    fn supervise(&mut self, d: &StepData) {
        let (xi, u) = (&d.xi, &d.u);
        let kappa = self.cfg.cost.kappa_n;
        let perr = Vector3::new(xi[0], xi[1], xi[2]).norm();
        self.position_error_m = perr;
        if d.airborne {
            self.sup.check_tracking(perr, d.time_us);
            if self.sup.retry_if_due(d.time_us) {
                self.buffer.clear();
                self.solves = SolveSchedule::default();
            }
        }
        let cfgc = &self.cfg.cost;
        self.cost_rate = stage_cost(
            xi,
            &[u.x, u.y, u.z],
            cfgc.q_position,
            cfgc.q_velocity,
            kappa,
            cfgc.r,
        );
    }

    fn buffer_capacity(&self) -> usize {
        (self.cfg.learner.max_window_s * 250.0).ceil() as usize + 16
    }
}
