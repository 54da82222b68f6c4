//! A velocity estimate that disagrees with the rate of the position estimate
//! (PX4's EKF2 on SIH, 0.05-0.3 m/s per axis) against config/px4.yaml's
//! controller, on the bundled SITL (sitl/scenarios/velocity-offset.yaml).
//! Run in release.

use irl_pilot::compare::{run_compare, CompareOptions, CompareReport};
use irl_pilot::config::Config;

fn fly(offset_filter: bool) -> CompareReport {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut cfg = Config::from_file(format!("{root}/config/px4.yaml"))
        .unwrap()
        .controller;
    cfg.velocity_offset.enabled = offset_filter;
    let sc = irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/velocity-offset.yaml"))
        .unwrap();
    run_compare(&cfg, &sc, &CompareOptions::default()).unwrap()
}

#[test]
fn the_velocity_offset_filter_keeps_the_learned_policy_linear_and_on_the_reference() {
    let with = fly(true);
    let without = fly(false);
    eprintln!(
        "with: actor {:.4} quad {:.4} rmse {:.4} | without: actor {:.4} quad {:.4} rmse {:.4}",
        with.learned.actor_max_rel_error,
        with.learned.actor_max_quadratic,
        with.rmse_m.learned,
        without.learned.actor_max_rel_error,
        without.learned.actor_max_quadratic,
        without.rmse_m.learned
    );
    assert!(with.learned.switched_at_s.is_some_and(|t| t <= 15.0));
    assert!(
        with.learned.actor_max_rel_error < 0.01,
        "{:?}",
        with.learned
    );
    assert!(
        with.learned.actor_max_quadratic < 0.004,
        "{:?}",
        with.learned
    );
    // The offset is what the filter is for: without it the same flight
    // learns a visibly non-linear policy and tracks worse.
    assert!(
        without.learned.actor_max_quadratic > 1.5 * with.learned.actor_max_quadratic,
        "{:?}",
        without.learned
    );
    // compare's evaluation starts from an initial error, so the steady
    // offset (K_v / K_p x 0.2 m/s = 0.15 m) is part of the RMS, not all.
    assert!(
        without.rmse_m.learned > 1.25 * with.rmse_m.learned,
        "with {:?}, without {:?}",
        with.rmse_m,
        without.rmse_m
    );
}
