//! Acceptance: the paper's scenario and parameters (Section 4) at a 50 Hz
//! state rate, learned in-process against the bundled SITL. Run in release.

use irl_pilot::compare::{run_compare, run_files, CompareOptions};
use irl_pilot::config::Config;
use irl_pilot::lqr;

fn paper() -> (irl_pilot::config::ControllerConfig, irl_sitl::Scenario) {
    let cfg = Config::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.yaml")).unwrap();
    let sc = irl_sitl::Scenario::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sitl/scenarios/paper.yaml"
    ))
    .unwrap();
    (cfg.controller, sc)
}

#[test]
fn paper_scenario_learns_the_closed_form_optimum_within_15_s() {
    let (cfg, sc) = paper();
    let r = run_compare(&cfg, &sc, &CompareOptions::default()).unwrap();
    let ideal = lqr::ideal_weights(1.121, 1.0, 1.0, 1.0, 10.0);
    for i in 0..3 {
        let a = r.learned.actor[i];
        assert!((a[0] / 0.1 - 1.0).abs() < 0.01, "axis {i} K1: {a:?}");
        assert!((a[1] / 0.180056 - 1.0).abs() < 0.01, "axis {i} K2: {a:?}");
        for q in &a[2..] {
            assert!(q.abs() < 0.005, "axis {i} quadratic term {q}");
        }
    }
    for k in 0..9 {
        let c = r.learned.critic[k];
        assert!(
            (c / ideal.critic[k] - 1.0).abs() < 0.02,
            "critic {k}: {c} vs {}",
            ideal.critic[k]
        );
    }
    let sw = r.learned.switched_at_s.expect("switched");
    let conv = r.learned.converged_at_s.expect("converged");
    assert!(
        conv <= sw && sw <= 15.0,
        "converged {conv} s, switched {sw} s"
    );
    assert!(r.cost.learned <= 1.01 * r.cost.optimal, "{:?}", r.cost);
    // The behaviour policy costs clearly more (21-24 % above the optimum
    // on the paper scenario: docs/learning.md, "Measured").
    assert!(
        r.ratio.behaviour > 1.1 && r.ratio.behaviour < 1.35,
        "{:?}",
        r.ratio
    );
    assert!(r.learned.iterations >= 2 && r.learned.iterations <= 30);
}

#[test]
fn compare_command_writes_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let (report, table) = run_files(
        &std::path::Path::new(root).join("config/paper.yaml"),
        &std::path::Path::new(root).join("sitl/scenarios/paper.yaml"),
        dir.path(),
        &CompareOptions::default(),
    )
    .unwrap();
    assert!(table.contains("px4_default") && table.contains("ratio"));
    let text = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let actor = v["learned"]["actor"].as_array().unwrap();
    assert_eq!(actor.len(), 3);
    assert!(actor.iter().all(|a| a.as_array().unwrap().len() == 5));
    assert_eq!(v["learned"]["critic"].as_array().unwrap().len(), 9);
    for key in ["converged_at_s", "switched_at_s", "iterations"] {
        assert!(v["learned"][key].is_number(), "learned.{key}");
    }
    assert_eq!(v["optimal"]["actor"].as_array().unwrap().len(), 3);
    assert_eq!(v["optimal"]["critic"].as_array().unwrap().len(), 9);
    for key in ["behaviour", "learned", "optimal", "px4_default"] {
        let c = v["cost"][key].as_f64().unwrap();
        assert!(c.is_finite() && c > 0.0, "cost.{key}");
    }
    assert!((v["learned"]["critic"][0].as_f64().unwrap() - report.learned.critic[0]).abs() < 1e-12);
}

#[test]
fn bad_config_is_refused_with_key_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.yaml");
    std::fs::write(&bad, "controller:\n  cost:\n    kappa_n: -3\n").unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let err = run_files(
        &bad,
        &std::path::Path::new(root).join("sitl/scenarios/paper.yaml"),
        dir.path(),
        &CompareOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("controller.cost.kappa_n"), "{err}");
    assert!(!dir.path().join("summary.json").exists());
}
