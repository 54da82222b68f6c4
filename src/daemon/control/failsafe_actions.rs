//! Failsafe actions: what the control task does when a trigger fires.

use mavlink::dialects::common::MavSeverity;

use crate::failsafe::{Action, Trigger};

use crate::daemon::control::ControlTask;
use crate::daemon::messages::{ControlMode, VehicleEvent};

impl ControlTask {
    pub(super) fn fire(&mut self, t: Trigger) {
        self.announce(MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
        self.st.failsafes.push(t.name().to_string());
        for a in t.actions(self.failsafe.config()) {
            match a {
                Action::StopLearning => self.learning_stopped = true,
                Action::FallBackToBehaviour => {
                    // The configured behaviour policy, no probing, no learning.
                    let b = &self.cfg.controller.behaviour;
                    let now_us = self.st.last_state.map(|s| s.time_us).unwrap_or(0);
                    self.ctl.set_fixed_policy(
                        crate::supervisor::BehaviourPolicy::Linear {
                            k_position: b.k_position_n_per_m,
                            k_velocity: b.k_velocity_n_per_mps,
                        },
                        now_us,
                    );
                }
                Action::HandBack(_) if matches!(t, Trigger::TrackingErrorSevere { .. }) => {
                    // States are valid: keep the stream (level hold) while
                    // the mission commands the hand-back mode; it stops the
                    // stream once the mode is confirmed.
                    self.mode = ControlMode::HandingBack;
                }
                Action::HandBack(_) | Action::StopSetpoints => {
                    // No valid state to answer (stale / invalid) or the
                    // vehicle is no longer ours: no setpoint leaves from
                    // here any more; the mission commands the hand-back mode.
                    self.mode = ControlMode::Stopped;
                }
            }
        }
        self.save_checkpoint(&format!("failsafe:{}", t.name()));
        let _ = self.events.send(VehicleEvent::Failsafe(t));
        let _ = self.status.send(self.st.clone());
    }
}
