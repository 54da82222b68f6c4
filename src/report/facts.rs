//! The report's summary: the facts of `summary.json` (outcome, flight
//! time, switch time, weights, tracking, cost, latency, failsafes) as rows
//! of text, each missing fact said to be missing (a real flight has no
//! cost comparison, an older directory no optimum for the mass in use).

use crate::irl::Weights;

/// A row of the summary table: what, and its value as text.
pub type Row = (String, String);

fn num(v: Option<f64>, digits: usize, unit: &str) -> String {
    match v {
        Some(x) => format!("{x:.digits$}{unit}"),
        None => "not recorded".into(),
    }
}

/// Flight facts from `summary.json`.
pub fn flight_rows(s: &serde_json::Value) -> Vec<Row> {
    let f = |p: &str| s.pointer(p).and_then(|v| v.as_f64());
    let mut rows = Vec::new();
    let outcome = s.pointer("/flight/outcome");
    let outcome_text = match outcome {
        Some(o) => match (o.get("outcome").and_then(|x| x.as_str()), o.get("reason")) {
            (Some(k), Some(r)) => format!("{k}: {}", r.as_str().unwrap_or(&r.to_string())),
            (Some(k), None) => k.to_string(),
            _ => o.to_string(),
        },
        None => "not recorded".into(),
    };
    rows.push(("outcome".into(), outcome_text));
    rows.push((
        "flight time".into(),
        num(f("/flight/flight_time_s"), 1, " s"),
    ));
    rows.push((
        "converged at (last learning episode)".into(),
        num(f("/learned/converged_at_s"), 2, " s of flight"),
    ));
    rows.push((
        "switched to the learned policy (last episode) at".into(),
        match f("/learned/switched_at_s") {
            Some(x) => format!("{x:.2} s of flight"),
            None => "never (the behaviour policy flew throughout)".into(),
        },
    ));
    rows.push((
        "policy iterations of the last solve".into(),
        s.pointer("/learned/iterations")
            .map(|v| v.to_string())
            .unwrap_or_else(|| "not recorded".into()),
    ));
    rows.push((
        "mass in (12) at the end".into(),
        num(f("/flight/mass_estimate_kg"), 3, " kg"),
    ));
    rows.push((
        "tracking RMS, behaviour (learning phase)".into(),
        num(f("/tracking/behaviour_rms_m"), 4, " m"),
    ));
    rows.push((
        "tracking RMS, learned policy".into(),
        num(f("/tracking/learned_rms_m"), 4, " m"),
    ));
    rows.push(("cost".into(), cost_text(s)));
    rows.push((
        "control latency (state in to setpoint out)".into(),
        match (
            f("/flight/control_latency_us/p50_us"),
            f("/flight/control_latency_us/p99_us"),
            f("/flight/control_latency_us/max_us"),
        ) {
            (Some(a), Some(b), Some(c)) => {
                format!("p50 {a:.1} us, p99 {b:.1} us, max {c:.1} us")
            }
            _ => "not recorded".into(),
        },
    ));
    rows.push((
        "setpoints sent / states dropped".into(),
        format!(
            "{} / {}",
            num(f("/flight/setpoints_sent"), 0, ""),
            num(f("/flight/states_dropped"), 0, "")
        ),
    ));
    let failsafes: Vec<String> = s
        .pointer("/flight/failsafes")
        .and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .map(|x| x.as_str().map(str::to_string).unwrap_or(x.to_string()))
                .collect()
        })
        .unwrap_or_default();
    rows.push((
        "failsafes".into(),
        if failsafes.is_empty() {
            "none".into()
        } else {
            failsafes.join(", ")
        },
    ));
    for (i, r) in s["relearn"].as_array().into_iter().flatten().enumerate() {
        let g = |p: &str| r.pointer(p).and_then(|v| v.as_f64());
        rows.push((
            format!("re-learning {}", i + 1),
            format!(
                "detected {}, switched {}, mass {}, actor {} from its optimum",
                num(g("/detected_at_s"), 2, " s"),
                num(g("/switched_at_s"), 2, " s"),
                num(g("/mass_kg"), 3, " kg"),
                num(g("/actor_max_rel_error").map(|e| e * 100.0), 3, " %"),
            ),
        ));
    }
    rows
}

/// The demo's cost comparison (cost (14) of four policies from the same
/// error), or a real flight's mean cost rate per phase.
fn cost_text(s: &serde_json::Value) -> String {
    let c = &s["cost"];
    let g = |k: &str| c.get(k).and_then(|v| v.as_f64());
    match g("optimal") {
        Some(o) => format!(
            "behaviour {}, learned {}, optimal {:.3}, PX4 default {} ({})",
            num(g("behaviour"), 3, ""),
            num(g("learned"), 3, ""),
            o,
            num(g("px4_default"), 3, ""),
            c["unit"].as_str().unwrap_or("")
        ),
        None => format!(
            "mean cost rate in flight: behaviour {}, learned {} (no cost comparison: \
             the optimum cannot be flown in the same flight)",
            num(g("behaviour"), 4, " /s"),
            num(g("learned"), 4, " /s"),
        ),
    }
}

/// The learned weights at the end, from `summary.json`.
pub fn learned_weights(s: &serde_json::Value) -> Option<Weights> {
    super::optimum::weights_of(s.get("learned")?)
}

/// Rows of the weights table: name, learned, optimal, relative error.
pub fn weight_rows(learned: &Weights, optimal: Option<&Weights>) -> Vec<[String; 4]> {
    let mut rows = Vec::new();
    let mut push = |name: String, l: f64, o: Option<f64>| {
        rows.push([
            name,
            format!("{l:.5}"),
            o.map(|o| format!("{o:.5}"))
                .unwrap_or_else(|| "not recorded".into()),
            o.map(|o| format!("{:.3} %", (l / o - 1.0) * 100.0))
                .unwrap_or_default(),
        ]);
    };
    for (ax, n) in ["x", "y", "z"].iter().enumerate() {
        for (k, kn) in ["K1/kappa", "K2/kappa"].iter().enumerate() {
            push(
                format!("actor {n} {kn}"),
                learned.actor[ax][k],
                optimal.map(|o| o.actor[ax][k]),
            );
        }
    }
    for (i, n) in ["p11", "p22", "2 p12"].iter().enumerate() {
        push(
            format!("critic x {n}"),
            learned.critic[3 * i],
            optimal.map(|o| o.critic[3 * i]),
        );
    }
    rows
}
