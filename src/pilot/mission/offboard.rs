//! The setpoint stream before offboard, the offboard handshake, and the
//! flight until the mission's time or until the vehicle is no longer ours.

use std::time::Duration;

use mavlink::dialects::common::{MavResult, MavSeverity};

use crate::config::Engage;
use crate::failsafe::Trigger;

use super::super::control::ControlMode;
use super::super::request::{Answer, Request};
use super::super::Outcome;
use super::{abort, Ctx, Flow, Mission, Step};

/// How long the setpoint stream may take to run its time (wall).
pub(super) const STREAM_TIMEOUT: Duration = Duration::from_secs(30);
/// Between two offboard requests that were refused (wall).
const OFFBOARD_RETRY: Duration = Duration::from_millis(300);
/// How long to wait for a heartbeat in the offboard mode after its ACK (wall).
const OFFBOARD_CONFIRM: Duration = Duration::from_secs(3);

impl Mission {
    /// The step once the vehicle is airborne: the stream before offboard
    /// (PX4), or on ArduPilot (no setpoints outside GUIDED_NOGPS, see
    /// `Autopilot::streams_outside_offboard`) the same time in the
    /// autopilot's own hover while the thrust it flies is measured; with
    /// `engage: pilot`, the pilot's step.
    pub(super) fn stream_step(c: &mut Ctx) -> Step {
        match c.cfg.mission.engage {
            Engage::Daemon => {
                if !c.ap.streams_outside_offboard() {
                    c.control.measure_flown_thrust();
                }
                Step::StreamBeforeOffboard {
                    until: c.now + STREAM_TIMEOUT,
                    from_us: None,
                }
            }
            Engage::Pilot => Step::PilotEngage {
                flying: false,
                stale_at: None,
            },
        }
    }

    /// 7. The setpoint stream has run long enough (vehicle clock), counted
    ///    from `from_us` (a re-engagement, or the first state of an
    ///    ArduPilot hover) or the first hold setpoint. On ArduPilot the
    ///    hover thrust becomes the one flown in GUIDED (ATTITUDE_TARGET.thrust:
    ///    measured 0.366 where MOT_THST_HOVER, which MOT_HOVER_LEARN did not
    ///    move in flight, says 0.39); not on a re-engagement, which keeps
    ///    what the flight has estimated.
    pub(super) fn stream_before_offboard(
        &mut self,
        c: &mut Ctx,
        until: Duration,
        from_us: Option<u64>,
    ) -> Flow {
        let need = c.cfg.mission.stream_before_offboard_s;
        let st = c.status();
        let t0 = if c.ap.streams_outside_offboard() {
            from_us.or(st.hold_since_us)
        } else {
            from_us.or(st.last_state.map(|s| s.time_us))
        };
        if from_us.is_none() && !c.ap.streams_outside_offboard() {
            self.step = Step::StreamBeforeOffboard { until, from_us: t0 };
        }
        let elapsed_s = match (t0, st.last_state) {
            (Some(t0), Some(s)) => s.time_us.saturating_sub(t0) as f64 * 1e-6,
            _ => 0.0,
        };
        let streamed = elapsed_s >= need;
        let measure = !c.ap.streams_outside_offboard() && !self.reengaging;
        if measure && elapsed_s < 0.5 * need {
            // Only the second half counts: the climb's end still brakes.
            c.control.measure_flown_thrust();
        }
        if streamed {
            if let Some((x, n)) = c.control.flown_thrust().filter(|_| measure) {
                if x > 0.05 && x < 0.95 && n >= 3 {
                    c.control.set_hover_thrust_norm(x);
                    c.say(
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("IRL: hover thrust flown {x:.3}"),
                    );
                }
            }
            Flow::Next(Step::Offboard {
                until: c.now + Duration::from_secs_f64(c.cfg.mission.offboard_timeout_s),
                retry_at: Some(c.now),
            })
        } else if c.now >= until {
            if self.reengaging {
                return self.reengage_failed(c, "no state stream");
            }
            abort(format!(
                "setpoint stream did not run {need:.1} s (vehicle clock) within 30 s"
            ))
        } else {
            Flow::Stay
        }
    }

    /// 8. The offboard handshake: one try at a time, again after a refusal.
    pub(super) fn offboard(
        &mut self,
        c: &mut Ctx,
        until: Duration,
        retry_at: Option<Duration>,
    ) -> Flow {
        let ap = c.ap;
        if let Some(at) = retry_at {
            if c.now < at {
                return Flow::Stay;
            }
            if c.now >= until {
                if self.reengaging {
                    return self.reengage_failed(c, "refused");
                }
                return abort(format!("{} refused", ap.offboard_name()));
            }
            let cmd = ap.set_mode_command(c.target, ap.offboard_custom_mode());
            self.start(Request::command(cmd, 1), c.now, c.out);
            self.step = Step::Offboard {
                until,
                retry_at: None,
            };
            return Flow::Stay;
        }
        match self.take_answer() {
            None => Flow::Stay,
            Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => {
                c.control.set_mode(ControlMode::Fly, c.now);
                let what = if std::mem::take(&mut self.reengaging) {
                    // The run goes on; its end is decided afresh.
                    self.ending = None;
                    "re-engaged"
                } else if self.resumed {
                    "resumed learned policy"
                } else {
                    "learning"
                };
                c.say(
                    MavSeverity::MAV_SEVERITY_NOTICE,
                    format!("IRL: {} accepted, {what}", ap.offboard_name()),
                );
                Flow::Next(Step::ConfirmOffboard {
                    until: c.now + OFFBOARD_CONFIRM,
                })
            }
            Some(a) => {
                tracing::info!(answer = ?a, "offboard refused, retrying");
                Flow::Next(Step::Offboard {
                    until,
                    retry_at: Some(c.now + OFFBOARD_RETRY),
                })
            }
        }
    }

    /// A heartbeat in the offboard mode confirms the ACK (a warning if none).
    pub(super) fn confirm_offboard(&mut self, c: &mut Ctx, until: Duration) -> Flow {
        if self
            .last_hb
            .as_ref()
            .is_some_and(|(_, h)| c.ap.is_offboard(h))
        {
            Flow::Next(Step::Flying)
        } else if c.now >= until {
            tracing::warn!("no heartbeat in offboard mode after ACK");
            Flow::Next(Step::Flying)
        } else {
            Flow::Stay
        }
    }

    /// 9. Fly until the mission's time, or until the vehicle leaves the
    ///    offboard mode or stops sending heartbeats.
    pub(super) fn fly(&mut self, c: &mut Ctx) -> Flow {
        if c.status().flight_time_s >= c.cfg.mission.duration_s {
            c.say(
                MavSeverity::MAV_SEVERITY_NOTICE,
                "IRL: mission complete, hand back",
            );
            return Flow::End(Outcome::Completed);
        }
        let hb_timeout = Duration::from_secs_f64(c.cfg.link.heartbeat_timeout_s);
        let lost = if std::mem::take(&mut self.hb_unseen) {
            self.last_hb
                .as_ref()
                .is_some_and(|(_, h)| !c.ap.is_offboard(h))
                .then_some(Trigger::OffboardLost)
        } else {
            // Any frame of the vehicle's autopilot proves it alive: at 30%
            // loss the 1 Hz heartbeat alone missed 3 s once in a 40 s flight.
            self.last_heard
                .is_some_and(|t| c.now.saturating_sub(t) > hb_timeout)
                .then_some(Trigger::VehicleLost)
        };
        let Some(t) = lost else {
            return Flow::Stay;
        };
        c.control.set_mode(ControlMode::Stopped, c.now);
        c.say(MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
        if t == Trigger::OffboardLost {
            c.control.save_checkpoint("offboard_lost", c.out);
        }
        Flow::End(Outcome::Failsafe { trigger: t.name() })
    }
}
