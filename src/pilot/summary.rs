//! The end-of-run `summary.json`: learned vs optimal weights, costs, flight facts.

use crate::config::Config;
use crate::learner::Learner;

use crate::supervisor::Phase;

use super::learning::learn_status;
use super::status::Status;
use super::Outcome;

/// `summary.json`: the keys of `compare` (learned, optimal, cost) plus the
/// flight's own (outcome, flight time, failsafes). Flight costs are the mean
/// cost rate (integrand of (14)) per phase; `optimal` and `px4_default`
/// cannot be flown in the same flight and are null here (`compare` and the
/// demo fill them).
pub(super) fn summary_json(
    cfg: &Config,
    learner: &Learner,
    st: &Status,
    outcome: &Outcome,
    cost_by_phase: &std::collections::BTreeMap<Phase, (f64, f64)>,
) -> serde_json::Value {
    let status = learn_status(learner);
    let w = status.weights;
    let actor: Vec<Vec<f64>> = (0..3).map(|i| w[9 + 5 * i..14 + 5 * i].to_vec()).collect();
    let c = &cfg.controller;
    let opt = crate::lqr::ideal_weights(
        c.vehicle.mass_kg,
        c.cost.q_position,
        c.cost.q_velocity,
        c.cost.r,
        c.cost.kappa_n,
    );
    let mean = |p: Phase| {
        cost_by_phase
            .get(&p)
            .filter(|(_, t)| *t > 0.0)
            .map(|(c, t)| c / t)
    };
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
        "optimal": {
            "actor": opt.actor.iter().map(|a| a.to_vec()).collect::<Vec<_>>(),
            "critic": opt.critic.to_vec(),
        },
        "cost": {
            "behaviour": mean(Phase::Learning),
            "learned": mean(Phase::Learned),
            "optimal": serde_json::Value::Null,
            "px4_default": serde_json::Value::Null,
            "unit": "mean cost rate over the phase in flight, 1/s",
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
