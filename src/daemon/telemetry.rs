//! The telemetry task: HEARTBEAT, NAMED_VALUE_FLOAT / `irl_w` and STATUSTEXT
//! on the vehicle and GCS links.

use std::time::Duration;

use mavlink::dialects::common::{MavSeverity, MavState};
use tokio::sync::{mpsc, watch};

use crate::link::telemetry;
use crate::link::Link;

use crate::daemon::messages::ControlStatus;

/// Sends heartbeats, learning telemetry and status texts until the text channel closes.
pub(super) async fn telemetry_task(
    links: Vec<Link>,
    rate_hz: f64,
    default_sysid: u8,
    status: watch::Receiver<ControlStatus>,
    mut texts: mpsc::UnboundedReceiver<(MavSeverity, String)>,
) {
    let mut hb = tokio::time::interval(Duration::from_secs(1));
    let mut tele = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
    tele.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let sysid = |s: &ControlStatus| s.vehicle.map(|v| v.0).unwrap_or(default_sysid);
    loop {
        tokio::select! {
            _ = hb.tick() => {
                let st = status.borrow().clone();
                let msg = telemetry::heartbeat(MavState::MAV_STATE_ACTIVE);
                for l in &links {
                    l.send(sysid(&st), &msg).await;
                }
            }
            _ = tele.tick() => {
                let st = status.borrow().clone();
                if st.fly_since_us.is_none() {
                    continue;
                }
                let t_us = st.last_state.map(|s| s.time_us).unwrap_or(0);
                let t_ms = (t_us / 1000) as u32;
                let l = &st.learn;
                let msgs = [
                    telemetry::named_value(t_ms, "irl_phase", l.phase_code),
                    telemetry::named_value(t_ms, "irl_iter", l.iteration as f32),
                    telemetry::named_value(t_ms, "irl_resid", l.bellman_residual as f32),
                    telemetry::named_value(t_ms, "irl_cost", l.cost_rate as f32),
                    telemetry::named_value(t_ms, "irl_mass", l.mass_kg as f32),
                    telemetry::weights_array(t_us, &l.weights),
                ];
                for link in &links {
                    for m in &msgs {
                        link.send(sysid(&st), m).await;
                    }
                }
            }
            t = texts.recv() => match t {
                Some((sev, text)) => {
                    let st = status.borrow().clone();
                    let msg = telemetry::statustext(sev, &text);
                    for l in &links {
                        l.send(sysid(&st), &msg).await;
                    }
                }
                None => break,
            }
        }
    }
}
