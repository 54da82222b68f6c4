//! A sans-IO ArduCopter stand-in on its companion port (SERIAL1), written
//! from what docs/autopilots.md measured on ArduCopter 4.7 SITL: modes
//! GUIDED 4, LOITER 5, LAND 9, BRAKE 17, GUIDED_NOGPS 20; no ODOMETRY (its
//! interval is DENIED); LOCAL_POSITION_NED and ATTITUDE_QUATERNION stamped
//! with the same `time_boot_ms`; NAV_TAKEOFF only in GUIDED and armed;
//! arming FAILED until the EKF uses GPS; ATTITUDE_TARGET.thrust is the
//! thrust GUIDED flies. Its own constants: none of the daemon's ArduPilot
//! profile is shared, so a wrong mode number there fails a test here.

use std::collections::HashMap;
use std::time::Duration;

use irl_pilot::pilot::drive::Vehicle;
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MessageData};
use nalgebra::UnitQuaternion;

/// ArduCopter flight modes (custom_mode), as ArduCopter 4.7 numbers them.
pub mod mode {
    /// GUIDED: position targets; NAV_TAKEOFF works only here.
    pub const GUIDED: u32 = 4;
    /// LOITER: follows the RC sticks (descends without RC).
    pub const LOITER: u32 = 5;
    /// LAND.
    pub const LAND: u32 = 9;
    /// BRAKE: holds without sticks.
    pub const BRAKE: u32 = 17;
    /// GUIDED_NOGPS: obeys SET_ATTITUDE_TARGET.
    pub const GUIDED_NOGPS: u32 = 20;
}
use mode::*;

/// The thrust ArduCopter SITL's GUIDED flies in its hover (measured 0.366).
pub const HOVER_FLOWN: f32 = 0.366;
/// MOT_THST_HOVER at boot (0.39), for the thrust while the climb brakes.
pub const MOT_THST_HOVER: f32 = 0.39;

/// What the stand-in received and did.
#[derive(Debug, Default)]
pub struct Log {
    /// SET_ATTITUDE_TARGET: (time, mode it arrived in, message).
    pub setpoints: Vec<(Duration, u32, SET_ATTITUDE_TARGET_DATA)>,
    /// COMMAND_LONG: (time, mode it arrived in, command, param1, param2,
    /// param7, result).
    pub commands: Vec<(Duration, u32, MavCmd, f32, f32, f32, MavResult)>,
    /// STATUSTEXTs (chunks joined).
    pub texts: Vec<String>,
    /// LOCAL_POSITION_NED published in GUIDED_NOGPS.
    pub positions_in_nogps: u64,
}

/// ArduCopter on its companion port (SERIAL1); see the module docs.
pub struct FakeArdupilot {
    pub mode: u32,
    pub armed: bool,
    /// Arm attempts to answer FAILED before one is ACCEPTED.
    pub arm_failures: u32,
    /// The EKF has a position (an origin): LOCAL_POSITION_NED flows, GUIDED
    /// and BRAKE are accepted. Without it both are DENIED (hold refused).
    pub position: bool,
    pub guid_options: f32,
    pub pos_ned_m: [f32; 3],
    pub vel_ned_mps: [f32; 3],
    pub yaw_rad: f32,
    /// NAV_TAKEOFF target altitude (m above home) while climbing.
    pub climb_to: Option<f32>,
    /// Vehicle time the GUIDED hover began (after the climb), ms.
    pub hover_since_ms: Option<u32>,
    /// SET_MESSAGE_INTERVAL in force: message id -> interval, ms.
    pub intervals: HashMap<u32, u32>,
    pub last_ms: u32,
    pub seq: u8,
    pub chunks: String,
    pub log: Log,
}

fn command_ack(command: MavCmd, result: MavResult, h: &MavHeader) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: h.system_id as u8,
        target_component: h.component_id,
    })
}

impl FakeArdupilot {
    /// On the ground in STABILIZE (0), disarmed, EKF with a position.
    pub fn new() -> Self {
        Self {
            mode: 0,
            armed: false,
            arm_failures: 0,
            position: true,
            guid_options: 8.0,
            pos_ned_m: [0.0; 3],
            vel_ned_mps: [0.0; 3],
            yaw_rad: 0.0,
            climb_to: None,
            hover_since_ms: None,
            intervals: HashMap::new(),
            last_ms: 0,
            seq: 0,
            chunks: String::new(),
            log: Log::default(),
        }
    }

    /// Boot time: 10 s before the test's zero.
    /// The stand-in's `time_boot_ms` at `now`.
    pub fn time_ms(now: Duration) -> u32 {
        now.as_millis() as u32 + 10_000
    }

    fn due(&self, id: u32, t_ms: u32) -> bool {
        self.intervals.get(&id).is_some_and(|&i| t_ms % i == 0)
    }

    fn header(&mut self) -> MavHeader {
        self.seq = self.seq.wrapping_add(1);
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: self.seq,
        }
    }

    fn landed(&self) -> MavLandedState {
        if self.pos_ned_m[2] < -0.1 {
            MavLandedState::MAV_LANDED_STATE_IN_AIR
        } else {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        }
    }

    fn tick(&mut self, t_ms: u32, out: &mut Vec<MavMessage>) {
        // The climb: 1 m/s up to the take-off altitude, then the GUIDED hover.
        if let Some(alt) = self.climb_to {
            if -self.pos_ned_m[2] < alt {
                self.vel_ned_mps = [0.0, 0.0, -1.0];
                self.pos_ned_m[2] -= 0.001;
            } else {
                self.vel_ned_mps = [0.0; 3];
                self.climb_to = None;
                self.hover_since_ms = Some(t_ms);
            }
        }
        if t_ms % 200 == 0 {
            let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
        }
        if self.due(EXTENDED_SYS_STATE_DATA::ID, t_ms) {
            out.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                landed_state: self.landed(),
            }));
        }
        if self.due(HIGHRES_IMU_DATA::ID, t_ms) {
            out.push(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: t_ms as u64 * 1000,
                zacc: -9.81,
                ..Default::default()
            }));
        }
        if self.due(LOCAL_POSITION_NED_DATA::ID, t_ms) && self.position {
            let (p, v) = (self.pos_ned_m, self.vel_ned_mps);
            out.push(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: p[0],
                y: p[1],
                z: p[2],
                vx: v[0],
                vy: v[1],
                vz: v[2],
            }));
            if self.mode == GUIDED_NOGPS {
                self.log.positions_in_nogps += 1;
            }
        }
        if self.due(ATTITUDE_QUATERNION_DATA::ID, t_ms) {
            let q = UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad as f64);
            out.push(MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: t_ms,
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                ..Default::default()
            }));
        }
        if self.due(ATTITUDE_TARGET_DATA::ID, t_ms) && self.mode == GUIDED && self.armed {
            // GUIDED's own thrust: MOT_THST_HOVER while climbing and for
            // the first second of the hover (braking), the flown hover after.
            let braking = self.hover_since_ms.is_none_or(|t0| t_ms < t0 + 1000);
            out.push(MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
                time_boot_ms: t_ms,
                q: [1.0, 0.0, 0.0, 0.0],
                thrust: if braking { MOT_THST_HOVER } else { HOVER_FLOWN },
                ..Default::default()
            }));
        }
    }

    fn command(&mut self, c: &COMMAND_LONG_DATA) -> MavResult {
        use MavResult::*;
        match c.command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = c.param1 as u32;
                if id == ODOMETRY_DATA::ID {
                    // "No ap_message for mavlink id (331)"
                    return MAV_RESULT_DENIED;
                }
                self.intervals
                    .insert(id, (c.param2 / 1000.0).round() as u32);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1 == 1.0 => {
                if self.arm_failures > 0 {
                    self.arm_failures -= 1;
                    MAV_RESULT_FAILED
                } else {
                    self.armed = true;
                    MAV_RESULT_ACCEPTED
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                if self.mode == GUIDED && self.armed {
                    self.climb_to = Some(c.param7);
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let mode = c.param2 as u32;
                let needs_position = mode == GUIDED || mode == BRAKE || mode == LOITER;
                if needs_position && !self.position {
                    return MAV_RESULT_DENIED;
                }
                if mode == LAND {
                    self.vel_ned_mps = [0.0, 0.0, 0.5];
                }
                self.mode = mode;
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }
}

impl Default for FakeArdupilot {
    fn default() -> Self {
        Self::new()
    }
}

impl Vehicle for FakeArdupilot {
    fn poll(&mut self, now: Duration) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        let t_end = Self::time_ms(now);
        while self.last_ms < t_end {
            self.last_ms = if self.last_ms == 0 {
                t_end
            } else {
                self.last_ms + 1
            };
            self.tick(self.last_ms, &mut out);
        }
        out.into_iter().map(|m| (self.header(), m)).collect()
    }

    fn on_message(
        &mut self,
        now: Duration,
        h: &MavHeader,
        m: &MavMessage,
    ) -> Vec<(MavHeader, MavMessage)> {
        let reply = match m {
            MavMessage::SET_ATTITUDE_TARGET(sp) => {
                self.log.setpoints.push((now, self.mode, sp.clone()));
                None
            }
            MavMessage::COMMAND_LONG(c) => {
                let r = self.command(c);
                self.log
                    .commands
                    .push((now, self.mode, c.command, c.param1, c.param2, c.param7, r));
                Some(command_ack(c.command, r, h))
            }
            MavMessage::PARAM_REQUEST_READ(p) => {
                let name = String::from_utf8_lossy(&p.param_id[..])
                    .trim_end_matches('\0')
                    .to_string();
                let value = match name.as_str() {
                    "GUID_OPTIONS" => self.guid_options,
                    "MOT_THST_HOVER" => MOT_THST_HOVER,
                    _ => 0.0,
                };
                Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: value,
                    param_count: 1,
                    param_index: 0,
                    param_id: p.param_id,
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                }))
            }
            MavMessage::STATUSTEXT(t) => {
                let text = String::from_utf8_lossy(&t.text[..]).to_string();
                let end = text.find('\0');
                self.chunks.push_str(&text[..end.unwrap_or(text.len())]);
                if t.id == 0 || end.is_some() {
                    self.log.texts.push(std::mem::take(&mut self.chunks));
                }
                None
            }
            _ => None,
        };
        reply.into_iter().map(|m| (self.header(), m)).collect()
    }
}
