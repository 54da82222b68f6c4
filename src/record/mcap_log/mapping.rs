//! What a [`FlightRecord`] becomes in `flight.mcap`: its messages, one per
//! channel, and their time.

use serde::Serialize;

use super::channels::{phase_code, Topic};
use crate::record::{EventKind, FlightRecord};
use crate::supervisor::Phase;

#[derive(Serialize)]
struct StateMsg<'a> {
    t_s: f64,
    pos_ned_m: &'a [f64; 3],
    vel_ned_mps: &'a [f64; 3],
}

#[derive(Serialize)]
struct ReferenceMsg<'a> {
    t_s: f64,
    ref_ned_m: &'a [f64; 3],
}

#[derive(Serialize)]
struct SetpointMsg {
    t_s: f64,
    thrust_norm: f64,
}

#[derive(Serialize)]
struct PhaseMsg {
    t_s: f64,
    phase: Phase,
    phase_code: u8,
}

#[derive(Serialize)]
struct LearningMsg<'a> {
    t_s: f64,
    phase: Phase,
    phase_code: u8,
    iteration: u64,
    bellman_residual: f64,
    cost_rate: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    velocity_offset_ned_mps: &'a Option<[f64; 3]>,
}

#[derive(Serialize)]
struct WeightsMsg<'a> {
    t_s: f64,
    weights: &'a [f64],
}

#[derive(Serialize)]
struct MassMsg {
    t_s: f64,
    mass_kg: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    estimated_mass_kg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    true_mass_kg: Option<f64>,
}

#[derive(Serialize)]
struct SolveIterateMsg {
    t_s: f64,
    episode: u64,
    mass_kg: f64,
    iteration: usize,
    actor: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    critic: Option<[f64; 9]>,
    optimal_actor: Vec<f64>,
    optimal_critic: [f64; 9],
}

#[derive(Serialize)]
struct EventMsg<'a> {
    t_s: f64,
    kind: EventKind,
    text: &'a str,
}

/// The messages one record becomes: its vehicle time, and a JSON message
/// per channel. An exhaustive match with no catch-all: a new
/// [`FlightRecord`] variant does not compile until it is mapped here.
pub fn messages(r: &FlightRecord) -> (f64, Vec<(Topic, Vec<u8>)>) {
    fn enc<T: Serialize>(topic: Topic, m: &T) -> (Topic, Vec<u8>) {
        // Plain structs of numbers and strings: serde_json cannot fail on
        // them (a non-finite number becomes null, as in flight.jsonl).
        (topic, serde_json::to_vec(m).unwrap_or_default())
    }
    match r {
        FlightRecord::State {
            t_s,
            pos_ned_m,
            vel_ned_mps,
            ref_ned_m,
            thrust_norm,
            phase,
        } => {
            let t_s = *t_s;
            let mut out = vec![enc(
                Topic::State,
                &StateMsg {
                    t_s,
                    pos_ned_m,
                    vel_ned_mps,
                },
            )];
            if let Some(ref_ned_m) = ref_ned_m {
                out.push(enc(Topic::Reference, &ReferenceMsg { t_s, ref_ned_m }));
            }
            out.push(enc(
                Topic::Setpoint,
                &SetpointMsg {
                    t_s,
                    thrust_norm: *thrust_norm,
                },
            ));
            out.push(enc(
                Topic::Phase,
                &PhaseMsg {
                    t_s,
                    phase: *phase,
                    phase_code: phase_code(*phase),
                },
            ));
            (t_s, out)
        }
        FlightRecord::Learning {
            t_s,
            phase,
            iteration,
            bellman_residual,
            cost_rate,
            mass_kg,
            estimated_mass_kg,
            true_mass_kg,
            weights,
            velocity_offset_ned_mps,
        } => {
            let t_s = *t_s;
            let out = vec![
                enc(
                    Topic::Learning,
                    &LearningMsg {
                        t_s,
                        phase: *phase,
                        phase_code: phase_code(*phase),
                        iteration: *iteration,
                        bellman_residual: *bellman_residual,
                        cost_rate: *cost_rate,
                        velocity_offset_ned_mps,
                    },
                ),
                enc(Topic::Weights, &WeightsMsg { t_s, weights }),
                enc(
                    Topic::Mass,
                    &MassMsg {
                        t_s,
                        mass_kg: *mass_kg,
                        estimated_mass_kg: *estimated_mass_kg,
                        true_mass_kg: *true_mass_kg,
                    },
                ),
            ];
            (t_s, out)
        }
        FlightRecord::Solve {
            t_s,
            episode,
            mass_kg,
            iterates,
            optimal,
        } => {
            let flat = |a: &crate::irl::policy::ActorWeights| a.iter().flatten().copied().collect();
            let out = iterates
                .iter()
                .enumerate()
                .map(|(i, it)| {
                    enc(
                        Topic::Solve,
                        &SolveIterateMsg {
                            t_s: *t_s,
                            episode: *episode,
                            mass_kg: *mass_kg,
                            iteration: i,
                            actor: flat(&it.actor),
                            critic: it.critic,
                            optimal_actor: flat(&optimal.actor),
                            optimal_critic: optimal.critic,
                        },
                    )
                })
                .collect();
            (*t_s, out)
        }
        FlightRecord::Event { t_s, kind, text } => (
            *t_s,
            vec![enc(
                Topic::Events,
                &EventMsg {
                    t_s: *t_s,
                    kind: *kind,
                    text,
                },
            )],
        ),
    }
}

/// A vehicle time in s as MCAP's ns (negative or non-finite: 0).
pub fn log_time_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}
