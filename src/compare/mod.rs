//! The evaluation behind `irl-pilot compare`: the daemon's [`Pilot`]
//! learns against the bundled `irl-sitl` vehicle in-process (`flight`: the
//! sans-IO PX4 endpoint, the simulated clock, no sockets); then from the
//! same post-learning state and the same fresh initial error the bare
//! controller flies four fixed policies on the plant (`plant`) - behaviour,
//! learned, the closed-form LQR optimum and a PX4-default cascade - and
//! their costs (14) are compared.
//!
//! This is a tool, not part of the control path: with `demo` and `bench`
//! it is where the library uses the SITL crate.
//!
//! [`Pilot`]: crate::pilot::Pilot

mod flight;
mod plant;

pub use flight::PilotFlight;
pub use plant::{
    evaluate, measurement_to_state, plant_steps_per_update, setpoint_to_target, step_closed_loop,
    EvalPolicy,
};

use std::path::Path;

use irl_sitl::{Scenario, Sim};
use serde::{Deserialize, Serialize};

use crate::config::{Config, HoverThrustSource};
use crate::controller::{Controller, ControllerError, Phase};
use crate::irl::{gradient, regression, Weights};
use crate::learner::Learner;
use crate::lqr;
use crate::px4_cascade::Px4Gains;
use crate::record::EventKind;
use crate::supervisor::BehaviourPolicy;
use irl_core::config::{ControllerConfig, LearnerMethod};

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// Controller construction failed.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// The configuration file is invalid.
    #[error(transparent)]
    Config(#[from] irl_core::config::ConfigError),
    /// The scenario file is invalid.
    #[error("scenario: {0}")]
    Scenario(String),
    /// Bad options.
    #[error("invalid option: {0}")]
    Options(String),
    /// The in-process flight did not reach the learning controller, or
    /// ended before learning did.
    #[error("flight: {0}")]
    Flight(String),
    /// Writing the summary failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// Path.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
}

/// Options of the evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompareOptions {
    /// State (and setpoint) rate, Hz.
    pub state_rate_hz: f64,
    /// Fresh initial error on each axis, m (north, east and up).
    pub initial_error_m: f64,
    /// Length of each evaluation flight, s.
    pub eval_duration_s: f64,
    /// Give up learning after this much flight, s.
    pub max_learning_s: f64,
    /// Seed of the SITL's noise and gusts.
    pub seed: u64,
    /// Also fly a behaviour + probing flight of this length and run least
    /// squares and the gradient law (39) on the same samples, s (None = skip).
    pub gradient_window_s: Option<f64>,
    /// Use noise-free measurements (the SITL's truth) instead of noisy ones.
    pub truth_measurements: bool,
}

impl Default for CompareOptions {
    fn default() -> Self {
        Self {
            state_rate_hz: 50.0,
            initial_error_m: 0.5,
            eval_duration_s: 20.0,
            max_learning_s: 100.0,
            seed: 1,
            gradient_window_s: None,
            truth_measurements: false,
        }
    }
}

/// What learning produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LearnedSummary {
    /// Actor weights per axis (x, y, z) on [p, v, p^2, p v, v^2].
    pub actor: [[f64; 5]; 3],
    /// Critic weights (54).
    pub critic: [f64; 9],
    /// Flight time at convergence, s (None if it never converged).
    pub converged_at_s: Option<f64>,
    /// Flight time at the completed switch, s.
    pub switched_at_s: Option<f64>,
    /// Policy iterations of the final solve.
    pub iterations: usize,
    /// Solves performed.
    pub solves: usize,
    /// Largest relative Bellman residual of the final solve.
    pub residual: f64,
    /// Largest relative deviation of an actor linear weight from the optimum.
    pub actor_max_rel_error: f64,
    /// Largest absolute quadratic actor weight.
    pub actor_max_quadratic: f64,
    /// Largest relative deviation of a critic weight from the optimum.
    pub critic_max_rel_error: f64,
}

/// The closed-form optimum.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OptimalSummary {
    /// Actor weights per axis.
    pub actor: [[f64; 5]; 3],
    /// Critic weights (54).
    pub critic: [f64; 9],
    /// Gains [K1, K2].
    pub gains: [f64; 2],
}

/// Costs (14) of the four policies over the evaluation flight.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Costs {
    /// u_c = -k_p p~ - k_v v~.
    pub behaviour: f64,
    /// The learned actor.
    pub learned: f64,
    /// The closed-form LQR optimum.
    pub optimal: f64,
    /// PX4-default cascade.
    pub px4_default: f64,
}

/// One policy's evaluation flight.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct PolicyEval {
    /// Cost (14) integrated over the flight (truth state, commanded u_c).
    pub cost: f64,
    /// RMS position error, m.
    pub rmse_m: f64,
    /// Largest position error after the first second, m.
    pub max_error_after_1s_m: f64,
}

/// Least squares and the gradient law on the same samples.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GradientComparison {
    /// Seconds of behaviour + probing data.
    pub window_s: f64,
    /// Least-squares weights (24, paper order).
    pub least_squares: [f64; 24],
    /// Gradient-law weights (24).
    pub gradient: [f64; 24],
    /// Largest relative actor linear-weight error, least squares.
    pub least_squares_actor_max_rel_error: f64,
    /// Largest relative actor linear-weight error, gradient law.
    pub gradient_actor_max_rel_error: f64,
    /// Fraction of the way from the initial actor to the optimum the
    /// gradient law moved the velocity gains (mean over axes; 1 = arrived).
    pub gradient_progress: f64,
    /// Solve time for least squares, ms.
    pub least_squares_ms: f64,
    /// Solve time for the gradient law, ms.
    pub gradient_ms: f64,
}

/// Everything `compare` reports; written as `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompareReport {
    /// Scenario name.
    pub scenario: String,
    /// Options used.
    pub options: CompareOptions,
    /// Learned weights and timing.
    pub learned: LearnedSummary,
    /// Closed-form optimum.
    pub optimal: OptimalSummary,
    /// Cost per policy.
    pub cost: Costs,
    /// Cost ratio to the optimum per policy.
    pub ratio: Costs,
    /// RMS tracking error per policy, m.
    pub rmse_m: Costs,
    /// Least squares vs gradient law, if requested.
    pub gradient_vs_least_squares: Option<GradientComparison>,
}

/// Outcome of a learning flight.
#[derive(Debug, Clone)]
pub struct LearnRun {
    /// The plant at the end, at the instant the next state is due.
    pub sim: Sim,
    /// The learner at the end, with everything it learned.
    pub learner: Learner,
    /// Flight under the learning controller when learning ended (switched
    /// or gave up), s.
    pub end_s: f64,
    /// The flight log's events (vehicle time s, kind), in order.
    pub events: Vec<(f64, EventKind)>,
}

/// The daemon's configuration for an in-process flight of `cfg`: state
/// streams at the evaluation's rate, a mission that never ends first, the
/// hover thrust read from the vehicle (MPC_THR_HOVER), no flight log, and
/// no online mass estimate: `compare` measures learning against the closed
/// form at the configured mass, the mass in use throughout (the estimator
/// and re-learning are the payload tests' subject; with it on, the noisy
/// `realistic` flights end with a mass estimate 0.4-1% off and the weights
/// learned on a moving mass 1-1.5% off their optimum).
pub fn flight_config(cfg: &ControllerConfig, opts: &CompareOptions) -> Config {
    let mut c = Config {
        controller: cfg.clone(),
        ..Config::default()
    };
    c.controller.mass_estimator.enabled = false;
    c.link.stream_rate_hz = opts.state_rate_hz;
    c.mission.duration_s = 86_400.0;
    c.mission.hover_thrust = HoverThrustSource::Vehicle;
    c.records.flight_log = false;
    c
}

/// The scenario the flight flies: noise-free when the options ask for the
/// SITL's truth.
fn plant_scenario(scenario: &Scenario, opts: &CompareOptions) -> Scenario {
    let mut sc = scenario.clone();
    if opts.truth_measurements {
        sc.noise = Default::default();
    }
    sc
}

/// Flies the daemon's pilot until `done(status)` once the learning
/// controller has the vehicle; the plant is then advanced to the instant of
/// the next state (where a bare-controller flight takes over).
fn fly_pilot(
    cfg: &ControllerConfig,
    scenario: &Scenario,
    opts: &CompareOptions,
    mut done: impl FnMut(&crate::pilot::Status) -> bool,
) -> Result<PilotFlight, CompareError> {
    let mut f = PilotFlight::new(
        flight_config(cfg, opts),
        &plant_scenario(scenario, opts),
        opts.seed,
    )
    .map_err(CompareError::Flight)?;
    loop {
        f.step();
        if let Some(o) = f.outcome() {
            return Err(CompareError::Flight(format!("the mission ended: {o:?}")));
        }
        let st = f.status();
        if st.fly_since_us.is_some() {
            if done(st) {
                break;
            }
        } else if f.sim().time_us() > ENGAGE_TIMEOUT_US {
            return Err(CompareError::Flight(
                "the learning controller never got the vehicle".into(),
            ));
        }
    }
    f.advance_to_next_state();
    Ok(f)
}

/// Simulated time the mission may take to reach OFFBOARD (it takes about
/// 1.5 s: streams, parameters, 1 s of hold setpoints, the mode change).
const ENGAGE_TIMEOUT_US: u64 = 60_000_000;

/// Fly the daemon's pilot (the mission `irl-pilot run` flies) until the
/// switch to the learned policy has completed, learning gave up, or
/// `max_learning_s` of flight under the learning controller.
pub fn learn(
    cfg: &ControllerConfig,
    scenario: &Scenario,
    opts: &CompareOptions,
) -> Result<LearnRun, CompareError> {
    let f = fly_pilot(cfg, scenario, opts, |st| {
        matches!(
            st.learn.phase,
            Phase::Learned | Phase::Behaviour | Phase::Fallback
        ) || st.flight_time_s >= opts.max_learning_s
    })?;
    let end_s = f.status().flight_time_s;
    let (sim, learner, events) = f.into_parts();
    Ok(LearnRun {
        sim,
        learner,
        end_s,
        events,
    })
}

fn actor_errors(w: &Weights, ideal: &Weights) -> (f64, f64, f64) {
    let mut a_rel = 0.0f64;
    let mut quad = 0.0f64;
    for i in 0..3 {
        for c in 0..2 {
            a_rel = a_rel.max((w.actor[i][c] / ideal.actor[i][c] - 1.0).abs());
        }
        for c in 2..5 {
            quad = quad.max(w.actor[i][c].abs());
        }
    }
    let mut c_rel = 0.0f64;
    for k in 0..9 {
        c_rel = c_rel.max((w.critic[k] / ideal.critic[k] - 1.0).abs());
    }
    (a_rel, quad, c_rel)
}

/// Least squares and the gradient law (39) on the samples of one behaviour
/// + probing flight of `window_s`.
pub fn gradient_comparison(
    cfg: &ControllerConfig,
    scenario: &Scenario,
    opts: &CompareOptions,
    window_s: f64,
) -> Result<GradientComparison, CompareError> {
    let mut c = cfg.clone();
    c.learner.method = LearnerMethod::LeastSquares;
    c.learner.max_window_s = window_s + 1.0;
    // Keep collecting for the whole window: never converge early.
    c.learner.solve_every_s = window_s + 1.0;
    // `window_s` of states: the last one less than a state period before it.
    let period_s = 1.0 / opts.state_rate_hz;
    let f = fly_pilot(&c, scenario, opts, |st| {
        st.flight_time_s + period_s > window_s - 1e-9
    })?;
    let (_, learner, _) = f.into_parts();
    let ctl = learner.controller();
    let prm = ctl.learn_params();
    let mut samples = ctl.buffer().samples().to_vec();
    let sm = &c.learner.smoother;
    if sm.enabled {
        crate::irl::smoother::smooth(
            &mut samples,
            &crate::irl::smoother::SmootherParams {
                position_noise_m: sm.position_noise_m,
                velocity_noise_mps: sm.velocity_noise_mps,
                residual_accel_psd: sm.residual_accel_psd,
            },
        );
    }
    let initial = ctl.supervisor().behaviour().as_actor(cfg.cost.kappa_n);
    let ideal = lqr::ideal_weights(
        cfg.vehicle.mass_kg,
        cfg.cost.q_position,
        cfg.cost.q_velocity,
        cfg.cost.r,
        cfg.cost.kappa_n,
    );
    let t = std::time::Instant::now();
    let ls = regression::policy_iteration(&samples, &initial, &prm);
    let ls_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = std::time::Instant::now();
    let gr = gradient::gradient_law(&samples, &initial, &prm);
    let gr_ms = t.elapsed().as_secs_f64() * 1e3;
    let ls_w = ls.map(|s| s.weights).unwrap_or(Weights {
        critic: [f64::NAN; 9],
        actor: [[f64::NAN; 5]; 3],
    });
    let gr_w = gr.map(|s| s.weights).unwrap_or(Weights {
        critic: [f64::NAN; 9],
        actor: [[f64::NAN; 5]; 3],
    });
    let progress = (0..3)
        .map(|i| (gr_w.actor[i][1] - initial[i][1]) / (ideal.actor[i][1] - initial[i][1]))
        .sum::<f64>()
        / 3.0;
    Ok(GradientComparison {
        window_s,
        least_squares: ls_w.to_vec24(),
        gradient: gr_w.to_vec24(),
        least_squares_actor_max_rel_error: actor_errors(&ls_w, &ideal).0,
        gradient_actor_max_rel_error: actor_errors(&gr_w, &ideal).0,
        gradient_progress: progress,
        least_squares_ms: ls_ms,
        gradient_ms: gr_ms,
    })
}

/// Learn, then fly the four policies from the same post-learning state
/// with the same fresh initial error.
pub fn run_compare(
    cfg: &ControllerConfig,
    scenario: &Scenario,
    opts: &CompareOptions,
) -> Result<CompareReport, CompareError> {
    if !(opts.state_rate_hz > 0.0 && opts.eval_duration_s > 0.0 && opts.max_learning_s > 0.0) {
        return Err(CompareError::Options(
            "rates and durations must be positive".into(),
        ));
    }
    let run = learn(cfg, scenario, opts)?;
    let (learned, learned_w) = learned_summary(cfg, run.learner.controller());
    let m = run.learner.controller().mass_estimate_kg();
    let (qp, qv, r) = (cfg.cost.q_position, cfg.cost.q_velocity, cfg.cost.r);
    let ideal = lqr::ideal_weights(m, qp, qv, r, cfg.cost.kappa_n);
    let opt = lqr::axis_optimum(m, qp, qv, r);
    let (cost, ratio, rmse_m) = evaluate_policies(cfg, &run, &learned_w, &opt, opts);
    let gradient_vs_least_squares = match opts.gradient_window_s {
        Some(w) => Some(gradient_comparison(cfg, scenario, opts, w)?),
        None => None,
    };
    Ok(CompareReport {
        scenario: scenario.name.clone(),
        options: opts.clone(),
        learned,
        optimal: OptimalSummary {
            actor: ideal.actor,
            critic: ideal.critic,
            gains: [opt.k_position, opt.k_velocity],
        },
        cost,
        ratio,
        rmse_m,
        gradient_vs_least_squares,
    })
}

/// What was learned (or, before a solve, the behaviour policy as weights)
/// against the closed-form optimum for the mass estimate in use.
fn learned_summary(cfg: &ControllerConfig, ctl: &Controller) -> (LearnedSummary, Weights) {
    let sup = ctl.supervisor();
    let kappa = cfg.cost.kappa_n;
    let learned_w = sup
        .learned()
        .copied()
        .or_else(|| sup.last_solution().map(|s| s.weights))
        .unwrap_or(Weights {
            critic: [0.0; 9],
            actor: sup.behaviour().as_actor(kappa),
        });
    let (qp, qv, r) = (cfg.cost.q_position, cfg.cost.q_velocity, cfg.cost.r);
    let ideal = lqr::ideal_weights(ctl.mass_estimate_kg(), qp, qv, r, kappa);
    let (a_rel, quad, c_rel) = actor_errors(&learned_w, &ideal);
    let last = sup.last_solution();
    let summary = LearnedSummary {
        actor: learned_w.actor,
        critic: learned_w.critic,
        converged_at_s: sup.converged_at_s(),
        switched_at_s: sup.switched_at_s(),
        iterations: last.map(|s| s.iterations).unwrap_or(0),
        solves: sup.solves(),
        residual: last
            .map(|s| s.residual_rel.iter().cloned().fold(0.0, f64::max))
            .unwrap_or(f64::NAN),
        actor_max_rel_error: a_rel,
        actor_max_quadratic: quad,
        critic_max_rel_error: c_rel,
    };
    (summary, learned_w)
}

/// The behaviour, learned, optimal and PX4-default policies flown from the
/// same post-learning state with the same fresh error: costs, cost ratios
/// to the optimum, RMS errors.
fn evaluate_policies(
    cfg: &ControllerConfig,
    run: &LearnRun,
    learned_w: &Weights,
    opt: &lqr::AxisOptimum,
    opts: &CompareOptions,
) -> (Costs, Costs, Costs) {
    let e = opts.initial_error_m;
    let err = [e, e, -e];
    let fly = |p: EvalPolicy| evaluate(&run.sim, run.learner.controller(), p, err, opts);
    let ev_b = fly(EvalPolicy::Fixed(BehaviourPolicy::Linear {
        k_position: cfg.behaviour.k_position_n_per_m,
        k_velocity: cfg.behaviour.k_velocity_n_per_mps,
    }));
    let ev_l = fly(EvalPolicy::Fixed(BehaviourPolicy::Actor {
        weights: learned_w.actor,
    }));
    let ev_o = fly(EvalPolicy::Fixed(BehaviourPolicy::Linear {
        k_position: opt.k_position,
        k_velocity: opt.k_velocity,
    }));
    let ev_p = fly(EvalPolicy::Px4(Px4Gains::default()));
    let cost = Costs {
        behaviour: ev_b.cost,
        learned: ev_l.cost,
        optimal: ev_o.cost,
        px4_default: ev_p.cost,
    };
    let ratio = Costs {
        behaviour: ev_b.cost / ev_o.cost,
        learned: ev_l.cost / ev_o.cost,
        optimal: 1.0,
        px4_default: ev_p.cost / ev_o.cost,
    };
    let rmse_m = Costs {
        behaviour: ev_b.rmse_m,
        learned: ev_l.rmse_m,
        optimal: ev_o.rmse_m,
        px4_default: ev_p.rmse_m,
    };
    (cost, ratio, rmse_m)
}

/// The human-readable table.
pub fn format_table(r: &CompareReport) -> String {
    let mut s = String::new();
    let l = &r.learned;
    s.push_str(&format!("scenario: {}\n", r.scenario));
    s.push_str(&format!(
        "learning: converged at {} s, switched at {} s, {} solves, {} policy iterations, residual {:.2e}\n",
        l.converged_at_s.map(|x| format!("{x:.2}")).unwrap_or("-".into()),
        l.switched_at_s.map(|x| format!("{x:.2}")).unwrap_or("-".into()),
        l.solves,
        l.iterations,
        l.residual
    ));
    for i in 0..3 {
        let a = l.actor[i];
        let o = r.optimal.actor[i];
        s.push_str(&format!(
            "  actor {}: [{:.6}, {:.6}, {:.1e}, {:.1e}, {:.1e}]  optimum [{:.6}, {:.6}, 0, 0, 0]\n",
            ["x", "y", "z"][i],
            a[0],
            a[1],
            a[2],
            a[3],
            a[4],
            o[0],
            o[1]
        ));
    }
    s.push_str(&format!(
        "  critic: {:?}\n  optimum: {:?}\n",
        l.critic.map(|x| (x * 1e4).round() / 1e4),
        r.optimal.critic.map(|x| (x * 1e4).round() / 1e4)
    ));
    s.push_str(&format!(
        "  max error vs optimum: actor {:.3}%, critic {:.3}%, quadratic actor terms {:.1e}\n",
        100.0 * l.actor_max_rel_error,
        100.0 * l.critic_max_rel_error,
        l.actor_max_quadratic
    ));
    if l.switched_at_s.is_none() {
        s.push_str("  WARNING: learning did not switch; 'learned' below flies the latest solve\n");
    }
    s.push_str(&format!(
        "\nfrom a fresh {} m error per axis, {} s each:\n",
        r.options.initial_error_m, r.options.eval_duration_s
    ));
    s.push_str("  policy        cost (14)   ratio   RMSE [m]\n");
    for (name, c, q, e) in [
        (
            "behaviour",
            r.cost.behaviour,
            r.ratio.behaviour,
            r.rmse_m.behaviour,
        ),
        ("learned", r.cost.learned, r.ratio.learned, r.rmse_m.learned),
        ("optimal", r.cost.optimal, r.ratio.optimal, r.rmse_m.optimal),
        (
            "px4_default",
            r.cost.px4_default,
            r.ratio.px4_default,
            r.rmse_m.px4_default,
        ),
    ] {
        s.push_str(&format!("  {name:<12} {c:>10.4}  {q:>6.4}  {e:>8.4}\n"));
    }
    if let Some(g) = &r.gradient_vs_least_squares {
        s.push_str(&format!(
            "\nsame {} s of behaviour + probing data:\n  least squares: actor error {:.3}% ({:.2} ms)\n  gradient law (39): actor error {:.2}%, moved {:.2}% of the way to the optimum ({:.2} ms)\n",
            g.window_s,
            100.0 * g.least_squares_actor_max_rel_error,
            g.least_squares_ms,
            100.0 * g.gradient_actor_max_rel_error,
            100.0 * g.gradient_progress,
            g.gradient_ms
        ));
    }
    s
}

/// Write `summary.json` into `dir` (created if missing).
pub fn write_summary(r: &CompareReport, dir: &Path) -> Result<std::path::PathBuf, CompareError> {
    let io = |e: std::io::Error, p: &Path| CompareError::Io {
        path: p.display().to_string(),
        source: e,
    };
    std::fs::create_dir_all(dir).map_err(|e| io(e, dir))?;
    let path = dir.join("summary.json");
    let text = serde_json::to_string_pretty(r).expect("report serialises");
    std::fs::write(&path, text).map_err(|e| io(e, &path))?;
    Ok(path)
}

/// The whole `irl-pilot compare` command: load the files, run, print the
/// table (returned), write `out/summary.json`.
pub fn run_files(
    config: &Path,
    scenario: &Path,
    out: &Path,
    opts: &CompareOptions,
) -> Result<(CompareReport, String), CompareError> {
    let cfg = crate::config::Config::from_file(config)?;
    let sc = Scenario::from_file(scenario)
        .map_err(|e| CompareError::Scenario(format!("{}: {e}", scenario.display())))?;
    let report = run_compare(&cfg.controller, &sc, opts)?;
    let path = write_summary(&report, out)?;
    let mut table = format_table(&report);
    table.push_str(&format!("\nwrote {}\n", path.display()));
    Ok((report, table))
}
