//! The flight sequence: vehicle, streams, hover thrust, take-off, setpoint
//! stream, offboard handshake, fly.

use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavLandedState, MavResult, MavSeverity};

use crate::failsafe::Trigger;
use crate::link::profile::{self, Autopilot};

use crate::config::HoverThrustSource;
use crate::daemon::messages::{ControlCmd, ControlMode, VehicleEvent};
use crate::daemon::options::Outcome;

use super::Mission;

/// How long to wait for the first landed state (EXTENDED_SYS_STATE, asked
/// at 5 Hz) before giving up (wall clock).
const LANDED_STATE_TIMEOUT: Duration = Duration::from_secs(3);

impl Mission {
    pub(super) async fn fly(&mut self) -> Result<Outcome, Outcome> {
        let cfg = self.cfg.clone();
        // 1. The vehicle.
        let found = self
            .wait_status(
                Duration::from_secs_f64(cfg.mission.vehicle_timeout_s),
                |s, _| s.vehicle.is_some(),
            )
            .await?;
        if !found {
            return Ok(Outcome::Aborted {
                reason: "no autopilot heartbeat".into(),
            });
        }
        let (vs, vc, ap) = self.vehicle();
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("IRL: found {ap:?} sys {vs}, requesting streams"),
        );
        // 2. Streams.
        let rate = cfg.link.stream_rate_hz;
        for (id, hz) in [(331u32, rate), (105, rate), (245, 5.0)] {
            let c = profile::message_interval_command((vs, vc), id, hz);
            match self.command(c, 3).await? {
                Some(MavResult::MAV_RESULT_ACCEPTED) => {}
                r => {
                    tracing::warn!(message_id = id, result = ?r, "SET_MESSAGE_INTERVAL not accepted")
                }
            }
        }
        // 3. ArduPilot must take thrust as thrust (GUID_OPTIONS bit 3),
        //    or the outer loop's thrust would be read as a climb-rate stick.
        if ap == Autopilot::Ardupilot {
            let bit = profile::ardupilot::GUID_OPTIONS_THRUST_AS_THRUST;
            match self.read_param("GUID_OPTIONS").await? {
                Some(v) if (v as u32) & bit != 0 => {}
                Some(v) => {
                    self.say(
                        MavSeverity::MAV_SEVERITY_ERROR,
                        "IRL: set GUID_OPTIONS bit 3 (8): thrust as thrust",
                    );
                    return Ok(Outcome::Aborted {
                        reason: format!("GUID_OPTIONS = {v}: bit 3 (value 8) must be set"),
                    });
                }
                None => {
                    return Ok(Outcome::Aborted {
                        reason: "GUID_OPTIONS could not be read".into(),
                    })
                }
            }
        }
        // 4. Hover thrust: PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER.
        if cfg.mission.hover_thrust == HoverThrustSource::Vehicle {
            let name = match ap {
                Autopilot::Px4 => "MPC_THR_HOVER",
                Autopilot::Ardupilot => "MOT_THST_HOVER",
            };
            match self.read_param(name).await? {
                Some(x) if x > 0.05 && x < 0.95 => {
                    let _ = self.cmds.send(ControlCmd::HoverThrust(x as f64));
                    self.say(
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("IRL: {name} {x:.3}"),
                    );
                }
                r => {
                    tracing::warn!(param = name, value = ?r, "hover thrust not usable; using the configured value")
                }
            }
        }
        // 4. State flowing at the rate we asked for.
        let ok = self
            .wait_status(Duration::from_secs(5), |s, _| s.state_rate_hz.is_some())
            .await?;
        if !ok {
            return Ok(Outcome::Aborted {
                reason: "no ODOMETRY stream".into(),
            });
        }
        let got = self.status.borrow().state_rate_hz.unwrap_or(0.0);
        if got < rate * cfg.link.min_rate_fraction {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                format!("IRL: state at {got:.0} Hz, asked {rate:.0}"),
            );
        }
        // The landed state decides whether the vehicle is airborne; without
        // it (EXTENDED_SYS_STATE refused or rate-limited) a vehicle on the
        // ground would look airborne and the daemon would learn on ground data.
        let have_landed = self
            .wait_status(LANDED_STATE_TIMEOUT, |s, _| s.landed.is_some())
            .await?;
        if !have_landed {
            self.say(
                MavSeverity::MAV_SEVERITY_ERROR,
                "IRL: no landed state (EXTENDED_SYS_STATE)",
            );
            return Ok(Outcome::Aborted {
                reason: "no landed state (EXTENDED_SYS_STATE) from the vehicle".into(),
            });
        }
        // 5. Setpoint stream (level hover) and, optionally, take-off.
        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Hold));
        if cfg.mission.arm_and_takeoff {
            self.arm_and_takeoff(ap, (vs, vc)).await?;
        } else {
            let airborne = self
                .wait_status(
                    Duration::from_secs_f64(cfg.mission.takeoff_timeout_s),
                    |s, _| s.landed == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR),
                )
                .await?;
            if !airborne {
                return Ok(Outcome::Aborted {
                    reason: "vehicle on the ground and arm_and_takeoff is off".into(),
                });
            }
        }
        // 6. Offboard handshake.
        let need = cfg.mission.stream_before_offboard_s;
        let streamed = self
            .wait_status(Duration::from_secs(30), |s, _| {
                match (s.hold_since_us, s.last_state) {
                    (Some(t0), Some(st)) => (st.time_us.saturating_sub(t0)) as f64 * 1e-6 >= need,
                    _ => false,
                }
            })
            .await?;
        if !streamed {
            return Ok(Outcome::Aborted {
                reason: format!(
                    "setpoint stream did not run {need:.1} s (vehicle clock) within 30 s"
                ),
            });
        }
        let offboard = ap.offboard_custom_mode();
        let deadline = Instant::now() + Duration::from_secs_f64(cfg.mission.offboard_timeout_s);
        let mut accepted = false;
        while Instant::now() < deadline {
            let r = self
                .command(ap.set_mode_command((vs, vc), offboard), 1)
                .await?;
            match r {
                Some(MavResult::MAV_RESULT_ACCEPTED) => {
                    accepted = true;
                    break;
                }
                r => {
                    tracing::info!(result = ?r, "offboard refused, retrying");
                    self.next_event(Duration::from_millis(300)).await?;
                }
            }
        }
        if !accepted {
            return Ok(Outcome::Aborted {
                reason: format!("{} refused", ap.offboard_name()),
            });
        }
        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Fly));
        self.say(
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
        // Confirm by heartbeat.
        let in_mode = self
            .wait_status(Duration::from_secs(3), |_, hb| {
                hb.is_some_and(|h| ap.is_offboard(h))
            })
            .await?;
        if !in_mode {
            tracing::warn!("no heartbeat in offboard mode after ACK");
        }
        // 7. Fly.
        let duration = cfg.mission.duration_s;
        let hb_timeout = Duration::from_secs_f64(cfg.link.heartbeat_timeout_s);
        loop {
            if self.status.borrow().flight_time_s >= duration {
                self.say(
                    MavSeverity::MAV_SEVERITY_NOTICE,
                    "IRL: mission complete, hand back",
                );
                return Ok(Outcome::Completed);
            }
            match self.next_event(Duration::from_millis(50)).await? {
                Some(VehicleEvent::Heartbeat(hb)) => {
                    if !ap.is_offboard(&hb) {
                        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Stopped));
                        let t = Trigger::OffboardLost;
                        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
                        let _ = self
                            .cmds
                            .send(ControlCmd::Checkpoint("offboard_lost".into()));
                        return Err(Outcome::Failsafe {
                            trigger: t.name().into(),
                        });
                    }
                }
                _ => {
                    if self
                        .last_hb
                        .as_ref()
                        .is_some_and(|(t, _)| t.elapsed() > hb_timeout)
                    {
                        let _ = self.cmds.send(ControlCmd::Mode(ControlMode::Stopped));
                        let t = Trigger::VehicleLost;
                        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, t.statustext());
                        return Err(Outcome::Failsafe {
                            trigger: t.name().into(),
                        });
                    }
                }
            }
        }
    }
}
