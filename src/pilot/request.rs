//! Requests that expect an answer from the vehicle: COMMAND_LONG ->
//! COMMAND_ACK, PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE. A request is
//! re-sent when its answer does not come within its timeout (wall clock),
//! and given up after its tries, as MAVSDK does.

use std::time::Duration;

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavResult, COMMAND_ACK_DATA, COMMAND_LONG_DATA, PARAM_VALUE_DATA,
};

use crate::link::telemetry::{self, char_array_str};

/// How long to wait for an answer before sending again (wall clock).
pub(crate) const ANSWER_TIMEOUT: Duration = Duration::from_millis(500);

/// The answer a request got.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Answer {
    /// COMMAND_ACK with a final result (not IN_PROGRESS).
    Ack(MavResult),
    /// PARAM_VALUE of the parameter asked for.
    Param(f32),
    /// Every try went unanswered.
    GaveUp,
}

#[derive(Debug, Clone)]
enum Expect {
    Ack(MavCmd),
    Param(String),
}

/// One request in flight.
#[derive(Debug)]
pub(crate) struct Request {
    msg: MavMessage,
    expect: Expect,
    /// What is asked, for the give-up announcement.
    what: String,
    tries: u32,
    tries_left: u32,
    next_send: Duration,
}

impl Request {
    /// A command, sent up to `tries` times.
    pub(crate) fn command(cmd: COMMAND_LONG_DATA, tries: u32) -> Self {
        let name = format!("{:?}", cmd.command);
        let name = name.trim_start_matches("MAV_CMD_");
        let what = match cmd.command {
            // Which stream: the message id.
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => format!("{name} {}", cmd.param1),
            _ => name.to_string(),
        };
        Self {
            what,
            tries,
            expect: Expect::Ack(cmd.command),
            msg: MavMessage::COMMAND_LONG(cmd),
            tries_left: tries,
            next_send: Duration::ZERO,
        }
    }

    /// A parameter read or set (`msg`) answered by PARAM_VALUE of `name`.
    pub(crate) fn param(name: &str, msg: MavMessage, tries: u32) -> Self {
        let what = match &msg {
            MavMessage::PARAM_SET(_) => format!("PARAM_SET {name}"),
            _ => format!("PARAM {name}"),
        };
        Self {
            what,
            tries,
            expect: Expect::Param(name.into()),
            msg,
            tries_left: tries,
            next_send: Duration::ZERO,
        }
    }

    /// The give-up announcement (STATUSTEXT and log), when the request had
    /// more than one try (a single-try request is retried by its step).
    pub(crate) fn give_up_text(&self) -> Option<String> {
        (self.tries > 1).then(|| format!("IRL: no answer to {} ({} tries)", self.what, self.tries))
    }

    /// The message to send now, if a (re)send is due; `Err(GaveUp)` when the
    /// last try has timed out.
    pub(crate) fn poll(&mut self, now: Duration) -> Result<Option<MavMessage>, Answer> {
        if now < self.next_send {
            return Ok(None);
        }
        if self.tries_left == 0 {
            return Err(Answer::GaveUp);
        }
        self.tries_left -= 1;
        self.next_send = now + ANSWER_TIMEOUT;
        Ok(Some(self.msg.clone()))
    }

    /// The answer, if `m` (from the vehicle `our_sysid` talks to) is one.
    pub(crate) fn answer(&self, m: &MavMessage, our_sysid: u8) -> Option<Answer> {
        match (&self.expect, m) {
            (Expect::Ack(cmd), MavMessage::COMMAND_ACK(a)) => (ack_answers(a, *cmd, our_sysid)
                && a.result != MavResult::MAV_RESULT_IN_PROGRESS)
                .then_some(Answer::Ack(a.result)),
            (Expect::Param(name), MavMessage::PARAM_VALUE(p)) => {
                param_named(p, name).then_some(Answer::Param(p.param_value))
            }
            _ => None,
        }
    }
}

fn param_named(p: &PARAM_VALUE_DATA, name: &str) -> bool {
    char_array_str(&p.param_id[..]) == name
}

/// True when a COMMAND_ACK answers our `cmd`: same command, and addressed to
/// us (we send as the vehicle's system id, component 191). Behind a router
/// the vehicle also acks the GCS's commands; 0 = an autopilot that does not
/// fill the MAVLink 2 extension fields.
pub(crate) fn ack_answers(a: &COMMAND_ACK_DATA, cmd: MavCmd, our_sysid: u8) -> bool {
    a.command == cmd
        && (a.target_system == 0 || a.target_system == our_sysid)
        && (a.target_component == 0 || a.target_component == telemetry::COMPANION_COMPONENT_ID)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::profile;

    /// An ACK of the same command meant for a GCS (or another companion)
    /// behind a router is not ours: behind a router the vehicle also acks
    /// the ground station's commands (docs/daemon.md, "What it does").
    #[test]
    fn acks_for_other_components_are_not_ours() {
        let cmd = profile::Autopilot::Px4.set_mode_command((1, 1), 0).command;
        let ack = |sys: u8, comp: u8| COMMAND_ACK_DATA {
            command: cmd,
            result: MavResult::MAV_RESULT_ACCEPTED,
            target_system: sys,
            target_component: comp,
            ..Default::default()
        };
        assert!(ack_answers(&ack(1, 191), cmd, 1));
        assert!(ack_answers(&ack(0, 0), cmd, 1), "no extension fields");
        assert!(!ack_answers(&ack(255, 190), cmd, 1), "the GCS's ack");
        assert!(!ack_answers(&ack(1, 197), cmd, 1), "another companion's");
        assert!(!ack_answers(&ack(2, 191), cmd, 1));
        assert!(!ack_answers(
            &ack(1, 191),
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            1
        ));
    }

    #[test]
    fn resent_on_timeout_then_given_up() {
        let mut r = Request::command(profile::arm_command((1, 1), true), 2);
        let ms = Duration::from_millis;
        assert!(r.poll(ms(0)).unwrap().is_some());
        assert!(r.poll(ms(499)).unwrap().is_none());
        assert!(r.poll(ms(500)).unwrap().is_some(), "second try");
        assert_eq!(r.poll(ms(999)), Ok(None));
        assert_eq!(r.poll(ms(1000)), Err(Answer::GaveUp));
        let in_progress = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_IN_PROGRESS,
            ..Default::default()
        });
        assert_eq!(r.answer(&in_progress, 1), None, "not final");
    }
}
