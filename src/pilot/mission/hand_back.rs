//! The way out: command the hand-back mode while the setpoint stream still
//! runs (so the vehicle never sees a stream loss first), wait for a
//! heartbeat in that mode (PX4 acks before it switches), then stop.

use std::time::Duration;

use mavlink::dialects::common::{MavResult, MavSeverity};

use crate::config::HandBack;

use super::super::control::{Control, ControlMode};
use super::super::out::Out;
use super::super::request::Answer;
use super::{Flow, Mission, Step};

/// How long the setpoint stream runs on after a hand-back ACK while waiting
/// for a heartbeat in the new mode (wall clock).
const HAND_BACK_CONFIRM_TIMEOUT: Duration = Duration::from_secs(2);

impl Mission {
    pub(super) fn hand_back_step(
        &mut self,
        now: Duration,
        to: HandBack,
        mode: u32,
        confirm_until: Option<Duration>,
        control: &mut Control,
        out: &mut Out,
    ) -> Flow {
        let Some((_, _, ap)) = control.status().vehicle else {
            return self.handed_back(now, to, false, control, out);
        };
        match confirm_until {
            None => match self.take_answer() {
                None => Flow::Stay,
                Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => Flow::Next(Step::HandBack {
                    to,
                    mode,
                    confirm_until: Some(now + HAND_BACK_CONFIRM_TIMEOUT),
                }),
                Some(_) => self.handed_back(now, to, false, control, out),
            },
            Some(until) => {
                if self
                    .last_hb
                    .as_ref()
                    .is_some_and(|(_, h)| ap.is_mode(h, mode))
                {
                    self.handed_back(now, to, true, control, out)
                } else if now >= until {
                    tracing::warn!(?to, "hand-back acked but no heartbeat in the mode");
                    self.handed_back(now, to, true, control, out)
                } else {
                    Flow::Stay
                }
            }
        }
    }

    fn handed_back(
        &mut self,
        now: Duration,
        to: HandBack,
        acked: bool,
        control: &mut Control,
        out: &mut Out,
    ) -> Flow {
        control.set_mode(ControlMode::Stopped, now);
        Self::say(
            control,
            out,
            if acked {
                MavSeverity::MAV_SEVERITY_NOTICE
            } else {
                MavSeverity::MAV_SEVERITY_ERROR
            },
            format!(
                "IRL: hand back to {to:?} {}",
                if acked { "accepted" } else { "NOT acked" }
            ),
        );
        self.outcome = self.ending.take();
        self.step = Step::Done;
        Flow::Stay
    }
}
