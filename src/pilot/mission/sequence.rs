//! The steps up to and including the flight: vehicle, streams, ArduPilot's
//! thrust option, hover thrust, state stream, landed state, take-off,
//! setpoint stream, offboard handshake, fly.

use std::time::Duration;

use mavlink::dialects::common::{
    MavLandedState, MavMessage, MavModeFlag, MavResult, MavSeverity, EXTENDED_SYS_STATE_DATA,
    HIGHRES_IMU_DATA, ODOMETRY_DATA, PARAM_REQUEST_READ_DATA,
};

use mavlink::MessageData;

use crate::config::{Config, HoverThrustSource};
use crate::failsafe::Trigger;
use crate::link::profile::{self, Autopilot};

use super::super::control::{Control, ControlMode};
use super::super::out::Out;
use super::super::request::{Answer, Request};
use super::super::Outcome;
use super::{Flow, Mission, Step};

/// How long to wait for the state stream to flow once asked for (wall).
const STATE_STREAM_TIMEOUT: Duration = Duration::from_secs(5);
/// How long to wait for the first landed state (EXTENDED_SYS_STATE, asked
/// at 5 Hz) before giving up (wall clock).
const LANDED_STATE_TIMEOUT: Duration = Duration::from_secs(3);
/// How long the setpoint stream may take to run its time (wall).
const STREAM_TIMEOUT: Duration = Duration::from_secs(30);
/// Between two offboard requests that were refused (wall).
const OFFBOARD_RETRY: Duration = Duration::from_millis(300);
/// How long to wait for a heartbeat in the offboard mode after its ACK (wall).
const OFFBOARD_CONFIRM: Duration = Duration::from_secs(3);

/// The streams asked for, with the rate (None = `link.stream_rate_hz`).
const STREAMS: [(u32, Option<f64>); 3] = [
    (ODOMETRY_DATA::ID, None),
    (HIGHRES_IMU_DATA::ID, None),
    (EXTENDED_SYS_STATE_DATA::ID, Some(5.0)),
];

fn abort(reason: impl Into<String>) -> Flow {
    Flow::End(Outcome::Aborted {
        reason: reason.into(),
    })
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
    Request::param(name, msg, 3)
}

/// What the steps read of the status, copied so the control room stays free
/// to be changed while a step acts.
#[derive(Clone, Copy)]
struct Seen {
    vehicle: Option<crate::pilot::vehicle::VehicleId>,
    last_state: Option<crate::state::VehicleState>,
    state_rate_hz: Option<f64>,
    landed: Option<MavLandedState>,
    hold_since_us: Option<u64>,
}

impl Seen {
    fn of(control: &Control) -> Self {
        let s = control.status();
        Self {
            vehicle: s.vehicle,
            last_state: s.last_state,
            state_rate_hz: s.state_rate_hz,
            landed: s.landed,
            hold_since_us: s.hold_since_us,
        }
    }
}

impl Mission {
    pub(super) fn sequence_step(
        &mut self,
        now: Duration,
        cfg: &Config,
        control: &mut Control,
        out: &mut Out,
    ) -> Flow {
        let st = Seen::of(control);
        // 1. The vehicle.
        let Some((vs, vc, ap)) = st.vehicle else {
            let Step::FindVehicle { until } = self.step else {
                unreachable!("every step after the first knows the vehicle")
            };
            let until =
                until.unwrap_or(now + Duration::from_secs_f64(cfg.mission.vehicle_timeout_s));
            self.step = Step::FindVehicle { until: Some(until) };
            return if now >= until {
                abort("no autopilot heartbeat")
            } else {
                Flow::Stay
            };
        };
        let target = (vs, vc);
        match self.step {
            Step::FindVehicle { .. } => {
                Self::say(
                    control,
                    out,
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("IRL: found {ap:?} sys {vs}, requesting streams"),
                );
                Flow::Next(Step::Streams { next: 0 })
            }
            // 2. Streams, each asked for up to 3 times; a refusal is logged.
            Step::Streams { next } => {
                if next > 0 || self.req.is_some() {
                    let Some(a) = self.take_answer() else {
                        return Flow::Stay;
                    };
                    if a != Answer::Ack(MavResult::MAV_RESULT_ACCEPTED) {
                        tracing::warn!(message_id = STREAMS[next - 1].0, answer = ?a, "SET_MESSAGE_INTERVAL not accepted");
                    }
                }
                if next == STREAMS.len() {
                    return Flow::Next(if ap == Autopilot::Ardupilot {
                        self.start(param_read(target, "GUID_OPTIONS"), now, out);
                        Step::GuidOptions
                    } else {
                        self.hover_thrust_request(cfg, ap, target, now, out)
                    });
                }
                let (id, hz) = STREAMS[next];
                let hz = hz.unwrap_or(cfg.link.stream_rate_hz);
                self.start(
                    Request::command(profile::message_interval_command(target, id, hz), 3),
                    now,
                    out,
                );
                self.step = Step::Streams { next: next + 1 };
                Flow::Stay
            }
            // 3. ArduPilot must take thrust as thrust (GUID_OPTIONS bit 3),
            //    or the outer loop's thrust would be read as a climb-rate stick.
            Step::GuidOptions => match self.take_answer() {
                None => Flow::Stay,
                Some(Answer::Param(v))
                    if (v as u32) & profile::ardupilot::GUID_OPTIONS_THRUST_AS_THRUST != 0 =>
                {
                    Flow::Next(self.hover_thrust_request(cfg, ap, target, now, out))
                }
                Some(Answer::Param(v)) => {
                    Self::say(
                        control,
                        out,
                        MavSeverity::MAV_SEVERITY_ERROR,
                        "IRL: set GUID_OPTIONS bit 3 (8): thrust as thrust",
                    );
                    abort(format!("GUID_OPTIONS = {v}: bit 3 (value 8) must be set"))
                }
                Some(_) => abort("GUID_OPTIONS could not be read"),
            },
            // 4. Hover thrust: PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER.
            Step::HoverThrust => {
                let Some(a) = self.take_answer() else {
                    return Flow::Stay;
                };
                let name = hover_param(ap);
                match a {
                    Answer::Param(x) if x > 0.05 && x < 0.95 => {
                        control.set_hover_thrust_norm(x as f64);
                        Self::say(
                            control,
                            out,
                            MavSeverity::MAV_SEVERITY_INFO,
                            format!("IRL: {name} {x:.3}"),
                        );
                    }
                    r => {
                        tracing::warn!(param = name, answer = ?r, "hover thrust not usable; using the configured value")
                    }
                }
                Flow::Next(Step::StateStream {
                    until: now + STATE_STREAM_TIMEOUT,
                })
            }
            // 5. State flowing at the rate asked for.
            Step::StateStream { until } => match st.state_rate_hz {
                Some(got) => {
                    let rate = cfg.link.stream_rate_hz;
                    if got < rate * cfg.link.min_rate_fraction {
                        Self::say(
                            control,
                            out,
                            MavSeverity::MAV_SEVERITY_WARNING,
                            format!("IRL: state at {got:.0} Hz, asked {rate:.0}"),
                        );
                    }
                    Flow::Next(Step::LandedState {
                        until: now + LANDED_STATE_TIMEOUT,
                    })
                }
                None if now >= until => abort("no ODOMETRY stream"),
                None => Flow::Stay,
            },
            // The landed state decides whether the vehicle is airborne;
            // without it (EXTENDED_SYS_STATE refused or rate-limited) a
            // vehicle on the ground would look airborne and the daemon would
            // learn on ground data.
            Step::LandedState { until } => {
                if st.landed.is_none() {
                    if now < until {
                        return Flow::Stay;
                    }
                    Self::say(
                        control,
                        out,
                        MavSeverity::MAV_SEVERITY_ERROR,
                        "IRL: no landed state (EXTENDED_SYS_STATE)",
                    );
                    return abort("no landed state (EXTENDED_SYS_STATE) from the vehicle");
                }
                // 6. Setpoint stream (level hover) and, optionally, take-off.
                control.set_mode(ControlMode::Hold, now);
                if !cfg.mission.arm_and_takeoff {
                    return Flow::Next(Step::WaitAirborne {
                        until: now + Duration::from_secs_f64(cfg.mission.takeoff_timeout_s),
                    });
                }
                let airborne = st.landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
                let armed = self.last_hb.as_ref().is_some_and(|(_, h)| {
                    h.base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
                });
                if airborne && armed {
                    return Flow::Next(self.stream_step(now));
                }
                Self::say(control, out, MavSeverity::MAV_SEVERITY_INFO, "IRL: arming");
                self.start(
                    Request::command(profile::arm_command(target, true), 5),
                    now,
                    out,
                );
                Flow::Next(Step::Arm)
            }
            Step::WaitAirborne { until } => {
                if st.landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR) {
                    Flow::Next(self.stream_step(now))
                } else if now >= until {
                    abort("vehicle on the ground and arm_and_takeoff is off")
                } else {
                    Flow::Stay
                }
            }
            Step::Arm => match self.take_answer() {
                None => Flow::Stay,
                Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => {
                    let z0 = st.last_state.map(|s| s.pos_ned_m.z).unwrap_or(0.0);
                    let alt = cfg.mission.takeoff_altitude_m as f32;
                    // PX4 reads NAV_TAKEOFF's altitude as AMSL: the relative
                    // altitude goes to MIS_TAKEOFF_ALT first, param7 is NaN.
                    match ap.takeoff_altitude_param() {
                        Some(param) => {
                            let msg = MavMessage::PARAM_SET(profile::param_set_real32(
                                target, param, alt,
                            ));
                            self.start(Request::param(param, msg, 3), now, out);
                            Flow::Next(Step::TakeoffAltitude { z0 })
                        }
                        None => Flow::Next(self.takeoff_request(ap, target, alt, z0, now, out)),
                    }
                }
                Some(a) => abort(format!("arm refused: {}", answer_text(a))),
            },
            Step::TakeoffAltitude { z0 } => {
                let Some(a) = self.take_answer() else {
                    return Flow::Stay;
                };
                let alt = cfg.mission.takeoff_altitude_m as f32;
                let param = ap.takeoff_altitude_param().unwrap_or_default();
                match a {
                    Answer::Param(v) if (v - alt).abs() <= 1e-3 * alt.abs().max(1.0) => {
                        Flow::Next(self.takeoff_request(ap, target, alt, z0, now, out))
                    }
                    _ => abort(format!("{param} could not be set to {alt:.1} m")),
                }
            }
            Step::Takeoff { z0 } => match self.take_answer() {
                None => Flow::Stay,
                Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => {
                    let alt = cfg.mission.takeoff_altitude_m;
                    Self::say(
                        control,
                        out,
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("IRL: taking off to {alt:.1} m"),
                    );
                    let timeout_s = cfg.mission.takeoff_timeout_s;
                    Flow::Next(Step::Climb {
                        z0,
                        t0_us: st.last_state.map(|s| s.time_us).unwrap_or(0),
                        until: now + Duration::from_secs_f64(timeout_s * 2.0 + 5.0),
                    })
                }
                Some(a) => abort(format!("take-off refused: {}", answer_text(a))),
            },
            // Reached: 90% of the altitude and nearly still, within the
            // take-off timeout in vehicle time (a wall-clock bound of twice
            // that plus 5 s covers a vehicle whose clock stopped).
            Step::Climb { z0, t0_us, until } => {
                let alt = cfg.mission.takeoff_altitude_m;
                let timeout_s = cfg.mission.takeoff_timeout_s;
                let climbed = st.last_state.map(|s| z0 - s.pos_ned_m.z).unwrap_or(0.0);
                let settled = st
                    .last_state
                    .is_some_and(|s| climbed >= 0.9 * alt && s.vel_ned_mps.norm() < 0.3);
                let late = st
                    .last_state
                    .is_some_and(|s| s.time_us.saturating_sub(t0_us) as f64 * 1e-6 > timeout_s);
                if settled {
                    Flow::Next(self.stream_step(now))
                } else if late || now >= until {
                    abort(format!(
                        "take-off did not reach {alt:.1} m (climbed {climbed:.2} m)"
                    ))
                } else {
                    Flow::Stay
                }
            }
            // 7. The setpoint stream has run long enough (vehicle clock).
            Step::StreamBeforeOffboard { until } => {
                let need = cfg.mission.stream_before_offboard_s;
                let streamed = match (st.hold_since_us, st.last_state) {
                    (Some(t0), Some(s)) => s.time_us.saturating_sub(t0) as f64 * 1e-6 >= need,
                    _ => false,
                };
                if streamed {
                    Flow::Next(Step::Offboard {
                        until: now + Duration::from_secs_f64(cfg.mission.offboard_timeout_s),
                        retry_at: Some(now),
                    })
                } else if now >= until {
                    abort(format!(
                        "setpoint stream did not run {need:.1} s (vehicle clock) within 30 s"
                    ))
                } else {
                    Flow::Stay
                }
            }
            // 8. Offboard handshake: one try at a time, again after a refusal.
            Step::Offboard { until, retry_at } => {
                if let Some(at) = retry_at {
                    if now < at {
                        return Flow::Stay;
                    }
                    if now >= until {
                        return abort(format!("{} refused", ap.offboard_name()));
                    }
                    let cmd = ap.set_mode_command(target, ap.offboard_custom_mode());
                    self.start(Request::command(cmd, 1), now, out);
                    self.step = Step::Offboard {
                        until,
                        retry_at: None,
                    };
                    return Flow::Stay;
                }
                match self.take_answer() {
                    None => Flow::Stay,
                    Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => {
                        control.set_mode(ControlMode::Fly, now);
                        Self::say(
                            control,
                            out,
                            MavSeverity::MAV_SEVERITY_NOTICE,
                            format!(
                                "IRL: {} accepted, {}",
                                ap.offboard_name(),
                                if self.resumed {
                                    "resumed learned policy"
                                } else {
                                    "learning"
                                }
                            ),
                        );
                        Flow::Next(Step::ConfirmOffboard {
                            until: now + OFFBOARD_CONFIRM,
                        })
                    }
                    Some(a) => {
                        tracing::info!(answer = ?a, "offboard refused, retrying");
                        Flow::Next(Step::Offboard {
                            until,
                            retry_at: Some(now + OFFBOARD_RETRY),
                        })
                    }
                }
            }
            Step::ConfirmOffboard { until } => {
                if self
                    .last_hb
                    .as_ref()
                    .is_some_and(|(_, h)| ap.is_offboard(h))
                {
                    Flow::Next(Step::Flying)
                } else if now >= until {
                    tracing::warn!("no heartbeat in offboard mode after ACK");
                    Flow::Next(Step::Flying)
                } else {
                    Flow::Stay
                }
            }
            Step::Flying | Step::HandBack { .. } | Step::Done => Flow::Stay,
        }
    }

    fn stream_step(&mut self, now: Duration) -> Step {
        Step::StreamBeforeOffboard {
            until: now + STREAM_TIMEOUT,
        }
    }

    fn hover_thrust_request(
        &mut self,
        cfg: &Config,
        ap: Autopilot,
        target: (u8, u8),
        now: Duration,
        out: &mut Out,
    ) -> Step {
        if cfg.mission.hover_thrust == HoverThrustSource::Vehicle {
            self.start(param_read(target, hover_param(ap)), now, out);
            Step::HoverThrust
        } else {
            Step::StateStream {
                until: now + STATE_STREAM_TIMEOUT,
            }
        }
    }

    fn takeoff_request(
        &mut self,
        ap: Autopilot,
        target: (u8, u8),
        alt: f32,
        z0: f64,
        now: Duration,
        out: &mut Out,
    ) -> Step {
        self.start(
            Request::command(ap.takeoff_command(target, alt), 5),
            now,
            out,
        );
        Step::Takeoff { z0 }
    }

    /// 9. Fly until the mission's time, or until the vehicle is no longer ours.
    pub(super) fn fly_step(
        &mut self,
        now: Duration,
        cfg: &Config,
        control: &mut Control,
        out: &mut Out,
    ) -> Flow {
        let Some((_, _, ap)) = control.status().vehicle else {
            return Flow::Stay;
        };
        if control.status().flight_time_s >= cfg.mission.duration_s {
            Self::say(
                control,
                out,
                MavSeverity::MAV_SEVERITY_NOTICE,
                "IRL: mission complete, hand back",
            );
            return Flow::End(Outcome::Completed);
        }
        let hb_timeout = Duration::from_secs_f64(cfg.link.heartbeat_timeout_s);
        let lost = if std::mem::take(&mut self.hb_unseen) {
            self.last_hb
                .as_ref()
                .is_some_and(|(_, h)| !ap.is_offboard(h))
                .then_some(Trigger::OffboardLost)
        } else {
            self.last_hb
                .as_ref()
                .is_some_and(|(t, _)| now.saturating_sub(*t) > hb_timeout)
                .then_some(Trigger::VehicleLost)
        };
        let Some(t) = lost else {
            return Flow::Stay;
        };
        control.set_mode(ControlMode::Stopped, now);
        Self::say(
            control,
            out,
            MavSeverity::MAV_SEVERITY_CRITICAL,
            t.statustext(),
        );
        if t == Trigger::OffboardLost {
            control.save_checkpoint("offboard_lost", out);
        }
        Flow::End(Outcome::Failsafe { trigger: t.name() })
    }
}

fn hover_param(ap: Autopilot) -> &'static str {
    match ap {
        Autopilot::Px4 => "MPC_THR_HOVER",
        Autopilot::Ardupilot => "MOT_THST_HOVER",
    }
}

/// An answer in an abort reason: `Some(MAV_RESULT_DENIED)` / `None` as before.
fn answer_text(a: Answer) -> String {
    match a {
        Answer::Ack(r) => format!("Some({r:?})"),
        Answer::Param(v) => format!("Some({v})"),
        Answer::GaveUp => "None".into(),
    }
}
