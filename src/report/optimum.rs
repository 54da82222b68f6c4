//! What the records say about the closed-form optimum, without the
//! configuration: `summary.json` `parameters` (the cost (14), the
//! behaviour gains, the configured mass) and the optimum each `solve`
//! record carries for the mass it was learned at. Records older than
//! either say nothing, and the report says so rather than guess.

use crate::irl::Weights;
use crate::plots::{OptimumSeries, Series};

/// `summary.json` `parameters`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parameters {
    /// State weight on position, cost (14).
    pub q_position: f64,
    /// State weight on velocity.
    pub q_velocity: f64,
    /// Control weight.
    pub r: f64,
    /// Saturation bound kappa, N.
    pub kappa_n: f64,
    /// The behaviour policy's gains (k_position N/m, k_velocity N/(m/s)).
    pub behaviour: Option<(f64, f64)>,
    /// The configured mass, kg.
    pub configured_mass_kg: Option<f64>,
}

impl Parameters {
    /// From `summary.json`; None when it has no `parameters.cost`.
    pub fn from_summary(summary: Option<&serde_json::Value>) -> Option<Self> {
        let p = summary?.get("parameters")?;
        let f = |ptr: &str| p.pointer(ptr).and_then(|v| v.as_f64());
        Some(Self {
            q_position: f("/cost/q_position")?,
            q_velocity: f("/cost/q_velocity")?,
            r: f("/cost/r")?,
            kappa_n: f("/cost/kappa_n")?,
            behaviour: f("/behaviour/k_position_n_per_m").zip(f("/behaviour/k_velocity_n_per_mps")),
            configured_mass_kg: f("/configured_mass_kg"),
        })
    }

    /// The closed-form optimum for a mass ([`crate::lqr::ideal_weights`]).
    pub fn optimum(&self, mass_kg: f64) -> Weights {
        crate::lqr::ideal_weights(
            mass_kg,
            self.q_position,
            self.q_velocity,
            self.r,
            self.kappa_n,
        )
    }
}

/// The optimum for the mass in (12) at each learning record (the weights
/// over time figure of records without `solve` records); None without
/// parameters.
pub fn over_time(s: &Series, p: Option<&Parameters>) -> Option<OptimumSeries> {
    let p = p?;
    Some(s.mass_kg.iter().map(|m| p.optimum(*m).to_vec24()).collect())
}

/// The optimum the learned weights at the end are judged against: the
/// summary's `optimal_for_mass_in_use`, else the last solve's, else from
/// the parameters at the summary's final mass. With where it came from.
pub fn for_mass_in_use(
    summary: Option<&serde_json::Value>,
    s: &Series,
    p: Option<&Parameters>,
) -> Option<(Weights, f64, &'static str)> {
    let from_summary = summary.and_then(|v| {
        let o = v.get("optimal_for_mass_in_use")?;
        let w = weights_of(o)?;
        Some((w, o.get("mass_kg")?.as_f64()?, "summary.json"))
    });
    if from_summary.is_some() {
        return from_summary;
    }
    if let Some(last) = s.solves.last() {
        return Some((last.optimal, last.mass_kg, "the last solve record"));
    }
    let m = summary?.pointer("/flight/mass_estimate_kg")?.as_f64()?;
    Some((p?.optimum(m), m, "summary.json parameters"))
}

/// `{"actor": [[5] x3], "critic": [9]}` as weights.
pub fn weights_of(v: &serde_json::Value) -> Option<Weights> {
    let actor: [[f64; 5]; 3] = serde_json::from_value(v.get("actor")?.clone()).ok()?;
    let critic: [f64; 9] = serde_json::from_value(v.get("critic")?.clone()).ok()?;
    Some(Weights { critic, actor })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_give_the_paper_optimum() {
        let s = serde_json::json!({"parameters": {
            "cost": {"q_position": 1.0, "q_velocity": 1.0, "r": 1.0, "kappa_n": 10.0},
            "behaviour": {"k_position_n_per_m": 1.0, "k_velocity_n_per_mps": 1.0},
            "configured_mass_kg": 1.121}});
        let p = Parameters::from_summary(Some(&s)).unwrap();
        assert_eq!(p.behaviour, Some((1.0, 1.0)));
        let w = p.optimum(1.121);
        assert!((w.actor[0][1] - 0.180056).abs() < 1e-6);
        assert!(Parameters::from_summary(Some(&serde_json::json!({}))).is_none());
    }
}
