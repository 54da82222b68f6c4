//! Arming and take-off with the autopilot's own take-off mode, or waiting
//! for someone else to have the vehicle in the air.

use std::time::Duration;

use mavlink::dialects::common::{MavLandedState, MavMessage, MavResult, MavSeverity};

use crate::config::Engage;
use crate::link::profile;

use super::super::control::ControlMode;

use super::super::request::{Answer, Request};
use super::{abort, Ctx, Flow, Mission, Step};

/// An answer in an abort reason: `Some(MAV_RESULT_DENIED)` / `None`.
fn answer_text(a: Answer) -> String {
    match a {
        Answer::Ack(r) => format!("Some({r:?})"),
        Answer::Param(v) => format!("Some({v})"),
        Answer::GaveUp => "None".into(),
    }
}

/// `arm_and_takeoff` off: the climb is over below this vertical speed...
pub(super) const STILL_VERTICAL_MPS: f64 = 0.3;
/// ...and the vehicle is not being flown somewhere below this horizontal
/// one. Not the climb's 0.3 m/s in 3-D: PX4 SIH's own AUTO.LOITER wanders
/// faster than that horizontally, and with a 3-D bound the daemon waited
/// seconds after AUTO.LOITER for a lull in that noise (measured:
/// docs/autopilots.md, "Numbers behind the settings").
pub(super) const STILL_HORIZONTAL_MPS: f64 = 1.0;
/// Both held this long in vehicle time, so that the slow sample at the
/// top of an overshoot or a pause in a manual climb is not taken for its
/// end...
pub(super) const STILL_FOR_US: u64 = 1_000_000;
/// ...with the altitude within this of where that second began: the tail
/// of PX4's climb in AUTO.LOITER is slow but not over, while SIH's hold
/// moves less than this in a second (docs/autopilots.md, "Numbers behind
/// the settings").
pub(super) const STILL_ALTITUDE_M: f64 = 0.1;

/// Slow enough for the take-off to be over (see the bounds above).
fn still(v_ned_mps: &nalgebra::Vector3<f64>) -> bool {
    v_ned_mps.z.abs() < STILL_VERTICAL_MPS && v_ned_mps.xy().norm() < STILL_HORIZONTAL_MPS
}

impl Mission {
    /// `arm_and_takeoff` off: someone else takes off; the daemon takes over
    /// once that take-off is over, not at the first IN_AIR (which PX4
    /// reports a few centimetres into its climb). Over means: IN_AIR, not
    /// in the autopilot's take-off mode (PX4 AUTO.TAKEOFF; ArduPilot takes
    /// off in GUIDED, its hover mode too, so it has none) and for 1 s of
    /// vehicle time slower than 0.3 m/s vertically and 1 m/s horizontally,
    /// the altitude within 0.1 m (PX4 ends AUTO.TAKEOFF below the altitude
    /// and climbs on in AUTO.LOITER: docs/autopilots.md). The window
    /// starts again when the altitude leaves it. No setpoint leaves before (the
    /// hold stream starts then), so nothing the daemon does can cut the
    /// take-off short. `engage: pilot` waits for IN_AIR only: the pilot
    /// chooses when to switch.
    pub(super) fn wait_airborne(
        &mut self,
        c: &mut Ctx,
        until: Duration,
        still_from: Option<(u64, f64)>,
    ) -> Flow {
        let in_air = c.status().landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
        let pilot = c.cfg.mission.engage == Engage::Pilot;
        if in_air && pilot {
            return Flow::Next(Self::stream_step(c));
        }
        let taking_off = self
            .last_hb
            .as_ref()
            .is_some_and(|(_, h)| c.ap.is_takeoff_mode(h));
        let last = c.status().last_state;
        let slow = last.filter(|s| still(&s.vel_ned_mps));
        let since = match slow {
            Some(s) if in_air && !taking_off => {
                let here = (s.time_us, s.pos_ned_m.z);
                match still_from {
                    Some((_, z0)) if (s.pos_ned_m.z - z0).abs() > STILL_ALTITUDE_M => Some(here),
                    Some(from) => Some(from),
                    None => Some(here),
                }
            }
            _ => None,
        };
        let steady = since
            .zip(last)
            .is_some_and(|((t0, _), s)| s.time_us.saturating_sub(t0) >= STILL_FOR_US);
        if steady {
            c.say(
                MavSeverity::MAV_SEVERITY_NOTICE,
                "IRL: airborne and steady, taking over",
            );
            if c.ap.streams_outside_offboard() {
                c.control.set_mode(ControlMode::Hold, c.now);
            }
            Flow::Next(Self::stream_step(c))
        } else if c.now >= until && !in_air {
            abort("vehicle on the ground and arm_and_takeoff is off")
        } else if c.now >= until {
            let why = if taking_off {
                "still in its take-off mode".to_string()
            } else {
                let v = last.map_or([f64::NAN; 2], |s| {
                    [s.vel_ned_mps.z.abs(), s.vel_ned_mps.xy().norm()]
                });
                format!(
                    "moving at {:.2} m/s vertically, {:.2} m/s horizontally",
                    v[0], v[1]
                )
            };
            abort(format!("vehicle airborne but not steady: {why}"))
        } else {
            self.step = Step::WaitAirborne {
                until,
                still_from: since,
            };
            Flow::Stay
        }
    }

    /// The take-off mode's answer (ArduPilot GUIDED); then arm.
    pub(super) fn takeoff_mode(&mut self, c: &mut Ctx) -> Flow {
        match self.take_answer() {
            None => Flow::Stay,
            Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => Flow::Next(self.arm_request(c)),
            Some(a) => abort(format!("take-off mode refused: {}", answer_text(a))),
        }
    }

    pub(super) fn arm_request(&mut self, c: &mut Ctx) -> Step {
        c.say(MavSeverity::MAV_SEVERITY_INFO, "IRL: arming");
        let arm = profile::arm_command(c.target, true);
        self.start(Request::command(arm, 5), c.now, c.out);
        Step::Arm {
            until: c.now + Duration::from_secs_f64(c.cfg.mission.takeoff_timeout_s),
            retry_at: None,
        }
    }

    /// The arm command's answer; then the take-off altitude (PX4) or the
    /// take-off itself. A refusal is retried every second until the
    /// take-off timeout: right after boot both stacks refuse (PX4
    /// TEMPORARILY_REJECTED, ArduPilot FAILED until its EKF uses GPS,
    /// ~40 s), so a daemon started with the vehicle waits for it.
    pub(super) fn armed(
        &mut self,
        c: &mut Ctx,
        until: Duration,
        retry_at: Option<Duration>,
    ) -> Flow {
        if let Some(at) = retry_at {
            if c.now < at {
                return Flow::Stay;
            }
            let arm = profile::arm_command(c.target, true);
            self.start(Request::command(arm, 5), c.now, c.out);
            self.step = Step::Arm {
                until,
                retry_at: None,
            };
            return Flow::Stay;
        }
        match self.take_answer() {
            None => Flow::Stay,
            Some(Answer::Ack(r)) if r != MavResult::MAV_RESULT_ACCEPTED && c.now < until => {
                tracing::info!(answer = ?r, "arm refused, retrying");
                Flow::Next(Step::Arm {
                    until,
                    retry_at: Some(c.now + Duration::from_secs(1)),
                })
            }
            Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => {
                let z0 = c.status().last_state.map(|s| s.pos_ned_m.z).unwrap_or(0.0);
                let alt = c.cfg.mission.takeoff_altitude_m as f32;
                // PX4 reads NAV_TAKEOFF's altitude as AMSL: the relative
                // altitude goes to MIS_TAKEOFF_ALT first, param7 is NaN.
                match c.ap.takeoff_altitude_param() {
                    Some(param) => {
                        let set = profile::param_set_real32(c.target, param, alt);
                        let req = Request::param(
                            param,
                            MavMessage::PARAM_SET(set),
                            super::startup::REQUEST_TRIES,
                        );
                        self.start(req, c.now, c.out);
                        Flow::Next(Step::TakeoffAltitude { z0 })
                    }
                    None => Flow::Next(self.takeoff_request(c, z0)),
                }
            }
            Some(a) => abort(format!("arm refused: {}", answer_text(a))),
        }
    }

    /// PX4's MIS_TAKEOFF_ALT echoed with the value set.
    pub(super) fn takeoff_altitude(&mut self, c: &mut Ctx, z0: f64) -> Flow {
        let Some(a) = self.take_answer() else {
            return Flow::Stay;
        };
        let alt = c.cfg.mission.takeoff_altitude_m as f32;
        match a {
            Answer::Param(v) if (v - alt).abs() <= 1e-3 * alt.abs().max(1.0) => {
                Flow::Next(self.takeoff_request(c, z0))
            }
            _ => {
                let param = c.ap.takeoff_altitude_param().unwrap_or_default();
                abort(format!("{param} could not be set to {alt:.1} m"))
            }
        }
    }

    fn takeoff_request(&mut self, c: &mut Ctx, z0: f64) -> Step {
        let alt = c.cfg.mission.takeoff_altitude_m as f32;
        let cmd = c.ap.takeoff_command(c.target, alt);
        self.start(Request::command(cmd, 5), c.now, c.out);
        Step::Takeoff { z0 }
    }

    /// NAV_TAKEOFF's answer; then the climb.
    pub(super) fn takeoff(&mut self, c: &mut Ctx, z0: f64) -> Flow {
        match self.take_answer() {
            None => Flow::Stay,
            Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => {
                let alt = c.cfg.mission.takeoff_altitude_m;
                c.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("IRL: taking off to {alt:.1} m"),
                );
                let timeout_s = c.cfg.mission.takeoff_timeout_s;
                Flow::Next(Step::Climb {
                    z0,
                    t0_us: c.status().last_state.map(|s| s.time_us).unwrap_or(0),
                    until: c.now + Duration::from_secs_f64(timeout_s * 2.0 + 5.0),
                })
            }
            Some(a) => abort(format!("take-off refused: {}", answer_text(a))),
        }
    }

    /// Reached: 90% of the altitude and nearly still, within the take-off
    /// timeout in vehicle time (a wall-clock bound of twice that plus 5 s
    /// covers a vehicle whose clock stopped).
    pub(super) fn climb(&mut self, c: &mut Ctx, z0: f64, t0_us: u64, until: Duration) -> Flow {
        let alt = c.cfg.mission.takeoff_altitude_m;
        let timeout_s = c.cfg.mission.takeoff_timeout_s;
        let last = c.status().last_state;
        let climbed = last.map(|s| z0 - s.pos_ned_m.z).unwrap_or(0.0);
        let settled = last.is_some_and(|s| climbed >= 0.9 * alt && s.vel_ned_mps.norm() < 0.3);
        let late = last.is_some_and(|s| s.time_us.saturating_sub(t0_us) as f64 * 1e-6 > timeout_s);
        if settled {
            Flow::Next(Self::stream_step(c))
        } else if late || c.now >= until {
            abort(format!(
                "take-off did not reach {alt:.1} m (climbed {climbed:.2} m)"
            ))
        } else {
            Flow::Stay
        }
    }
}
