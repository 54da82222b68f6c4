//! The monitor's words: the lines every panel shows and `--once` prints, so
//! a script and a person read the same numbers.

use std::fmt::Write as _;
use std::time::Duration;

use mavlink::dialects::common::{MavCmd, MavResult, MavSeverity};

use super::model::{Fleet, VehicleView};

/// A command's name as the monitor's keys call it.
pub fn command_name(c: MavCmd, param1: f32) -> &'static str {
    match (c, param1 as i32) {
        (MavCmd::MAV_CMD_USER_1, _) => "re-learn",
        (MavCmd::MAV_CMD_USER_2, _) => "hand back",
        (MavCmd::MAV_CMD_USER_3, 1) => "pause learning",
        (MavCmd::MAV_CMD_USER_3, _) => "resume learning",
        _ => "command",
    }
}

/// A result without its MAV_RESULT_ prefix.
pub fn result_name(r: MavResult) -> String {
    format!("{r:?}")
        .trim_start_matches("MAV_RESULT_")
        .to_string()
}

/// A severity without its MAV_SEVERITY_ prefix.
pub fn severity_name(s: MavSeverity) -> String {
    format!("{s:?}")
        .trim_start_matches("MAV_SEVERITY_")
        .to_string()
}

// A NaN (no residual yet after a switch, say) shows as "-", as a missing value.
fn num(v: Option<f64>, unit: &str, digits: usize) -> String {
    match v.filter(|x| x.is_finite()) {
        Some(x) => format!("{x:.digits$}{unit}"),
        None => "-".into(),
    }
}

fn sci(v: Option<f64>) -> String {
    match v.filter(|x| x.is_finite()) {
        Some(x) => format!("{x:.1e}"),
        None => "-".into(),
    }
}

/// The phase now and how it got there.
pub fn phase_line(v: &VehicleView) -> String {
    let history: Vec<String> = v
        .phase_history
        .iter()
        .map(|(t, p)| format!("{p} {t:.1} s"))
        .collect();
    format!(
        "phase {}   ({})",
        v.phase().unwrap_or("-"),
        if history.is_empty() {
            "no telemetry yet".into()
        } else {
            history.join(" -> ")
        }
    )
}

/// The learning numbers: iteration, residual, cost rate, masses, tracking.
pub fn learning_lines(v: &VehicleView) -> Vec<String> {
    let l = &v.learning;
    vec![
        format!(
            "policy iteration {}   Bellman residual {}   cost rate {}",
            num(l.iteration.last(), "", 0),
            sci(l.residual.last()),
            sci(l.cost_rate.last()),
        ),
        format!(
            "mass in use {}   estimate {}   tracking error {}",
            num(l.mass_used_kg.last(), " kg", 3),
            num(l.mass_estimate_kg.last(), " kg", 3),
            num(l.position_error_m.last(), " m", 3),
        ),
        format!(
            "actor vs optimum for the mass in use: largest gain error {}",
            num(l.actor_error.last().map(|e| 100.0 * e), " %", 2),
        ),
    ]
}

/// The actor's gains per axis, learned beside the optimum.
pub fn gain_lines(v: &VehicleView) -> Vec<String> {
    let Some(w) = v.weights else {
        return vec!["actor gains: waiting for irl_w".into()];
    };
    let g = VehicleView::gains(&w);
    let go = v.optimum.map(|o| VehicleView::gains(&o));
    let opt = |i: usize, k: usize| match go {
        Some(o) => format!("{:.4}", o[i][k]),
        None => "  -   ".into(),
    };
    let mut out = vec!["axis  k_p     (optimum)  k_v     (optimum)".to_string()];
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        out.push(format!(
            "{axis}     {:.4}  ({})   {:.4}  ({})",
            g[i][0],
            opt(i, 0),
            g[i][1],
            opt(i, 1)
        ));
    }
    out
}

/// Link health as seen from the monitor, at monitor time `now`.
pub fn link_line(v: &VehicleView, now: Duration) -> String {
    let l = &v.link;
    format!(
        "link {:.1} frames/s  {:.0} B/s  lost {:.1} %  refused {}  heartbeat {}",
        l.frames_per_s(),
        l.bytes_per_s(),
        100.0 * l.loss(),
        l.refused,
        match l.last_heartbeat {
            Some(t) => format!("{:.1} s ago", now.saturating_sub(t).as_secs_f64()),
            None => "none".into(),
        }
    )
}

/// The last command and its ACK.
pub fn command_line(v: &VehicleView) -> Option<String> {
    let c = v.command.as_ref()?;
    let name = command_name(c.command, c.param1);
    Some(match c.ack {
        Some((r, dt)) => format!(
            "{name}: {} in {:.1} ms",
            result_name(r),
            dt.as_secs_f64() * 1e3
        ),
        None => format!("{name}: sent, no ACK yet"),
    })
}

/// A STATUSTEXT line.
pub fn text_line(t: &super::model::Text) -> String {
    format!(
        "[{}] {} {}",
        num(t.t_s, " s", 1),
        severity_name(t.severity),
        t.text
    )
}

/// `--once`: every vehicle, as plain text.
pub fn once(f: &Fleet, now: Duration) -> String {
    let mut s = String::new();
    if f.vehicles.is_empty() {
        let _ = writeln!(s, "no irl-pilot daemon (component 191) heard");
    }
    for v in f.vehicles.values() {
        let _ = writeln!(
            s,
            "system {}  vehicle time {}",
            v.sysid,
            num(v.t_s, " s", 1)
        );
        let _ = writeln!(s, "  {}", phase_line(v));
        for l in learning_lines(v).iter().chain(&gain_lines(v)) {
            let _ = writeln!(s, "  {l}");
        }
        let _ = writeln!(s, "  {}", link_line(v, now));
        if let Some(c) = command_line(v) {
            let _ = writeln!(s, "  last command: {c}");
        }
        for t in &v.texts {
            let _ = writeln!(s, "  {}", text_line(t));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::telemetry;
    use mavlink::MavHeader;

    #[test]
    fn once_shows_each_vehicle_with_its_numbers() {
        let mut f = Fleet::default();
        let h = |sys| MavHeader {
            system_id: sys,
            component_id: 191,
            sequence: 0,
        };
        let t = Duration::from_secs(2);
        for (name, v) in [
            ("irl_phase", 2.0),
            ("irl_mass", 1.532),
            ("irl_aerr", 0.0123),
        ] {
            f.on_frame(t, &h(1), &telemetry::named_value(9000, name, v), 30);
        }
        f.on_frame(
            t,
            &h(3),
            &telemetry::named_value(1000, "irl_phase", 0.0),
            30,
        );
        let s = once(&f, t);
        assert!(s.contains("system 1  vehicle time 9.0 s"), "{s}");
        assert!(s.contains("phase learned   (learned 9.0 s)"), "{s}");
        assert!(s.contains("mass in use 1.532 kg"), "{s}");
        assert!(s.contains("largest gain error 1.23 %"), "{s}");
        assert!(
            s.contains("system 3") && s.contains("phase learning"),
            "{s}"
        );
    }
}
