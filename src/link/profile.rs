//! Autopilot profiles: how PX4 and ArduPilot Copter want to be driven by a
//! companion (mode numbers, the offboard handshake, setpoint conventions).
//!
//! Detected from the vehicle's HEARTBEAT (`autopilot` field, never the
//! component id). Everything here is pure encoding, no I/O.

use mavlink::dialects::common::{
    AttitudeTargetTypemask, MavAutopilot, MavCmd, MavModeFlag, MavParamType, COMMAND_LONG_DATA,
    HEARTBEAT_DATA, PARAM_SET_DATA,
};
use serde::{Deserialize, Serialize};

pub use crate::config::{BodyRatesConfig, HandBack};

/// The flight stack on the other end of the vehicle link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// PX4: OFFBOARD mode (main mode 6), PX4 custom_mode encoding.
    Px4,
    /// ArduPilot Copter: GUIDED_NOGPS (mode 20), thrust as thrust (GUID_OPTIONS bit 3).
    Ardupilot,
}

/// PX4 main modes and AUTO sub modes (`custom_mode = main << 16 | sub << 24`).
pub mod px4 {
    /// Main mode POSCTL.
    pub const MAIN_POSCTL: u32 = 3;
    /// Main mode AUTO.
    pub const MAIN_AUTO: u32 = 4;
    /// Main mode OFFBOARD.
    pub const MAIN_OFFBOARD: u32 = 6;
    /// AUTO sub mode TAKEOFF.
    pub const SUB_TAKEOFF: u32 = 2;
    /// AUTO sub mode LOITER (hold).
    pub const SUB_LOITER: u32 = 3;
    /// AUTO sub mode LAND.
    pub const SUB_LAND: u32 = 6;

    /// HEARTBEAT custom_mode of a PX4 main/sub mode.
    pub const fn custom_mode(main: u32, sub: u32) -> u32 {
        (main << 16) | (sub << 24)
    }
    /// Main mode of a HEARTBEAT custom_mode.
    pub const fn main_mode(custom_mode: u32) -> u32 {
        (custom_mode >> 16) & 0xff
    }
    /// Sub mode of a HEARTBEAT custom_mode.
    pub const fn sub_mode(custom_mode: u32) -> u32 {
        (custom_mode >> 24) & 0xff
    }
}

/// ArduPilot Copter flight mode numbers (HEARTBEAT custom_mode).
pub mod ardupilot {
    /// GUIDED.
    pub const GUIDED: u32 = 4;
    /// LOITER.
    pub const LOITER: u32 = 5;
    /// LAND.
    pub const LAND: u32 = 9;
    /// GUIDED_NOGPS: attitude + thrust setpoints without position.
    pub const GUIDED_NOGPS: u32 = 20;
    /// GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET.thrust is thrust, not a climb-rate stick.
    pub const GUID_OPTIONS_THRUST_AS_THRUST: u32 = 8;
}

impl Autopilot {
    /// The profile for a heartbeat, or `None` for anything that is not a
    /// supported flight stack (GCS, companion, camera...).
    pub fn detect(hb: &HEARTBEAT_DATA) -> Option<Self> {
        match hb.autopilot {
            MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Self::Px4),
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Self::Ardupilot),
            _ => None,
        }
    }

    /// Human-readable name of the offboard mode this profile uses.
    pub fn offboard_name(self) -> &'static str {
        match self {
            Self::Px4 => "OFFBOARD",
            Self::Ardupilot => "GUIDED_NOGPS",
        }
    }

    /// custom_mode value of the offboard mode.
    pub fn offboard_custom_mode(self) -> u32 {
        match self {
            Self::Px4 => px4::custom_mode(px4::MAIN_OFFBOARD, 0),
            Self::Ardupilot => ardupilot::GUIDED_NOGPS,
        }
    }

    /// custom_mode value of the hand-back mode.
    pub fn hand_back_custom_mode(self, to: HandBack) -> u32 {
        match (self, to) {
            (Self::Px4, HandBack::Hold) => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_LOITER),
            (Self::Px4, HandBack::Land) => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_LAND),
            (Self::Ardupilot, HandBack::Hold) => ardupilot::GUIDED,
            (Self::Ardupilot, HandBack::Land) => ardupilot::LAND,
        }
    }

    /// The mode NAV_TAKEOFF must be sent in, if any: ArduPilot takes off only
    /// in GUIDED (measured: refused in the others); PX4 from any mode.
    pub fn takeoff_mode(self) -> Option<u32> {
        match self {
            Self::Px4 => None,
            Self::Ardupilot => Some(ardupilot::GUIDED),
        }
    }

    /// Whether the daemon may send setpoints outside the offboard mode: PX4
    /// wants the stream running before OFFBOARD and until the hand-back mode
    /// is confirmed. ArduPilot must not get any: GUIDED takes
    /// SET_ATTITUDE_TARGET as its own angle target (measured on ArduCopter
    /// SITL: the level hold at MOT_THST_HOVER streamed during the GUIDED
    /// take-off climbed 255 m; one arriving after the hand-back to GUIDED
    /// ends its position hold), and GUIDED_NOGPS needs no stream before it.
    pub fn streams_outside_offboard(self) -> bool {
        match self {
            Self::Px4 => true,
            Self::Ardupilot => false,
        }
    }

    /// True when the heartbeat says the vehicle is in this profile's offboard mode.
    pub fn is_offboard(self, hb: &HEARTBEAT_DATA) -> bool {
        match self {
            Self::Px4 => px4::main_mode(hb.custom_mode) == px4::MAIN_OFFBOARD,
            Self::Ardupilot => hb.custom_mode == ardupilot::GUIDED_NOGPS,
        }
    }

    /// True when the heartbeat shows the autopilot's own take-off under
    /// way: PX4 AUTO.TAKEOFF. ArduPilot Copter takes off in GUIDED (or
    /// AUTO), which are not take-off modes: never.
    pub fn is_takeoff_mode(self, hb: &HEARTBEAT_DATA) -> bool {
        match self {
            Self::Px4 => {
                px4::main_mode(hb.custom_mode) == px4::MAIN_AUTO
                    && px4::sub_mode(hb.custom_mode) == px4::SUB_TAKEOFF
            }
            Self::Ardupilot => false,
        }
    }

    /// True when the heartbeat says the vehicle is in the given hand-back mode.
    pub fn is_mode(self, hb: &HEARTBEAT_DATA, custom_mode: u32) -> bool {
        match self {
            // PX4 reports the main mode, and the sub mode only for AUTO.
            Self::Px4 => {
                px4::main_mode(hb.custom_mode) == px4::main_mode(custom_mode)
                    && (px4::main_mode(custom_mode) != px4::MAIN_AUTO
                        || px4::sub_mode(hb.custom_mode) == px4::sub_mode(custom_mode))
            }
            Self::Ardupilot => hb.custom_mode == custom_mode,
        }
    }

    /// COMMAND_LONG DO_SET_MODE to a custom mode.
    pub fn set_mode_command(self, target: (u8, u8), custom_mode: u32) -> COMMAND_LONG_DATA {
        let (param2, param3) = match self {
            Self::Px4 => (
                px4::main_mode(custom_mode) as f32,
                px4::sub_mode(custom_mode) as f32,
            ),
            Self::Ardupilot => (custom_mode as f32, 0.0),
        };
        command_long(
            target,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [
                MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
                param2,
                param3,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
        )
    }

    /// The SET_ATTITUDE_TARGET type mask for `link.body_rates`: attitude and
    /// thrust always, the body rates asked for (see `LinkConfig::body_rates`).
    pub fn type_mask(self, rates: BodyRatesConfig) -> AttitudeTargetTypemask {
        use AttitudeTargetTypemask as M;
        let roll_pitch = M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE;
        match (rates, self) {
            (BodyRatesConfig::All, _) => M::empty(),
            (BodyRatesConfig::Yaw, _) | (BodyRatesConfig::Auto, Self::Px4) => roll_pitch,
            (BodyRatesConfig::None, _) | (BodyRatesConfig::Auto, Self::Ardupilot) => {
                roll_pitch | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
            }
        }
    }
}

/// A COMMAND_LONG with explicit fields (no generated defaults for enums/bitflags).
pub fn command_long(target: (u8, u8), command: MavCmd, p: [f32; 7]) -> COMMAND_LONG_DATA {
    COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: target.0,
        target_component: target.1,
        confirmation: 0,
    }
}

/// COMPONENT_ARM_DISARM.
pub fn arm_command(target: (u8, u8), arm: bool) -> COMMAND_LONG_DATA {
    command_long(
        target,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [if arm { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// NAV_TAKEOFF to an altitude above home (param7, metres; PX4 uses it as AMSL
/// but its SITL and the bundled one accept NaN = default; we send the relative
/// altitude the config asks for in param7 and NaN for lat/lon/yaw).
pub fn takeoff_command(target: (u8, u8), altitude_m: f32) -> COMMAND_LONG_DATA {
    command_long(
        target,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [-1.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, altitude_m],
    )
}

/// PARAM_SET of a REAL32 parameter.
pub fn param_set_real32(target: (u8, u8), name: &str, value: f32) -> PARAM_SET_DATA {
    let mut id = [0u8; 16];
    let n = name.len().min(16);
    id[..n].copy_from_slice(&name.as_bytes()[..n]);
    PARAM_SET_DATA {
        param_value: value,
        target_system: target.0,
        target_component: target.1,
        param_id: id.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }
}

impl Autopilot {
    /// NAV_TAKEOFF to `altitude_m` above the take-off point. PX4 reads
    /// param7 as an AMSL altitude, so it gets NaN (= MIS_TAKEOFF_ALT, which
    /// [`Self::takeoff_altitude_param`] names and the caller sets first);
    /// ArduPilot Copter reads param7 as the altitude above home.
    pub fn takeoff_command(self, target: (u8, u8), altitude_m: f32) -> COMMAND_LONG_DATA {
        match self {
            Self::Px4 => takeoff_command(target, f32::NAN),
            Self::Ardupilot => takeoff_command(target, altitude_m),
        }
    }

    /// The parameter that holds the take-off altitude above home, to be set
    /// before [`Self::takeoff_command`] (PX4 MIS_TAKEOFF_ALT).
    pub fn takeoff_altitude_param(self) -> Option<&'static str> {
        match self {
            Self::Px4 => Some("MIS_TAKEOFF_ALT"),
            Self::Ardupilot => None,
        }
    }
}

/// SET_MESSAGE_INTERVAL for a message id at a rate (Hz > 0).
pub fn message_interval_command(
    target: (u8, u8),
    message_id: u32,
    rate_hz: f64,
) -> COMMAND_LONG_DATA {
    let interval_us = (1e6 / rate_hz).round() as f32;
    command_long(
        target,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [message_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavState, MavType};

    fn hb(autopilot: MavAutopilot, custom_mode: u32) -> HEARTBEAT_DATA {
        HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }
    }

    #[test]
    fn px4_offboard_is_393216_and_detected() {
        assert_eq!(Autopilot::Px4.offboard_custom_mode(), 393216);
        let h = hb(MavAutopilot::MAV_AUTOPILOT_PX4, 393216);
        assert_eq!(Autopilot::detect(&h), Some(Autopilot::Px4));
        assert!(Autopilot::Px4.is_offboard(&h));
        let hold = hb(
            MavAutopilot::MAV_AUTOPILOT_PX4,
            px4::custom_mode(px4::MAIN_AUTO, px4::SUB_LOITER),
        );
        assert!(!Autopilot::Px4.is_offboard(&hold));
        assert!(Autopilot::Px4.is_mode(&hold, Autopilot::Px4.hand_back_custom_mode(HandBack::Hold)));
        assert!(
            !Autopilot::Px4.is_mode(&hold, Autopilot::Px4.hand_back_custom_mode(HandBack::Land))
        );
        assert!(!Autopilot::Px4.is_takeoff_mode(&hold));
        let takeoff = hb(
            MavAutopilot::MAV_AUTOPILOT_PX4,
            px4::custom_mode(px4::MAIN_AUTO, px4::SUB_TAKEOFF),
        );
        assert_eq!(takeoff.custom_mode, 0x0204_0000);
        assert!(Autopilot::Px4.is_takeoff_mode(&takeoff));
        let guided = hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, ardupilot::GUIDED);
        assert!(!Autopilot::Ardupilot.is_takeoff_mode(&guided));
    }

    #[test]
    fn companion_and_gcs_heartbeats_are_not_autopilots() {
        let h = hb(MavAutopilot::MAV_AUTOPILOT_INVALID, 0);
        assert_eq!(Autopilot::detect(&h), None);
        let h = hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 20);
        assert_eq!(Autopilot::detect(&h), Some(Autopilot::Ardupilot));
        assert!(Autopilot::Ardupilot.is_offboard(&h));
    }

    /// PX4 takes NAV_TAKEOFF param7 as AMSL (docs/daemon.md, "Beside PX4"), so the
    /// relative altitude goes to MIS_TAKEOFF_ALT and param7 is NaN; ArduPilot
    /// takes the relative altitude in param7.
    #[test]
    fn takeoff_altitude_per_stack() {
        let c = Autopilot::Px4.takeoff_command((1, 1), 3.5);
        assert_eq!(c.command, MavCmd::MAV_CMD_NAV_TAKEOFF);
        assert!(c.param7.is_nan(), "PX4 param7 is AMSL: {}", c.param7);
        assert_eq!(
            Autopilot::Px4.takeoff_altitude_param(),
            Some("MIS_TAKEOFF_ALT")
        );
        let c = Autopilot::Ardupilot.takeoff_command((1, 1), 3.5);
        assert_eq!(c.param7, 3.5);
        assert_eq!(Autopilot::Ardupilot.takeoff_altitude_param(), None);
        let p = param_set_real32((1, 1), "MIS_TAKEOFF_ALT", 3.5);
        assert_eq!(&p.param_id[..15], b"MIS_TAKEOFF_ALT");
        assert_eq!(p.param_id[15], 0);
        assert_eq!(
            (p.param_value, p.target_system, p.target_component),
            (3.5, 1, 1)
        );
        assert_eq!(p.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
    }

    #[test]
    fn set_mode_commands_encode_each_stack() {
        let c = Autopilot::Px4.set_mode_command((1, 1), 393216);
        assert_eq!(c.command, MavCmd::MAV_CMD_DO_SET_MODE);
        assert_eq!((c.param1, c.param2, c.param3), (1.0, 6.0, 0.0));
        let land = Autopilot::Px4.hand_back_custom_mode(HandBack::Land);
        let c = Autopilot::Px4.set_mode_command((1, 1), land);
        assert_eq!((c.param2, c.param3), (4.0, 6.0));
        let c = Autopilot::Ardupilot.set_mode_command((1, 1), 20);
        assert_eq!((c.param1, c.param2), (1.0, 20.0));
        use AttitudeTargetTypemask as M;
        assert!(Autopilot::Px4.type_mask(BodyRatesConfig::All).is_empty());
        assert_eq!(Autopilot::Px4.type_mask(BodyRatesConfig::Auto).bits(), 3);
        assert_eq!(
            Autopilot::Ardupilot.type_mask(BodyRatesConfig::Auto).bits(),
            7
        );
        assert_eq!(
            Autopilot::Ardupilot.type_mask(BodyRatesConfig::Yaw),
            M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
        );
    }

    #[test]
    fn message_interval_is_in_microseconds() {
        let c = message_interval_command((1, 1), 331, 100.0);
        assert_eq!(c.param1, 331.0);
        assert_eq!(c.param2, 10_000.0);
    }
}
