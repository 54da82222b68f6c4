//! Hand-back: command the hand-back mode while the stream runs, then stop setpoints.

use std::time::Duration;

use mavlink::dialects::common::{MavResult, MavSeverity};
use tokio::sync::watch;

use crate::link::profile::HandBack;

use crate::daemon::messages::{ControlCmd, ControlMode};

use super::Mission;

/// How long the setpoint stream runs on after a hand-back ACK while waiting
/// for a heartbeat in the new mode (wall clock).
const HAND_BACK_CONFIRM_TIMEOUT: Duration = Duration::from_secs(2);

impl Mission {
    /// Commands the hand-back mode (while the setpoint stream still runs, so
    /// the vehicle never sees a stream loss first), then stops setpoints.
    pub(in crate::daemon) async fn hand_back(&mut self, to: HandBack) -> bool {
        let Some((vs, vc, ap)) = self.status.borrow().vehicle else {
            return false;
        };
        let mode = ap.hand_back_custom_mode(to);
        let cmd = ap.set_mode_command((vs, vc), mode);
        // Ignore shutdown while handing back: this is the shutdown path.
        let (_tx, rx) = watch::channel(false);
        let saved = std::mem::replace(&mut self.shutdown, rx);
        let r = self.command(cmd, 5).await;
        let ok = matches!(r, Ok(Some(MavResult::MAV_RESULT_ACCEPTED)));
        // The stream runs on until a heartbeat confirms the mode (PX4 acks
        // before it switches), then stops.
        let confirmed = ok
            && self
                .wait_status(HAND_BACK_CONFIRM_TIMEOUT, |_, hb| {
                    hb.is_some_and(|h| ap.is_mode(h, mode))
                })
                .await
                .unwrap_or(false);
        self.shutdown = saved;
        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Stopped));
        if ok && !confirmed {
            tracing::warn!(?to, "hand-back acked but no heartbeat in the mode");
        }
        self.say(
            if ok {
                MavSeverity::MAV_SEVERITY_NOTICE
            } else {
                MavSeverity::MAV_SEVERITY_ERROR
            },
            format!(
                "IRL: hand back to {to:?} {}",
                if ok { "accepted" } else { "NOT acked" }
            ),
        );
        ok
    }
}
