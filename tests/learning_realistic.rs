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

/// Why the shipped config smooths and regresses on the total force: the
/// same noisy flight (same seed, same 20 s) learns with them and does not
/// with the paper-literal regressor (the commanded thrust through the
/// measured attitude, raw samples). Both flights solve from the same data
/// rate; the literal one's weights stay off the optimum or never pass the
/// gate, the shipped one's land within 2 %.
#[test]
fn smoothing_and_total_force_are_what_learn_the_noisy_realistic_case() {
    let root = env!("CARGO_MANIFEST_DIR");
    let shipped = Config::from_file(format!("{root}/config/realistic.yaml"))
        .unwrap()
        .controller;
    let mut literal = shipped.clone();
    literal.learner.smoother.enabled = false;
    literal.learner.applied_control = irl_pilot::config::AppliedControl::MeasuredAttitude;
    let sc =
        irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/realistic.yaml")).unwrap();
    let opts = CompareOptions {
        max_learning_s: 20.0,
        ..Default::default()
    };
    let good = run_compare(&shipped, &sc, &opts).unwrap().learned;
    let bad = run_compare(&literal, &sc, &opts).unwrap().learned;
    eprintln!(
        "shipped: switched {:?}, actor {:.3} %, residual {:.2e}, {} solves; \
         paper-literal: switched {:?}, actor {:.3} %, residual {:.2e}, {} solves",
        good.switched_at_s,
        good.actor_max_rel_error * 100.0,
        good.residual,
        good.solves,
        bad.switched_at_s,
        bad.actor_max_rel_error * 100.0,
        bad.residual,
        bad.solves
    );
    assert!(good.switched_at_s.is_some(), "{good:?}");
    assert!(good.actor_max_rel_error < 0.02, "{good:?}");
    // The literal flight did learn (solved on its data) ...
    assert!(bad.solves >= 3, "{bad:?}");
    // ... and what it learned is not the optimum.
    assert!(
        bad.switched_at_s.is_none() || bad.actor_max_rel_error > 0.02,
        "{bad:?}"
    );
    assert!(
        bad.actor_max_rel_error > 5.0 * good.actor_max_rel_error,
        "paper-literal {} vs shipped {}",
        bad.actor_max_rel_error,
        good.actor_max_rel_error
    );
}
