//! A scripted PX4 stand-in with no I/O and no clock: it is told the time
//! and the messages, and answers with messages. [`super::FakeVehicle`] puts
//! it on a UDP socket for the benchmark and the socket tests; the protocol
//! tests drive it directly, beside a `Pilot`, on a fake clock.
//!
//! It is not a simulator (that is `irl-sitl`): it hovers at a fixed point,
//! publishes ODOMETRY at its rate and HEARTBEAT + EXTENDED_SYS_STATE at
//! 5 Hz once the companion has spoken, answers commands like PX4 (OFFBOARD
//! refused until a setpoint stream has run for 0.9 s, left for AUTO.LOITER
//! when the stream stops for 1 s), records everything it receives, and can
//! be told to misbehave.

use std::collections::HashMap;
use std::time::Duration;

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavEstimatorType, MavFrame, MavLandedState, MavMessage, MavModeFlag,
    MavParamType, MavResult, MavState, MavType, MavVtolState, ATTITUDE_QUATERNION_DATA,
    COMMAND_ACK_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
    ODOMETRY_DATA, PARAM_VALUE_DATA, SET_ATTITUDE_TARGET_DATA,
};
use mavlink::MavHeader;

use crate::link::profile::px4;
use crate::link::telemetry::char_array_str;

/// What the fake vehicle saw and did.
#[derive(Debug, Default, Clone)]
pub struct FakeLog {
    /// SET_ATTITUDE_TARGETs received: (time, message).
    pub setpoints: Vec<(Duration, SET_ATTITUDE_TARGET_DATA)>,
    /// COMMAND_LONGs received and the result sent: (time, command, param2, result).
    pub commands: Vec<(Duration, MavCmd, f32, MavResult)>,
    /// Parameter reads and sets received: (time, name).
    pub param_requests: Vec<(Duration, String)>,
    /// STATUSTEXTs received.
    pub texts: Vec<String>,
    /// Companion heartbeats received: (sysid, compid, type).
    pub heartbeats: Vec<(u32, u8, MavType)>,
    /// NAMED_VALUE_FLOAT names received.
    pub named_values: Vec<String>,
    /// DEBUG_FLOAT_ARRAY names received.
    pub arrays: Vec<String>,
    /// Round-trip latency samples: ODOMETRY sent -> its SET_ATTITUDE_TARGET
    /// received, microseconds.
    pub rtt_us: Vec<f64>,
    /// ODOMETRY messages published.
    pub odometry_sent: u64,
    /// TIMESYNC answers received.
    pub timesync_answers: u64,
    /// COMMAND_ACKs from the companion (of commands sent to it): (command, result).
    pub acks: Vec<(MavCmd, MavResult)>,
}

/// Knobs the test turns while the vehicle runs.
#[derive(Debug, Clone)]
pub struct FakeControl {
    /// Publish ODOMETRY.
    pub odometry: bool,
    /// Current custom_mode (PX4 encoding).
    pub custom_mode: u32,
    /// Armed.
    pub armed: bool,
    /// Position published, NED m.
    pub pos_ned_m: [f32; 3],
    /// Velocity published, NED m/s (level and nose north: ODOMETRY's body
    /// FRD velocity is the same vector).
    pub vel_ned_mps: [f32; 3],
    /// Publish NaN velocity.
    pub nan_state: bool,
    /// Publish HEARTBEAT.
    pub heartbeat: bool,
    /// Publish EXTENDED_SYS_STATE (the landed state).
    pub landed_state: bool,
    /// MPC_THR_HOVER as the parameter protocol reports it.
    pub hover_thrust: f32,
    /// Answers (COMMAND_ACK, PARAM_VALUE) to lose before answering again:
    /// a lossy link in one direction.
    pub drop_answers: u32,
    /// Refuse ODOMETRY (SET_MESSAGE_INTERVAL 331 DENIED, as ArduPilot does)
    /// and publish LOCAL_POSITION_NED + ATTITUDE_QUATERNION, one stamp each cycle.
    pub no_odometry: bool,
    /// Refuse AUTO.LOITER (as a vehicle without a position estimate does).
    pub refuse_hold: bool,
    /// The radio link is cut: nothing arrives either way (the vehicle runs
    /// on: its offboard-loss failsafe still switches to AUTO.LOITER).
    pub link_cut: bool,
    /// Time stamps of the states are this far ahead (us; one-off spoofs).
    pub time_offset_us: u64,
}

/// The stand-in; see the module docs.
#[derive(Debug)]
pub struct FakePx4 {
    /// The knobs.
    pub ctl: FakeControl,
    /// What it saw.
    pub log: FakeLog,
    period: Duration,
    next_tick: Duration,
    ticks: u64,
    talking: bool,
    stream_start: Option<Duration>,
    last_setpoint: Option<Duration>,
    odom_sent_at: HashMap<u32, Duration>,
    seq: u8,
    /// A chunked STATUSTEXT being reassembled: (id, text so far).
    text_chunks: Option<(u16, String)>,
}

/// The vehicle's header: system 1, component 1 (PX4's autopilot).
fn header(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: seq,
    }
}

impl FakePx4 {
    /// Publishing ODOMETRY at `rate_hz`, hovering at 1.5 m, PX4 in POSCTL, armed.
    pub fn new(rate_hz: f64) -> Self {
        Self {
            ctl: FakeControl {
                odometry: true,
                custom_mode: px4::custom_mode(px4::MAIN_POSCTL, 0),
                armed: true,
                pos_ned_m: [0.0, 0.0, -1.5],
                vel_ned_mps: [0.0; 3],
                nan_state: false,
                heartbeat: true,
                landed_state: true,
                hover_thrust: 0.42,
                drop_answers: 0,
                no_odometry: false,
                refuse_hold: false,
                link_cut: false,
                time_offset_us: 0,
            },
            log: FakeLog::default(),
            period: Duration::from_secs_f64(1.0 / rate_hz),
            next_tick: Duration::ZERO,
            ticks: 0,
            talking: false,
            stream_start: None,
            last_setpoint: None,
            odom_sent_at: HashMap::new(),
            seq: 0,
            text_chunks: None,
        }
    }

    /// Starts publishing before the companion has spoken (a `udpin`
    /// companion waits for the vehicle's first datagram).
    pub fn start_talking(&mut self) {
        self.talking = true;
    }

    /// Vehicle time of a state published at `now`: 1 s after the fake's start.
    pub fn time_us(now: Duration) -> u64 {
        now.as_micros() as u64 + 1_000_000
    }

    /// A hovering ODOMETRY at `time_us` (also for injection tests).
    pub fn odometry(time_us: u64, pos: [f32; 3], vel: [f32; 3]) -> MavMessage {
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: time_us,
            x: pos[0],
            y: pos[1],
            z: pos[2],
            q: [1.0, 0.0, 0.0, 0.0],
            vx: vel[0],
            vy: vel[1],
            vz: vel[2],
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.0,
            pose_covariance: [f32::NAN; 21],
            velocity_covariance: [f32::NAN; 21],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            reset_counter: 0,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE,
            quality: 100,
        })
    }

    fn next_header(&mut self) -> MavHeader {
        self.seq = self.seq.wrapping_add(1);
        header(self.seq)
    }

    /// One tick scheduled at `now`, sent at `sent_at` (the round trip counts
    /// from the send).
    fn tick(&mut self, now: Duration, sent_at: Duration, out: &mut Vec<(MavHeader, MavMessage)>) {
        self.ticks += 1;
        if !self.talking {
            return;
        }
        // PX4 leaves OFFBOARD when the setpoint stream stops (COM_OF_LOSS_T 1 s).
        if px4::main_mode(self.ctl.custom_mode) == px4::MAIN_OFFBOARD
            && self
                .last_setpoint
                .is_some_and(|t| now.saturating_sub(t) > Duration::from_secs(1))
        {
            self.ctl.custom_mode = px4::custom_mode(px4::MAIN_AUTO, px4::SUB_LOITER);
        }
        // 5 Hz heartbeats: quick tests.
        let hb_every = (1.0 / self.period.as_secs_f64() / 5.0).max(1.0) as u64;
        if self.ticks % hb_every == 0 && self.ctl.heartbeat {
            let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.ctl.armed {
                base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.ctl.custom_mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            });
            out.push((self.next_header(), hb));
            if self.ctl.landed_state {
                let e = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                    landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
                });
                out.push((self.next_header(), e));
            }
        }
        if self.ctl.odometry {
            let time_us = Self::time_us(now) + self.ctl.time_offset_us;
            let mut vel = self.ctl.vel_ned_mps;
            if self.ctl.nan_state {
                vel[0] = f32::NAN;
            }
            let p = self.ctl.pos_ned_m;
            if self.ctl.no_odometry {
                let t_ms = (time_us / 1000) as u32;
                let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: t_ms,
                    x: p[0],
                    y: p[1],
                    z: p[2],
                    vx: vel[0],
                    vy: vel[1],
                    vz: vel[2],
                });
                let att = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: t_ms,
                    q1: 1.0,
                    ..Default::default()
                });
                out.push((self.next_header(), pos));
                out.push((self.next_header(), att));
            } else {
                let m = Self::odometry(time_us, p, vel);
                out.push((self.next_header(), m));
            }
            self.log.odometry_sent += 1;
            self.odom_sent_at.insert((time_us / 1000) as u32, sent_at);
        }
    }

    /// A setpoint: its round trip measured, the stream's start (after a
    /// gap of 500 ms) and its arrival noted.
    fn on_setpoint(&mut self, now: Duration, sp: &SET_ATTITUDE_TARGET_DATA) {
        if let Some(t) = self.odom_sent_at.remove(&sp.time_boot_ms) {
            self.log
                .rtt_us
                .push(now.saturating_sub(t).as_secs_f64() * 1e6);
        }
        if self.odom_sent_at.len() > 1000 {
            self.odom_sent_at.clear();
        }
        let stale = self
            .last_setpoint
            .is_none_or(|t| now.saturating_sub(t) > Duration::from_millis(500));
        if stale {
            self.stream_start = Some(now);
        }
        self.last_setpoint = Some(now);
        self.log.setpoints.push((now, sp.clone()));
    }

    /// The answers that survive the link (`drop_answers` are lost), with
    /// our headers.
    fn through_the_link(&mut self, replies: Vec<MavMessage>) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::with_capacity(replies.len());
        for m in replies {
            if self.ctl.drop_answers > 0 {
                self.ctl.drop_answers -= 1;
            } else {
                out.push((self.next_header(), m));
            }
        }
        out
    }

    fn command(
        &mut self,
        now: Duration,
        cmd: MavCmd,
        param1: f32,
        param2: f32,
        param3: f32,
    ) -> MavResult {
        match cmd {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL if self.ctl.no_odometry && param1 == 331.0 => {
                MavResult::MAV_RESULT_DENIED
            }
            MavCmd::MAV_CMD_DO_SET_MODE
                if self.ctl.refuse_hold
                    && param2 as u32 == px4::MAIN_AUTO
                    && param3 as u32 == px4::SUB_LOITER =>
            {
                MavResult::MAV_RESULT_DENIED
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let (main, sub) = (param2 as u32, param3 as u32);
                let streaming = self
                    .stream_start
                    .is_some_and(|t| now.saturating_sub(t) > Duration::from_millis(900))
                    && self
                        .last_setpoint
                        .is_some_and(|t| now.saturating_sub(t) < Duration::from_millis(500));
                if main == px4::MAIN_OFFBOARD && !streaming {
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                } else {
                    self.ctl.custom_mode = px4::custom_mode(main, sub);
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL | MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    /// Logs a STATUSTEXT, reassembling MAVLink 2 chunks (same non-zero `id`,
    /// `chunk_seq` from 0, the text ends at the first NUL).
    fn on_statustext(&mut self, t: &mavlink::dialects::common::STATUSTEXT_DATA) {
        let part = char_array_str(&t.text[..]);
        if t.id == 0 {
            self.log.texts.push(part);
            return;
        }
        let mut acc = match self.text_chunks.take() {
            Some((id, s)) if id == t.id && t.chunk_seq > 0 => s,
            _ => String::new(),
        };
        acc.push_str(&part);
        if t.text.contains(&0) {
            self.log.texts.push(acc);
        } else {
            self.text_chunks = Some((t.id, acc));
        }
    }

    /// A TIMESYNC request as PX4 sends it.
    pub fn timesync_request() -> MavMessage {
        MavMessage::TIMESYNC(mavlink::dialects::common::TIMESYNC_DATA {
            tc1: 0,
            ts1: 123_456_789,
            target_system: 0,
            target_component: 0,
        })
    }
}

impl crate::pilot::drive::Vehicle for FakePx4 {
    fn poll(&mut self, now: Duration) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        if now.saturating_sub(self.next_tick) > Duration::from_millis(100) {
            self.next_tick = now;
        }
        while self.next_tick <= now {
            let t = self.next_tick;
            self.next_tick += self.period;
            self.tick(t, now, &mut out);
        }
        if self.ctl.link_cut {
            out.clear();
        }
        out
    }

    fn on_message(
        &mut self,
        now: Duration,
        h: &MavHeader,
        msg: &MavMessage,
    ) -> Vec<(MavHeader, MavMessage)> {
        if self.ctl.link_cut {
            return Vec::new();
        }
        self.talking = true;
        let mut replies = Vec::new();
        match msg {
            MavMessage::HEARTBEAT(hb) => {
                self.log
                    .heartbeats
                    .push((h.system_id, h.component_id, hb.mavtype))
            }
            MavMessage::SET_ATTITUDE_TARGET(sp) => self.on_setpoint(now, sp),
            MavMessage::COMMAND_LONG(c) => {
                let result = self.command(now, c.command, c.param1, c.param2, c.param3);
                self.log.commands.push((now, c.command, c.param2, result));
                replies.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: c.command,
                    result,
                    progress: 0,
                    result_param2: 0,
                    target_system: h.system_id as u8,
                    target_component: h.component_id,
                }));
            }
            MavMessage::PARAM_REQUEST_READ(p) => {
                let name = char_array_str(&p.param_id[..]);
                self.log.param_requests.push((now, name.clone()));
                replies.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: if name == "MPC_THR_HOVER" {
                        self.ctl.hover_thrust
                    } else {
                        0.0
                    },
                    param_count: 1,
                    param_index: 0,
                    param_id: p.param_id,
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                }));
            }
            MavMessage::STATUSTEXT(t) => self.on_statustext(t),
            MavMessage::NAMED_VALUE_FLOAT(v) => {
                self.log.named_values.push(char_array_str(&v.name[..]))
            }
            MavMessage::DEBUG_FLOAT_ARRAY(a) => self.log.arrays.push(char_array_str(&a.name[..])),
            MavMessage::TIMESYNC(t) if t.tc1 != 0 => self.log.timesync_answers += 1,
            MavMessage::COMMAND_ACK(a) => self.log.acks.push((a.command, a.result)),
            _ => {}
        }
        self.through_the_link(replies)
    }
}
