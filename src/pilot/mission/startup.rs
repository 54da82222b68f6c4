//! The start: the vehicle, its streams, ArduPilot's thrust option, the hover
//! thrust, the state stream and the landed state.

use std::time::Duration;

use mavlink::dialects::common::{
    MavLandedState, MavMessage, MavModeFlag, MavResult, MavSeverity, EXTENDED_SYS_STATE_DATA,
    HIGHRES_IMU_DATA, ODOMETRY_DATA, PARAM_REQUEST_READ_DATA,
};
use mavlink::MessageData;

use crate::config::{Config, HoverThrustSource};
use crate::link::profile::{self, Autopilot};

use super::super::control::ControlMode;
use super::super::request::{Answer, Request};
use super::{abort, Ctx, Flow, Mission, Step};

/// How long to wait for the state stream to flow once asked for (wall).
pub(super) const STATE_STREAM_TIMEOUT: Duration = Duration::from_secs(5);
/// How long to wait for the first landed state (EXTENDED_SYS_STATE, asked
/// at 5 Hz) before giving up (wall clock).
const LANDED_STATE_TIMEOUT: Duration = Duration::from_secs(3);

/// The streams asked for, with the rate (None = `link.stream_rate_hz`).
const STREAMS: [(u32, Option<f64>); 3] = [
    (ODOMETRY_DATA::ID, None),
    (HIGHRES_IMU_DATA::ID, None),
    (EXTENDED_SYS_STATE_DATA::ID, Some(5.0)),
];

fn param_read(target: (u8, u8), name: &str) -> Request {
    let mut id = [0u8; 16];
    let n = name.len().min(16);
    id[..n].copy_from_slice(&name.as_bytes()[..n]);
    let msg = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: target.0,
        target_component: target.1,
        param_id: id.into(),
    });
    Request::param(name, msg, 3)
}

fn hover_param(ap: Autopilot) -> &'static str {
    match ap {
        Autopilot::Px4 => "MPC_THR_HOVER",
        Autopilot::Ardupilot => "MOT_THST_HOVER",
    }
}

impl Mission {
    /// 1. No vehicle yet: wait for its heartbeat.
    pub(super) fn find_vehicle(
        &mut self,
        now: Duration,
        until: Option<Duration>,
        cfg: &Config,
    ) -> Flow {
        let until = until.unwrap_or(now + Duration::from_secs_f64(cfg.mission.vehicle_timeout_s));
        self.step = Step::FindVehicle { until: Some(until) };
        if now >= until {
            abort("no autopilot heartbeat")
        } else {
            Flow::Stay
        }
    }

    pub(super) fn found(&mut self, c: &mut Ctx) -> Flow {
        let (ap, vs) = (c.ap, c.target.0);
        c.say(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("IRL: found {ap:?} sys {vs}, requesting streams"),
        );
        Flow::Next(Step::Streams { next: 0 })
    }

    /// 2. Streams, each asked for up to 3 times; a refusal is logged.
    pub(super) fn streams(&mut self, c: &mut Ctx, next: usize) -> Flow {
        if next > 0 {
            let Some(a) = self.take_answer() else {
                return Flow::Stay;
            };
            if a != Answer::Ack(MavResult::MAV_RESULT_ACCEPTED) {
                tracing::warn!(message_id = STREAMS[next - 1].0, answer = ?a, "SET_MESSAGE_INTERVAL not accepted");
            }
        }
        if next == STREAMS.len() {
            return Flow::Next(if c.ap == Autopilot::Ardupilot {
                self.start(param_read(c.target, "GUID_OPTIONS"), c.now, c.out);
                Step::GuidOptions
            } else {
                self.hover_thrust_request(c)
            });
        }
        let (id, hz) = STREAMS[next];
        let hz = hz.unwrap_or(c.cfg.link.stream_rate_hz);
        let cmd = profile::message_interval_command(c.target, id, hz);
        self.start(Request::command(cmd, 3), c.now, c.out);
        self.step = Step::Streams { next: next + 1 };
        Flow::Stay
    }

    /// 3. ArduPilot must take thrust as thrust (GUID_OPTIONS bit 3), or the
    ///    outer loop's thrust would be read as a climb-rate stick.
    pub(super) fn guid_options(&mut self, c: &mut Ctx) -> Flow {
        match self.take_answer() {
            None => Flow::Stay,
            Some(Answer::Param(v))
                if (v as u32) & profile::ardupilot::GUID_OPTIONS_THRUST_AS_THRUST != 0 =>
            {
                Flow::Next(self.hover_thrust_request(c))
            }
            Some(Answer::Param(v)) => {
                c.say(
                    MavSeverity::MAV_SEVERITY_ERROR,
                    "IRL: set GUID_OPTIONS bit 3 (8): thrust as thrust",
                );
                abort(format!("GUID_OPTIONS = {v}: bit 3 (value 8) must be set"))
            }
            Some(_) => abort("GUID_OPTIONS could not be read"),
        }
    }

    fn hover_thrust_request(&mut self, c: &mut Ctx) -> Step {
        if c.cfg.mission.hover_thrust == HoverThrustSource::Vehicle {
            self.start(param_read(c.target, hover_param(c.ap)), c.now, c.out);
            Step::HoverThrust
        } else {
            Step::StateStream {
                until: c.now + STATE_STREAM_TIMEOUT,
            }
        }
    }

    /// 4. Hover thrust: PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER.
    pub(super) fn hover_thrust(&mut self, c: &mut Ctx) -> Flow {
        let Some(a) = self.take_answer() else {
            return Flow::Stay;
        };
        let name = hover_param(c.ap);
        match a {
            Answer::Param(x) if x > 0.05 && x < 0.95 => {
                c.control.set_hover_thrust_norm(x as f64);
                c.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("IRL: {name} {x:.3}"),
                );
            }
            r => {
                tracing::warn!(param = name, answer = ?r, "hover thrust not usable; using the configured value")
            }
        }
        Flow::Next(Step::StateStream {
            until: c.now + STATE_STREAM_TIMEOUT,
        })
    }

    /// 5. State flowing at the rate asked for.
    pub(super) fn state_stream(&mut self, c: &mut Ctx, until: Duration) -> Flow {
        match c.status().state_rate_hz {
            Some(got) => {
                let rate = c.cfg.link.stream_rate_hz;
                if got < rate * c.cfg.link.min_rate_fraction {
                    c.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        format!("IRL: state at {got:.0} Hz, asked {rate:.0}"),
                    );
                }
                Flow::Next(Step::LandedState {
                    until: c.now + LANDED_STATE_TIMEOUT,
                })
            }
            None if c.now >= until => abort("no ODOMETRY stream"),
            None => Flow::Stay,
        }
    }

    /// 6. The landed state decides whether the vehicle is airborne; without
    ///    it (EXTENDED_SYS_STATE refused or rate-limited) a vehicle on the
    ///    ground would look airborne and the daemon would learn on ground
    ///    data. Then the setpoint stream (level hover) starts, and the
    ///    take-off if the mission asks for it.
    pub(super) fn landed_state(&mut self, c: &mut Ctx, until: Duration) -> Flow {
        let landed = c.status().landed;
        if landed.is_none() {
            if c.now < until {
                return Flow::Stay;
            }
            c.say(
                MavSeverity::MAV_SEVERITY_ERROR,
                "IRL: no landed state (EXTENDED_SYS_STATE)",
            );
            return abort("no landed state (EXTENDED_SYS_STATE) from the vehicle");
        }
        c.control.set_mode(ControlMode::Hold, c.now);
        if !c.cfg.mission.arm_and_takeoff {
            return Flow::Next(Step::WaitAirborne {
                until: c.now + Duration::from_secs_f64(c.cfg.mission.takeoff_timeout_s),
            });
        }
        let airborne = landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
        let armed = self.last_hb.as_ref().is_some_and(|(_, h)| {
            h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        });
        if airborne && armed {
            return Flow::Next(Self::stream_step(c.now));
        }
        c.say(MavSeverity::MAV_SEVERITY_INFO, "IRL: arming");
        let arm = profile::arm_command(c.target, true);
        self.start(Request::command(arm, 5), c.now, c.out);
        Flow::Next(Step::Arm)
    }
}
