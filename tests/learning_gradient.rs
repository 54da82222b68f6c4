//! The paper's gradient law (39) measured against batch least squares on the
//! same 100 s behaviour + probing flight (the paper's learning window).

use irl_pilot::compare::{gradient_comparison, CompareOptions};
use irl_pilot::config::Config;

#[test]
fn least_squares_and_gradient_law_on_the_same_flight() {
    let root = env!("CARGO_MANIFEST_DIR");
    let cfg = Config::from_file(format!("{root}/config/paper.yaml"))
        .unwrap()
        .controller;
    let sc = irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/paper.yaml")).unwrap();
    let g = gradient_comparison(&cfg, &sc, &CompareOptions::default(), 100.0).unwrap();
    println!(
        "least squares actor error {:.4}% in {:.2} ms; gradient law actor error {:.2}%, progress {:.3}% in {:.2} ms",
        100.0 * g.least_squares_actor_max_rel_error,
        g.least_squares_ms,
        100.0 * g.gradient_actor_max_rel_error,
        100.0 * g.gradient_progress,
        g.gradient_ms
    );
    assert!(g.least_squares_actor_max_rel_error < 0.01);
    assert!(g.gradient.iter().all(|w| w.is_finite()));
    // The gradient law (39) with Gamma = diag(50 I9, 5 I15) barely moves in
    // 100 s (docs/learning.md, "Least squares vs the gradient law"); least
    // squares is at the optimum.
    assert!(g.gradient_actor_max_rel_error > g.least_squares_actor_max_rel_error);
    assert!(g.gradient_progress.abs() < 0.5, "{}", g.gradient_progress);
    // ...but it did run: a no-op or a zero learning rate would leave the
    // actor where it started and the critic at zero (measured: the actor's
    // velocity gains moved 18.7% of the way, away from the optimum).
    assert!(g.gradient_progress.abs() > 0.05, "{}", g.gradient_progress);
    assert!(
        g.gradient[..9].iter().any(|w| w.abs() > 1e-6),
        "{:?}",
        g.gradient
    );
}

#[test]
fn gradient_method_never_passes_the_gate_and_keeps_the_behaviour_policy() {
    use irl_pilot::compare::learn;
    use irl_pilot::config::LearnerMethod;
    use irl_pilot::controller::Phase;
    use irl_pilot::record::EventKind;
    let root = env!("CARGO_MANIFEST_DIR");
    let mut cfg = Config::from_file(format!("{root}/config/paper.yaml"))
        .unwrap()
        .controller;
    cfg.learner.method = LearnerMethod::Gradient;
    cfg.learner.max_window_s = 20.0;
    let sc = irl_sitl::Scenario::from_file(format!("{root}/sitl/scenarios/paper.yaml")).unwrap();
    let opts = CompareOptions {
        max_learning_s: 25.0,
        ..Default::default()
    };
    let run = learn(&cfg, &sc, &opts).unwrap();
    assert_eq!(run.learner.phase(), Phase::Behaviour);
    // The core's events, as the daemon's pilot recorded them in the flight log.
    let kinds: Vec<EventKind> = run.events.iter().map(|&(_, k)| k).collect();
    assert!(kinds.contains(&EventKind::WindowExhausted), "{kinds:?}");
    assert!(!kinds.contains(&EventKind::Switch), "{kinds:?}");
    // Solves did run (the gradient law itself worked), the gate refused them.
    assert!(run.learner.controller().supervisor().solves() >= 10);
    assert!(run.learner.telemetry().position_error_m < 0.2);
}
