//! Outdoor air over many seeds (issue 17): 100 lockstep flights of 90 s of
//! the shipped PX4 configuration in `sitl/scenarios/turbulence.yaml`
//! (constant mass, ArduCopter-like wind and `SIM_WIND_TURB` 2 m/s
//! turbulence, the rotors' one-sided inflow thrust loss), two at a time.
//! Any mass step or re-learning here is the air's doing; none is allowed.
//! Nor is a tracking failsafe, a flight that never switched, or a learned
//! policy that costs more on the vehicle's cost (14) than PX4's default
//! gains flown from the same state (the demo's evaluation, in every summary
//! of this scenario).
//!
//! The behaviour policy is compared on the sum over the flights: on one
//! evaluation flight in this air the softer behaviour gains cost less than
//! the closed-form optimum itself in about 3 flights of 10 (the learned
//! policy is within a few per cent of that optimum on every flight), so the
//! comparison that says which policy is cheaper is the expectation.
//!
//! `IRL_SEEDS=N` flies N seeds instead of 100 (from `IRL_SEEDS_FIRST`, 1);
//! `IRL_SEEDS_CONFIG=FILE` and
//! `IRL_SEEDS_SCENARIO=FILE` fly another configuration or scenario (for
//! measuring a change); `IRL_SEEDS_KEEP=DIR` keeps the flight log of every
//! flight with a mass step or a re-learning in DIR/seed-N.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use irl_pilot::demo::{self, DemoClock, DemoOptions};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `var` as a path, else `default` under the repository root.
fn path_or(var: &str, default: &str) -> PathBuf {
    std::env::var(var).map_or_else(|_| root().join(default), PathBuf::from)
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

fn fly(seed: u64, duration_s: f64) -> Tally {
    let dir = tempfile::tempdir().unwrap();
    let opts = DemoOptions {
        scenario: Some(path_or(
            "IRL_SEEDS_SCENARIO",
            "sitl/scenarios/turbulence.yaml",
        )),
        config: Some(path_or("IRL_SEEDS_CONFIG", "config/px4.yaml")),
        out: dir.path().to_path_buf(),
        clock: DemoClock::Lockstep,
        progress: false,
        duration_s: Some(duration_s),
        seed,
        ..Default::default()
    };
    // One worker: two flights run at a time on a 2-core machine.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(demo::run(&opts)).unwrap();
    let text = std::fs::read_to_string(dir.path().join("flight.jsonl")).unwrap();
    let log: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    let event = |kind: &str| {
        log.iter()
            .filter(|r| r["type"] == "event" && r["kind"] == kind)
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
        std::fs::write(to.join("flight.jsonl"), &text).unwrap();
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

/// 100 seeds of 90 s in turbulence at constant mass: no mass step, no
/// re-learning, no failsafe, every flight switched; the learned policy no
/// costlier than PX4's defaults on any flight, than the behaviour policy
/// over the 100, and within 5 % of the closed-form optimum on each.
/// Measured: 0 steps and 0 re-learnings in 100 (three runs), in 28-34 s on
/// two cores; before the heavier-step persistence 21-22 steps in 19-21
/// flights and 6-9 re-learnings.
#[test]
fn a_hundred_gusty_flights_raise_no_mass_step() {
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
                let t = fly(seed, 90.0);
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
    let steps: usize = tallies.iter().map(|t| t.steps.len()).sum();
    let stepped = tallies.iter().filter(|t| !t.steps.is_empty()).count();
    let relearns: usize = tallies.iter().map(|t| t.relearns.len()).sum();
    let failsafes: usize = tallies.iter().map(|t| t.failsafes).sum();
    let unswitched: Vec<u64> = tallies
        .iter()
        .filter(|t| !t.switched)
        .map(|t| t.seed)
        .collect();
    let uncosted: Vec<u64> = tallies
        .iter()
        .filter(|t| t.cost.is_none())
        .map(|t| t.seed)
        .collect();
    let costs: Vec<(u64, [f64; 4])> = tallies
        .iter()
        .filter_map(|t| t.cost.map(|c| (t.seed, c)))
        .collect();
    let sum = |k: usize| costs.iter().map(|(_, c)| c[k]).sum::<f64>();
    let (learned, behaviour, px4, optimum) = (sum(0), sum(1), sum(2), sum(3));
    let over_px4: Vec<_> = costs.iter().filter(|(_, c)| c[0] > c[2]).collect();
    let over_behaviour = costs.iter().filter(|(_, c)| c[0] > c[1]).count();
    let worst_vs_optimum = costs
        .iter()
        .map(|(_, c)| c[0] / c[3])
        .fold(0.0f64, f64::max);
    eprintln!(
        "{seeds} gusty flights in {:.1} s: {steps} mass steps ({stepped} flights), {relearns} re-learns, \
         {failsafes} failsafes, {} not switched; cost (14) summed learned {learned:.1}, behaviour {behaviour:.1}, \
         PX4 {px4:.1}, optimum {optimum:.1} (learned over behaviour in {over_behaviour}, over PX4 in {}, \
         worst learned / optimum {worst_vs_optimum:.3})",
        t0.elapsed().as_secs_f64(),
        unswitched.len(),
        over_px4.len(),
    );
    assert_eq!(steps, 0, "mass steps at constant mass");
    assert_eq!(relearns, 0, "re-learnings at constant mass");
    assert_eq!(failsafes, 0, "failsafes");
    assert!(unswitched.is_empty(), "never switched: {unswitched:?}");
    assert!(uncosted.is_empty(), "no cost comparison: {uncosted:?}");
    assert!(
        over_px4.is_empty(),
        "learned costlier than PX4: {over_px4:?}"
    );
    assert!(learned <= behaviour, "{learned} > {behaviour}");
    assert!(worst_vs_optimum <= 1.05, "{worst_vs_optimum}");
}
