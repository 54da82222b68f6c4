//! Benchmarks of the core's two hot paths:
//! - one learning step, `Learner::control` then `Learner::after` (the mass
//!   estimate, probing, sample recording and solve scheduling included) -
//!   must stay at or below 20 us median;
//! - one policy-iteration solve (`SolveRequest::solve`) on 20 s of 50 Hz
//!   data - must stay at or below 5 ms, and runs off the control path;
//! - the Pilot's part of the daemon's control path: an ODOMETRY message in
//!   flight -> its SET_ATTITUDE_TARGET out of the queue (no socket), the
//!   in-process share of `irl-pilot bench`'s "inside the daemon" latency.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use irl_pilot::compare::{
    measurement_to_state, plant_steps_per_update, setpoint_to_target, step_closed_loop,
};
use irl_pilot::config::Config;
use irl_pilot::controller::SolveRequest;
use irl_pilot::learner::{Learner, LearnerEvent};
use irl_pilot::pilot::drive::Vehicle as _;

/// A learner mid-flight (learning paused: it never switches) and a recorded
/// stream of states to feed it.
fn learning_fixture(
    config: &str,
    scenario: &str,
) -> (Learner, Vec<irl_pilot::state::VehicleState>) {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut cfg = Config::from_file(format!("{root}/{config}"))
        .unwrap()
        .controller;
    // Keep learning for the whole benchmark (never switch).
    cfg.learner.max_window_s = 1000.0;
    cfg.learner.convergence_consecutive = 1_000;
    let sc = irl_sitl::Scenario::from_file(format!("{root}/{scenario}")).unwrap();
    let mut sim = irl_sitl::Sim::new(&sc, 1);
    let mut ctl = Learner::new(&cfg).unwrap();
    ctl.set_hover_thrust_norm(sim.hover_thrust_norm());
    ctl.pause(true);
    let steps = plant_steps_per_update(&sim, 50.0);
    for _ in 0..(5 * 50) {
        step_closed_loop(&mut sim, &mut ctl, steps, false);
    }
    let mut states = Vec::new();
    let mut shadow = ctl.clone();
    for _ in 0..2000 {
        let s = measurement_to_state(&sim.measure());
        let sp = shadow.control(&s);
        shadow.after();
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
    let mut ctl = Learner::new(&cfg).unwrap();
    ctl.set_hover_thrust_norm(sim.hover_thrust_norm());
    let steps = plant_steps_per_update(&sim, 50.0);
    loop {
        let s = measurement_to_state(&sim.measure());
        let sp = ctl.control(&s);
        sim.set_attitude_target(setpoint_to_target(&sp));
        for e in ctl.after() {
            if let LearnerEvent::Solve(req) = e {
                assert!(req.samples.len() >= 1000, "{} samples", req.samples.len());
                return *req;
            }
        }
        for _ in 0..steps {
            sim.step();
        }
    }
}

fn bench_update(c: &mut Criterion) {
    let (ctl, states) = learning_fixture("config/paper.yaml", "sitl/scenarios/paper.yaml");
    let mut g = c.benchmark_group("learner_step");
    g.bench_function("paper_learning", |b| {
        let base = ctl.clone();
        let mut ctl = ctl.clone();
        let mut k = 0;
        b.iter(|| {
            let sp = ctl.control(black_box(&states[k % states.len()]));
            black_box(ctl.after());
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
            let sp = ctl.control(black_box(&states_r[k % states_r.len()]));
            black_box(ctl.after());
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

/// A Pilot flying (OFFBOARD, learning) against the sans-IO PX4 stand-in.
fn flying_pilot() -> (
    irl_pilot::pilot::Pilot,
    irl_pilot::bench::FakePx4,
    std::time::Duration,
) {
    use irl_pilot::bench::FakePx4;
    use irl_pilot::pilot::{Input, Output, Pilot, PilotOptions};
    use std::time::Duration;
    let mut cfg = Config::default();
    cfg.controller.reference = irl_pilot::config::ReferenceConfig::Hover {
        position_enu_m: [0.0, 0.0, 0.0],
        anchor: irl_pilot::config::Anchor::Start,
    };
    cfg.mission.duration_s = 86_400.0;
    let learner = Learner::new(&cfg.controller).unwrap();
    let mut pilot = Pilot::new(std::sync::Arc::new(cfg), learner, PilotOptions::default());
    let mut px4 = FakePx4::new(100.0);
    let me = mavlink::MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    let mut now = Duration::ZERO;
    let mut inbox = Vec::new();
    while irl_pilot::link::profile::px4::main_mode(px4.ctl.custom_mode)
        != irl_pilot::link::profile::px4::MAIN_OFFBOARD
        || now < Duration::from_secs(5)
    {
        now += Duration::from_millis(1);
        inbox.extend(px4.poll(now));
        inbox.push((
            me,
            mavlink::dialects::common::MavMessage::HEARTBEAT(Default::default()),
        ));
        for (h, m) in std::mem::take(&mut inbox) {
            if h.component_id == 191 {
                pilot.handle(now, Input::Tick);
            } else {
                pilot.handle(now, Input::Vehicle(&h, &m));
            }
            while let Some(o) = pilot.poll_output() {
                match o {
                    Output::Setpoint(m) | Output::Vehicle(m) | Output::AllLinks(m) => {
                        inbox.extend(px4.on_message(now, &me, &m))
                    }
                    Output::Solve(req) => {
                        pilot.handle(now, Input::Solved(Box::new(req.solve())));
                    }
                    _ => {}
                }
            }
        }
    }
    // From here the benchmark sends the states itself.
    px4.ctl.odometry = false;
    (pilot, px4, now)
}

fn bench_pilot_state(c: &mut Criterion) {
    use irl_pilot::bench::FakePx4;
    use irl_pilot::pilot::{Input, Output};
    use std::time::{Duration, Instant};
    let (mut pilot, mut px4, mut now) = flying_pilot();
    let me = mavlink::MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 0,
    };
    let vehicle = mavlink::MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let mut seq = 0u8;
    c.bench_function("pilot_state_to_setpoint", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                if now > Duration::from_secs(80_000) {
                    // Untimed: near the end of the mission (criterion asks
                    // for millions of states), a fresh flying pilot.
                    (pilot, px4, now) = flying_pilot();
                }
                now += Duration::from_millis(10);
                seq = seq.wrapping_add(1);
                let h = mavlink::MavHeader {
                    sequence: seq,
                    ..vehicle
                };
                let m = FakePx4::odometry(FakePx4::time_us(now), [0.1, -0.1, -1.4], [0.0; 3]);
                let t = Instant::now();
                pilot.handle(now, Input::Vehicle(&h, &m));
                let first = pilot.poll_output();
                spent += t.elapsed();
                let Some(Output::Setpoint(sp)) = first else {
                    panic!("no setpoint: {first:?}, {:?}", pilot.outcome());
                };
                // Untimed: the vehicle sees the setpoint, the rest of the
                // outputs are handled, the vehicle's heartbeats come in.
                let mut inbox = px4.on_message(now, &me, &sp);
                while let Some(o) = pilot.poll_output() {
                    if let Output::Solve(req) = o {
                        pilot.handle(now, Input::Solved(Box::new(req.solve())));
                    }
                }
                inbox.extend(px4.poll(now));
                for (h, m) in inbox {
                    pilot.handle(now, Input::Vehicle(&h, &m));
                    while pilot.poll_output().is_some() {}
                }
            }
            spent
        })
    });
}

criterion_group!(benches, bench_update, bench_solve, bench_pilot_state);
criterion_main!(benches);
