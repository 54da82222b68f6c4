//! Acceptance: other valid masses, weights and saturation bounds learn their
//! own closed-form optimum within 2% (paper scenario physics, the vehicle
//! mass changed to match). Run in release.

use irl_pilot::compare::{run_compare, CompareOptions};
use irl_pilot::config::Config;
use irl_pilot::lqr;

fn check(m: f64, qp: f64, qv: f64, r: f64, kappa: f64) {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut cfg = Config::from_file(format!("{root}/config/paper.yaml"))
        .unwrap()
        .controller;
    cfg.vehicle.mass_kg = m;
    cfg.vehicle.hover_thrust_norm = m * 9.8 / 30.0;
    cfg.cost.q_position = qp;
    cfg.cost.q_velocity = qv;
    cfg.cost.r = r;
    cfg.cost.kappa_n = kappa;
    cfg.validate("controller").unwrap();
    let text = std::fs::read_to_string(format!("{root}/sitl/scenarios/paper.yaml"))
        .unwrap()
        .replace("mass_kg: 1.121", &format!("mass_kg: {m}"))
        .replace("max_thrust_n: 22.0", "max_thrust_n: 30.0");
    let sc = irl_sitl::Scenario::from_yaml_str(&text).unwrap();
    let rep = run_compare(&cfg, &sc, &CompareOptions::default()).unwrap();
    let ideal = lqr::ideal_weights(m, qp, qv, r, kappa);
    let tag = format!("m {m} qp {qp} qv {qv} r {r} kappa {kappa}");
    for i in 0..3 {
        for c in 0..2 {
            let (l, o) = (rep.learned.actor[i][c], ideal.actor[i][c]);
            assert!(
                (l / o - 1.0).abs() < 0.02,
                "{tag}: axis {i} actor {c}: {l} vs {o}"
            );
        }
    }
    for k in 0..9 {
        let (l, o) = (rep.learned.critic[k], ideal.critic[k]);
        assert!((l / o - 1.0).abs() < 0.02, "{tag}: critic {k}: {l} vs {o}");
    }
    assert!(rep.learned.switched_at_s.is_some(), "{tag}: never switched");
    assert!(
        rep.cost.learned <= 1.01 * rep.cost.optimal,
        "{tag}: {:?}",
        rep.cost
    );
}

#[test]
fn heavy_vehicle_cheap_control() {
    check(2.0, 2.0, 0.5, 0.5, 15.0);
}

#[test]
fn light_vehicle_expensive_control_tight_saturation() {
    check(0.8, 1.0, 2.0, 2.0, 6.0);
}

#[test]
fn stiff_position_weight() {
    check(1.5, 4.0, 1.0, 1.0, 10.0);
}

#[test]
fn paper_mass_after_payload() {
    // After a +30 % payload, m = 1.457 with Q = I, R = I gives
    // K2 = sqrt(2m+1) = 1.9784.
    check(1.457, 1.0, 1.0, 1.0, 10.0);
}
