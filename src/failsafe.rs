//! Failsafes of the daemon: what is checked, what it triggers, in which order
//! the actions run. Pure: wall-clock time is passed in (seconds on a
//! monotonic clock of the caller's choosing), so every path is tested by
//! scripting time.
//!
//! | trigger | actions, in order |
//! |---|---|
//! | state silent > `state_timeout_s` (wall) | stop learning, hand back |
//! | `max_invalid_states` NaN / out-of-range states in a row | stop learning, hand back |
//! | one NaN / out-of-range state | drop it: no setpoint, no learning from it |
//! | a state not newer than the last one (reordered, duplicate) | drop it |
//! | vehicle clock jumps back > `CLOCK_RESET_S` (autopilot reboot) | stop learning, hand back |
//! | tracking error > `tracking_fallback_m` | stop learning, fall back to the behaviour policy |
//! | tracking error > `tracking_hand_back_m` | stop learning, hand back |
//! | learner divergence (non-finite or huge weights) | stop learning, fall back to the behaviour policy |
//! | offboard lost (the vehicle left the mode) | stop learning, stop setpoints (the pilot or autopilot has it) |
//! | vehicle heartbeat lost | stop learning, stop setpoints |
//!
//! Every trigger fires once (latched) and is announced by STATUSTEXT.

use serde::{Deserialize, Serialize};

pub use crate::config::FailsafeConfig;
use crate::config::HandBack;
use crate::state::VehicleState;

/// A vehicle clock that jumps back by more than this (s) is a reset (the
/// autopilot rebooted), not a reordered frame.
pub const CLOCK_RESET_S: f64 = 1.0;

/// A state stamped more than this (s) ahead of the last valid one is not
/// believed until the states after it confirm it (100 state periods at
/// 100 Hz; a link cut of any length is such a jump, and is confirmed).
pub const FUTURE_JUMP_S: f64 = 1.0;

/// States in a row, each newer than the one before and within
/// [`FUTURE_JUMP_S`] of it, that make a jump ahead believed (the jumped
/// state included): 30 ms at 100 Hz.
pub const FUTURE_CONFIRM_STATES: u32 = 3;

/// A trigger's name, as summary.json, the flight log and `Outcome` spell it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TriggerName {
    /// No valid state for `state_timeout_s`.
    StateStale,
    /// Too many invalid states in a row.
    InvalidState,
    /// Tracking error above the fallback bound.
    TrackingError,
    /// Tracking error above the hand-back bound.
    TrackingErrorSevere,
    /// Non-finite or huge weights.
    LearnerDivergence,
    /// The vehicle clock jumped back (autopilot reboot).
    ClockReset,
    /// The vehicle left the offboard mode.
    OffboardLost,
    /// No vehicle heartbeat.
    VehicleLost,
}

impl TriggerName {
    /// The snake_case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::StateStale => "state_stale",
            Self::InvalidState => "invalid_state",
            Self::TrackingError => "tracking_error",
            Self::TrackingErrorSevere => "tracking_error_severe",
            Self::LearnerDivergence => "learner_divergence",
            Self::ClockReset => "clock_reset",
            Self::OffboardLost => "offboard_lost",
            Self::VehicleLost => "vehicle_lost",
        }
    }
}

impl std::fmt::Display for TriggerName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What went wrong.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "trigger", rename_all = "snake_case")]
pub enum Trigger {
    /// No valid state for `age_s` seconds of wall time.
    StateStale {
        /// Seconds since the last valid state.
        age_s: f64,
    },
    /// Too many invalid states in a row.
    InvalidState {
        /// The last reason.
        reason: String,
    },
    /// Tracking error beyond the fallback bound.
    TrackingError {
        /// Position error, m.
        error_m: f64,
    },
    /// Tracking error beyond the hand-back bound.
    TrackingErrorSevere {
        /// Position error, m.
        error_m: f64,
    },
    /// The learner's weights are non-finite or too large.
    LearnerDivergence {
        /// What was seen.
        reason: String,
    },
    /// The vehicle's clock jumped back (autopilot reboot in the air).
    ClockReset {
        /// How far back, s.
        back_s: f64,
    },
    /// The vehicle left the offboard mode (pilot, or its own failsafe).
    OffboardLost,
    /// The vehicle's heartbeat stopped.
    VehicleLost,
}

/// One step of a failsafe response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    /// Stop feeding the learner; keep the current policy.
    StopLearning,
    /// Fly the fixed behaviour policy (no probing).
    FallBackToBehaviour,
    /// Command the hand-back mode and stop setpoints.
    HandBack(HandBack),
    /// Stop sending setpoints (the vehicle is no longer ours to fly).
    StopSetpoints,
}

impl Trigger {
    /// Short stable name (for logs and the flight record).
    pub fn name(&self) -> TriggerName {
        match self {
            Self::StateStale { .. } => TriggerName::StateStale,
            Self::InvalidState { .. } => TriggerName::InvalidState,
            Self::TrackingError { .. } => TriggerName::TrackingError,
            Self::TrackingErrorSevere { .. } => TriggerName::TrackingErrorSevere,
            Self::LearnerDivergence { .. } => TriggerName::LearnerDivergence,
            Self::ClockReset { .. } => TriggerName::ClockReset,
            Self::OffboardLost => TriggerName::OffboardLost,
            Self::VehicleLost => TriggerName::VehicleLost,
        }
    }

    /// The ordered actions for this trigger.
    pub fn actions(&self, cfg: &FailsafeConfig) -> Vec<Action> {
        match self {
            Self::StateStale { .. }
            | Self::InvalidState { .. }
            | Self::ClockReset { .. }
            | Self::TrackingErrorSevere { .. } => {
                vec![Action::StopLearning, Action::HandBack(cfg.hand_back)]
            }
            Self::TrackingError { .. } | Self::LearnerDivergence { .. } => {
                vec![Action::StopLearning, Action::FallBackToBehaviour]
            }
            Self::OffboardLost | Self::VehicleLost => {
                vec![Action::StopLearning, Action::StopSetpoints]
            }
        }
    }

    /// True when the trigger ends the daemon's control of the vehicle.
    pub fn ends_control(&self, cfg: &FailsafeConfig) -> bool {
        self.actions(cfg)
            .iter()
            .any(|a| matches!(a, Action::HandBack(_) | Action::StopSetpoints))
    }

    /// The STATUSTEXT announcing it (at most 50 characters).
    pub fn statustext(&self) -> String {
        match self {
            Self::StateStale { age_s } => {
                format!("IRL failsafe: state stale {age_s:.2}s, hand back")
            }
            Self::InvalidState { reason } => format!("IRL failsafe: bad state ({reason})"),
            Self::TrackingError { error_m } => {
                format!("IRL failsafe: track err {error_m:.2}m, behaviour")
            }
            Self::TrackingErrorSevere { error_m } => {
                format!("IRL failsafe: track err {error_m:.2}m, hand back")
            }
            Self::LearnerDivergence { .. } => "IRL failsafe: learner diverged, behaviour".into(),
            Self::ClockReset { back_s } => {
                format!("IRL failsafe: clock {back_s:.1}s back, hand back")
            }
            Self::OffboardLost => "IRL failsafe: offboard lost, stopped".into(),
            Self::VehicleLost => "IRL failsafe: vehicle heartbeat lost".into(),
        }
    }
}

/// What to do with one received state.
#[derive(Debug, Clone, PartialEq)]
pub enum StateVerdict {
    /// Use it.
    Valid,
    /// Drop it (no setpoint, no learning); the reason is for the counters.
    Drop(String),
    /// Drop it, and this trigger fired.
    Trigger(Trigger),
}

/// The failsafe monitor.
#[derive(Debug, Clone)]
pub struct Failsafe {
    cfg: FailsafeConfig,
    last_valid_s: Option<f64>,
    /// Vehicle time of the last valid state, us.
    last_time_us: Option<u64>,
    /// Control has started (`arm_stale_check`): before it, bad states are
    /// only dropped (PX4 sends NaN positions before its EKF aligns) and do
    /// not use up the latch of the invalid-state trigger.
    active: bool,
    invalid_run: u32,
    fired: Vec<TriggerName>,
    /// A jump ahead not yet believed: (vehicle time of its newest state, us,
    /// states that agree so far).
    ahead: Option<(u64, u32)>,
}

impl Failsafe {
    /// A monitor with the given limits.
    pub fn new(cfg: FailsafeConfig) -> Self {
        Self {
            cfg,
            last_valid_s: None,
            last_time_us: None,
            active: false,
            invalid_run: 0,
            fired: Vec::new(),
            ahead: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &FailsafeConfig {
        &self.cfg
    }

    /// Latches a trigger: returns it the first time, `None` after.
    pub fn fire(&mut self, t: Trigger) -> Option<Trigger> {
        if self.fired.contains(&t.name()) {
            None
        } else {
            self.fired.push(t.name());
            Some(t)
        }
    }

    /// Lets `name` fire again: control was given back and then taken again
    /// (re-engaged after a link loss), so its next occurrence is a new one.
    pub fn rearm(&mut self, name: TriggerName) {
        self.fired.retain(|n| *n != name);
    }

    /// Why a state is not usable, or `None` when it is.
    pub fn invalid_reason(&self, s: &VehicleState) -> Option<String> {
        if !s.is_finite() {
            return Some("NaN".into());
        }
        let c = &self.cfg;
        if s.pos_ned_m.amax() > c.max_abs_position_m {
            return Some(format!("position {:.0} m", s.pos_ned_m.amax()));
        }
        if s.vel_ned_mps.norm() > c.max_speed_mps {
            return Some(format!("speed {:.1} m/s", s.vel_ned_mps.norm()));
        }
        if s.omega_frd_radps.amax() > c.max_rate_radps {
            return Some(format!("rate {:.1} rad/s", s.omega_frd_radps.amax()));
        }
        // Tilt: angle between body z (FRD down) and NED down.
        let down = s.q_ned_frd.transform_vector(&nalgebra::Vector3::z());
        let tilt_deg = down.z.clamp(-1.0, 1.0).acos().to_degrees();
        if tilt_deg > c.max_tilt_deg {
            return Some(format!("tilt {tilt_deg:.0} deg"));
        }
        None
    }

    /// Checks one received state at wall time `now_s`. A valid state must
    /// also be newer than the last valid one (vehicle clock): a reordered or
    /// duplicated frame is dropped and does not hold off the stale-state
    /// failsafe; a jump back by more than [`CLOCK_RESET_S`] (autopilot
    /// reboot) fires [`Trigger::ClockReset`] once control has started, and
    /// before that restarts the ordering from the new clock.
    pub fn check_state(&mut self, s: &VehicleState, now_s: f64) -> StateVerdict {
        match self.invalid_reason(s) {
            None => {
                if let Some(last) = self.last_time_us.filter(|&l| s.time_us <= l) {
                    let back_s = (last - s.time_us) as f64 * 1e-6;
                    if back_s <= CLOCK_RESET_S {
                        return StateVerdict::Drop(format!(
                            "time not increasing ({back_s:.3} s back)"
                        ));
                    }
                    if self.active {
                        return match self.fire(Trigger::ClockReset { back_s }) {
                            Some(t) => StateVerdict::Trigger(t),
                            None => StateVerdict::Drop("vehicle clock reset".into()),
                        };
                    }
                }
                if let Some(d) = self.unconfirmed_jump(s.time_us) {
                    return StateVerdict::Drop(d);
                }
                self.last_time_us = Some(s.time_us);
                self.invalid_run = 0;
                self.last_valid_s = Some(now_s);
                StateVerdict::Valid
            }
            Some(reason) => {
                self.invalid_run += 1;
                if self.active && self.invalid_run >= self.cfg.max_invalid_states {
                    if let Some(t) = self.fire(Trigger::InvalidState {
                        reason: reason.clone(),
                    }) {
                        return StateVerdict::Trigger(t);
                    }
                }
                StateVerdict::Drop(reason)
            }
        }
    }

    /// Why a state stamped far ahead of the last valid one is not (yet)
    /// believed: one plausible ODOMETRY 1000 s ahead would otherwise make
    /// every real state after it look old (a clock-reset hand-back). A jump
    /// is believed once [`FUTURE_CONFIRM_STATES`] states in a row agree with
    /// it; a state that agrees with the old clock again forgets it.
    fn unconfirmed_jump(&mut self, t_us: u64) -> Option<String> {
        let jump_us = (FUTURE_JUMP_S * 1e6) as u64;
        let last = self.last_time_us?;
        if t_us <= last + jump_us {
            self.ahead = None;
            return None;
        }
        let n = match self.ahead {
            Some((prev, n)) if t_us > prev && t_us - prev <= jump_us => n + 1,
            _ => 1,
        };
        if n >= FUTURE_CONFIRM_STATES {
            self.ahead = None;
            return None;
        }
        self.ahead = Some((t_us, n));
        Some(format!(
            "{:.3} s ahead, not confirmed",
            (t_us - last) as f64 * 1e-6
        ))
    }

    /// Starts the stale-state clock and the invalid-state trigger (call
    /// when setpoints start flowing). A run of bad states before it counts
    /// from here.
    pub fn arm_stale_check(&mut self, now_s: f64) {
        self.last_valid_s = Some(now_s);
        if !self.active {
            self.invalid_run = 0;
        }
        self.active = true;
    }

    /// Checks for a silent state stream at wall time `now_s`.
    pub fn check_stale(&mut self, now_s: f64) -> Option<Trigger> {
        let last = self.last_valid_s?;
        let age_s = now_s - last;
        if age_s > self.cfg.state_timeout_s {
            self.fire(Trigger::StateStale { age_s })
        } else {
            None
        }
    }

    /// Checks the tracking error (m) of the latest state.
    pub fn check_tracking(&mut self, error_m: f64) -> Option<Trigger> {
        if !error_m.is_finite() || error_m > self.cfg.tracking_hand_back_m {
            return self.fire(Trigger::TrackingErrorSevere { error_m });
        }
        if error_m > self.cfg.tracking_fallback_m {
            return self.fire(Trigger::TrackingError { error_m });
        }
        None
    }

    /// Checks the learner's weights.
    pub fn check_learner(&mut self, weights: &[f64]) -> Option<Trigger> {
        if let Some(i) = weights.iter().position(|w| !w.is_finite()) {
            return self.fire(Trigger::LearnerDivergence {
                reason: format!("weight {i} not finite"),
            });
        }
        let max = weights.iter().fold(0.0f64, |m, w| m.max(w.abs()));
        if max > self.cfg.max_weight_abs {
            return self.fire(Trigger::LearnerDivergence {
                reason: format!("|w| = {max:.3e}"),
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn state() -> VehicleState {
        VehicleState {
            time_us: 1,
            pos_ned_m: Vector3::new(1.0, 0.0, -0.5),
            vel_ned_mps: Vector3::new(0.1, 0.0, 0.0),
            q_ned_frd: UnitQuaternion::identity(),
            omega_frd_radps: Vector3::zeros(),
            specific_force_frd_mps2: None,
            airborne: true,
        }
    }

    #[test]
    fn a_jump_ahead_is_believed_only_when_confirmed() {
        let mut f = Failsafe::new(FailsafeConfig::default());
        f.arm_stale_check(0.0);
        let at = |t_us: u64| VehicleState {
            time_us: t_us,
            ..state()
        };
        assert_eq!(f.check_state(&at(10_000_000), 0.0), StateVerdict::Valid);
        // One state 1000 s ahead: dropped; the next real one is valid.
        assert!(matches!(
            f.check_state(&at(1_010_000_000), 0.01),
            StateVerdict::Drop(_)
        ));
        assert_eq!(f.check_state(&at(10_010_000), 0.02), StateVerdict::Valid);
        // 1.0 s ahead is not a jump; 1.2 s ahead needs 3 states in a row.
        assert_eq!(f.check_state(&at(11_010_000), 0.03), StateVerdict::Valid);
        let base = 12_210_000;
        assert!(matches!(
            f.check_state(&at(base), 0.04),
            StateVerdict::Drop(_)
        ));
        assert!(matches!(
            f.check_state(&at(base + 10_000), 0.05),
            StateVerdict::Drop(_)
        ));
        assert_eq!(
            f.check_state(&at(base + 20_000), 0.06),
            StateVerdict::Valid,
            "confirmed by the third"
        );
        assert_eq!(f.check_state(&at(base + 30_000), 0.07), StateVerdict::Valid);
        // Two spoofed states far ahead, far apart: never confirmed.
        assert!(matches!(
            f.check_state(&at(900_000_000), 0.08),
            StateVerdict::Drop(_)
        ));
        assert!(matches!(
            f.check_state(&at(950_000_000), 0.09),
            StateVerdict::Drop(_)
        ));
        assert_eq!(f.check_state(&at(base + 40_000), 0.1), StateVerdict::Valid);
    }

    #[test]
    fn stale_state_hands_back_once() {
        let mut f = Failsafe::new(FailsafeConfig::default());
        assert_eq!(f.check_stale(10.0), None, "not armed before the stream");
        assert_eq!(f.check_state(&state(), 10.0), StateVerdict::Valid);
        assert_eq!(f.check_stale(10.4), None);
        let t = f.check_stale(10.6).expect("stale after 0.5 s");
        assert_eq!(t.name().as_str(), "state_stale");
        assert_eq!(
            t.actions(f.config()),
            vec![Action::StopLearning, Action::HandBack(HandBack::Hold)]
        );
        assert_eq!(f.check_stale(11.0), None, "latched");
    }

    /// NaN states before control starts (PX4 sends them before its EKF has
    /// aligned) are dropped but must not use up the latch, or the first real
    /// invalid state in flight would find the failsafe already spent.
    #[test]
    fn invalid_states_before_control_do_not_use_up_the_latch() {
        let mut f = Failsafe::new(FailsafeConfig::default());
        let mut s = state();
        s.pos_ned_m.x = f64::NAN;
        for i in 0..20 {
            assert!(matches!(
                f.check_state(&s, i as f64 * 0.01),
                StateVerdict::Drop(_)
            ));
        }
        f.arm_stale_check(1.0);
        for i in 0..4 {
            assert!(matches!(
                f.check_state(&s, 1.0 + i as f64 * 0.01),
                StateVerdict::Drop(_)
            ));
        }
        let StateVerdict::Trigger(t) = f.check_state(&s, 1.1) else {
            panic!("a run of 5 in flight must trigger")
        };
        assert_eq!(t.name().as_str(), "invalid_state");
    }

    #[test]
    fn nan_is_dropped_and_a_run_of_them_hands_back() {
        let mut f = Failsafe::new(FailsafeConfig::default());
        f.arm_stale_check(0.0);
        let mut s = state();
        s.vel_ned_mps.y = f64::NAN;
        for i in 0..4 {
            assert!(matches!(
                f.check_state(&s, i as f64 * 0.01),
                StateVerdict::Drop(_)
            ));
        }
        // A valid state in between resets the run.
        assert_eq!(f.check_state(&state(), 0.05), StateVerdict::Valid);
        for i in 0..4 {
            assert!(matches!(
                f.check_state(&s, 0.1 + i as f64 * 0.01),
                StateVerdict::Drop(_)
            ));
        }
        let StateVerdict::Trigger(t) = f.check_state(&s, 0.2) else {
            panic!("fifth NaN in a row must trigger")
        };
        assert!(t.ends_control(f.config()));
    }

    /// States not newer than the last valid one (a reordering or
    /// duplicating link) are dropped and do not refresh the stale clock; a reboot-sized jump back
    /// fires once control runs, and only restarts the clock before.
    #[test]
    fn time_must_increase() {
        let at = |t_us: u64| VehicleState {
            time_us: t_us,
            ..state()
        };
        let mut f = Failsafe::new(FailsafeConfig::default());
        assert_eq!(f.check_state(&at(10_000_000), 0.0), StateVerdict::Valid);
        // Before control: a reboot restarts the ordering.
        assert_eq!(f.check_state(&at(2_000_000), 0.01), StateVerdict::Valid);
        f.arm_stale_check(0.02);
        assert_eq!(f.check_state(&at(2_010_000), 0.03), StateVerdict::Valid);
        for (i, t) in [2_010_000, 2_000_000, 1_500_000].into_iter().enumerate() {
            assert!(
                matches!(
                    f.check_state(&at(t), 0.1 + 0.1 * i as f64),
                    StateVerdict::Drop(_)
                ),
                "{t}"
            );
        }
        // Only dropped states since 0.03 s: the stale-state failsafe fires.
        assert_eq!(f.check_stale(0.5), None);
        assert_eq!(
            f.check_stale(0.6).map(|t| t.name().as_str()),
            Some("state_stale")
        );
        let mut f = Failsafe::new(FailsafeConfig::default());
        f.arm_stale_check(0.0);
        assert_eq!(f.check_state(&at(10_000_000), 0.0), StateVerdict::Valid);
        let StateVerdict::Trigger(t) = f.check_state(&at(3_000_000), 0.01) else {
            panic!("a 7 s jump back in flight is a reset")
        };
        assert_eq!(t, Trigger::ClockReset { back_s: 7.0 });
        assert!(t.ends_control(f.config()));
        assert!(matches!(
            f.check_state(&at(3_010_000), 0.02),
            StateVerdict::Drop(_)
        ));
        assert_eq!(f.check_state(&at(10_010_000), 0.03), StateVerdict::Valid);
    }

    #[test]
    fn out_of_range_values_are_invalid() {
        let f = Failsafe::new(FailsafeConfig::default());
        let mut s = state();
        s.vel_ned_mps = Vector3::new(30.0, 0.0, 0.0);
        assert!(f.invalid_reason(&s).unwrap().contains("speed"));
        let mut s = state();
        s.q_ned_frd = UnitQuaternion::from_euler_angles(80f64.to_radians(), 0.0, 0.0);
        assert!(f.invalid_reason(&s).unwrap().contains("tilt"));
        let mut s = state();
        s.q_ned_frd = UnitQuaternion::from_euler_angles(0.0, 60f64.to_radians(), 2.0);
        assert!(f.invalid_reason(&s).is_none(), "60 deg is allowed");
        let mut s = state();
        s.omega_frd_radps.z = -11.0;
        assert!(f.invalid_reason(&s).unwrap().contains("rate"));
    }

    #[test]
    fn tracking_error_falls_back_then_hands_back() {
        let mut f = Failsafe::new(FailsafeConfig::default());
        assert_eq!(f.check_tracking(1.0), None);
        let t = f.check_tracking(3.0).unwrap();
        assert_eq!(
            t.actions(f.config()),
            vec![Action::StopLearning, Action::FallBackToBehaviour]
        );
        assert!(!t.ends_control(f.config()));
        assert_eq!(f.check_tracking(3.0), None);
        let t = f.check_tracking(6.0).unwrap();
        assert!(t.ends_control(f.config()));
        assert!(t.statustext().len() <= 50, "{}", t.statustext());
    }

    #[test]
    fn divergence_on_nan_or_huge_weights() {
        let mut f = Failsafe::new(FailsafeConfig::default());
        assert_eq!(f.check_learner(&[0.1, 1.8, 2.0]), None);
        let t = f.check_learner(&[0.1, f64::INFINITY]).unwrap();
        assert_eq!(t.name().as_str(), "learner_divergence");
        let mut f = Failsafe::new(FailsafeConfig::default());
        assert!(f.check_learner(&[1e4]).is_some());
    }

    #[test]
    fn all_texts_fit_statustext() {
        let ts = [
            Trigger::StateStale { age_s: 123.456 },
            Trigger::InvalidState {
                reason: "speed 123.4 m/s".into(),
            },
            Trigger::TrackingError { error_m: 12.34 },
            Trigger::TrackingErrorSevere { error_m: 123.4 },
            Trigger::LearnerDivergence { reason: "x".into() },
            Trigger::ClockReset { back_s: 12345.6 },
            Trigger::OffboardLost,
            Trigger::VehicleLost,
        ];
        for t in ts {
            assert!(t.statustext().len() <= 50, "{}", t.statustext());
        }
    }

    #[test]
    fn bad_config_names_the_key() {
        let c = FailsafeConfig {
            tracking_hand_back_m: 1.0,
            ..Default::default()
        };
        let e = c.validate("failsafe").unwrap_err().to_string();
        assert!(e.contains("failsafe.tracking_hand_back_m"), "{e}");
    }
}
