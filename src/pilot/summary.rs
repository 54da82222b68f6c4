//! The end-of-run `summary.json`: learned vs optimal weights, costs, flight facts.

use crate::config::Config;
use crate::learner::Learner;

use crate::supervisor::Phase;

use super::learning::{learn_status, PhaseSums};
use super::status::Status;
use super::Outcome;

/// `summary.json`: the keys of `compare` (learned, optimal, cost) plus the
/// flight's own (outcome, flight time, failsafes, tracking). Flight costs are
/// the mean cost rate (integrand of (14)) per phase; `optimal` and
/// `px4_default` cannot be flown in the same flight and are null here
/// (`compare` and the demo fill them). `optimal` is the closed-form optimum
/// for the configured mass, `optimal_for_mass_in_use` for the estimate the
/// learner flies with at the end: what the learned weights are judged
/// against, so that no tool re-derives it. `parameters` holds what the
/// optimum for any other mass needs (`irl-pilot report` reads it).
pub(super) fn summary_json(
    cfg: &Config,
    learner: &Learner,
    st: &Status,
    outcome: &Outcome,
    by_phase: &std::collections::BTreeMap<Phase, PhaseSums>,
) -> serde_json::Value {
    let status = learn_status(learner);
    let w = status.weights;
    let actor: Vec<Vec<f64>> = (0..3).map(|i| w[9 + 5 * i..14 + 5 * i].to_vec()).collect();
    let c = &cfg.controller;
    let optimum = |mass_kg: f64| {
        let o = crate::lqr::ideal_weights(
            mass_kg,
            c.cost.q_position,
            c.cost.q_velocity,
            c.cost.r,
            c.cost.kappa_n,
        );
        serde_json::json!({
            "mass_kg": mass_kg,
            "actor": o.actor.iter().map(|a| a.to_vec()).collect::<Vec<_>>(),
            "critic": o.critic.to_vec(),
        })
    };
    let sums = |p: Phase| by_phase.get(&p).filter(|s| s.time_s > 0.0);
    let mean = |p: Phase| sums(p).map(|s| s.cost / s.time_s);
    let rms_m = |p: Phase| sums(p).map(|s| (s.error_m2_s / s.time_s).sqrt());
    let sup = learner.controller().supervisor();
    serde_json::json!({
        "learned": {
            "actor": actor,
            "critic": w[..9].to_vec(),
            "converged_at_s": sup.converged_at_s(),
            "switched_at_s": sup.switched_at_s(),
            "iterations": learner.telemetry().iteration,
            "phase": status.phase,
        },
        "parameters": parameters(cfg),
        "optimal": optimum(c.vehicle.mass_kg),
        "optimal_for_mass_in_use": optimum(status.mass_kg),
        "cost": {
            "behaviour": mean(Phase::Learning),
            "learned": mean(Phase::Learned),
            "optimal": serde_json::Value::Null,
            "px4_default": serde_json::Value::Null,
            "unit": "mean cost rate over the phase in flight, 1/s",
        },
        "tracking": {
            "behaviour_rms_m": rms_m(Phase::Learning),
            "learned_rms_m": rms_m(Phase::Learned),
            "unit": "RMS of the 3-D distance to the reference over the phase in flight, m",
        },
        "flight": {
            "outcome": outcome,
            "flight_time_s": st.flight_time_s,
            "setpoints_sent": st.setpoints_sent,
            "states_dropped": st.states_dropped,
            "state_rate_hz": st.state_rate_hz,
            "mass_estimate_kg": status.mass_kg,
            "failsafes": st.failsafes,
        },
    })
}

/// `summary.json` `relearn[]`: one entry per confirmed mass change (vehicle
/// time, s since boot), with the weights at the switch and the closed-form
/// optimum for the estimated mass.
pub(super) fn relearn_json(recs: &[crate::payload::RelearnRecord]) -> serde_json::Value {
    recs.iter()
        .map(|r| {
            let done = r.switched_at_s.is_some();
            serde_json::json!({
                "detected_at_s": r.detected_at_s,
                "switched_at_s": r.switched_at_s,
                "mass_kg": r.mass_kg,
                "rel_change": r.rel_change,
                "trigger": r.trigger,
                "actor": r.actor,
                "critic": r.critic,
                "optimal": {"actor": r.optimal_actor, "critic": r.optimal_critic},
                "actor_max_rel_error": done.then(|| r.actor_max_rel_error()),
                "critic_max_rel_error": done.then(|| r.critic_max_rel_error()),
            })
        })
        .collect()
}

/// `summary.json` `parameters`: the cost (14) and the behaviour policy of
/// this run, and the configured mass, so that the records alone give the
/// closed-form optimum for any mass and the iteration-0 gains.
fn parameters(cfg: &Config) -> serde_json::Value {
    let c = &cfg.controller;
    serde_json::json!({
        "cost": {
            "q_position": c.cost.q_position,
            "q_velocity": c.cost.q_velocity,
            "r": c.cost.r,
            "kappa_n": c.cost.kappa_n,
        },
        "behaviour": {
            "k_position_n_per_m": c.behaviour.k_position_n_per_m,
            "k_velocity_n_per_mps": c.behaviour.k_velocity_n_per_mps,
        },
        "configured_mass_kg": c.vehicle.mass_kg,
    })
}
