//! Benchmarks of the core's two hot paths:
//! - one `Controller::update` while learning (probing, sample recording and
//!   solve scheduling included) - must stay at or below 20 us median;
//! - one policy-iteration solve (`SolveRequest::solve`) on 20 s of 50 Hz
//!   data - must stay at or below 5 ms, and runs off the control path.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use irl_pilot::compare::{
    measurement_to_state, plant_steps_per_update, setpoint_to_target, step_closed_loop,
};
use irl_pilot::config::Config;
use irl_pilot::controller::{Controller, SolveRequest};

/// A learning controller mid-flight and a recorded stream of states to feed it.
fn learning_fixture(
    config: &str,
    scenario: &str,
) -> (Controller, Vec<irl_pilot::state::VehicleState>) {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut cfg = Config::from_file(format!("{root}/{config}"))
        .unwrap()
        .controller;
    // Keep learning for the whole benchmark (never switch).
    cfg.learner.max_window_s = 1000.0;
    cfg.learner.convergence_consecutive = 1_000_000;
    let sc = irl_sitl::Scenario::from_file(format!("{root}/{scenario}")).unwrap();
    let mut sim = irl_sitl::Sim::new(&sc, 1);
    let mut ctl = Controller::new(&cfg).unwrap();
    ctl.set_hover_thrust_norm(sim.hover_thrust_norm());
    let steps = plant_steps_per_update(&sim, 50.0);
    for _ in 0..(5 * 50) {
        step_closed_loop(&mut sim, &mut ctl, steps, false, true);
    }
    let mut states = Vec::new();
    let mut shadow = ctl.clone();
    for _ in 0..2000 {
        let s = measurement_to_state(&sim.measure());
        let sp = shadow.update(&s);
        sim.set_attitude_target(setpoint_to_target(&sp));
        for _ in 0..steps {
            sim.step();
        }
        states.push(s);
    }
    (ctl, states)
}

/// A solve request holding 20 s of 50 Hz learning data.
fn solve_fixture(config: &str, scenario: &str) -> SolveRequest {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut cfg = Config::from_file(format!("{root}/{config}"))
        .unwrap()
        .controller;
    cfg.learner.min_data_s = 20.0;
    cfg.learner.solve_every_s = 20.0;
    let sc = irl_sitl::Scenario::from_file(format!("{root}/{scenario}")).unwrap();
    let mut sim = irl_sitl::Sim::new(&sc, 1);
    let mut ctl = Controller::new(&cfg).unwrap();
    ctl.set_hover_thrust_norm(sim.hover_thrust_norm());
    let steps = plant_steps_per_update(&sim, 50.0);
    loop {
        step_closed_loop(&mut sim, &mut ctl, steps, false, false);
        if let Some(req) = ctl.take_solve_request() {
            assert!(req.samples.len() >= 1000, "{} samples", req.samples.len());
            return req;
        }
    }
}

fn bench_update(c: &mut Criterion) {
    let (ctl, states) = learning_fixture("config/paper.yaml", "sitl/scenarios/paper.yaml");
    let mut g = c.benchmark_group("controller_update");
    g.bench_function("paper_learning", |b| {
        let base = ctl.clone();
        let mut ctl = ctl.clone();
        let mut k = 0;
        b.iter(|| {
            let sp = ctl.update(black_box(&states[k % states.len()]));
            // Drop requests: the solve is not on the control path.
            let _ = ctl.take_solve_request().map(|r| r.generation);
            k += 1;
            if k % states.len() == 0 {
                // Restart the stream without time going backwards.
                ctl = base.clone();
            }
            sp
        })
    });
    let (ctl_r, states_r) =
        learning_fixture("config/realistic.yaml", "sitl/scenarios/realistic.yaml");
    g.bench_function("realistic_learning", |b| {
        let base_r = ctl_r.clone();
        let mut ctl = ctl_r.clone();
        let mut k = 0;
        b.iter(|| {
            let sp = ctl.update(black_box(&states_r[k % states_r.len()]));
            let _ = ctl.take_solve_request().map(|r| r.generation);
            k += 1;
            if k % states_r.len() == 0 {
                ctl = base_r.clone();
            }
            sp
        })
    });
    g.finish();
}

fn bench_solve(c: &mut Criterion) {
    let mut g = c.benchmark_group("policy_iteration_solve_20s");
    let req = solve_fixture("config/paper.yaml", "sitl/scenarios/paper.yaml");
    g.bench_function("paper_least_squares", |b| {
        b.iter(|| black_box(req.clone()).solve())
    });
    let req_r = solve_fixture("config/realistic.yaml", "sitl/scenarios/realistic.yaml");
    g.bench_function("realistic_least_squares_smoothed", |b| {
        b.iter(|| black_box(req_r.clone()).solve())
    });
    g.finish();
}

criterion_group!(benches, bench_update, bench_solve);
criterion_main!(benches);
