//! Outdoor air over many seeds (issue 17), two lockstep flights at a time,
//! the shipped PX4 configuration:
//!
//! - 100 flights of 90 s in `sitl/scenarios/turbulence.yaml` (constant
//!   mass, ArduCopter-like wind and `SIM_WIND_TURB` 2 m/s turbulence, the
//!   rotors' one-sided inflow thrust loss). Any mass step or re-learning
//!   here is the air's doing; none is allowed, nor a tracking failsafe or
//!   a flight that never switched; the learned policy within 5 % of the
//!   closed-form optimum on the vehicle's cost (14).
//! - 100 flights of `sitl/scenarios/gusts.yaml` (the gusts: 2 m/s
//!   wind, 1.5 m/s gusts, a 4 m/s squall): the same, and the learned
//!   policy no costlier than the behaviour policy or PX4's default gains
//!   flown from the same state (the demo's evaluation) on any flight.
//!
//! Why the cost comparison is not made in the 41 ms turbulence: there the
//! fast vertical disturbance observer (`vertical_bandwidth_radps` 16)
//! spends thrust fighting air that cost (14) with q_position 16 says is
//! not worth fighting (docs/learning.md, "Which cost outdoors"): it buys
//! the down-axis RMS from 0.086 to 0.034 m, and the cost it adds falls on
//! every policy flown through the controller, the learned one most.
//!
//! `IRL_SEEDS=N` flies N seeds instead of 100 (from `IRL_SEEDS_FIRST`, 1);
//! `IRL_SEEDS_CONFIG=FILE` and `IRL_SEEDS_SCENARIO=FILE` fly another
//! configuration or scenario (for measuring a change); `IRL_SEEDS_KEEP=DIR`
//! keeps the flight log of every flight with a mass step or a re-learning
//! in DIR/seed-N.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

mod common;

use common::lockstep;

/// `var` as a path, else `default` under the repository root.
fn path_or(var: &str, default: &str) -> PathBuf {
    std::env::var(var).map_or_else(|_| common::root().join(default), PathBuf::from)
}

/// What one flight came to.
#[derive(Debug)]
struct Tally {
    seed: u64,
    /// The "mass_step" and "mass_change" events (time and text).
    steps: Vec<String>,
    relearns: Vec<String>,
    failsafes: usize,
    switched: bool,
    /// Cost (14) of the evaluation flights: (learned, behaviour, PX4
    /// default, closed-form optimum).
    cost: Option<[f64; 4]>,
}

fn fly(scenario: &str, seed: u64, duration_s: f64) -> Tally {
    let f = lockstep::fly(
        path_or("IRL_SEEDS_SCENARIO", scenario),
        path_or("IRL_SEEDS_CONFIG", "config/px4.yaml"),
        seed,
        Some(duration_s),
    );
    let (summary, text) = (&f.summary, &f.jsonl);
    let event = |kind: &str| {
        f.events(kind)
            .iter()
            .map(|e| format!("{} s: {}", e["t_s"], e["text"]))
            .collect::<Vec<_>>()
    };
    let (steps, relearns) = (event("mass_step"), event("mass_change"));
    let relearned = summary["relearn"].as_array().map_or(0, Vec::len);
    assert_eq!(relearned, relearns.len(), "seed {seed}: {relearns:?}");
    if let (true, Ok(keep)) = (
        !steps.is_empty() || !relearns.is_empty(),
        std::env::var("IRL_SEEDS_KEEP"),
    ) {
        let to = Path::new(&keep).join(format!("seed-{seed}"));
        std::fs::create_dir_all(&to).unwrap();
        std::fs::write(to.join("flight.jsonl"), text).unwrap();
    }
    let c = &summary["cost"];
    let cost = ["learned", "behaviour", "px4_default", "optimal"].map(|k| c[k].as_f64());
    Tally {
        seed,
        steps,
        relearns,
        failsafes: summary["flight"]["failsafes"]
            .as_array()
            .map_or(usize::MAX, Vec::len),
        switched: !event("switch").is_empty(),
        cost: cost
            .iter()
            .all(Option::is_some)
            .then(|| cost.map(Option::unwrap)),
    }
}

/// What `seeds` flights of `scenario` came to, flown two at a time.
struct Many {
    tallies: Vec<Tally>,
    wall_s: f64,
}

/// One batch at a time: the tests of this file would otherwise fly four
/// flights at once on two cores (each flight is one thread on simulated
/// time, so the load changes how long they take, not what they fly).
static ONE_BATCH: Mutex<()> = Mutex::new(());

fn fly_many(scenario: &str, duration_s: f64) -> Many {
    let _one = ONE_BATCH.lock().unwrap_or_else(|e| e.into_inner());
    let seeds: u64 = std::env::var("IRL_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let first: u64 = std::env::var("IRL_SEEDS_FIRST")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let next = AtomicU64::new(first);
    let tallies = Mutex::new(Vec::new());
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let seed = next.fetch_add(1, Ordering::Relaxed);
                if seed >= first + seeds {
                    break;
                }
                let t = fly(scenario, seed, duration_s);
                tallies.lock().unwrap().push(t);
            });
        }
    });
    let mut tallies = tallies.into_inner().unwrap();
    tallies.sort_by_key(|t| t.seed);
    for t in &tallies {
        for e in t.steps.iter().chain(&t.relearns) {
            eprintln!("seed {}: {e}", t.seed);
        }
    }
    Many {
        tallies,
        wall_s: t0.elapsed().as_secs_f64(),
    }
}

impl Many {
    /// The tally line, then the assertions every outdoor flight must pass:
    /// no mass step, no re-learning, no failsafe, every flight switched
    /// and costed, the learned policy within 5 % of the optimum.
    /// Returns the costs (seed, [learned, behaviour, PX4, optimum]).
    fn check(&self, what: &str) -> Vec<(u64, [f64; 4])> {
        let t = &self.tallies;
        let steps: usize = t.iter().map(|t| t.steps.len()).sum();
        let stepped = t.iter().filter(|t| !t.steps.is_empty()).count();
        let relearns: usize = t.iter().map(|t| t.relearns.len()).sum();
        let failsafes: usize = t.iter().map(|t| t.failsafes).sum();
        let unswitched: Vec<u64> = t.iter().filter(|t| !t.switched).map(|t| t.seed).collect();
        let uncosted: Vec<u64> = t
            .iter()
            .filter(|t| t.cost.is_none())
            .map(|t| t.seed)
            .collect();
        let costs: Vec<(u64, [f64; 4])> = t
            .iter()
            .filter_map(|t| t.cost.map(|c| (t.seed, c)))
            .collect();
        let sum = |k: usize| costs.iter().map(|(_, c)| c[k]).sum::<f64>();
        let over = |k: usize| costs.iter().filter(|(_, c)| c[0] > c[k]).count();
        let worst_vs_optimum = costs
            .iter()
            .map(|(_, c)| c[0] / c[3])
            .fold(0.0f64, f64::max);
        eprintln!(
            "{} {what} flights in {:.1} s: {steps} mass steps ({stepped} flights), {relearns} re-learns, \
             {failsafes} failsafes, {} not switched; cost (14) summed learned {:.1}, behaviour {:.1}, \
             PX4 {:.1}, optimum {:.1} (learned over behaviour in {}, over PX4 in {}, \
             worst learned / optimum {worst_vs_optimum:.3})",
            t.len(),
            self.wall_s,
            unswitched.len(),
            sum(0),
            sum(1),
            sum(2),
            sum(3),
            over(1),
            over(2),
        );
        assert_eq!(steps, 0, "mass steps at constant mass");
        assert_eq!(relearns, 0, "re-learnings at constant mass");
        assert_eq!(failsafes, 0, "failsafes");
        assert!(unswitched.is_empty(), "never switched: {unswitched:?}");
        assert!(uncosted.is_empty(), "no cost comparison: {uncosted:?}");
        assert!(worst_vs_optimum <= 1.05, "{worst_vs_optimum}");
        costs
    }
}

/// 100 seeds of 90 s in turbulence at constant mass: no mass step, no
/// re-learning, no failsafe, every flight switched, the learned policy
/// within 5 % of the closed-form optimum. Measured: 0 steps and 0
/// re-learnings in seeds 1-400, 14-17 s per 100 on two cores; the largest
/// residual held over the Bellman test's 3 windows 0.147 (seed 319), under
/// the 0.25 floor (with 0.15, when the take-over instant still followed
/// the wall clock, seed 62 at 0.146 re-learned in one run of three, and on
/// CI).
/// Before the heavier-step persistence 21-22 steps in 19-21 flights and
/// 6-9 re-learnings.
#[test]
fn a_hundred_gusty_flights_raise_no_mass_step() {
    fly_many("sitl/scenarios/turbulence.yaml", 90.0).check("turbulent");
}

/// 100 seeds of the gusts scenario (squall at 60-90 s, 130 s flown): the
/// same, and on every flight the learned policy costs no more on (14) than
/// the behaviour policy or PX4's default gains. Measured over the 100:
/// learned 25246, behaviour 35147, PX4 40256 summed, never over either on
/// a flight; the learned policy within 0.7 % of the optimum.
#[test]
fn in_a_hundred_gusty_flights_the_learned_policy_costs_least() {
    let costs = fly_many("sitl/scenarios/gusts.yaml", 130.0).check("gusts");
    let over: Vec<_> = costs
        .iter()
        .filter(|(_, c)| c[0] > c[1] || c[0] > c[2])
        .collect();
    assert!(over.is_empty(), "learned costlier: {over:?}");
}
