//! Arming and take-off with the autopilot's own take-off mode.

use std::time::Duration;

use mavlink::dialects::common::{
    MavLandedState, MavModeFlag, MavResult, MavSeverity, HEARTBEAT_DATA,
};

use crate::link::profile::{self, Autopilot};

use crate::daemon::options::Outcome;

use super::Mission;

impl Mission {
    pub(super) async fn arm_and_takeoff(
        &mut self,
        ap: Autopilot,
        target: (u8, u8),
    ) -> Result<(), Outcome> {
        let cfg = self.cfg.clone();
        let armed = |hb: Option<&HEARTBEAT_DATA>| {
            hb.is_some_and(|h| {
                h.base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
            })
        };
        let airborne = self.status.borrow().landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR);
        if airborne && armed(self.last_hb.as_ref().map(|h| &h.1)) {
            return Ok(());
        }
        self.say(MavSeverity::MAV_SEVERITY_INFO, "IRL: arming");
        let r = self.command(profile::arm_command(target, true), 5).await?;
        if r != Some(MavResult::MAV_RESULT_ACCEPTED) {
            return Err(Outcome::Aborted {
                reason: format!("arm refused: {r:?}"),
            });
        }
        let z0 = self
            .status
            .borrow()
            .last_state
            .map(|s| s.pos_ned_m.z)
            .unwrap_or(0.0);
        let alt = cfg.mission.takeoff_altitude_m;
        // PX4 reads NAV_TAKEOFF's altitude as AMSL: the relative altitude
        // goes to MIS_TAKEOFF_ALT first and param7 is NaN.
        if let Some(param) = ap.takeoff_altitude_param() {
            if !self.set_param(param, alt as f32).await? {
                return Err(Outcome::Aborted {
                    reason: format!("{param} could not be set to {alt:.1} m"),
                });
            }
        }
        let r = self
            .command(ap.takeoff_command(target, alt as f32), 5)
            .await?;
        if r != Some(MavResult::MAV_RESULT_ACCEPTED) {
            return Err(Outcome::Aborted {
                reason: format!("take-off refused: {r:?}"),
            });
        }
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("IRL: taking off to {alt:.1} m"),
        );
        // Reached: 90% of the altitude (vehicle time limit via the wall clock
        // fallback of 2x the configured timeout).
        let t_start = self
            .status
            .borrow()
            .last_state
            .map(|s| s.time_us)
            .unwrap_or(0);
        let timeout_s = cfg.mission.takeoff_timeout_s;
        let ok = self
            .wait_status(
                Duration::from_secs_f64(timeout_s * 2.0 + 5.0),
                |s, _| match s.last_state {
                    Some(st) => {
                        let climbed = z0 - st.pos_ned_m.z;
                        climbed >= 0.9 * alt && st.vel_ned_mps.norm() < 0.3
                            || (st.time_us.saturating_sub(t_start)) as f64 * 1e-6 > timeout_s
                    }
                    None => false,
                },
            )
            .await?;
        let climbed = z0
            - self
                .status
                .borrow()
                .last_state
                .map(|s| s.pos_ned_m.z)
                .unwrap_or(z0);
        if !ok || climbed < 0.9 * alt {
            return Err(Outcome::Aborted {
                reason: format!("take-off did not reach {alt:.1} m (climbed {climbed:.2} m)"),
            });
        }
        Ok(())
    }
}
