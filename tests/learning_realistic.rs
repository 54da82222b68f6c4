//! Acceptance: the realistic scenario (motor lag, drag, wind and gusts,
//! sensor noise) with config/realistic.yaml. Run in release.

use irl_pilot::compare::{run_compare, CompareOptions};
use irl_pilot::config::Config;
use irl_pilot::lqr;

#[test]
fn realistic_scenario_learns_within_2_percent_and_costs_within_3() {
    let root = env!("CARGO_MANIFEST_DIR");
    let cfg = Config::from_file(format!("{root}/config/realistic.yaml"))
        .unwrap()
        .controller;
    let sc =
        irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/realistic.yaml")).unwrap();
    let ideal = lqr::ideal_weights(1.121, 1.0, 1.0, 1.0, 10.0);
    for seed in [1, 2] {
        let opts = CompareOptions {
            seed,
            ..Default::default()
        };
        let r = run_compare(&cfg, &sc, &opts).unwrap();
        for i in 0..3 {
            for c in 0..2 {
                let (l, o) = (r.learned.actor[i][c], ideal.actor[i][c]);
                assert!(
                    (l / o - 1.0).abs() < 0.02,
                    "seed {seed} axis {i} actor {c}: {l} vs {o}"
                );
            }
            for q in &r.learned.actor[i][2..] {
                assert!(q.abs() < 0.01, "seed {seed} axis {i} quadratic {q}");
            }
        }
        for k in 0..9 {
            let (l, o) = (r.learned.critic[k], ideal.critic[k]);
            assert!(
                (l / o - 1.0).abs() < 0.02,
                "seed {seed} critic {k}: {l} vs {o}"
            );
        }
        assert!(r.learned.switched_at_s.unwrap() <= 15.0);
        assert!(
            r.cost.learned <= 1.03 * r.cost.optimal,
            "seed {seed}: {:?}",
            r.cost
        );
        assert!(
            r.cost.learned < r.cost.behaviour,
            "seed {seed}: {:?}",
            r.cost
        );
    }
}

#[test]
fn without_smoothing_and_total_force_the_noisy_realistic_case_is_not_learned() {
    // The reason for those two choices: with the paper-literal regressor the
    // same flight never passes the gate (or learns nonsense).
    let root = env!("CARGO_MANIFEST_DIR");
    let mut cfg = Config::from_file(format!("{root}/config/realistic.yaml"))
        .unwrap()
        .controller;
    cfg.learner.smoother.enabled = false;
    cfg.learner.applied_control = irl_pilot::config::AppliedControl::MeasuredAttitude;
    let sc =
        irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/realistic.yaml")).unwrap();
    let opts = CompareOptions {
        max_learning_s: 20.0,
        ..Default::default()
    };
    let r = run_compare(&cfg, &sc, &opts).unwrap();
    assert!(
        r.learned.switched_at_s.is_none() || r.learned.actor_max_rel_error > 0.02,
        "{:?}",
        r.learned
    );
}
