//! Control given up and taken again: the standby after a stale-state
//! hand-back (the daemon stays up; `mission.reengage` takes the vehicle
//! again when the state stream returns, only from the mode the daemon
//! handed back to), and `engage: pilot`, where the pilot's mode switch
//! engages and disengages the learning controller.

use std::time::Duration;

use mavlink::dialects::common::{MavLandedState, MavSeverity};

use crate::config::HandBack;

use super::super::control::ControlMode;
use super::super::Outcome;
use super::offboard::STREAM_TIMEOUT;
use super::{Ctx, Flow, Mission, Step};

/// Valid states in a row that make a returned stream (0.1 s at 100 Hz): a
/// lone frame through a failing link is not a stream.
const STATES_BACK: u64 = 10;

impl Mission {
    /// The vehicle time since the first learning setpoint, s.
    fn mission_time_s(c: &Ctx) -> f64 {
        let st = c.status();
        match (st.fly_since_us, st.last_state) {
            (Some(t0), Some(s)) => s.time_us.saturating_sub(t0) as f64 * 1e-6,
            _ => 0.0,
        }
    }

    /// The standby after a stale-state hand-back: ends when the vehicle
    /// lands, when the mission's time is over, or when nothing is heard of
    /// the vehicle for `mission.vehicle_timeout_s`; re-engages when the
    /// state stream is back, `mission.reengage` is on, the hand-back was a
    /// hold and the vehicle has stayed in that mode.
    pub(super) fn standby(
        &mut self,
        c: &mut Ctx,
        to: HandBack,
        mode: u32,
        states_at: u64,
        mut overridden: bool,
        mut said: bool,
    ) -> Flow {
        let pending = || {
            self.ending.clone().unwrap_or(Outcome::Failsafe {
                trigger: crate::failsafe::TriggerName::StateStale,
            })
        };
        if Self::standby_over(self.last_heard, c) {
            return Flow::End(pending());
        }
        let hb_mode = self.hand_back_mode(c, mode, &mut overridden);
        let back = c.status().valid_states >= states_at + STATES_BACK;
        let why_not = Self::why_not_reengage(c, to, overridden);
        let stay = |said: bool| {
            Flow::Next(Step::Standby {
                to,
                mode,
                states_at,
                overridden,
                said,
            })
        };
        match (back, why_not) {
            (false, _) => self.same_step(stay(said)),
            (true, Some(why)) => {
                if !said {
                    c.say(
                        MavSeverity::MAV_SEVERITY_NOTICE,
                        format!("IRL: state back, not re-engaging ({why})"),
                    );
                    said = true;
                }
                self.same_step(stay(said))
            }
            // Back, allowed, and the vehicle shows our hand-back mode.
            (true, None) if hb_mode == Some((true, false)) => {
                c.say(
                    MavSeverity::MAV_SEVERITY_NOTICE,
                    "IRL: state back, re-engaging",
                );
                self.reengaging = true;
                c.control.reengage();
                c.control.set_mode(ControlMode::Hold, c.now);
                let from_us = c.status().last_state.map(|s| s.time_us);
                Flow::Next(Step::StreamBeforeOffboard {
                    until: c.now + STREAM_TIMEOUT,
                    from_us,
                })
            }
            (true, None) => self.same_step(stay(said)),
        }
    }

    /// The standby's end, announced: the vehicle landed, the mission's time
    /// is over, or nothing heard of the vehicle for `vehicle_timeout_s`.
    fn standby_over(last_heard: Option<Duration>, c: &mut Ctx) -> bool {
        if c.status().landed == Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND) {
            c.say(
                MavSeverity::MAV_SEVERITY_NOTICE,
                "IRL: landed, standby ends",
            );
            return true;
        }
        if Self::mission_time_s(c) >= c.cfg.mission.duration_s {
            c.say(MavSeverity::MAV_SEVERITY_NOTICE, "IRL: mission time over");
            return true;
        }
        let silent = Duration::from_secs_f64(c.cfg.mission.vehicle_timeout_s);
        if last_heard.is_some_and(|t| c.now.saturating_sub(t) > silent) {
            c.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "IRL: vehicle silent, standby ends",
            );
            return true;
        }
        false
    }

    /// The vehicle's mode from its last heartbeat: (in our hand-back mode
    /// `mode`, offboard). Sets `overridden` once a new heartbeat shows a
    /// mode neither ours nor offboard (offboard: the hand-back is not through
    /// yet): chosen by the pilot or the autopilot's own failsafe, and never
    /// overridden.
    fn hand_back_mode(
        &mut self,
        c: &Ctx,
        mode: u32,
        overridden: &mut bool,
    ) -> Option<(bool, bool)> {
        let hb_mode = self
            .last_hb
            .as_ref()
            .map(|(_, h)| (c.ap.is_mode(h, mode), c.ap.is_offboard(h)));
        if std::mem::take(&mut self.hb_unseen) {
            if let Some((false, false)) = hb_mode {
                if !*overridden {
                    tracing::info!("standby: the vehicle left the hand-back mode");
                }
                *overridden = true;
            }
        }
        hb_mode
    }

    /// Why a returned state stream does not re-engage, if it does not.
    fn why_not_reengage(c: &Ctx, to: HandBack, overridden: bool) -> Option<&'static str> {
        if !c.cfg.mission.reengage {
            Some("reengage off")
        } else if to == HandBack::Land {
            Some("landing")
        } else if overridden {
            Some("mode changed")
        } else {
            None
        }
    }

    /// Stores a step that only changed its fields and waits.
    fn same_step(&mut self, f: Flow) -> Flow {
        if let Flow::Next(s) = f {
            self.step = s;
        }
        Flow::Stay
    }

    /// A re-engagement that did not get through: back to standby, and no
    /// second try (the vehicle is left in the hand-back mode).
    pub(super) fn reengage_failed(&mut self, c: &mut Ctx, why: &str) -> Flow {
        self.reengaging = false;
        c.control.set_mode(ControlMode::Standby, c.now);
        c.say(
            MavSeverity::MAV_SEVERITY_WARNING,
            format!("IRL: re-engage failed ({why}), standby"),
        );
        let mode = c.ap.hand_back_custom_mode(HandBack::Hold);
        Flow::Next(Step::Standby {
            to: HandBack::Hold,
            mode,
            states_at: c.status().valid_states,
            overridden: true,
            said: true,
        })
    }

    /// `engage: pilot`: level hold setpoints while airborne (so the pilot
    /// can switch to offboard on the radio), the learning controller while
    /// the vehicle is in offboard, hold again when the pilot switches away.
    /// No mode is ever commanded.
    pub(super) fn pilot_engage(
        &mut self,
        c: &mut Ctx,
        flying: bool,
        stale_at: Option<u64>,
    ) -> Flow {
        if flying && c.status().flight_time_s >= c.cfg.mission.duration_s {
            c.control.set_mode(ControlMode::Hold, c.now);
            c.say(
                MavSeverity::MAV_SEVERITY_NOTICE,
                "IRL: mission complete, switch mode",
            );
            return Flow::Next(Step::PilotDone);
        }
        let silent = Duration::from_secs_f64(c.cfg.mission.vehicle_timeout_s);
        if self
            .last_heard
            .is_some_and(|t| c.now.saturating_sub(t) > silent)
        {
            c.control.set_mode(ControlMode::Stopped, c.now);
            return Flow::End(Outcome::Failsafe {
                trigger: crate::failsafe::TriggerName::VehicleLost,
            });
        }
        let mut flying = flying;
        if c.control.mode() == ControlMode::Standby {
            // A stale stream stopped the setpoints: wait for it.
            let at = stale_at.unwrap_or(c.status().valid_states);
            if c.status().valid_states < at + STATES_BACK {
                self.step = Step::PilotEngage {
                    flying,
                    stale_at: Some(at),
                };
                return Flow::Stay;
            }
            c.say(MavSeverity::MAV_SEVERITY_NOTICE, "IRL: state back, holding");
            c.control.reengage();
            c.control.set_mode(ControlMode::Hold, c.now);
            flying = false;
        }
        let airborne = c.status().landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
        let offboard = self
            .last_hb
            .as_ref()
            .is_some_and(|(_, h)| c.ap.is_offboard(h));
        let want = match (airborne, offboard) {
            (true, true) => ControlMode::Fly,
            (true, false) => ControlMode::Hold,
            (false, _) => ControlMode::Idle,
        };
        if want != c.control.mode() {
            match want {
                ControlMode::Fly => {
                    c.control.reengage();
                    c.say(
                        MavSeverity::MAV_SEVERITY_NOTICE,
                        format!("IRL: {} by pilot, flying", c.ap.offboard_name()),
                    );
                }
                _ if flying => c.say(
                    MavSeverity::MAV_SEVERITY_NOTICE,
                    "IRL: pilot took over, holding",
                ),
                _ => {}
            }
            c.control.set_mode(want, c.now);
        }
        self.step = Step::PilotEngage {
            flying: want == ControlMode::Fly,
            stale_at: None,
        };
        Flow::Stay
    }

    /// `engage: pilot`, the mission's time is over: hold setpoints until the
    /// vehicle leaves offboard, then the run is complete.
    pub(super) fn pilot_done(&mut self, c: &mut Ctx) -> Flow {
        let offboard = self
            .last_hb
            .as_ref()
            .is_some_and(|(_, h)| c.ap.is_offboard(h));
        if offboard {
            Flow::Stay
        } else {
            Flow::End(Outcome::Completed)
        }
    }
}
