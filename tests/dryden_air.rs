//! Dryden air, lockstep: the shipped PX4 configuration beside the bundled
//! SITL in `sitl/scenarios/dryden.yaml` (6 m/s at 20 ft from the
//! north-east, 4.2 m/s at the 3 m flown, MIL-F-8785C Dryden turbulence for
//! that wind: sigma_u = sigma_v 1.18 m/s, sigma_w 0.6 m/s, eddies of 23 m
//! along the wind and 3 m vertically; rotor inflow), several seeds, each
//! flight in about a second. What physics says must hold: the learner
//! switches to its policy, tracks better under it than under the probing
//! behaviour policy, and no failsafe fires. Mass steps are printed, not
//! asserted: a downdraft of seconds in this air still looks like a payload
//! now and then (10 flights in 100; docs/payload.md, "Outdoor air").

use std::time::Instant;

mod common;

use common::lockstep;

use lockstep::Flight;

/// `scenario` flown by `config/px4.yaml` in lockstep for `duration_s`.
fn fly(scenario: &str, seed: u64, duration_s: f64) -> Flight {
    lockstep::fly(scenario, "config/px4.yaml", seed, Some(duration_s))
}

/// Constant mass in Dryden air, 4 seeds, 120 s each: every flight switches
/// to the learned policy (within 60 s of the take-over), tracks better
/// learned than under the behaviour policy, and raises no failsafe.
#[test]
fn in_dryden_air_the_learner_switches_and_tracks_better_learned() {
    for seed in 1..=4 {
        let wall = Instant::now();
        let f = fly("sitl/scenarios/dryden.yaml", seed, 120.0);
        let wall_s = wall.elapsed().as_secs_f64();
        let entry = f.entry_s();
        let switched = f
            .events("switch")
            .first()
            .and_then(|e| e["t_s"].as_f64())
            .map(|s| s - entry);
        let steps = f.events("mass_step");
        for e in f.events("mass_change").iter().chain(&steps) {
            eprintln!("seed {seed}: {} s: {}", e["t_s"], e["text"]);
        }
        let relearns = f.summary["relearn"].as_array().map_or(0, Vec::len);
        let t = &f.summary["tracking"];
        let (b, l) = (
            t["behaviour_rms_m"].as_f64().unwrap_or(f64::NAN),
            t["learned_rms_m"].as_f64().unwrap_or(f64::NAN),
        );
        let failsafes = &f.summary["flight"]["failsafes"];
        eprintln!(
            "seed {seed}: switched {switched:.2?} s after entry, RMS learned {l:.3} m vs behaviour {b:.3} m, {} mass steps, {relearns} re-learns, failsafes {failsafes}, mass in use {} kg, {wall_s:.2} s wall",
            steps.len(),
            f.summary["flight"]["mass_estimate_kg"]
        );
        let switched = switched.unwrap_or_else(|| panic!("seed {seed}: never switched"));
        assert!(
            switched <= 60.0,
            "seed {seed}: switched {switched:.1} s after entry"
        );
        assert!(l < b, "seed {seed}: learned {l} m, behaviour {b} m");
        assert_eq!(
            failsafes.as_array().map(Vec::len),
            Some(0),
            "seed {seed}: {failsafes}"
        );
    }
}

/// A 20 % payload in the same air (`dryden-payload.yaml`: picked up at 60 s,
/// dropped at 120 s), 2 seeds: the flight stays failsafe-free and switches;
/// when the estimator finds each change is printed, not asserted.
#[test]
fn a_payload_in_dryden_air_flies_without_failsafe() {
    for seed in 1..=2 {
        let f = fly("sitl/scenarios/dryden-payload.yaml", seed, 170.0);
        for e in f.events("mass_change").iter().chain(&f.events("mass_step")) {
            eprintln!("seed {seed}: {} s: {}", e["t_s"], e["text"]);
        }
        let failsafes = &f.summary["flight"]["failsafes"];
        eprintln!(
            "seed {seed}: relearn {}, failsafes {failsafes}",
            f.summary["relearn"]
                .as_array()
                .map(|r| r
                    .iter()
                    .map(|x| format!(
                        "detected {} switched {} rel {:.3}",
                        x["detected_at_s"], x["switched_at_s"], x["rel_change"]
                    ))
                    .collect::<Vec<_>>()
                    .join("; "))
                .unwrap_or_default()
        );
        assert!(
            !f.events("switch").is_empty(),
            "seed {seed}: never switched"
        );
        assert_eq!(
            failsafes.as_array().map(Vec::len),
            Some(0),
            "seed {seed}: {failsafes}"
        );
    }
}
