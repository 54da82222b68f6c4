//! The mission room: the flight sequence as a state machine driven by the
//! vehicle's messages and the wall time. One method per step: `startup`
//! (vehicle, streams, parameters, state and landed state), `takeoff`
//! (arm, take-off, climb), `offboard` (setpoint stream, handshake, flight),
//! `hand_back` (the way out).
//!
//! Every input ends in [`Mission::advance`], which first looks at what ends
//! a run from any step (a failsafe that ends control, a shutdown request, a
//! dead link), then (re)sends the request in flight, then lets the current
//! step act until it has to wait.

mod engage;
mod hand_back;
mod offboard;
mod startup;
mod takeoff;

use std::time::Duration;

use mavlink::dialects::common::{MavMessage, MavSeverity, HEARTBEAT_DATA};

use crate::config::{Config, Engage, HandBack};
use crate::failsafe::TriggerName;
use crate::link::profile::Autopilot;

use super::control::{Control, ControlMode};
use super::out::Out;
use super::request::{Answer, Request};
use super::Outcome;

/// Where the mission is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    FindVehicle {
        until: Option<Duration>,
    },
    Streams {
        next: usize,
    },
    GuidOptions,
    HoverThrust,
    StateStream {
        until: Duration,
    },
    LandedState {
        until: Duration,
    },
    /// Arming; a refusal is retried at `retry_at` until `until` (wall).
    Arm {
        until: Duration,
        retry_at: Option<Duration>,
    },
    TakeoffAltitude {
        z0: f64,
    },
    Takeoff {
        z0: f64,
    },
    Climb {
        z0: f64,
        t0_us: u64,
        until: Duration,
    },
    /// `arm_and_takeoff` off: wait for the pilot's take-off to be over;
    /// `still_from`: since when (vehicle time, us) and at which NED z (m)
    /// the vehicle has been steady.
    WaitAirborne {
        until: Duration,
        still_from: Option<(u64, f64)>,
    },
    TakeoffMode,
    StreamBeforeOffboard {
        until: Duration,
        /// Vehicle time the stream counts from (a re-engagement, or the
        /// first state of an ArduPilot hover, which has no stream); `None`:
        /// the first hold setpoint.
        from_us: Option<u64>,
    },
    Offboard {
        until: Duration,
        retry_at: Option<Duration>,
    },
    ConfirmOffboard {
        until: Duration,
    },
    Flying,
    /// Handed back after a stale state stream: the daemon stays up and
    /// waits for the stream (and maybe re-engages, `mission.reengage`).
    Standby {
        to: HandBack,
        mode: u32,
        /// Valid states counted when standby began.
        states_at: u64,
        /// The vehicle was seen in a mode the daemon did not choose.
        overridden: bool,
        /// "State back, not re-engaging" was said.
        said: bool,
    },
    /// `engage: pilot`: hold setpoints while airborne, the learning
    /// controller while the pilot has the vehicle in offboard.
    PilotEngage {
        flying: bool,
        /// Valid states counted when a stale stream stopped the setpoints.
        stale_at: Option<u64>,
    },
    /// `engage: pilot`, mission time over while engaged: hold setpoints
    /// until the pilot switches away.
    PilotDone,
    HandBack {
        to: HandBack,
        mode: u32,
        confirm_until: Option<Duration>,
    },
    Done,
}

/// What a step did.
enum Flow {
    /// Wait for the next input.
    Stay,
    /// Go on to this step now.
    Next(Step),
    /// The run is over (a hand-back may follow).
    End(Outcome),
}

/// What a step acts with.
pub(super) struct Ctx<'a> {
    now: Duration,
    cfg: &'a Config,
    control: &'a mut Control,
    out: &'a mut Out,
    /// The vehicle's (system, component) and autopilot, once found.
    target: (u8, u8),
    ap: Autopilot,
}

impl Ctx<'_> {
    fn say(&mut self, sev: MavSeverity, text: impl Into<String>) {
        Mission::say(self.control, self.out, sev, text);
    }

    fn status(&self) -> &super::status::Status {
        self.control.status()
    }
}

/// An aborted start, with its reason.
fn abort(reason: impl Into<String>) -> Flow {
    Flow::End(Outcome::Aborted {
        reason: reason.into(),
    })
}

/// See the module docs.
pub(crate) struct Mission {
    step: Step,
    req: Option<Request>,
    answer: Option<Answer>,
    last_hb: Option<(Duration, HEARTBEAT_DATA)>,
    /// When anything was last heard from the vehicle (any valid frame of
    /// its autopilot proves it alive, not only its 1 Hz heartbeat).
    last_heard: Option<Duration>,
    /// A ground station commanded the hand-back, to this mode.
    commanded: Option<HandBack>,
    /// After the hand-back, stay up in standby (a stale-state hand-back).
    stay_up: bool,
    /// A re-engagement after a standby is under way.
    reengaging: bool,
    /// A heartbeat arrived that the flight step has not looked at.
    hb_unseen: bool,
    shutdown: bool,
    link_closed: Option<String>,
    resumed: bool,
    /// Decided while the hand-back runs.
    ending: Option<Outcome>,
    /// The streams asked for, and what the vehicle answered.
    streams: Vec<startup::Stream>,
    outcome: Option<Outcome>,
}

impl Mission {
    pub(crate) fn new(resumed: bool) -> Self {
        Self {
            step: Step::FindVehicle { until: None },
            req: None,
            answer: None,
            last_hb: None,
            last_heard: None,
            stay_up: false,
            commanded: None,
            reengaging: false,
            hb_unseen: false,
            shutdown: false,
            link_closed: None,
            resumed,
            ending: None,
            streams: Vec::new(),
            outcome: None,
        }
    }

    pub(crate) fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }

    pub(crate) fn request_shutdown(&mut self) {
        self.shutdown = true;
    }

    pub(crate) fn link_closed(&mut self, reason: String) {
        self.link_closed = Some(reason);
    }

    /// MAV_CMD_USER_2 (param1 0 = `mission.hand_back`, 1 = hold, 2 = land),
    /// or a plan's end: hand back now and end the run, while the daemon has
    /// the vehicle. `by` says who asked, in the STATUSTEXT.
    pub(crate) fn request_hand_back(
        &mut self,
        (p1, by): (f32, &str),
        cfg: &Config,
        control: &Control,
        out: &mut Out,
    ) -> mavlink::dialects::common::MavResult {
        use mavlink::dialects::common::MavResult;
        let to = match p1 {
            0.0 => cfg.mission.hand_back,
            1.0 => HandBack::Hold,
            2.0 => HandBack::Land,
            _ => return MavResult::MAV_RESULT_DENIED,
        };
        if cfg.mission.engage == Engage::Pilot {
            return MavResult::MAV_RESULT_DENIED;
        }
        let ours = matches!(
            self.step,
            Step::Flying
                | Step::ConfirmOffboard { .. }
                | Step::Offboard { .. }
                | Step::StreamBeforeOffboard { .. }
        );
        if !ours || self.commanded.is_some() {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        self.commanded = Some(to);
        Self::say(
            control,
            out,
            MavSeverity::MAV_SEVERITY_NOTICE,
            format!("IRL: hand back to {to:?} ({by})"),
        );
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Heartbeats and answers from the vehicle `sysid`.
    pub(crate) fn on_message(&mut self, now: Duration, m: &MavMessage, sysid: u8) {
        self.last_heard = Some(now);
        startup::heard(&mut self.streams, mavlink::Message::message_id(m));
        match m {
            MavMessage::HEARTBEAT(hb) => {
                self.last_hb = Some((now, hb.clone()));
                self.hb_unseen = true;
            }
            MavMessage::COMMAND_ACK(_) | MavMessage::PARAM_VALUE(_) => {
                if let Some(a) = self.req.as_ref().and_then(|r| r.answer(m, sysid)) {
                    self.answer = Some(a);
                    self.req = None;
                }
            }
            _ => {}
        }
    }

    /// Sends `r` now and keeps it until it is answered or given up.
    fn start(&mut self, mut r: Request, now: Duration, out: &mut Out) {
        self.answer = None;
        if let Ok(Some(m)) = r.poll(now) {
            out.vehicle(m);
        }
        self.req = Some(r);
    }

    /// The answer to the request in flight, once it has one.
    fn take_answer(&mut self) -> Option<Answer> {
        self.answer.take()
    }

    fn say(control: &Control, out: &mut Out, sev: MavSeverity, text: impl Into<String>) {
        out.announce(control.status().vehicle_time_s(), sev, text.into());
    }

    pub(crate) fn advance(
        &mut self,
        now: Duration,
        cfg: &Config,
        control: &mut Control,
        out: &mut Out,
    ) {
        loop {
            if self.step == Step::Done {
                return;
            }
            if !matches!(self.step, Step::HandBack { .. }) {
                if let Some(o) = self.run_ending(cfg, control) {
                    self.end(o, now, cfg, control, out);
                    continue;
                }
            } else {
                // Handing back: what fires now changes nothing.
                control.take_fired();
            }
            if let Some(r) = self.req.as_mut() {
                match r.poll(now) {
                    Ok(Some(m)) => out.vehicle(m),
                    Ok(None) => {}
                    Err(a) => {
                        if let Some(text) = r.give_up_text() {
                            tracing::warn!(%text, "request given up");
                            Self::say(control, out, MavSeverity::MAV_SEVERITY_WARNING, text);
                        }
                        self.answer = Some(a);
                        self.req = None;
                    }
                }
            }
            match self.act(now, cfg, control, out) {
                Flow::Stay => return,
                Flow::Next(s) => self.step = s,
                Flow::End(o) => self.end(o, now, cfg, control, out),
            }
        }
    }

    /// What ends the run from any step.
    fn run_ending(&mut self, cfg: &Config, control: &mut Control) -> Option<Outcome> {
        for t in control.take_fired() {
            if cfg.mission.engage == Engage::Pilot
                && matches!(t, crate::failsafe::Trigger::StateStale { .. })
            {
                // The setpoints stopped; the pilot step takes up the stream
                // again when it returns.
                continue;
            }
            // Only a trigger that ends control ends the mission; a fallback
            // (tracking error, learner divergence) keeps flying the
            // behaviour policy.
            if t.ends_control(&cfg.failsafe) {
                return Some(Outcome::Failsafe { trigger: t.name() });
            }
            tracing::warn!(trigger = %t.name(), "failsafe: flying on with the behaviour policy");
        }
        if self.shutdown {
            return Some(Outcome::Shutdown);
        }
        if self.commanded.is_some() {
            return Some(Outcome::Commanded);
        }
        self.link_closed
            .take()
            .map(|reason| Outcome::Aborted { reason })
    }

    fn act(&mut self, now: Duration, cfg: &Config, control: &mut Control, out: &mut Out) -> Flow {
        let Some((vs, vc, ap)) = control.status().vehicle else {
            // Only the first step has no vehicle yet.
            let Step::FindVehicle { until } = self.step else {
                unreachable!("the vehicle is known from the second step on")
            };
            return self.find_vehicle(now, until, cfg);
        };
        let c = &mut Ctx {
            now,
            cfg,
            control,
            out,
            target: (vs, vc),
            ap,
        };
        match self.step {
            Step::FindVehicle { .. } => self.found(c),
            Step::Streams { next } => self.streams(c, next),
            Step::GuidOptions => self.guid_options(c),
            Step::HoverThrust => self.hover_thrust(c),
            Step::StateStream { until } => self.state_stream(c, until),
            Step::LandedState { until } => self.landed_state(c, until),
            Step::WaitAirborne { until, still_from } => self.wait_airborne(c, until, still_from),
            Step::TakeoffMode => self.takeoff_mode(c),
            Step::Arm { until, retry_at } => self.armed(c, until, retry_at),
            Step::TakeoffAltitude { z0 } => self.takeoff_altitude(c, z0),
            Step::Takeoff { z0 } => self.takeoff(c, z0),
            Step::Climb { z0, t0_us, until } => self.climb(c, z0, t0_us, until),
            Step::StreamBeforeOffboard { until, from_us } => {
                self.stream_before_offboard(c, until, from_us)
            }
            Step::Offboard { until, retry_at } => self.offboard(c, until, retry_at),
            Step::ConfirmOffboard { until } => self.confirm_offboard(c, until),
            Step::Flying => self.fly(c),
            Step::Standby {
                to,
                mode,
                states_at,
                overridden,
                said,
            } => self.standby(c, to, mode, states_at, overridden, said),
            Step::PilotEngage { flying, stale_at } => self.pilot_engage(c, flying, stale_at),
            Step::PilotDone => self.pilot_done(c),
            Step::HandBack {
                to,
                mode,
                confirm_until,
            } => self.hand_back(c, to, mode, confirm_until),
            Step::Done => Flow::Stay,
        }
    }

    /// The run is over: hand back when the vehicle is still ours, else stop.
    fn end(
        &mut self,
        o: Outcome,
        now: Duration,
        cfg: &Config,
        control: &mut Control,
        out: &mut Out,
    ) {
        tracing::info!(outcome = ?o, "mission ended");
        self.req = None;
        self.answer = None;
        let had_control = self.had_control(cfg, control);
        self.tell_the_pilot(cfg, control, out);
        let lost = matches!(
            o,
            Outcome::Failsafe {
                trigger: TriggerName::OffboardLost | TriggerName::VehicleLost
            }
        );
        match control.status().vehicle {
            Some(v) if had_control && !lost => self.start_hand_back(o, v, now, cfg, control, out),
            _ => {
                control.set_mode(ControlMode::Stopped, now);
                self.ending = None;
                self.outcome = Some(o);
                self.step = Step::Done;
            }
        }
    }

    /// Setpoints have left (hold stream, or ArduPilot straight in
    /// GUIDED_NOGPS): the vehicle is ours to hand back; not when handed
    /// back already (standby), nor when the pilot engages: no mode
    /// command then, whatever ended the run.
    fn had_control(&self, cfg: &Config, control: &Control) -> bool {
        (control.status().hold_since_us.is_some()
            || control.status().fly_since_us.is_some()
            || control.flying())
            && !matches!(self.step, Step::Standby { .. })
            && cfg.mission.engage == Engage::Daemon
    }

    /// `engage: pilot` and the vehicle still in offboard: the pilot must
    /// take it, the daemon commands no mode.
    fn tell_the_pilot(&self, cfg: &Config, control: &mut Control, out: &mut Out) {
        if cfg.mission.engage == Engage::Pilot
            && control.mode() != ControlMode::Idle
            && self
                .last_hb
                .as_ref()
                .zip(control.status().vehicle)
                .is_some_and(|((_, h), v)| v.2.is_offboard(h))
        {
            Self::say(
                control,
                out,
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "IRL: stopped, take the vehicle",
            );
        }
    }

    /// The hand-back mode command for outcome `o`, then wait for its
    /// confirmation (`Step::HandBack`).
    fn start_hand_back(
        &mut self,
        o: Outcome,
        (vs, vc, ap): (u8, u8, Autopilot),
        now: Duration,
        cfg: &Config,
        control: &mut Control,
        out: &mut Out,
    ) {
        let to = match o {
            Outcome::Failsafe { .. } => cfg.failsafe.hand_back,
            Outcome::Commanded => self.commanded.unwrap_or(cfg.mission.hand_back),
            _ => cfg.mission.hand_back,
        };
        let mode = ap.hand_back_custom_mode(to);
        if !ap.streams_outside_offboard() {
            // ArduPilot: no setpoint after the mode command (GUIDED
            // would fly it as an angle target); GUIDED_NOGPS holds
            // the last one for GUID_TIMEOUT meanwhile.
            control.set_mode(ControlMode::Stopped, now);
        }
        self.start(
            Request::command(ap.set_mode_command((vs, vc), mode), 5),
            now,
            out,
        );
        // A stale stream may come back (a link cut): stay up.
        self.stay_up = matches!(
            o,
            Outcome::Failsafe {
                trigger: TriggerName::StateStale
            }
        );
        // The autopilot may fly its own mode before its heartbeat
        // says so: the mass estimator must not read its thrust as
        // ours (on PX4 SIH it found a false "mass step" before
        // AUTO.LOITER showed, and wrote it into the summary and the
        // checkpoint: docs/autopilots.md, "Numbers behind the
        // settings"). The controller flies on until then.
        control.freeze_mass_estimate();
        self.ending = Some(o);
        self.step = Step::HandBack {
            to,
            mode,
            confirm_until: None,
        };
    }
}
