//! The start: the vehicle, its streams, ArduPilot's thrust option, the hover
//! thrust, the state stream and the landed state.

use std::time::Duration;

use mavlink::dialects::common::{
    MavLandedState, MavMessage, MavModeFlag, MavResult, MavSeverity, ATTITUDE_QUATERNION_DATA,
    ATTITUDE_TARGET_DATA, EXTENDED_SYS_STATE_DATA, HIGHRES_IMU_DATA, LOCAL_POSITION_NED_DATA,
    ODOMETRY_DATA, PARAM_REQUEST_READ_DATA,
};
use mavlink::MessageData;

use crate::config::{Config, HoverThrustSource, StateSourceConfig};
use crate::link::profile::{self, Autopilot};
use crate::link::state::StateSource;

use super::super::control::ControlMode;
use super::super::request::{Answer, Request};
use super::{abort, Ctx, Flow, Mission, Step};

/// Tries of a stream request or a parameter read (500 ms apart): with 20%
/// loss each way a try goes unanswered 36% of the time, three tries 4.7%,
/// five 0.6%.
pub(super) const REQUEST_TRIES: u32 = 5;
/// How long to wait for the state stream to flow once asked for (wall).
pub(super) const STATE_STREAM_TIMEOUT: Duration = Duration::from_secs(5);
/// How long to wait for the first landed state (EXTENDED_SYS_STATE, asked
/// at 5 Hz) before giving up (wall clock).
const LANDED_STATE_TIMEOUT: Duration = Duration::from_secs(3);

/// One stream asked for with SET_MESSAGE_INTERVAL, and its answer.
#[derive(Debug, Clone, Copy)]
pub(super) struct Stream {
    id: u32,
    name: &'static str,
    hz: f64,
    answer: Option<Answer>,
    /// The message has arrived at least once.
    heard: bool,
}

impl Stream {
    fn new(id: u32, name: &'static str, hz: f64) -> Self {
        Self {
            id,
            name,
            hz,
            answer: None,
            heard: false,
        }
    }
}

/// Marks the stream of message `id` as heard.
pub(super) fn heard(streams: &mut [Stream], id: u32) {
    for s in streams.iter_mut().filter(|s| s.id == id) {
        s.heard = true;
    }
}

/// The streams that make the state, at `hz`.
fn state_streams(source: StateSource, hz: f64) -> Vec<Stream> {
    match source {
        StateSource::Odometry => vec![Stream::new(ODOMETRY_DATA::ID, "ODOMETRY", hz)],
        StateSource::LocalPosition => vec![
            Stream::new(LOCAL_POSITION_NED_DATA::ID, "LOCAL_POSITION_NED", hz),
            Stream::new(ATTITUDE_QUATERNION_DATA::ID, "ATTITUDE_QUATERNION", hz),
        ],
    }
}

/// An answer as a user reads it: ACCEPTED, DENIED, unanswered...
fn answer_word(a: Option<Answer>) -> String {
    match a {
        Some(Answer::Ack(r)) => format!("{r:?}")
            .trim_start_matches("MAV_RESULT_")
            .to_string(),
        Some(Answer::GaveUp) => "unanswered".into(),
        Some(Answer::Param(_)) | None => "not sent".into(),
    }
}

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
    Request::param(name, msg, REQUEST_TRIES)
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

    /// The vehicle is found: the state source for its autopilot, and the
    /// streams that go with it.
    pub(super) fn found(&mut self, c: &mut Ctx) -> Flow {
        let (ap, vs) = (c.ap, c.target.0);
        let source = match (c.cfg.link.state_source, ap) {
            (StateSourceConfig::Odometry, _) | (StateSourceConfig::Auto, Autopilot::Px4) => {
                StateSource::Odometry
            }
            (StateSourceConfig::LocalPosition, _)
            | (StateSourceConfig::Auto, Autopilot::Ardupilot) => StateSource::LocalPosition,
        };
        c.control.set_state_source(source);
        let hz = c.cfg.link.stream_rate_hz;
        self.streams = state_streams(source, hz);
        self.streams
            .push(Stream::new(HIGHRES_IMU_DATA::ID, "HIGHRES_IMU", hz));
        self.streams.push(Stream::new(
            EXTENDED_SYS_STATE_DATA::ID,
            "EXTENDED_SYS_STATE",
            5.0,
        ));
        if ap == Autopilot::Ardupilot {
            // The thrust GUIDED flies in its hover (see stream_before_offboard).
            self.streams.push(Stream::new(
                ATTITUDE_TARGET_DATA::ID,
                "ATTITUDE_TARGET",
                10.0,
            ));
        }
        c.say(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("IRL: found {ap:?} sys {vs}, requesting streams"),
        );
        Flow::Next(Step::Streams { next: 0 })
    }

    /// 2. Streams, each asked for up to 5 times; a refusal is logged. PX4
    ///    refusing ODOMETRY (with `state_source: auto`) switches the state to
    ///    LOCAL_POSITION_NED + ATTITUDE_QUATERNION, which are then asked for.
    pub(super) fn streams(&mut self, c: &mut Ctx, next: usize) -> Flow {
        if next > 0 {
            let Some(a) = self.take_answer() else {
                return Flow::Stay;
            };
            let asked = &mut self.streams[next - 1];
            asked.answer = Some(a);
            if a != Answer::Ack(MavResult::MAV_RESULT_ACCEPTED) {
                tracing::warn!(stream = asked.name, answer = ?a, "SET_MESSAGE_INTERVAL not accepted");
                if asked.id == ODOMETRY_DATA::ID
                    && c.cfg.link.state_source == StateSourceConfig::Auto
                {
                    c.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        format!(
                            "IRL: ODOMETRY {}, state from LOCAL_POSITION_NED + ATTITUDE_QUATERNION",
                            answer_word(Some(a))
                        ),
                    );
                    c.control.set_state_source(StateSource::LocalPosition);
                    let more = state_streams(StateSource::LocalPosition, c.cfg.link.stream_rate_hz);
                    self.streams.extend(more);
                }
            }
        }
        if next == self.streams.len() {
            return Flow::Next(if c.ap == Autopilot::Ardupilot {
                self.start(param_read(c.target, "GUID_OPTIONS"), c.now, c.out);
                Step::GuidOptions
            } else {
                self.hover_thrust_request(c)
            });
        }
        let Stream { id, hz, .. } = self.streams[next];
        let cmd = profile::message_interval_command(c.target, id, hz);
        self.start(Request::command(cmd, REQUEST_TRIES), c.now, c.out);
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
            None if c.now >= until => abort(self.missing_state_reason()),
            None => Flow::Stay,
        }
    }

    /// What the state needed, what of it never came (when some did) and
    /// what the vehicle answered, e.g. "no state (ODOMETRY) in 5 s: interval
    /// requests ODOMETRY DENIED" or "no state (LOCAL_POSITION_NED +
    /// ATTITUDE_QUATERNION) in 5 s: LOCAL_POSITION_NED never came; interval
    /// requests LOCAL_POSITION_NED ACCEPTED, ATTITUDE_QUATERNION ACCEPTED"
    /// (ArduPilot before its EKF has an origin).
    fn missing_state_reason(&self) -> String {
        let state: Vec<&Stream> = self
            .streams
            .iter()
            .filter(|s| {
                [
                    ODOMETRY_DATA::ID,
                    LOCAL_POSITION_NED_DATA::ID,
                    ATTITUDE_QUATERNION_DATA::ID,
                ]
                .contains(&s.id)
            })
            .collect();
        let names: Vec<&str> = state.iter().map(|s| s.name).collect();
        let answers: Vec<String> = state
            .iter()
            .map(|s| format!("{} {}", s.name, answer_word(s.answer)))
            .collect();
        let missing: Vec<&str> = state.iter().filter(|s| !s.heard).map(|s| s.name).collect();
        let what = if missing.len() == state.len() {
            String::new()
        } else if missing.is_empty() {
            "time_boot_ms never matched; ".to_string()
        } else {
            format!("{} never came; ", missing.join(" + "))
        };
        format!(
            "no state ({}) in {} s: {what}interval requests {}",
            names.join(" + "),
            STATE_STREAM_TIMEOUT.as_secs(),
            answers.join(", ")
        )
    }

    /// 6. The landed state decides whether the vehicle is airborne; without
    ///    it (EXTENDED_SYS_STATE refused or rate-limited) a vehicle on the
    ///    ground would look airborne and the daemon would learn on ground
    ///    data. Then the daemon's take-off with the setpoint stream (level
    ///    hover, PX4) running, or the wait for the pilot's take-off to end
    ///    (`arm_and_takeoff` off: no stream until then).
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
        if !c.cfg.mission.arm_and_takeoff {
            // No setpoint yet: the pilot's take-off is not ours (a shutdown
            // or a stale stream meanwhile must not command a hand-back).
            return Flow::Next(Step::WaitAirborne {
                until: c.now + Duration::from_secs_f64(c.cfg.mission.takeoff_timeout_s),
                still_from: None,
            });
        }
        if c.ap.streams_outside_offboard() {
            c.control.set_mode(ControlMode::Hold, c.now);
        }
        let airborne = landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
        let armed = self.last_hb.as_ref().is_some_and(|(_, h)| {
            h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        });
        if airborne && armed {
            return Flow::Next(Self::stream_step(c));
        }
        if let Some(mode) = c.ap.takeoff_mode() {
            let cmd = c.ap.set_mode_command(c.target, mode);
            self.start(Request::command(cmd, 5), c.now, c.out);
            return Flow::Next(Step::TakeoffMode);
        }
        Flow::Next(self.arm_request(c))
    }
}
