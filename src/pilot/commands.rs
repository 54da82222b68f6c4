//! Commands to the daemon (component 191) from a ground station: on the
//! ground-station link, or on the vehicle link when the autopilot forwards
//! them. Every COMMAND_LONG / COMMAND_INT addressed to us gets a
//! COMMAND_ACK, so QGroundControl or pymavlink can tell what happened:
//!
//! | command | param1 | effect | ACK |
//! |---|---|---|---|
//! | `MAV_CMD_USER_1` (31010) | - | re-learn now (Remark 4: the policy flying becomes the behaviour policy, data cleared, Algorithm 1 again) | ACCEPTED while the learning controller flies; TEMPORARILY_REJECTED when it does not; DENIED when a failsafe stopped learning |
//! | `MAV_CMD_USER_2` (31011) | 0 = `mission.hand_back`, 1 = hold, 2 = land | hand the vehicle back now and end the run (outcome `commanded`) | ACCEPTED while the daemon has the vehicle; DENIED with `engage: pilot` (it commands no mode) or a bad param1; TEMPORARILY_REJECTED otherwise |
//! | `MAV_CMD_USER_3` (31012) | 1 = pause, 0 = resume | learning paused: no solve, no switch; the policy flying flies on | ACCEPTED; DENIED for another param1 |
//! | anything else | | | UNSUPPORTED |

use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, COMMAND_ACK_DATA};
use mavlink::MavHeader;

use crate::link::telemetry::COMPANION_COMPONENT_ID;

/// A command addressed to us: (command, param1).
pub(crate) fn addressed_to_us(m: &MavMessage, our_sysid: u8) -> Option<(MavCmd, f32)> {
    let (cmd, p1, sys, comp) = match m {
        MavMessage::COMMAND_LONG(c) => (c.command, c.param1, c.target_system, c.target_component),
        MavMessage::COMMAND_INT(c) => (c.command, c.param1, c.target_system, c.target_component),
        _ => return None,
    };
    ((sys == our_sysid || sys == 0) && comp == COMPANION_COMPONENT_ID).then_some((cmd, p1))
}

/// The COMMAND_ACK of `cmd` for the sender of `h`.
pub(crate) fn ack(h: &MavHeader, cmd: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: cmd,
        result,
        progress: 0,
        result_param2: 0,
        target_system: u8::try_from(h.system_id).unwrap_or(0),
        target_component: h.component_id,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::COMMAND_LONG_DATA;

    #[test]
    fn only_commands_to_component_191_of_our_system_are_ours() {
        let cmd = |sys: u8, comp: u8| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_USER_1,
                target_system: sys,
                target_component: comp,
                param1: 2.0,
                ..Default::default()
            })
        };
        assert_eq!(
            addressed_to_us(&cmd(1, 191), 1),
            Some((MavCmd::MAV_CMD_USER_1, 2.0))
        );
        assert!(addressed_to_us(&cmd(0, 191), 1).is_some(), "any system");
        assert!(addressed_to_us(&cmd(1, 1), 1).is_none(), "the autopilot's");
        assert!(addressed_to_us(&cmd(1, 0), 1).is_none(), "broadcast");
        assert!(addressed_to_us(&cmd(2, 191), 1).is_none());
    }
}
