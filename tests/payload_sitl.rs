//! Acceptance: the daemon flies through payload changes and
//! re-learns (Remark 4), end to end: `irl-pilot demo`'s path (bundled SITL
//! in-process, lockstep over loopback UDP, the daemon, summary.json and the
//! flight log). Asserts the targets of the README's payload rows.

use std::path::Path;

use irl_pilot::demo::{self, DemoClock, DemoOptions};

/// Back within 5 cm of the reference altitude at most 5 s after a
/// payload step (and staying there until the next one).
const SETTLE_BOUND_S: f64 = 5.0;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn fly(
    scenario: &str,
    config: &str,
    duration_s: f64,
) -> (serde_json::Value, Vec<serde_json::Value>) {
    let dir = tempfile::tempdir().unwrap();
    let opts = DemoOptions {
        scenario: Some(root().join(scenario)),
        config: Some(root().join(config)),
        out: dir.path().to_path_buf(),
        clock: DemoClock::Lockstep,
        progress: false,
        duration_s: Some(duration_s),
        ..Default::default()
    };
    let rt = demo::runtime(DemoClock::Lockstep).unwrap();
    let r = rt.block_on(demo::run(&opts)).unwrap();
    let log: Vec<serde_json::Value> = std::fs::read_to_string(dir.path().join("flight.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["relearn"].as_array().map(|a| a.len()),
        r.daemon.summary["relearn"].as_array().map(|a| a.len())
    );
    (summary, log)
}

fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}

fn events<'a>(log: &'a [serde_json::Value], kind: &str) -> Vec<&'a serde_json::Value> {
    log.iter()
        .filter(|r| r["type"] == "event" && r["kind"] == kind)
        .collect()
}

/// Altitude after a payload step at `t_step` (until `next_s`): peak
/// deviation from the reference at most 0.3 m, back within 5 cm in at most
/// 5 s and staying there up to the next step (re-learning with probing
/// included). The measured numbers are printed for the record.
fn assert_altitude_recovers(log: &[serde_json::Value], t_step: f64, next_s: f64) {
    let (mut peak, mut settled_t) = (0.0f64, t_step);
    for s in log.iter().filter(|r| r["type"] == "state") {
        let t = f(s, "t_s");
        if t < t_step || t >= next_s {
            continue;
        }
        let dz = (s["pos_ned_m"][2].as_f64().unwrap() - s["ref_ned_m"][2].as_f64().unwrap()).abs();
        peak = peak.max(dz);
        if dz > 0.05 {
            settled_t = t;
        }
    }
    let back_within_5cm_s = settled_t - t_step;
    eprintln!(
        "step at {t_step} s: peak altitude deviation {peak:.3} m, back within 5 cm after {back_within_5cm_s:.2} s"
    );
    // The step must show (measured 0.026-0.046 m with the paper config).
    assert!(peak > 0.01, "the step must show: peak {peak}");
    assert!(peak <= 0.3, "peak altitude deviation {peak} m");
    assert!(
        back_within_5cm_s <= SETTLE_BOUND_S,
        "altitude back within 5 cm only after {back_within_5cm_s} s (step at {t_step} s)"
    );
}

#[test]
fn payload_steps_are_estimated_held_and_relearned() {
    // payload.yaml: +30 % at 150 s (1.4573 kg), nominal (1.121 kg) at 300 s.
    let steps = [(150.0, 1.4573, 1.0), (300.0, 1.121, -1.0)];
    let (summary, log) = fly("sitl/scenarios/payload.yaml", "config/paper.yaml", 400.0);
    let end_s = log
        .iter()
        .filter(|r| r["type"] == "state")
        .map(|r| f(r, "t_s"))
        .fold(0.0, f64::max);
    assert!(end_s > 395.0, "flew to {end_s} s");

    // Exactly one confirmed change per step: none while the mass is constant.
    let changes = events(&log, "mass_change");
    assert_eq!(changes.len(), 2, "{changes:?}");
    let rl = summary["relearn"].as_array().expect("relearn[]");
    assert_eq!(rl.len(), 2, "{rl:?}");

    for (k, (&(t_step, m_true, sign), r)) in steps.iter().zip(rl).enumerate() {
        let next_s = steps.get(k + 1).map(|s| s.0).unwrap_or(end_s);
        // Detected and switched within 20 s of the step, the right way.
        let det = f(r, "detected_at_s");
        let sw = f(r, "switched_at_s");
        assert!(det > t_step && det <= t_step + 5.0, "detected at {det}");
        assert!(sw > det && sw <= t_step + 20.0, "switched at {sw}");
        assert!(f(r, "rel_change") * sign > 0.15, "{r}");
        assert_eq!(r["trigger"], "mass_estimate", "{r}");
        // Learned for a mass within 2 % of the truth ...
        let m = f(r, "mass_kg");
        assert!((m / m_true - 1.0).abs() <= 0.02, "mass {m} vs {m_true}");
        // ... and within 2 % of the closed-form optimum for the estimate;
        // the optimum for the estimate within 2 % of the true mass's (K2 =
        // sqrt(2 m + 1) / kappa for this cost).
        for (a, o) in r["actor"]
            .as_array()
            .unwrap()
            .iter()
            .zip(r["optimal"]["actor"].as_array().unwrap())
        {
            for i in 0..2 {
                let (a, o) = (a[i].as_f64().unwrap(), o[i].as_f64().unwrap());
                assert!((a / o - 1.0).abs() <= 0.02, "actor {a} vs optimum {o}");
            }
        }
        let k2_true = (2.0 * m_true + 1.0f64).sqrt() / 10.0;
        let k2 = r["optimal"]["actor"][2][1].as_f64().unwrap();
        assert!((k2 / k2_true - 1.0).abs() <= 0.02, "{k2} vs {k2_true}");
        assert!(f(r, "actor_max_rel_error") <= 0.02);
        // Cost after re-learning at most 1.02 x the new optimum.
        let ratio = f(&r["cost"], "ratio");
        assert!(ratio <= 1.02, "cost ratio {ratio}");
        assert!((f(&r["cost"], "true_mass_kg") - m_true).abs() < 1e-9);

        // Mass estimate within 2 % of the truth from 5 s after the step on.
        let mut checked = 0;
        for l in log.iter().filter(|r| r["type"] == "learning") {
            let t = f(l, "t_s");
            if t >= t_step + 5.0 && t < next_s {
                let est = f(l, "estimated_mass_kg");
                let used = f(l, "mass_kg");
                assert!((est / m_true - 1.0).abs() <= 0.02, "t {t}: estimate {est}");
                assert!((used / m_true - 1.0).abs() <= 0.02, "t {t}: used {used}");
                checked += 1;
            }
        }
        assert!(checked > 100, "{checked}");

        assert_altitude_recovers(&log, t_step, next_s);
    }
    // Every event was announced (STATUSTEXT) and recorded.
    let texts: Vec<&str> = events(&log, "statustext")
        .iter()
        .filter_map(|e| e["text"].as_str())
        .collect();
    assert_eq!(
        texts
            .iter()
            .filter(|t| t.starts_with("IRL: mass ") && t.ends_with(", re-learning"))
            .count(),
        2
    );
    assert_eq!(
        texts
            .iter()
            .filter(|t| t.contains("re-learned for"))
            .count(),
        2
    );
}

/// At constant mass in noisy and gusty air: no confirmed change and no
/// re-learning, while the estimator ran the whole flight and tracked the
/// true mass (so the quiet is the estimator's, not its absence).
#[test]
fn no_relearning_in_realistic_or_gusty_air() {
    for sc in ["sitl/scenarios/realistic.yaml", "sitl/scenarios/gusts.yaml"] {
        let (summary, log) = fly(sc, "config/realistic.yaml", 300.0);
        assert_eq!(events(&log, "mass_change").len(), 0, "{sc}");
        assert_eq!(
            summary["relearn"].as_array().map(|a| a.len()),
            Some(0),
            "{sc}"
        );
        // From 20 s on (after the take-over and the estimator's first
        // seconds): an estimate in every learning record, within 2 % of the
        // truth, and the mass in (12) with it.
        let (mut n, mut worst_est, mut worst_used) = (0, 0.0f64, 0.0f64);
        for l in log.iter().filter(|r| r["type"] == "learning") {
            if f(l, "t_s") < 20.0 {
                continue;
            }
            let truth = f(l, "true_mass_kg");
            let est = l["estimated_mass_kg"]
                .as_f64()
                .unwrap_or_else(|| panic!("{sc}: no mass estimate in {l}"));
            worst_est = worst_est.max((est / truth - 1.0).abs());
            worst_used = worst_used.max((f(l, "mass_kg") / truth - 1.0).abs());
            n += 1;
        }
        eprintln!(
            "{sc}: {n} learning records, estimate within {:.2} % of the truth, mass in use within {:.2} %",
            worst_est * 100.0,
            worst_used * 100.0
        );
        assert!(n > 1000, "{sc}: {n} learning records after 20 s");
        assert!(worst_est <= 0.02, "{sc}: estimate {worst_est}");
        assert!(worst_used <= 0.02, "{sc}: mass in use {worst_used}");
    }
}

/// The same flight with the configuration tuned for real air
/// (`config/realistic.yaml`: gust-robust estimator, a 0.05 s motor model
/// against the scenario's ideal motors, the external-force observer on):
/// the altitude targets and the re-learning hold there too.
#[test]
fn payload_steps_with_the_realistic_configuration() {
    let steps = [(150.0, 1.4573), (300.0, 1.121)];
    let (summary, log) = fly(
        "sitl/scenarios/payload.yaml",
        "config/realistic.yaml",
        400.0,
    );
    assert_eq!(events(&log, "mass_change").len(), 2);
    let rl = summary["relearn"].as_array().expect("relearn[]");
    assert_eq!(rl.len(), 2, "{rl:?}");
    for (k, (&(t_step, m_true), r)) in steps.iter().zip(rl).enumerate() {
        let next_s = steps.get(k + 1).map(|s| s.0).unwrap_or(400.0);
        assert!(f(r, "switched_at_s") <= t_step + 20.0, "{r}");
        assert!(f(r, "actor_max_rel_error") <= 0.02, "{r}");
        assert!((f(r, "mass_kg") / m_true - 1.0).abs() <= 0.02, "{r}");
        assert!(f(&r["cost"], "ratio") <= 1.02, "{r}");
        assert_altitude_recovers(&log, t_step, next_s);
    }
}

/// Remark 4's monitor alone: with the estimate's test out of reach
/// (`rel_threshold: 0.9`), the Bellman residual of the learned weights on
/// fresh data (probing at `monitor_fraction`) must find both payload
/// changes and start the re-learning; the estimate still feeds (12).
#[test]
fn the_bellman_residual_alone_finds_both_changes() {
    let text = std::fs::read_to_string(root().join("config/paper.yaml")).unwrap();
    let mut cfg: serde_yaml::Value = serde_yaml::from_str(&text).unwrap();
    cfg["controller"]["mass_change"]["rel_threshold"] = 0.9.into();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bellman-only.yaml");
    std::fs::write(&path, serde_yaml::to_string(&cfg).unwrap()).unwrap();

    let steps = [(150.0, 1.4573), (300.0, 1.121)];
    let (summary, log) = fly("sitl/scenarios/payload.yaml", path.to_str().unwrap(), 400.0);
    let rl = summary["relearn"].as_array().expect("relearn[]");
    assert_eq!(rl.len(), 2, "{rl:?}");
    for (&(t_step, m_true), r) in steps.iter().zip(rl) {
        assert_eq!(r["trigger"], "bellman_residual", "{r}");
        let det = f(r, "detected_at_s");
        assert!(det > t_step && det <= t_step + 5.0, "detected at {det}");
        assert!(f(r, "switched_at_s") <= t_step + 20.0, "{r}");
        assert!((f(r, "mass_kg") / m_true - 1.0).abs() <= 0.02, "{r}");
        assert!(f(r, "actor_max_rel_error") <= 0.02, "{r}");
        assert!(f(&r["cost"], "ratio") <= 1.02, "{r}");
    }
    let texts: Vec<&str> = events(&log, "statustext")
        .iter()
        .filter_map(|e| e["text"].as_str())
        .collect();
    assert_eq!(
        texts
            .iter()
            .filter(|t| t.starts_with("IRL: policy residual ") && t.ends_with(", re-learning"))
            .count(),
        2,
        "{texts:?}"
    );
}
