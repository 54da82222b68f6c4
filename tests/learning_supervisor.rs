//! Closed-loop behaviour of the learner (the façade every caller flies)
//! against the bundled SITL: re-learning after a mass change, fallback,
//! bumpless switch, stale solves, checkpoints, the split step; and the
//! Controller beneath it: airborne-only data, bad states, gaps, resumes.

use irl_pilot::compare::{
    learn, measurement_to_state, plant_steps_per_update, setpoint_to_target, step_closed_loop,
    CompareOptions,
};
use irl_pilot::config::{Config, ControllerConfig};
use irl_pilot::controller::{Controller, ControllerEvent, Phase};
use irl_pilot::learner::{Learner, LearnerEvent};
use irl_pilot::supervisor::BehaviourPolicy;
use nalgebra::Vector3;

fn paper() -> (ControllerConfig, irl_sitl::Scenario) {
    let root = env!("CARGO_MANIFEST_DIR");
    let cfg = Config::from_file(format!("{root}/config/paper.yaml")).unwrap();
    let sc = irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/paper.yaml")).unwrap();
    (cfg.controller, sc)
}

#[test]
fn behaviour_policy_flies_back_from_an_offset() {
    // A sign error in any frame conversion makes this diverge.
    let (mut cfg, sc) = paper();
    cfg.probing.enabled = false;
    let mut sim = irl_sitl::Sim::new(&sc, 1);
    let mut ctl = Learner::new(&cfg).unwrap();
    ctl.set_hover_thrust_norm(sim.hover_thrust_norm());
    ctl.pause(true);
    let steps = plant_steps_per_update(&sim, 50.0);
    step_closed_loop(&mut sim, &mut ctl, steps, true);
    sim.displace([0.5, -0.4, -0.3]);
    for _ in 0..(15 * 50) {
        step_closed_loop(&mut sim, &mut ctl, steps, true);
    }
    let tel = ctl.telemetry();
    assert!(
        tel.position_error_m < 0.03,
        "error {} m",
        tel.position_error_m
    );
}

/// The learned weights flying (panics if none).
fn learned_weights(l: &irl_pilot::learner::Learner) -> irl_pilot::irl::Weights {
    l.controller()
        .supervisor()
        .learned()
        .copied()
        .expect("a learned policy")
}

#[test]
fn relearning_after_a_mass_change_finds_the_new_optimum() {
    let (cfg, sc) = paper();
    let opts = CompareOptions::default();
    let mut run = learn(&cfg, &sc, &opts).unwrap();
    assert_eq!(run.learner.phase(), Phase::Learned);
    let first = learned_weights(&run.learner);
    // Payload: 1.121 -> 1.457 kg, the mass in (12) told (compare flies
    // without the estimator: the payload tests fly it).
    run.sim.set_mass_kg(1.457);
    run.learner.set_mass_kg(1.457);
    let now = run.sim.time_us();
    run.learner.relearn("payload", now);
    let ev = run.learner.after();
    assert!(ev.iter().any(|e| matches!(e,
        LearnerEvent::Controller(ControllerEvent::Relearn { reason, .. }) if reason == "payload")));
    assert_eq!(run.learner.phase(), Phase::Learning);
    assert!(run.learner.controller().buffer().is_empty());
    // The previous learned policy is now the behaviour policy.
    match run.learner.controller().supervisor().behaviour() {
        BehaviourPolicy::Actor { weights } => assert_eq!(*weights, first.actor),
        other => panic!("behaviour is {other:?}"),
    }
    let steps = plant_steps_per_update(&run.sim, 50.0);
    let t0 = run.sim.time_us();
    while run.learner.phase() != Phase::Learned {
        step_closed_loop(&mut run.sim, &mut run.learner, steps, false);
        assert!(
            run.sim.time_us() - t0 < 30_000_000,
            "no re-learned switch within 30 s"
        );
    }
    let w = learned_weights(&run.learner);
    let k2 = (2.0f64 * 1.457 + 1.0).sqrt() / 10.0;
    for i in 0..3 {
        assert!((w.actor[i][0] / 0.1 - 1.0).abs() < 0.02, "{:?}", w.actor[i]);
        assert!(
            (w.actor[i][1] / k2 - 1.0).abs() < 0.02,
            "{} vs {k2}",
            w.actor[i][1]
        );
    }
}

#[test]
fn tracking_error_bound_falls_back_to_the_behaviour_policy() {
    let (cfg, sc) = paper();
    let mut run = learn(&cfg, &sc, &CompareOptions::default()).unwrap();
    assert_eq!(run.learner.phase(), Phase::Learned);
    run.learner.after();
    run.sim.displace([2.5, 0.0, 0.0]);
    let steps = plant_steps_per_update(&run.sim, 50.0);
    let (_, ev) = step_closed_loop(&mut run.sim, &mut run.learner, steps, true);
    assert_eq!(run.learner.phase(), Phase::Fallback);
    assert!(ev.iter().any(|e| matches!(e,
        LearnerEvent::Controller(ControllerEvent::Fallback { error_m, .. }) if *error_m > 2.0)));
    // It keeps flying (behaviour policy) back toward the reference.
    for _ in 0..(15 * 50) {
        step_closed_loop(&mut run.sim, &mut run.learner, steps, true);
    }
    assert!(run.learner.telemetry().position_error_m < 0.1);
}

#[test]
fn switch_is_bumpless() {
    let (cfg, sc) = paper();
    let mut sim = irl_sitl::Sim::new(&sc, 1);
    let mut ctl = Learner::new(&cfg).unwrap();
    ctl.set_hover_thrust_norm(sim.hover_thrust_norm());
    let steps = plant_steps_per_update(&sim, 50.0);
    let mut prev: Option<irl_pilot::state::AttitudeSetpoint> = None;
    let (mut max_learning, mut max_switch) = (0.0f64, 0.0f64);
    for _ in 0..(20 * 50) {
        let m = sim.measure();
        let s = measurement_to_state(&m);
        let phase_before = ctl.phase();
        let sp = ctl.control(&s);
        sim.set_attitude_target(setpoint_to_target(&sp));
        for e in ctl.after() {
            if let LearnerEvent::Solve(req) = e {
                ctl.apply_solve(req.solve());
            }
        }
        if let Some(p) = prev {
            let jump = (sp.thrust_norm - p.thrust_norm).abs() / sp.thrust_norm
                + sp.q_ned_frd.angle_to(&p.q_ned_frd);
            match phase_before {
                Phase::Learning => max_learning = max_learning.max(jump),
                Phase::Switching => max_switch = max_switch.max(jump),
                _ => {}
            }
        }
        prev = Some(sp);
        for _ in 0..steps {
            sim.step();
        }
    }
    assert!(max_switch > 0.0, "no switch happened");
    assert!(
        max_switch <= 1.2 * max_learning,
        "switch step {max_switch} vs learning step {max_learning}"
    );
}

fn hover_state(t_us: u64, airborne: bool) -> irl_pilot::state::VehicleState {
    irl_pilot::state::VehicleState {
        time_us: t_us,
        pos_ned_m: Vector3::new(0.0, 1.0, -0.5),
        vel_ned_mps: Vector3::zeros(),
        q_ned_frd: nalgebra::UnitQuaternion::identity(),
        omega_frd_radps: Vector3::zeros(),
        specific_force_frd_mps2: None,
        airborne,
    }
}

#[test]
fn no_learning_data_on_the_ground() {
    let (cfg, _) = paper();
    let mut ctl = Controller::new(&cfg).unwrap();
    for k in 0..(10 * 50) {
        ctl.update(&hover_state(1_000_000 + k * 20_000, false));
        assert!(ctl.take_solve_request().is_none());
    }
    assert!(ctl.buffer().is_empty());
    ctl.update(&hover_state(20_000_000, true));
    assert_eq!(ctl.buffer().len(), 1);
}

/// The daemon's split step: `Learner::control` returns the same setpoint
/// as `Controller::update` and leaves the sample for `after` (after the
/// send); a caller that forgets gets it done by the next step, in order.
#[test]
fn control_leaves_the_learning_bookkeeping_for_after_the_setpoint() {
    let (mut cfg, _) = paper();
    // The bare controller has no mass estimate: compare like with like.
    cfg.mass_estimator.enabled = false;
    let mut whole = Controller::new(&cfg).unwrap();
    let mut split = Learner::new(&cfg).unwrap();
    let len = |l: &Learner| l.controller().buffer().len();
    for k in 0..50u64 {
        let s = hover_state(1_000_000 + k * 20_000, true);
        let a = whole.update(&s);
        let b = split.control(&s);
        assert_eq!((a.thrust_norm, a.q_ned_frd), (b.thrust_norm, b.q_ned_frd));
        assert_eq!(len(&split), k as usize, "the sample waits");
        assert!(split.after_due());
        split.after();
        assert_eq!(len(&split), k as usize + 1);
        assert!(!split.after_due());
        split.after();
        assert_eq!(len(&split), k as usize + 1, "done once");
    }
    assert_eq!(
        whole.buffer().samples(),
        split.controller().buffer().samples()
    );
    // Two steps without the bookkeeping: the second does the first's.
    split.control(&hover_state(2_000_000, true));
    split.control(&hover_state(2_020_000, true));
    assert_eq!(len(&split), 51);
    split.after();
    let last_two: Vec<bool> = split.controller().buffer().samples()[50..]
        .iter()
        .map(|x| x.contiguous)
        .collect();
    assert_eq!(len(&split), 52);
    assert_eq!(last_two, [true, true], "contiguous across the deferral");
}

#[test]
fn nan_state_is_refused_and_the_last_setpoint_held() {
    let (cfg, _) = paper();
    let mut ctl = Controller::new(&cfg).unwrap();
    let good = ctl.update(&hover_state(1_000_000, true));
    let mut bad = hover_state(1_020_000, true);
    bad.pos_ned_m.x = f64::NAN;
    let held = ctl.update(&bad);
    assert_eq!(held.q_ned_frd, good.q_ned_frd);
    assert_eq!(held.thrust_norm, good.thrust_norm);
    assert_eq!(held.time_boot_ms, 1020);
    assert!(ctl
        .drain_events()
        .iter()
        .any(|e| matches!(e, ControllerEvent::InvalidState { .. })));
    assert_eq!(ctl.buffer().len(), 1);
}

#[test]
fn stale_solve_after_relearn_is_ignored() {
    let (cfg, sc) = paper();
    let mut sim = irl_sitl::Sim::new(&sc, 1);
    let mut ctl = Learner::new(&cfg).unwrap();
    ctl.set_hover_thrust_norm(sim.hover_thrust_norm());
    let steps = plant_steps_per_update(&sim, 50.0);
    let req = loop {
        let s = measurement_to_state(&sim.truth());
        let sp = ctl.control(&s);
        sim.set_attitude_target(setpoint_to_target(&sp));
        let solve = ctl.after().into_iter().find_map(|e| match e {
            LearnerEvent::Solve(r) => Some(r),
            _ => None,
        });
        for _ in 0..steps {
            sim.step();
        }
        if let Some(r) = solve {
            break r;
        }
    };
    ctl.relearn("test", sim.time_us());
    let res = std::thread::spawn(move || req.solve()).join().unwrap();
    assert!(res.outcome.is_ok());
    ctl.apply_solve(res);
    assert_eq!(ctl.controller().supervisor().solves(), 0);
    assert!(ctl.controller().supervisor().last_solution().is_none());
}

#[test]
fn checkpoint_resume_keeps_the_learned_policy() {
    let (cfg, sc) = paper();
    let run = learn(&cfg, &sc, &CompareOptions::default()).unwrap();
    let cp = run.learner.checkpoint();
    let text = serde_json::to_string(&cp).unwrap();
    let back: irl_pilot::controller::Checkpoint = serde_json::from_str(&text).unwrap();
    let resumed = Learner::resume(&cfg, &back).unwrap();
    assert_eq!(resumed.phase(), Phase::Learned);
    // serde_json without `float_roundtrip` may differ in the last ulp.
    let (a, b) = (resumed.telemetry().weights, run.learner.telemetry().weights);
    for k in 0..24 {
        assert!(
            (a[k] - b[k]).abs() <= 1e-15 * b[k].abs().max(1e-3),
            "weight {k}: {} vs {}",
            a[k],
            b[k]
        );
    }
    assert!((resumed.hover_thrust_norm() - run.learner.hover_thrust_norm()).abs() < 1e-12);
    let mut broken = back.clone();
    broken.mass_estimate_kg = f64::NAN;
    assert!(Learner::resume(&cfg, &broken).is_err());
    broken = back;
    broken.version = 99;
    assert!(Learner::resume(&cfg, &broken).is_err());
}

#[test]
fn monitoring_residual_is_small_on_policy_and_rises_after_a_mass_step() {
    let root = env!("CARGO_MANIFEST_DIR");
    let cfg = Config::from_file(format!("{root}/config/realistic.yaml"))
        .unwrap()
        .controller;
    let sc =
        irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/realistic.yaml")).unwrap();
    let mut run = learn(&cfg, &sc, &CompareOptions::default()).unwrap();
    assert_eq!(run.learner.phase(), Phase::Learned);
    let steps = plant_steps_per_update(&run.sim, 50.0);
    for _ in 0..(15 * 50) {
        step_closed_loop(&mut run.sim, &mut run.learner, steps, false);
    }
    let before = run.learner.telemetry().bellman_residual;
    assert!(
        before.is_finite() && before < 0.01,
        "on-policy residual {before}"
    );
    // The same 10 s twice from here: at constant mass, and after a +30%
    // step. The rise is the step's, not the flight's.
    let (mut sim_same, mut ctl_same) = (run.sim.clone(), run.learner.clone());
    for _ in 0..(10 * 50) {
        step_closed_loop(&mut sim_same, &mut ctl_same, steps, false);
    }
    let same = ctl_same.telemetry().bellman_residual;
    run.sim.set_mass_kg(1.457);
    for _ in 0..(10 * 50) {
        step_closed_loop(&mut run.sim, &mut run.learner, steps, false);
    }
    let after = run.learner.telemetry().bellman_residual;
    assert!(
        same < 0.01 && after > 2.5 * same,
        "residual {before} -> {same} at constant mass, {after} after the step"
    );
    assert_eq!(run.learner.phase(), Phase::Learned);
}

/// Control given back after a gap (link loss, the pilot flew): the
/// reference's clock stops over the gap, the reference moves to where the
/// vehicle is, and no learning interval spans the gap.
#[test]
fn after_a_gap_the_reference_continues_from_the_vehicle() {
    let (cfg, _) = paper();
    let mut ctl = Controller::new(&cfg).unwrap();
    let last_us = 1_000_000 + 99 * 10_000;
    for i in 0..100 {
        ctl.update(&hover_state(1_000_000 + i * 10_000, true));
    }
    let before = ctl.reference_at(last_us);
    let n = ctl.buffer().len();
    ctl.resume_after_gap();
    let mut s = hover_state(last_us + 10_000_000, true);
    s.pos_ned_m = Vector3::new(2.0, -1.0, -3.0);
    ctl.update(&s);
    let r = ctl.reference_at(s.time_us);
    // NED (2, -1, -3) is ENU (-1, 2, 3).
    assert!(
        (r.pos_enu_m - Vector3::new(-1.0, 2.0, 3.0)).norm() < 1e-9,
        "{:?}",
        r.pos_enu_m
    );
    assert!(
        (r.vel_enu_mps - before.vel_enu_mps).norm() < 1e-12,
        "the reference clock stopped over the gap"
    );
    assert_eq!(ctl.buffer().len(), n + 1);
    // Without the call, 10 s later, the figure-8 reference has moved on.
    let mut other = Controller::new(&cfg).unwrap();
    for i in 0..100 {
        other.update(&hover_state(1_000_000 + i * 10_000, true));
    }
    other.update(&s);
    let moved = other.reference_at(s.time_us);
    assert!((moved.vel_enu_mps - before.vel_enu_mps).norm() > 1e-3);
}

/// A resumed flight starts where the vehicle is, `anchor: absolute` too: a
/// reference metres away is a fallback at once (measured: docs/daemon.md,
/// `records`).
#[test]
fn a_resumed_flight_starts_at_the_vehicle() {
    use irl_pilot::config::{Anchor, ReferenceConfig};
    let (mut cfg, _) = paper();
    cfg.reference = ReferenceConfig::Hover {
        position_enu_m: [0.0, 0.0, 1.0],
        anchor: Anchor::Absolute,
    };
    let cp = Controller::new(&cfg).unwrap().checkpoint();
    let mut s = hover_state(5_000_000, true);
    s.pos_ned_m = Vector3::new(2.14, 0.0, -1.0);
    let mut fresh = Controller::new(&cfg).unwrap();
    fresh.update(&s);
    let r = fresh.reference_at(s.time_us).pos_enu_m;
    assert!((r - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12, "absolute");
    let mut resumed = Controller::resume(&cfg, &cp).unwrap();
    resumed.update(&s);
    let r = resumed.reference_at(s.time_us).pos_enu_m;
    // NED (2.14, 0, -1) is ENU (0, 2.14, 1).
    assert!((r - Vector3::new(0.0, 2.14, 1.0)).norm() < 1e-12, "{r:?}");
    assert!(resumed.telemetry().position_error_m < 1e-12);
}
