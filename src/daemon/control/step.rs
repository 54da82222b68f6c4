//! The per-state step: assemble, check, compute and send one setpoint.

use std::time::Instant;

use crate::failsafe::StateVerdict;
use crate::link::profile::Autopilot;
use crate::link::setpoint;
use crate::state::AttitudeSetpoint;

use crate::daemon::control::ControlTask;
use crate::daemon::messages::ControlMode;

impl ControlTask {
    pub(super) async fn on_odometry(
        &mut self,
        o: &mavlink::dialects::common::ODOMETRY_DATA,
        profile: Autopilot,
        target: (u8, u8),
        t_recv: Instant,
    ) {
        let assume_airborne = matches!(self.mode, ControlMode::Fly | ControlMode::HandingBack);
        let s = match self.assembler.on_odometry(o, assume_airborne) {
            Ok(s) => s,
            Err(e) => {
                self.st.states_dropped += 1;
                tracing::debug!(error = %e, "odometry dropped");
                return;
            }
        };
        let now_s = self.now_s();
        match self.failsafe.check_state(&s, now_s) {
            StateVerdict::Valid => {}
            StateVerdict::Drop(reason) => {
                self.st.states_dropped += 1;
                tracing::debug!(%reason, "state dropped");
                return;
            }
            StateVerdict::Trigger(t) => {
                self.st.states_dropped += 1;
                if self.mode == ControlMode::Fly || self.mode == ControlMode::Hold {
                    self.fire(t);
                }
                return;
            }
        }
        if let Some(prev) = self.st.last_state {
            let dt = s.time_us.saturating_sub(prev.time_us);
            if dt > 0 && dt <= 50_000 {
                self.period_us = Some(dt);
            }
        }
        self.rate.record(s.time_us);
        self.st.last_state = Some(s);
        self.st.state_rate_hz = self.rate.rate_hz();

        let sp: Option<AttitudeSetpoint> = match self.mode {
            ControlMode::Idle | ControlMode::Stopped => None,
            ControlMode::Hold | ControlMode::HandingBack => {
                if self.mode == ControlMode::Hold {
                    self.st.hold_since_us.get_or_insert(s.time_us);
                }
                let yaw = s.q_ned_frd.euler_angles().2;
                Some(setpoint::hold_setpoint(
                    (s.time_us / 1000) as u32,
                    yaw,
                    self.hover_thrust_norm,
                ))
            }
            ControlMode::Fly => {
                let t0 = *self.st.fly_since_us.get_or_insert(s.time_us);
                self.st.flight_time_s = (s.time_us.saturating_sub(t0)) as f64 * 1e-6;
                self.update_mass(&s);
                let mut sp = self.ctl.update(&s);
                sp.time_boot_ms = (s.time_us / 1000) as u32;
                Some(sp)
            }
        };
        if let Some(sp) = sp {
            let msg = setpoint::set_attitude_target(&sp, profile, target);
            if self.link.send(target.0, &msg).await {
                self.st.setpoints_sent += 1;
            }
            self.thrust_sent = [self.thrust_sent[1], sp.thrust_norm];
            if let Some(p) = self.payload.as_mut() {
                p.on_thrust_sent(s.time_us, sp.thrust_norm);
            }
            self.latency_us
                .push(t_recv.elapsed().as_secs_f64() as f32 * 1e6);
            if self.mode == ControlMode::Fly {
                self.after_update(&s, sp.thrust_norm);
            }
        }
        self.feed_watchdog();
        let _ = self.status.send(self.st.clone());
    }
}
