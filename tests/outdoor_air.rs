//! Outdoor air, lockstep: the shipped PX4 configuration beside the bundled
//! SITL in ArduCopter-like wind and turbulence (`sitl/scenarios/
//! turbulence.yaml`: 6 m/s from the north-east, `SIM_WIND_TURB` 2 m/s, the
//! rotors losing thrust to the air flowing into them), over several seeds,
//! each flight in about a second. Before the fitted disturbance, the step
//! persistence, the window restart and the calibrated Bellman test, the
//! same flight raised 56 "mass steps" and 53 gate refusals at constant
//! mass and never switched (docs/payload.md, "Outdoor air").

mod common;

use common::lockstep;

use lockstep::Flight;

/// `scenario` flown by `config/px4.yaml` in lockstep (`duration_s`: the
/// mission's, or the demo's default).
fn fly(scenario: &str, seed: u64, duration_s: Option<f64>) -> Flight {
    lockstep::fly(scenario, "config/px4.yaml", seed, duration_s)
}

/// Constant mass in turbulence, 8 seeds. Before the
/// outdoor-air work every one of these flights raised dozens of mass steps
/// and none switched; before the heavier-step persistence one or two of the
/// eight raised a false step. Now: every flight switches (within 30 s of the
/// take-over, 15 s in the median) and tracks better learned than under
/// probing noise, no mass step and no re-learning in any, and the median
/// flight at least 85 % under the learned policy. 100 seeds:
/// `tests/outdoor_air_seeds.rs`.
#[test]
fn constant_mass_in_turbulence_learns_once_and_raises_little() {
    let (mut steps_all, mut relearns_all, mut clean) = (0, 0, 0);
    let (mut switches, mut shares) = (Vec::new(), Vec::new());
    for seed in 1..=8 {
        let f = fly("sitl/scenarios/turbulence.yaml", seed, Some(120.0));
        let entry = f.entry_s();
        let after_entry = f.first_event_s("switch").map(|s| s - entry);
        let steps = f.events("mass_step").len();
        let relearns = f.summary["relearn"].as_array().map_or(0, Vec::len);
        for e in f.events("mass_change").iter().chain(&f.events("mass_step")) {
            eprintln!("seed {seed}: {} s: {}", e["t_s"], e["text"]);
        }
        // The first estimate replaces the configured mass at most once, as such.
        assert!(f.events("mass_settled").len() <= 1, "seed {seed}");
        let share = f.share("learned");
        let t = &f.summary["tracking"];
        let (b, l) = (
            t["behaviour_rms_m"].as_f64().unwrap_or(f64::NAN),
            t["learned_rms_m"].as_f64().unwrap_or(f64::NAN),
        );
        eprintln!(
            "seed {seed}: switched {after_entry:.2?} s after entry, {steps} mass steps, {relearns} re-learns, {:.1} % learned, RMS learned {l:.3} m vs behaviour {b:.3} m",
            share * 100.0
        );
        // No steady offset in the steady 6 m/s wind (the disturbance
        // observer's feed-forward): the mean north and east error of the
        // learned phase within 2 cm.
        let learned: Vec<_> = f
            .log
            .iter()
            .filter(|r| r["type"] == "state" && r["phase"] == "learned")
            .collect();
        for (axis, name) in [(0, "north"), (1, "east")] {
            let mean = learned
                .iter()
                .map(|r| {
                    r["pos_ned_m"][axis].as_f64().unwrap() - r["ref_ned_m"][axis].as_f64().unwrap()
                })
                .sum::<f64>()
                / learned.len() as f64;
            assert!(
                mean.abs() < 0.02,
                "seed {seed}: mean {name} error {mean:.3} m"
            );
        }
        let switched = after_entry.unwrap_or_else(|| panic!("seed {seed}: never switched"));
        assert!(
            switched <= 30.0,
            "seed {seed}: switched {switched:.1} s after entry"
        );
        assert!(
            l < b && l < 0.2,
            "seed {seed}: learned {l} m, behaviour {b} m"
        );
        steps_all += steps;
        relearns_all += relearns;
        clean += usize::from(steps == 0 && relearns == 0);
        switches.push(switched);
        shares.push(share);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[3] + v[4]) / 2.0
    };
    let (sw, sh) = (median(&mut switches), median(&mut shares));
    eprintln!(
        "8 flights: {steps_all} mass steps, {relearns_all} re-learns, {clean} clean; median switch {sw:.2} s after entry, median {:.1} % learned",
        sh * 100.0
    );
    assert_eq!(steps_all, 0, "mass steps in 8 flights");
    assert_eq!(relearns_all, 0, "re-learnings in 8 flights");
    assert_eq!(clean, 8, "{clean} of 8 flights clean");
    assert!(sw <= 15.0, "median switch {sw:.2} s after entry");
    assert!(sh >= 0.85, "median {:.1} % learned", sh * 100.0);
}

/// A payload in the same air, picked up at 60 s and dropped at 120 s
/// (`scenario`), seeds 1 to `seeds`: each change in (12) within `found_s`,
/// re-learned for (the re-learned policy switched in within `switched_s` of
/// the change), the re-learning named by its trigger with the mass's sign
/// and a size in `rel`; nothing before it. The delays found, s.
fn payload_is_found_and_named(
    scenario: &str,
    seeds: u64,
    found_s: f64,
    switched_s: f64,
    rel: std::ops::Range<f64>,
) -> Vec<f64> {
    let mut delays = Vec::new();
    for seed in 1..=seeds {
        let f = fly(scenario, seed, Some(170.0));
        let steps: Vec<f64> = f
            .events("mass_step")
            .into_iter()
            .map(|e| e["t_s"].as_f64().unwrap())
            .collect();
        assert!(steps.iter().all(|&t| t >= 60.0), "seed {seed}: {steps:?}");
        let changes = f.events("mass_change");
        for (k, (t_change, sign)) in [(60.0, "+"), (120.0, "-")].into_iter().enumerate() {
            let found = steps
                .iter()
                .find(|&&t| t >= t_change)
                .unwrap_or_else(|| panic!("seed {seed}: nothing after {t_change} s"));
            let r = &f.summary["relearn"][k];
            let switched = r["switched_at_s"].as_f64().unwrap_or(f64::NAN) - t_change;
            eprintln!(
                "{scenario} seed {seed}: the {t_change} s change in (12) {:.2} s after it, switched {switched:.2} s after it",
                found - t_change
            );
            assert!(
                found - t_change <= found_s,
                "seed {seed}: {:.2} s",
                found - t_change
            );
            delays.push(found - t_change);
            let c = changes
                .iter()
                .find(|e| e["t_s"].as_f64().unwrap() >= t_change)
                .unwrap_or_else(|| panic!("seed {seed}: no re-learning after {t_change} s"));
            // Named by what fired, with the mass's sign: the estimate's test
            // ("mass -17% (1.12 kg)"), or the Bellman test when the policy
            // stopped fitting first ("policy residual ...; mass 1.204 kg
            // (-15% since the switch)").
            let text = c["text"].as_str().unwrap();
            let named = text.starts_with(&format!("mass {sign}"))
                || (text.starts_with("policy residual ") && text.contains(&format!("({sign}")));
            assert!(named, "seed {seed}: {text}");
            let size = r["rel_change"].as_f64().unwrap().abs();
            assert!(rel.contains(&size), "seed {seed}: {size}");
            assert!(switched <= switched_s, "seed {seed}: {r}");
        }
    }
    delays
}

/// A 30 % payload (`turbulence-payload-30.yaml`: picked up at 60 s, +30 %,
/// dropped at 120 s, -23 %), four seeds: each change in (12) within 3 s
/// and the re-learned policy flown within 15 s of it (measured 10.0-13.0 s;
/// 10.0-13.4 s over seeds 1-8, the actor within 0.5 %). While the
/// regression took each sample's own mass in use (lagging the truth after
/// a step) and three converged solves, one re-learning in four or five
/// needed 17-21 s (actor up to 12 % from the optimum).
#[test]
fn a_30_percent_payload_in_turbulence_is_found_within_3_s_and_relearned_within_15_s() {
    let d = payload_is_found_and_named(
        "sitl/scenarios/turbulence-payload-30.yaml",
        4,
        3.0,
        15.0,
        0.18..0.4,
    );
    eprintln!("30 % payload: found {d:.2?} s after the changes");
}

/// A 20 % payload (`turbulence-payload.yaml`, +20 % at 60 s, -17 % at
/// 120 s), three seeds: in 2 s a 20 % payload is no more than the air's
/// longest thrust losses (docs/payload.md, "Outdoor air"), so the heavier
/// step is believed on its second re-fit, 4 s after it: found within 5 s,
/// the lighter one within 3 s, each re-learned for within 20 s (measured
/// 10.0-13.5 s; 10.0-16.4 s over seeds 1-8).
#[test]
fn a_20_percent_payload_in_turbulence_is_found_within_5_s_and_named() {
    let d = payload_is_found_and_named(
        "sitl/scenarios/turbulence-payload.yaml",
        3,
        5.0,
        20.0,
        0.1..0.3,
    );
    eprintln!("20 % payload: found {d:.2?} s after the changes");
    for (k, delay) in d.iter().enumerate().filter(|(k, _)| k % 2 == 1) {
        assert!(*delay <= 3.0, "drop {k}: {delay:.2} s");
    }
}

/// A guessed mass 40 % off (the vehicle 40 % heavier than its parameters
/// say, from the start) in the same air: the first certain estimate is told
/// as the configured mass corrected, learning starts from it, and one
/// window is all it costs: switched within 15 s of the take-over, no step
/// and no re-learning after it.
#[test]
fn a_config_mass_40_percent_off_costs_one_window_and_no_relearning() {
    for seed in 1..=3 {
        let f = fly("sitl/scenarios/turbulence-heavy.yaml", seed, Some(90.0));
        let entry = f.entry_s();
        let settled = f.events("mass_settled");
        assert_eq!(settled.len(), 1, "seed {seed}");
        let text = settled[0]["text"].as_str().unwrap();
        eprintln!("seed {seed}: {text} at {}", settled[0]["t_s"]);
        assert!(text.contains("% from the config"), "{text}");
        let switch = f.first_event_s("switch").expect("switched");
        eprintln!("seed {seed}: switched {:.2} s after entry", switch - entry);
        assert!(
            switch - entry <= 15.0,
            "seed {seed}: switched {:.1} s after entry",
            switch - entry
        );
        assert!(f.events("window_restarted").len() <= 1, "seed {seed}");
        assert_eq!(f.events("mass_change").len(), 0, "seed {seed}");
        assert_eq!(
            f.summary["relearn"].as_array().map(Vec::len),
            Some(0),
            "seed {seed}"
        );
        let m = f.summary["flight"]["mass_estimate_kg"].as_f64().unwrap();
        assert!(m / 1.121 > 1.3, "seed {seed}: {m} kg in use");
    }
}

/// The optimum of the plant, not only of the model: in `gusts.yaml` (2 m/s
/// wind, 1.5 m/s gusts, a 4 m/s squall) the policy learned with the
/// shipped vehicle cost (`config/px4.yaml`, q_position 16) costs no more
/// than the behaviour policy and PX4's default gains flown from the same
/// state on the same cost (the demo's comparison), and no failsafe fires.
/// With the paper's cost (`config/realistic.yaml`, Q = R = I) it does lose
/// to PX4's gains there (127.8 against 122.2): docs/learning.md, "Which
/// cost outdoors".
#[test]
fn in_gusts_the_learned_policy_costs_least_on_the_vehicle_cost() {
    let f = fly("sitl/scenarios/gusts.yaml", 1, None);
    let c = &f.summary["cost"];
    let cost = |k: &str| c[k].as_f64().unwrap_or_else(|| panic!("{k} in {c}"));
    let (learned, behaviour, px4) = (cost("learned"), cost("behaviour"), cost("px4_default"));
    eprintln!(
        "gusts, px4.yaml: learned {learned:.2}, behaviour {behaviour:.2}, PX4 defaults {px4:.2}"
    );
    assert!(learned <= behaviour && learned <= px4, "{c}");
    let failsafes = &f.summary["flight"]["failsafes"];
    assert_eq!(failsafes.as_array().map(Vec::len), Some(0), "{failsafes}");
}

/// Remark 4's monitor alone in the same air: with the estimate's test out
/// of reach (`rel_threshold` 0.9) and the shipped, air-calibrated Bellman
/// test, the 30 % payload picked up at 60 s (`turbulence-payload-30.yaml`)
/// is still found by the policy residual, four seeds, each within 10 s of
/// the pick-up and named by it ("policy residual 0.68 over 0.25; ... (+29%
/// since the switch)"). A threshold raised far enough to hide the air
/// would hide this too. Measured over 10 seeds: 4.2-4.8 s, residuals
/// 0.52-0.92 against thresholds 0.25-0.40.
#[test]
fn in_turbulence_the_residual_alone_finds_a_30_percent_payload() {
    let dir = tempfile::tempdir().unwrap();
    let path = lockstep::px4_config_with(dir.path(), |cfg| {
        cfg.controller.mass_change.rel_threshold = 0.9;
    });
    for seed in 1..=4 {
        let f = lockstep::fly(
            "sitl/scenarios/turbulence-payload-30.yaml",
            &path,
            seed,
            Some(80.0),
        );
        let rl = f.summary["relearn"].as_array().expect("relearn[]");
        assert_eq!(rl.len(), 1, "seed {seed}: {rl:?}");
        assert_eq!(rl[0]["trigger"], "bellman_residual", "seed {seed}: {rl:?}");
        let found = rl[0]["detected_at_s"].as_f64().unwrap() - 60.0;
        let text = f.events("mass_change")[0]["text"].as_str().unwrap();
        eprintln!("seed {seed}: found {found:.2} s after the pick-up: {text}");
        assert!(found > 0.0 && found <= 10.0, "seed {seed}: {found:.2} s");
        assert!(
            text.starts_with("policy residual ") && text.contains("(+"),
            "seed {seed}: {text}"
        );
    }
}

/// A seed is a flight: flown twice in lockstep, the same seed writes the
/// same flight log, bit for bit, from boot (the demo's runtime runs on
/// simulated time: `demo::runtime`), and another seed another flight. What
/// lets `irl-pilot demo --seed N` replay a CI seed's failure.
#[test]
fn a_seed_flies_the_same_flight_twice() {
    // The start line names the loopback port the SITL was given.
    let body = |f: &Flight| -> Vec<String> {
        f.jsonl
            .lines()
            .filter(|l| !l.contains(r#""kind":"start""#))
            .map(str::to_string)
            .collect()
    };
    let turbulence = "sitl/scenarios/turbulence.yaml";
    let a = body(&fly(turbulence, 7, Some(40.0)));
    let b = body(&fly(turbulence, 7, Some(40.0)));
    let c = body(&fly(turbulence, 8, Some(40.0)));
    assert!(a.len() > 1000, "{} records", a.len());
    let same = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    assert_eq!(
        (same, a.len()),
        (b.len(), b.len()),
        "seed 7 twice: the first {same} records equal; then {:?} / {:?}",
        a.get(same),
        b.get(same)
    );
    let same_c = a.iter().zip(&c).filter(|(x, y)| x == y).count();
    assert!(
        same_c < a.len() / 2,
        "seeds 7 and 8: {same_c} equal records"
    );
}

/// A guessed mass in still air, set up as PX4 users leave it: the vehicle
/// of `px4-sih.yaml` (PX4 SIH's: 20 N of thrust) at 0.8 or 1.6 kg,
/// `vehicle.mass_kg` 1.0 kg, `kappa_n` 9, the thrust anchored at PX4's
/// default hover thrust for that mass (0.4903 of full thrust). Learning
/// starts on the first certain estimate, which is still settling (0.842 kg
/// for 0.8): the total-force regression takes the newest estimate for every
/// sample, so every axis of the learned actor is within 1 % of the optimum
/// for the mass in use and its quadratic terms within 0.01. With each
/// sample's own mass the vertical axis learned 4.8 % / 0.038 off at 0.8 kg
/// (beside PX4 SIH: 4.2 % / 0.060). Measured: the vertical axis 0.39 % /
/// 0.006 at 0.8 kg and 0.30 % / 0.005 at 1.6 kg, the horizontal within
/// 0.7 %.
#[test]
fn a_guessed_mass_is_learned_for_on_every_axis() {
    let dir = tempfile::tempdir().unwrap();
    let config = lockstep::px4_config_with(dir.path(), |cfg| {
        cfg.controller.vehicle.mass_kg = 1.0;
        cfg.controller.cost.kappa_n = 9.0;
        cfg.mission.hover_thrust = irl_pilot::config::HoverThrustSource::Config;
        cfg.controller.vehicle.hover_thrust_norm = 1.0 * 9.80665 / 20.0;
    });
    let text = std::fs::read_to_string(common::root().join("sitl/scenarios/px4-sih.yaml")).unwrap();
    for mass_kg in [0.8, 1.6] {
        let mut sc: serde_yaml::Value = serde_yaml::from_str(&text).unwrap();
        sc["vehicle"]["mass_kg"] = mass_kg.into();
        let scenario = dir.path().join(format!("sih-{mass_kg}.yaml"));
        std::fs::write(&scenario, serde_yaml::to_string(&sc).unwrap()).unwrap();
        let f = lockstep::fly(&scenario, &config, 1, Some(60.0));
        let s = &f.summary;
        let in_use = s["optimal_for_mass_in_use"]["mass_kg"].as_f64().unwrap();
        assert!(
            (in_use / mass_kg - 1.0).abs() < 0.01,
            "{mass_kg} kg: {in_use} in use"
        );
        for axis in 0..3 {
            let w = &s["learned"]["actor"][axis];
            let o = &s["optimal_for_mass_in_use"]["actor"][axis];
            let rel = |c: usize| (w[c].as_f64().unwrap() / o[c].as_f64().unwrap() - 1.0).abs();
            let quad = (2..5)
                .map(|c| w[c].as_f64().unwrap().abs())
                .fold(0.0, f64::max);
            eprintln!(
                "{mass_kg} kg, axis {axis}: actor {:.2} % / {:.2} % off, quadratic {quad:.4}",
                rel(0) * 100.0,
                rel(1) * 100.0
            );
            assert!(
                rel(0) < 0.01 && rel(1) < 0.01,
                "{mass_kg} kg, axis {axis}: {w} vs {o}"
            );
            assert!(quad <= 0.01, "{mass_kg} kg, axis {axis}: {w}");
        }
    }
}
