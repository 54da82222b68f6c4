//! The way out: command the hand-back mode while the setpoint stream still
//! runs (so the vehicle never sees a stream loss first), wait for a
//! heartbeat in that mode (PX4 acks before it switches), then stop.

use std::time::Duration;

use mavlink::dialects::common::{MavResult, MavSeverity};

use crate::config::HandBack;

use super::super::control::ControlMode;
use super::super::request::{Answer, Request};
use super::{Ctx, Flow, Mission, Step};

/// How long the setpoint stream runs on after a hand-back ACK while waiting
/// for a heartbeat in the new mode (wall clock).
const HAND_BACK_CONFIRM_TIMEOUT: Duration = Duration::from_secs(2);

impl Mission {
    pub(super) fn hand_back(
        &mut self,
        c: &mut Ctx,
        to: HandBack,
        mode: u32,
        confirm_until: Option<Duration>,
    ) -> Flow {
        match confirm_until {
            None => match self.take_answer() {
                None => Flow::Stay,
                Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => Flow::Next(Step::HandBack {
                    to,
                    mode,
                    confirm_until: Some(c.now + HAND_BACK_CONFIRM_TIMEOUT),
                }),
                // Unanswered (a cut link): a land would be unanswered too;
                // the vehicle's own offboard-loss failsafe acts.
                Some(Answer::GaveUp) => self.handed_back(c, to, mode, false),
                // No position hold (no position estimate): land instead.
                Some(_) if to == HandBack::Hold => {
                    let land = c.ap.hand_back_custom_mode(HandBack::Land);
                    c.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "IRL: hold refused, landing",
                    );
                    let cmd = c.ap.set_mode_command(c.target, land);
                    self.start(Request::command(cmd, 5), c.now, c.out);
                    Flow::Next(Step::HandBack {
                        to: HandBack::Land,
                        mode: land,
                        confirm_until: None,
                    })
                }
                Some(_) => self.handed_back(c, to, mode, false),
            },
            Some(until) => {
                if self
                    .last_hb
                    .as_ref()
                    .is_some_and(|(_, h)| c.ap.is_mode(h, mode))
                {
                    self.handed_back(c, to, mode, true)
                } else if c.now >= until {
                    tracing::warn!(?to, "hand-back acked but no heartbeat in the mode");
                    self.handed_back(c, to, mode, true)
                } else {
                    Flow::Stay
                }
            }
        }
    }

    fn handed_back(&mut self, c: &mut Ctx, to: HandBack, mode: u32, acked: bool) -> Flow {
        let (sev, what) = if acked {
            (MavSeverity::MAV_SEVERITY_NOTICE, "accepted")
        } else {
            (MavSeverity::MAV_SEVERITY_ERROR, "NOT acked")
        };
        c.say(sev, format!("IRL: hand back to {to:?} {what}"));
        if std::mem::take(&mut self.stay_up) {
            // The outcome waits: standby may end the run, or re-engage.
            c.say(
                MavSeverity::MAV_SEVERITY_NOTICE,
                "IRL: standby, waiting for the state stream",
            );
            return Flow::Next(Step::Standby {
                to,
                mode,
                states_at: c.status().valid_states,
                overridden: false,
                said: false,
            });
        }
        c.control.set_mode(ControlMode::Stopped, c.now);
        self.outcome = self.ending.take();
        self.step = Step::Done;
        Flow::Stay
    }
}
