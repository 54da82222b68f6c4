//! `irl-pilot demo`: the bundled SITL in-process on loopback, the daemon
//! against it over real UDP MAVLink for the whole mission, then the summary,
//! the records and the report (figures and report.html).
//!
//! The daemon is the same code `irl-pilot run` runs; only its link URL,
//! records directory and mission (arm and take off if on the ground) are set
//! here. After the flight, the four policies of `compare` (behaviour, the
//! weights this flight learned, the LQR optimum, PX4-default gains) are flown
//! in-process from the same fresh error, for the cost figure.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;
use tokio::sync::watch;

use crate::config::Config;
use crate::daemon::{self, RunOptions, RunReport};
use crate::record;

/// How the SITL's clock runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DemoClock {
    /// Advance with the daemon's answers.
    Lockstep,
    /// Free-running at this multiple of real time.
    Speed(f64),
}

/// The runtime a demo flies on. Lockstep: one thread (the SITL and the
/// daemon's loop answer each other; a second core would only add wake-ups)
/// on tokio's paused clock, so the daemon's timers and the SITL's clock
/// before the setpoint stream run on simulated time, auto-advanced
/// whenever both wait: a seed flies the same flight bit for bit, from boot
/// (on the wall clock the take-over instant moved by a millisecond from run
/// to run, and the turbulent flight after it with it), and the ground
/// phase costs no wall time. Free-running: tokio's multi-threaded runtime
/// on the wall clock.
pub fn runtime(clock: DemoClock) -> std::io::Result<tokio::runtime::Runtime> {
    match clock {
        DemoClock::Lockstep => tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .start_paused(true)
            .build(),
        DemoClock::Speed(_) => tokio::runtime::Runtime::new(),
    }
}

/// The paper's scenario and configuration, built into the binary so that
/// `irl-pilot demo` runs from any directory and after `cargo install`.
const PAPER_SCENARIO: &str = include_str!("../sitl/scenarios/paper.yaml");
const PAPER_CONFIG: &str = include_str!("../config/paper.yaml");

/// Flight kept after a scenario's last event, s: the step, its detection,
/// re-learning and switch (about 8 s) and some flight on the new policy.
const AFTER_LAST_EVENT_S: f64 = 40.0;

/// Options of a demo run.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// SITL scenario; `None`: the paper's, built in.
    pub scenario: Option<PathBuf>,
    /// Daemon configuration; `None`: `config/paper.yaml`, built in.
    pub config: Option<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// SITL clock.
    pub clock: DemoClock,
    /// Ground-station link for the daemon's telemetry.
    pub gcs: Option<String>,
    /// Show a progress bar.
    pub progress: bool,
    /// Mission length override, s of flight.
    pub duration_s: Option<f64>,
    /// Draw the figures and fly the cost comparison.
    pub plots: bool,
    /// SITL seed.
    pub seed: u64,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            scenario: None,
            config: None,
            out: PathBuf::from("irl-out"),
            clock: DemoClock::Lockstep,
            gcs: None,
            progress: true,
            duration_s: None,
            plots: true,
            seed: 1,
        }
    }
}

/// Errors of the demo.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// Configuration or scenario refused.
    #[error("{0}")]
    Input(String),
    /// The SITL did not start.
    #[error("sitl: {0}")]
    Sitl(String),
    /// The daemon failed.
    #[error(transparent)]
    Daemon(#[from] daemon::DaemonError),
    /// Records or plots.
    #[error("{0}")]
    Output(String),
}

/// What the demo measured.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// The daemon's report (outcome, counters, summary).
    pub daemon: RunReport,
    /// Wall time of the flight, s.
    pub wall_s: f64,
    /// Simulation time at the end, s.
    pub sim_s: f64,
    /// Learned linear actor weights vs the optimum: largest relative error.
    pub actor_max_rel_error: f64,
    /// Largest quadratic actor weight.
    pub actor_max_quadratic: f64,
    /// Critic vs the optimum: largest relative error.
    pub critic_max_rel_error: f64,
    /// RMS tracking error with the learned policy, m.
    pub learned_rmse_m: Option<f64>,
    /// The true mass at the end (SITL), kg.
    pub true_mass_kg: f64,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Relative errors of the learned weights against the optimum in a summary.
pub fn weight_errors(summary: &serde_json::Value) -> (f64, f64, f64) {
    let get = |p: &str| -> Vec<f64> {
        summary
            .pointer(p)
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .flat_map(|x| match x.as_array() {
                        Some(inner) => inner.iter().filter_map(|y| y.as_f64()).collect(),
                        None => x.as_f64().into_iter().collect::<Vec<_>>(),
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    let (la, oa) = (get("/learned/actor"), get("/optimal/actor"));
    let (lc, oc) = (get("/learned/critic"), get("/optimal/critic"));
    let mut actor_rel: f64 = 0.0;
    let mut quad: f64 = 0.0;
    for (i, (l, o)) in la.iter().zip(&oa).enumerate() {
        if i % 5 < 2 {
            actor_rel = actor_rel.max(((l - o) / o).abs());
        } else {
            quad = quad.max(l.abs());
        }
    }
    let critic_rel = lc
        .iter()
        .zip(&oc)
        .map(|(l, o)| ((l - o) / o).abs())
        .fold(0.0, f64::max);
    if la.len() != 15 || lc.len() != 9 {
        return (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    }
    (actor_rel, quad, critic_rel)
}

/// Runs the demo on the caller's tokio runtime.
pub async fn run(opts: &DemoOptions) -> Result<DemoReport, DemoError> {
    let (scenario, cfg) = load_inputs(opts)?;
    let server = Arc::new(start_sitl(opts, &scenario).await?);
    let cfg = flight_config(cfg, opts, server.local_addrs()[0], &scenario)?;

    let (_stop_tx, stop_rx) = watch::channel(false);
    let mut ropts = RunOptions::new(stop_rx);
    let truth = server.clone();
    ropts.truth_mass_kg = Some(Arc::new(move || truth.mass_kg()));
    ropts.solve_inline = opts.clock == DemoClock::Lockstep;
    ropts.control_thread = opts.clock != DemoClock::Lockstep;

    let bar = opts
        .progress
        .then(|| progress_bar(server.clone(), cfg.mission.duration_s));
    if let Some((b, _)) = &bar {
        crate::logging::hold_bar(b);
    }
    let t0 = Instant::now();
    let result = daemon::run(cfg.clone(), ropts).await;
    let wall_s = t0.elapsed().as_secs_f64();
    if let Some((b, task)) = bar {
        task.abort();
        b.finish_and_clear();
        crate::logging::release_bar();
    }
    let sim_s = server.sim_time_us() as f64 * 1e-6;
    let true_mass_kg = server.mass_kg();
    let mut report = result?;
    if let Ok(s) = Arc::try_unwrap(server) {
        s.shutdown().await;
    }

    let (actor_rel, quad, critic_rel) = weight_errors(&report.summary);
    let recs = record::read_flight_log(&cfg.records.flight_log_path())
        .map_err(|e| DemoError::Output(e.to_string()))?;
    let learned_rmse_m = learned_rmse(&recs);
    annotate_relearn_costs(&cfg, &scenario, &mut report.summary, &recs, opts.seed)?;
    let mut files = vec![
        cfg.records.summary_path(),
        cfg.records.flight_log_path(),
        cfg.records.checkpoint_path(),
    ];
    if cfg.records.mcap {
        files.push(cfg.records.mcap_path());
    }
    if opts.plots {
        files.extend(write_figures(
            &cfg,
            &scenario,
            &mut report.summary,
            &recs,
            opts,
        )?);
    }
    Ok(DemoReport {
        daemon: report,
        wall_s,
        sim_s,
        actor_max_rel_error: actor_rel,
        actor_max_quadratic: quad,
        critic_max_rel_error: critic_rel,
        learned_rmse_m,
        true_mass_kg,
        files,
    })
}

/// The scenario and the configuration: the given files, else the built-in
/// paper ones.
fn load_inputs(opts: &DemoOptions) -> Result<(irl_sitl::Scenario, Config), DemoError> {
    let scenario = match &opts.scenario {
        Some(p) => irl_sitl::Scenario::from_file(p)
            .map_err(|e| DemoError::Input(format!("{}: {e}", p.display())))?,
        None => irl_sitl::Scenario::from_yaml_str(PAPER_SCENARIO)
            .map_err(|e| DemoError::Input(format!("built-in paper scenario: {e}")))?,
    };
    let cfg = match &opts.config {
        Some(p) => {
            Config::from_file(p).map_err(|e| DemoError::Input(format!("{}: {e}", p.display())))?
        }
        None => Config::from_yaml_str(PAPER_CONFIG)
            .map_err(|e| DemoError::Input(format!("built-in config/paper.yaml: {e}")))?,
    };
    Ok((scenario, cfg))
}

/// The bundled SITL in this process, on a loopback port of its own.
async fn start_sitl(
    opts: &DemoOptions,
    scenario: &irl_sitl::Scenario,
) -> Result<irl_sitl::server::ServerHandle, DemoError> {
    let clock = match opts.clock {
        DemoClock::Lockstep => irl_sitl::server::ClockMode::Lockstep {
            timeout: Duration::from_millis(500),
        },
        DemoClock::Speed(x) => irl_sitl::server::ClockMode::Speed(x),
    };
    irl_sitl::server::spawn(
        scenario.clone(),
        irl_sitl::server::ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock,
            seed: opts.seed,
            idle_speed: match opts.clock {
                DemoClock::Lockstep => 5.0,
                DemoClock::Speed(x) => x,
            },
        },
    )
    .await
    .map_err(|e| DemoError::Sitl(e.to_string()))
}

/// The daemon's configuration for this flight: the SITL's address, take-off
/// by the daemon, a duration that flies every event of the scenario, and a
/// fresh output directory (the log appends).
fn flight_config(
    mut cfg: Config,
    opts: &DemoOptions,
    sitl: std::net::SocketAddr,
    scenario: &irl_sitl::Scenario,
) -> Result<Config, DemoError> {
    cfg.link.url = format!("udpout:{sitl}");
    if opts.gcs.is_some() {
        cfg.link.gcs_url = opts.gcs.clone();
    }
    cfg.mission.arm_and_takeoff = true;
    match opts.duration_s {
        Some(d) => cfg.mission.duration_s = d,
        None => {
            let last = scenario.events.iter().map(|e| e.at_s).fold(0.0, f64::max);
            if last > 0.0 {
                cfg.mission.duration_s = cfg.mission.duration_s.max(last + AFTER_LAST_EVENT_S);
            }
        }
    }
    cfg.records.dir = opts.out.clone();
    std::fs::create_dir_all(&opts.out).map_err(|e| DemoError::Output(e.to_string()))?;
    for f in ["flight.jsonl", "summary.json", &cfg.records.checkpoint_file] {
        let _ = std::fs::remove_file(opts.out.join(f));
    }
    Ok(cfg)
}

/// A progress bar in simulation seconds, updated every 100 ms until aborted.
fn progress_bar(
    server: Arc<irl_sitl::server::ServerHandle>,
    duration_s: f64,
) -> (indicatif::ProgressBar, tokio::task::JoinHandle<()>) {
    let b = indicatif::ProgressBar::new(duration_s.ceil() as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} sim {pos:>3}/{len} s of flight [{bar:40}] {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let bar = b.clone();
    let task = tokio::spawn(async move {
        let t0 = Instant::now();
        let s0 = server.sim_time_us();
        loop {
            tokio::time::sleep(Duration::from_millis(100)).await;
            let sim_s = server.sim_time_us().saturating_sub(s0) as f64 * 1e-6;
            bar.set_position(sim_s as u64);
            let x = sim_s / t0.elapsed().as_secs_f64().max(1e-3);
            bar.set_message(format!("{x:.1}x real time"));
        }
    });
    (b, task)
}

/// Each re-learned policy against the closed-form optimum for the true
/// mass after the change, from the same fresh error (cost (14)), into the
/// summary (and `summary.json`).
fn annotate_relearn_costs(
    cfg: &Config,
    scenario: &irl_sitl::Scenario,
    summary: &mut serde_json::Value,
    recs: &[record::FlightRecord],
    seed: u64,
) -> Result<(), DemoError> {
    let Some(rl) = summary["relearn"].as_array().cloned() else {
        return Ok(());
    };
    for (i, r) in rl.iter().enumerate() {
        if let Some(c) = relearn_cost(cfg, scenario, r, recs, seed) {
            summary["relearn"][i]["cost"] = c;
        }
    }
    write_summary_file(cfg, summary)
}

fn write_summary_file(cfg: &Config, summary: &serde_json::Value) -> Result<(), DemoError> {
    record::write_atomic(
        &cfg.records.summary_path(),
        serde_json::to_string_pretty(summary)
            .unwrap_or_default()
            .as_bytes(),
    )
    .map_err(|e| DemoError::Output(e.to_string()))
}

/// The cost comparison (into the summary), then the report (the figures and
/// report.html: [`crate::report`], as `irl-pilot report` draws them from the
/// records, with this comparison passed in); the files written.
fn write_figures(
    cfg: &Config,
    scenario: &irl_sitl::Scenario,
    summary: &mut serde_json::Value,
    recs: &[record::FlightRecord],
    opts: &DemoOptions,
) -> Result<Vec<std::path::PathBuf>, DemoError> {
    let costs = cost_comparison(cfg, scenario, summary, opts.seed);
    if let Some((_, c)) = &costs {
        let flight_mean_rate = summary["cost"].clone();
        summary["cost"] = serde_json::to_value(c).unwrap_or_default();
        summary["cost"]["unit"] = "cost (14) over the evaluation flight".into();
        summary["cost"]["flight_mean_rate"] = flight_mean_rate;
    }
    write_summary_file(cfg, summary)?;
    let bars = costs.map(|(e, c)| crate::report::CostBars {
        bars: vec![
            ("behaviour".to_string(), c.behaviour),
            ("learned".into(), c.learned),
            ("optimal".into(), c.optimal),
            ("PX4 default".into(), c.px4_default),
        ],
        unit: format!("cost (14), {e} m initial error"),
    });
    let flight = crate::report::Flight {
        dir: opts.out.clone(),
        records: recs.to_vec(),
        summary: Some(summary.clone()),
    };
    crate::report::write(&flight, bars.as_ref()).map_err(|e| DemoError::Output(e.to_string()))
}

/// RMS position error while the learned policy flew, m.
fn learned_rmse(recs: &[record::FlightRecord]) -> Option<f64> {
    let (mut se, mut n) = (0.0, 0usize);
    for r in recs {
        if let record::FlightRecord::State {
            pos_ned_m,
            ref_ned_m: Some(rf),
            phase,
            ..
        } = r
        {
            if *phase == crate::supervisor::Phase::Learned {
                se += (0..3).map(|i| (pos_ned_m[i] - rf[i]).powi(2)).sum::<f64>();
                n += 1;
            }
        }
    }
    (n > 0).then(|| (se / n as f64).sqrt())
}

/// Flies behaviour, the learned actor of this flight, the LQR optimum and
/// PX4-default gains in-process from the same fresh error (the `compare`
/// evaluation), for the cost figure. `None` if the flight learned nothing.
fn cost_comparison(
    cfg: &Config,
    scenario: &irl_sitl::Scenario,
    summary: &serde_json::Value,
    seed: u64,
) -> Option<(f64, crate::compare::Costs)> {
    use crate::compare::{evaluate, CompareOptions, Costs, EvalPolicy};
    use crate::supervisor::BehaviourPolicy;
    let actor: Vec<Vec<f64>> =
        serde_json::from_value(summary.pointer("/learned/actor")?.clone()).ok()?;
    if actor.len() != 3 || actor.iter().any(|a| a.len() != 5) {
        return None;
    }
    let mut weights = [[0.0; 5]; 3];
    for (w, a) in weights.iter_mut().zip(&actor) {
        w.copy_from_slice(a);
    }
    let c = &cfg.controller;
    let opts = CompareOptions {
        seed,
        ..Default::default()
    };
    let sim = irl_sitl::Sim::new(scenario, seed);
    let ctl = crate::controller::Controller::new(c).ok()?;
    let e = opts.initial_error_m;
    let err = [e, e, -e];
    let opt = crate::lqr::axis_optimum(
        c.vehicle.mass_kg,
        c.cost.q_position,
        c.cost.q_velocity,
        c.cost.r,
    );
    let fly = |p| evaluate(&sim, &ctl, p, err, &opts).cost;
    Some((
        e,
        Costs {
            behaviour: fly(EvalPolicy::Fixed(BehaviourPolicy::Linear {
                k_position: c.behaviour.k_position_n_per_m,
                k_velocity: c.behaviour.k_velocity_n_per_mps,
            })),
            learned: fly(EvalPolicy::Fixed(BehaviourPolicy::Actor { weights })),
            optimal: fly(EvalPolicy::Fixed(BehaviourPolicy::Linear {
                k_position: opt.k_position,
                k_velocity: opt.k_velocity,
            })),
            px4_default: fly(EvalPolicy::Px4(Default::default())),
        },
    ))
}

/// Cost (14) of one re-learned actor and of the closed-form optimum for the
/// true mass at its switch, flown on the scenario's vehicle at that mass (no
/// events) with the controller at the estimated mass, from the same fresh
/// 0.5 m error.
fn relearn_cost(
    cfg: &Config,
    scenario: &irl_sitl::Scenario,
    r: &serde_json::Value,
    recs: &[record::FlightRecord],
    seed: u64,
) -> Option<serde_json::Value> {
    use crate::compare::{evaluate, CompareOptions, EvalPolicy};
    use crate::supervisor::BehaviourPolicy;
    let sw = r["switched_at_s"].as_f64()?;
    let m_hat = r["mass_kg"].as_f64()?;
    let actor: Vec<[f64; 5]> = serde_json::from_value(r["actor"].clone()).ok()?;
    let weights: [[f64; 5]; 3] = actor.try_into().ok()?;
    let m_true = recs
        .iter()
        .filter_map(|x| match x {
            record::FlightRecord::Learning {
                t_s,
                true_mass_kg: Some(m),
                ..
            } if *t_s >= sw => Some(*m),
            _ => None,
        })
        .next()
        .unwrap_or(m_hat);
    let mut sc = scenario.clone();
    sc.vehicle.mass_kg = m_true;
    sc.events.clear();
    let sim = irl_sitl::Sim::new(&sc, seed);
    let mut c = cfg.controller.clone();
    c.vehicle.mass_kg = m_hat;
    c.vehicle.hover_thrust_norm = sim.hover_thrust_norm() * m_hat / m_true;
    let ctl = crate::controller::Controller::new(&c).ok()?;
    let opts = CompareOptions {
        seed,
        ..Default::default()
    };
    let e = opts.initial_error_m;
    let err = [e, e, -e];
    let opt = crate::lqr::axis_optimum(m_true, c.cost.q_position, c.cost.q_velocity, c.cost.r);
    let fly = |p| evaluate(&sim, &ctl, p, err, &opts).cost;
    let learned = fly(EvalPolicy::Fixed(BehaviourPolicy::Actor { weights }));
    let optimal = fly(EvalPolicy::Fixed(BehaviourPolicy::Linear {
        k_position: opt.k_position,
        k_velocity: opt.k_velocity,
    }));
    Some(serde_json::json!({
        "true_mass_kg": m_true,
        "initial_error_m": e,
        "learned": learned,
        "optimal": optimal,
        "ratio": learned / optimal,
    }))
}

/// The summary the demo prints.
pub fn format_report(r: &DemoReport, out: &Path) -> String {
    let s = &r.daemon.summary;
    let f = |p: &str| s.pointer(p).and_then(|v| v.as_f64());
    let fmt = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
    let mut t = String::new();
    t += &format!(
        "irl-pilot demo: {:?} after {:.1} s of flight ({:.1} s sim, {:.1} s wall, {:.1}x)\n",
        r.daemon.outcome,
        r.daemon.flight_time_s,
        r.sim_s,
        r.wall_s,
        r.sim_s / r.wall_s.max(1e-9)
    );
    t += &format!(
        "  converged at {} s, switched at {} s of flight, {} iterations\n",
        fmt(f("/learned/converged_at_s")),
        fmt(f("/learned/switched_at_s")),
        s.pointer("/learned/iterations")
            .map(|v| v.to_string())
            .unwrap_or_default()
    );
    t += &weight_row(s, "learned actor", "/learned/actor");
    t += &weight_row(s, "optimal actor", "/optimal/actor");
    t += &weight_row(s, "learned critic", "/learned/critic");
    t += &weight_row(s, "optimal critic", "/optimal/critic");
    t += &format!(
        "  actor within {:.3}% of the optimum (quadratic terms <= {:.4}), critic within {:.3}%\n",
        r.actor_max_rel_error * 100.0,
        r.actor_max_quadratic,
        r.critic_max_rel_error * 100.0
    );
    if let Some(c) = s.pointer("/cost") {
        let g = |k: &str| c.get(k).and_then(|v| v.as_f64());
        t += &format!(
            "  cost: behaviour {}  learned {}  optimal {}  px4_default {}\n",
            fmt(g("behaviour")),
            fmt(g("learned")),
            fmt(g("optimal")),
            fmt(g("px4_default"))
        );
    }
    if let Some(e) = r.learned_rmse_m {
        t += &format!("  tracking RMSE with the learned policy: {:.4} m\n", e);
    }
    t += &format!(
        "  setpoints {}, states dropped {}, state rate {:.1} Hz, failsafes {:?}\n",
        r.daemon.setpoints_sent,
        r.daemon.states_dropped,
        r.daemon.state_rate_hz.unwrap_or(0.0),
        r.daemon.failsafes
    );
    t += &relearn_lines(s);
    t += &format!("  wrote {} files to {}\n", r.files.len(), out.display());
    t
}

/// One line of weights from the summary at `pointer`: the critic's, or each
/// axis' linear actor weights [K1, K2].
fn weight_row(s: &serde_json::Value, name: &str, pointer: &str) -> String {
    let v: Vec<String> = s
        .pointer(pointer)
        .and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .map(|x| {
                    x.as_array()
                        .map(|ax| {
                            format!(
                                "[{}]",
                                ax.iter()
                                    .take(2)
                                    .map(|y| format!("{:.5}", y.as_f64().unwrap_or(f64::NAN)))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            )
                        })
                        .unwrap_or_else(|| format!("{:.4}", x.as_f64().unwrap_or(f64::NAN)))
                })
                .collect()
        })
        .unwrap_or_default();
    format!("  {name:<16} {}\n", v.join(" "))
}

/// A line per re-learning in the summary: detection, switch, mass, how
/// close to its optimum.
fn relearn_lines(s: &serde_json::Value) -> String {
    let fmt = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
    let mut t = String::new();
    for rl in s["relearn"].as_array().into_iter().flatten() {
        let g = |k: &str| rl.pointer(k).and_then(|v| v.as_f64());
        t += &format!(
            "  re-learning: detected {} s, switched {} s, mass {} kg, actor {}% from its optimum, cost {} x optimum\n",
            fmt(g("/detected_at_s")),
            fmt(g("/switched_at_s")),
            g("/mass_kg").map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into()),
            fmt(g("/actor_max_rel_error").map(|e| e * 100.0)),
            g("/cost/ratio").map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into()),
        );
    }
    t
}
