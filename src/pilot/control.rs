//! The control room: one setpoint per fresh, valid state, stamped with that
//! state's time; the control mode the mission sets; the failsafe checks on
//! every state and every input, and what a fired trigger does.

use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::{MavMessage, MavSeverity};

use crate::config::Config;
use crate::controller::SolveResult;
use crate::failsafe::{Action, Failsafe, StateVerdict, Trigger};
use crate::learner::Gate;
use crate::learner::Learner;
use crate::link::setpoint;
use crate::link::state::{StateAssembler, StateSource};
use crate::link::timesync_answer;
use crate::state::{AttitudeSetpoint, VehicleState};

use super::out::{Out, Output};
use super::rate::RateMeter;
use super::status::Status;
use super::vehicle::VehicleId;

/// What the control room sends on each state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ControlMode {
    /// No setpoints.
    Idle,
    /// Level hover setpoints (before offboard: PX4 needs the stream).
    Hold,
    /// The learning controller flies.
    Fly,
    /// A hand-back mode command is on its way: level hold setpoints keep
    /// the stream alive until the autopilot confirms the mode (or a
    /// timeout), so its own offboard-loss failsafe never decides first.
    HandingBack,
    /// No setpoints for now: handed back after a stale state stream, the
    /// mission waits for the stream (and maybe re-engages).
    Standby,
    /// No setpoints ever again (handed back or lost).
    Stopped,
}

/// See the module docs.
pub(crate) struct Control {
    pub(super) cfg: Arc<Config>,
    /// The learning controller, the mass estimate and the learning gate.
    pub(super) learner: Learner,
    assembler: StateAssembler,
    /// Which messages make a state (the mission decides per vehicle).
    source: StateSource,
    pub(super) failsafe: Failsafe,
    mode: ControlMode,
    rate: RateMeter,
    pub(super) st: Status,
    /// Triggers fired since the mission last looked.
    fired: Vec<Trigger>,
    /// The thrust of the last learning-controller setpoint (for its record,
    /// written once it has left).
    last_thrust_norm: f64,
    pub(super) learning: super::learning::Learning,
    /// ATTITUDE_TARGET.thrust the autopilot flies in its own hover (sum,
    /// count), collected while the mission asks for it (ArduPilot GUIDED).
    flown_thrust: Option<(f64, u32)>,
}

impl Control {
    pub(crate) fn new(
        cfg: Arc<Config>,
        learner: Learner,
        truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>,
    ) -> Self {
        let st = Status {
            learn: super::learning::learn_status(&learner),
            ..Status::default()
        };
        Self {
            failsafe: Failsafe::new(cfg.failsafe.clone()),
            last_thrust_norm: cfg.controller.vehicle.hover_thrust_norm,
            learning: super::learning::Learning::new(truth_mass_kg),
            cfg,
            learner,
            assembler: StateAssembler::new(),
            source: StateSource::Odometry,
            mode: ControlMode::Idle,
            rate: RateMeter::new(1.0),
            st,
            fired: Vec::new(),
            flown_thrust: None,
        }
    }

    /// From now on, average the thrust the autopilot reports flying
    /// (ATTITUDE_TARGET.thrust, in SET_ATTITUDE_TARGET's units).
    pub(crate) fn measure_flown_thrust(&mut self) {
        self.flown_thrust = Some((0.0, 0));
    }

    /// The mean thrust flown since `measure_flown_thrust`, and its count.
    pub(crate) fn flown_thrust(&self) -> Option<(f64, u32)> {
        self.flown_thrust
            .filter(|&(_, n)| n > 0)
            .map(|(sum, n)| (sum / n as f64, n))
    }

    /// The learning controller has the vehicle (offboard accepted).
    pub(crate) fn flying(&self) -> bool {
        self.mode == ControlMode::Fly
    }

    pub(crate) fn status(&self) -> &Status {
        &self.st
    }

    /// The mission's mode change. Stopped is terminal; a hand-back only
    /// ends in Stopped.
    pub(crate) fn set_mode(&mut self, m: ControlMode, now: Duration) {
        if self.mode == ControlMode::Stopped
            || (self.mode == ControlMode::HandingBack && m != ControlMode::Stopped)
        {
            return;
        }
        if matches!(m, ControlMode::Hold | ControlMode::Fly) {
            self.failsafe.arm_stale_check(now.as_secs_f64());
        }
        self.mode = m;
    }

    /// The mode in force.
    pub(crate) fn mode(&self) -> ControlMode {
        self.mode
    }

    /// Control is taken again after a gap (re-engaged after a stale-state
    /// hand-back, or the pilot switched back to offboard): the stale-state
    /// failsafe can fire again, learning stopped by it runs on, and the
    /// controller continues its reference from where the vehicle is.
    pub(crate) fn reengage(&mut self) {
        self.failsafe
            .rearm(crate::failsafe::TriggerName::StateStale);
        self.learner.reengage();
    }

    /// MAV_CMD_USER_1: re-learn now (Remark 4), while the learning
    /// controller flies and no failsafe stopped learning.
    pub(crate) fn relearn_now(&mut self, out: &mut Out) -> mavlink::dialects::common::MavResult {
        use mavlink::dialects::common::MavResult;
        if self.mode != ControlMode::Fly {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if matches!(
            self.learner.gate(),
            Gate::Stopped | Gate::StoppedUntilReengaged { .. }
        ) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let now_us = self.st.last_state.map(|s| s.time_us).unwrap_or(0);
        self.learner.relearn("ground station", now_us);
        // A solve in flight is of the old data: its result is ignored.
        out.announce(
            self.st.vehicle_time_s(),
            MavSeverity::MAV_SEVERITY_NOTICE,
            "IRL: re-learning (ground station)".into(),
        );
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// MAV_CMD_USER_3: learning paused (no solve, no switch; the policy
    /// flying flies on) or resumed.
    pub(crate) fn pause_learning(
        &mut self,
        pause: bool,
        out: &mut Out,
    ) -> mavlink::dialects::common::MavResult {
        if self.learner.pause(pause) {
            let text = if pause {
                "IRL: learning paused (ground station)"
            } else {
                "IRL: learning resumed (ground station)"
            };
            out.announce(
                self.st.vehicle_time_s(),
                MavSeverity::MAV_SEVERITY_NOTICE,
                text.into(),
            );
        }
        mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED
    }

    /// The hand-back mode was commanded: from here the autopilot may fly
    /// its own mode, so the mass estimate stops where it is.
    pub(crate) fn freeze_mass_estimate(&mut self) {
        self.learner.freeze_mass();
    }

    /// States from now on come from `source`.
    pub(crate) fn set_state_source(&mut self, source: StateSource) {
        self.source = source;
    }

    /// The vehicle's hover thrust at its nominal mass (MPC_THR_HOVER,
    /// MOT_THST_HOVER): the controller owns it, the mass estimator models
    /// the thrust with it.
    pub(crate) fn set_hover_thrust_norm(&mut self, x: f64) {
        self.learner.set_hover_thrust_norm(x);
    }

    pub(crate) fn apply_solve(&mut self, r: SolveResult) {
        self.learner.apply_solve(r);
    }

    /// Triggers fired since the last call, for the mission.
    pub(crate) fn take_fired(&mut self) -> Vec<Trigger> {
        std::mem::take(&mut self.fired)
    }

    /// The stale-state check (wall clock), on every input.
    pub(crate) fn check_stale(&mut self, now: Duration, out: &mut Out) {
        if matches!(self.mode, ControlMode::Fly | ControlMode::Hold) {
            if let Some(t) = self.failsafe.check_stale(now.as_secs_f64()) {
                self.fire(t, out);
            }
        }
    }

    /// A message from the vehicle's autopilot.
    pub(crate) fn on_message(
        &mut self,
        now: Duration,
        m: &MavMessage,
        v: VehicleId,
        out: &mut Out,
    ) {
        self.st.vehicle.get_or_insert(v);
        let airborne_hint = matches!(self.mode, ControlMode::Fly | ControlMode::HandingBack);
        let odometry = self.source == StateSource::Odometry;
        let state = match m {
            MavMessage::ODOMETRY(o) if odometry => {
                Some(self.assembler.on_odometry(o, airborne_hint).map(Some))
            }
            MavMessage::LOCAL_POSITION_NED(p) if !odometry => {
                Some(Ok(self.assembler.on_local_position_ned(p, airborne_hint)))
            }
            MavMessage::ATTITUDE_QUATERNION(a) if !odometry => {
                Some(self.assembler.on_attitude_quaternion(a, airborne_hint))
            }
            _ => None,
        };
        match state {
            Some(Ok(Some(s))) => return self.on_state(now, s, v, out),
            Some(Ok(None)) => return,
            Some(Err(e)) => {
                self.st.states_dropped += 1;
                tracing::debug!(error = %e, "state message dropped");
                return;
            }
            None => {}
        }
        match m {
            MavMessage::HIGHRES_IMU(i) => self.assembler.on_highres_imu(i),
            MavMessage::ATTITUDE_TARGET(a) => {
                if let Some((sum, n)) = self.flown_thrust.as_mut() {
                    if a.thrust.is_finite() {
                        *sum += a.thrust as f64;
                        *n += 1;
                    }
                }
            }
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.assembler.on_extended_sys_state(e);
                self.st.landed = Some(e.landed_state);
            }
            MavMessage::TIMESYNC(t) => {
                let now_ns = now.as_nanos() as i64 + 1;
                if let Some(a) = timesync_answer(t, now_ns, (v.0, v.1)) {
                    out.vehicle(a);
                }
            }
            _ => {}
        }
    }

    fn on_state(&mut self, now: Duration, s: VehicleState, v: VehicleId, out: &mut Out) {
        match self.failsafe.check_state(&s, now.as_secs_f64()) {
            StateVerdict::Valid => {}
            StateVerdict::Drop(reason) => {
                self.st.states_dropped += 1;
                tracing::debug!(%reason, "state dropped");
                return;
            }
            StateVerdict::Trigger(t) => {
                self.st.states_dropped += 1;
                if matches!(self.mode, ControlMode::Fly | ControlMode::Hold) {
                    self.fire(t, out);
                }
                return;
            }
        }
        self.rate.record(s.time_us);
        self.st.valid_states += 1;
        self.st.last_state = Some(s);
        self.st.state_rate_hz = self.rate.rate_hz();
        let Some(sp) = self.setpoint(&s) else {
            return;
        };
        // The setpoint leaves first; bookkeeping comes after it.
        let mask = v.2.type_mask(self.cfg.link.body_rates);
        out.push(Output::Setpoint(setpoint::set_attitude_target(
            &sp,
            mask,
            (v.0, v.1),
        )));
        self.st.setpoints_sent += 1;
        self.last_thrust_norm = sp.thrust_norm;
    }

    /// True when a learning-controller setpoint has left and its
    /// bookkeeping is still to do (the learner's `after`).
    pub(crate) fn has_deferred(&self) -> bool {
        self.learner.after_due()
    }

    /// The bookkeeping after the last setpoint: the learner's (its sample,
    /// the monitors, the mass decisions, the solve, its events), then (in
    /// flight) the failsafes and records.
    pub(crate) fn run_deferred(&mut self, out: &mut Out) {
        if !self.learner.after_due() {
            return;
        }
        let events = self.learner.after();
        self.tell_learner_events(events, out);
        if self.mode == ControlMode::Fly {
            if let Some(s) = self.st.last_state {
                self.after_update(&s, self.last_thrust_norm, out);
            }
        }
    }

    fn setpoint(&mut self, s: &VehicleState) -> Option<AttitudeSetpoint> {
        match self.mode {
            ControlMode::Idle | ControlMode::Standby | ControlMode::Stopped => {
                self.learner.observe(s);
                None
            }
            ControlMode::Hold | ControlMode::HandingBack => {
                self.learner.observe(s);
                if self.mode == ControlMode::Hold {
                    self.st.hold_since_us.get_or_insert(s.time_us);
                }
                let yaw = s.q_ned_frd.euler_angles().2;
                Some(setpoint::hold_setpoint(
                    (s.time_us / 1000) as u32,
                    yaw,
                    self.learner.hover_thrust_norm(),
                ))
            }
            ControlMode::Fly => {
                let t0 = *self.st.fly_since_us.get_or_insert(s.time_us);
                self.st.flight_time_s = (s.time_us.saturating_sub(t0)) as f64 * 1e-6;
                // The mass estimate and the setpoint alone: the step's
                // learning bookkeeping runs after it has left (`run_deferred`).
                let mut sp = self.learner.control(s);
                sp.time_boot_ms = (s.time_us / 1000) as u32;
                Some(sp)
            }
        }
    }

    /// A trigger fired: announce it, run its actions, save, tell the mission.
    pub(crate) fn fire(&mut self, t: Trigger, out: &mut Out) {
        let t_s = self.st.vehicle_time_s();
        out.announce(t_s, MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
        self.st.failsafes.push(t.name());
        let stale = matches!(t, Trigger::StateStale { .. });
        for a in t.actions(self.failsafe.config()) {
            match a {
                // A stale stream (a cut link) stops learning until a
                // re-engagement; any other trigger for the flight.
                Action::StopLearning => self.learner.stop(stale),
                Action::FallBackToBehaviour => {
                    // The configured behaviour policy, no probing, no learning.
                    let now_us = self.st.last_state.map(|s| s.time_us).unwrap_or(0);
                    self.learner.fly_behaviour(now_us);
                }
                Action::HandBack(_) if matches!(t, Trigger::TrackingErrorSevere { .. }) => {
                    // States are valid: keep the stream (level hold) while
                    // the mission commands the hand-back mode; it stops the
                    // stream once the mode is confirmed.
                    self.mode = ControlMode::HandingBack;
                }
                Action::HandBack(_) if stale => {
                    // No state to answer; the stream may come back (a link
                    // cut): the mission hands back and waits in standby.
                    self.mode = ControlMode::Standby;
                }
                Action::HandBack(_) | Action::StopSetpoints => {
                    // No valid state to answer (stale / invalid) or the
                    // vehicle is no longer ours: no setpoint leaves from
                    // here any more; the mission commands the hand-back mode.
                    self.mode = ControlMode::Stopped;
                }
            }
        }
        self.save_checkpoint(&format!("failsafe:{}", t.name()), out);
        self.fired.push(t);
    }

    pub(crate) fn into_parts(self) -> (Learner, Status) {
        (self.learner, self.st)
    }
}
