//! The core on the bare plant, no pilot, no MAVLink: the SITL's
//! measurement into the core, its setpoint into the plant.
//!
//! `compare` learns through the daemon's `Pilot` (`super::flight`); this
//! room is for what is not a flight of the daemon:
//! - [`evaluate`]: the cost (14) of a *fixed* policy from a cloned
//!   post-learning plant and controller. It integrates on the plant's true
//!   state with the controller's commanded virtual control at every step,
//!   flies four policies from the identical state (a `Pilot` can be neither
//!   cloned nor told to fly a given policy), and flies the PX4-default
//!   cascade in place of the actor (`Controller::update_with_policy`): none
//!   of that is a decision the daemon makes, so going through the pilot
//!   would add a mission per policy and change nothing measured.
//! - [`step_closed_loop`] and the conversions: a [`Learner`] (the façade
//!   the daemon flies) on the plant, for the core's closed-loop tests and
//!   benchmarks (`tests/learning_supervisor.rs`, `benches/core.rs`).

use irl_sitl::{AttitudeTarget, Measurement, Sim};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::controller::Controller;
use crate::frames;
use crate::irl::cost::stage_cost;
use crate::learner::{Learner, LearnerEvent};
use crate::outer_loop;
use crate::px4_cascade::{Px4Cascade, Px4Gains};
use crate::state::{AttitudeSetpoint, VehicleState};
use crate::supervisor::BehaviourPolicy;

use super::{CompareOptions, PolicyEval};

/// Convert a SITL measurement to the core's input.
pub fn measurement_to_state(m: &Measurement) -> VehicleState {
    let [w, x, y, z] = m.q_ned_frd;
    VehicleState {
        time_us: m.time_us,
        pos_ned_m: Vector3::from(m.pos_ned_m),
        vel_ned_mps: Vector3::from(m.vel_ned_mps),
        q_ned_frd: UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
        omega_frd_radps: Vector3::from(m.omega_frd_radps),
        specific_force_frd_mps2: Some(Vector3::from(m.specific_force_frd_mps2)),
        airborne: !m.landed,
    }
}

/// Convert the core's setpoint to a SITL attitude target.
pub fn setpoint_to_target(sp: &AttitudeSetpoint) -> AttitudeTarget {
    let q = sp.q_ned_frd;
    AttitudeTarget {
        q_ned_frd: [q.w, q.i, q.j, q.k],
        body_rates_frd_radps: Some(sp.body_rates_frd_radps.into()),
        thrust_norm: sp.thrust_norm,
    }
}

/// Physics steps of the plant per state at `rate_hz`.
pub fn plant_steps_per_update(sim: &Sim, rate_hz: f64) -> usize {
    ((1e6 / rate_hz) / sim.dt_us() as f64).round().max(1.0) as usize
}

/// One closed-loop step: measure, control, command, the learner's
/// bookkeeping, advance the plant. A solve the learner asks for is run
/// inline (synchronously); pause the learner ([`Learner::pause`]) for a
/// flight without. Returns the state and the learner's other events.
pub fn step_closed_loop(
    sim: &mut Sim,
    learner: &mut Learner,
    steps: usize,
    truth: bool,
) -> (VehicleState, Vec<LearnerEvent>) {
    let m = if truth { sim.truth() } else { sim.measure() };
    let s = measurement_to_state(&m);
    let sp = learner.control(&s);
    sim.set_attitude_target(setpoint_to_target(&sp));
    let mut events = learner.after();
    let solves: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            LearnerEvent::Solve(req) => Some((**req).clone()),
            _ => None,
        })
        .collect();
    events.retain(|e| !matches!(e, LearnerEvent::Solve(_)));
    for req in solves {
        learner.apply_solve(req.solve());
    }
    for _ in 0..steps {
        sim.step();
    }
    (s, events)
}

/// Which policy an evaluation flight uses.
#[derive(Debug, Clone, Copy)]
pub enum EvalPolicy {
    /// A fixed policy through the controller (behaviour, learned, LQR).
    Fixed(BehaviourPolicy),
    /// The PX4-default cascade.
    Px4(Px4Gains),
}

/// Fly `policy` from (sim, ctl) for `duration_s` after displacing the
/// vehicle by `error_ned_m`; integrate the cost (14) on the true state.
pub fn evaluate(
    sim: &Sim,
    ctl: &Controller,
    policy: EvalPolicy,
    error_ned_m: [f64; 3],
    opts: &CompareOptions,
) -> PolicyEval {
    let mut sim = sim.clone();
    let mut ctl = ctl.clone();
    sim.displace(error_ned_m);
    let now = sim.time_us();
    let mut cascade = None;
    match policy {
        EvalPolicy::Fixed(p) => ctl.set_fixed_policy(p, now),
        EvalPolicy::Px4(g) => {
            ctl.set_fixed_policy(*ctl.supervisor().behaviour(), now);
            cascade = Some(Px4Cascade::new(g));
        }
    }
    let _ = ctl.drain_events();
    let steps = plant_steps_per_update(&sim, opts.state_rate_hz);
    let dt = 1.0 / opts.state_rate_hz;
    let n = (opts.eval_duration_s * opts.state_rate_hz).round() as usize;
    let c = ctl.config().cost.clone();
    let mass = ctl.mass_estimate_kg();
    let (mut cost, mut se, mut max_after) = (0.0, 0.0, 0.0f64);
    for k in 0..n {
        let truth = sim.truth();
        let m = if opts.truth_measurements {
            truth
        } else {
            sim.measure()
        };
        let s = measurement_to_state(&m);
        let sp = match cascade.as_mut() {
            Some(cas) => {
                let mut f = |xi: &[f64; 6], r: &crate::reference::RefSample, h: f64| {
                    cas.control(xi, r, h, mass)
                };
                ctl.update_with_policy(&s, &mut f)
            }
            None => ctl.update(&s),
        };
        sim.set_attitude_target(setpoint_to_target(&sp));
        // Cost on the true state with the total commanded virtual control
        // (disturbance cancellation included, so that every policy pays for
        // holding against the wind).
        let u = ctl.telemetry().u_cmd_enu_n;
        let r = ctl.reference_at(truth.time_us);
        let pos = frames::enu_from_ned(&Vector3::from(truth.pos_ned_m));
        let vel = frames::enu_from_ned(&Vector3::from(truth.vel_ned_mps));
        let xi = outer_loop::error_state(&pos, &vel, &r);
        cost += dt * stage_cost(&xi, &u, c.q_position, c.q_velocity, c.kappa_n, c.r);
        let e2 = xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2];
        se += e2;
        if k as f64 * dt >= 1.0 {
            max_after = max_after.max(e2.sqrt());
        }
        for _ in 0..steps {
            sim.step();
        }
    }
    PolicyEval {
        cost,
        rmse_m: (se / n.max(1) as f64).sqrt(),
        max_error_after_1s_m: max_after,
    }
}
