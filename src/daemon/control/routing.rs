//! Message routing: choosing the vehicle and dispatching its messages.

use std::time::Instant;

use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};

use crate::link::profile::Autopilot;
use crate::link::telemetry::char_array_str;
use crate::link::timesync_answer;

use crate::daemon::control::ControlTask;
use crate::daemon::messages::VehicleEvent;

impl ControlTask {
    /// Chooses the vehicle from the first autopilot heartbeat (or the
    /// configured system id).
    pub(super) fn accept_vehicle(&mut self, sysid: u8, compid: u8, hb: &HEARTBEAT_DATA) {
        if self.vehicle.is_some() {
            return;
        }
        let want = self.cfg.link.vehicle_sysid;
        if want != 0 && sysid != want {
            return;
        }
        if compid != self.cfg.link.vehicle_compid {
            return;
        }
        if let Some(ap) = Autopilot::detect(hb) {
            tracing::info!(sysid, compid, autopilot = ?ap, "vehicle found");
            self.vehicle = Some((sysid, compid, ap));
            self.st.vehicle = self.vehicle;
        }
    }

    pub(super) async fn on_message(
        &mut self,
        h: mavlink::MavHeader,
        m: MavMessage,
        t_recv: Instant,
    ) {
        // mavlink 0.21 carries the system id as u32: an id that does not fit
        // a byte is nobody we talk to (clamping it would make it 255, a GCS).
        let Ok(sysid) = u8::try_from(h.system_id) else {
            self.link
                .stats
                .wrong_sysid
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            return;
        };
        let compid = h.component_id;
        if let MavMessage::HEARTBEAT(hb) = &m {
            self.accept_vehicle(sysid, compid, hb);
        }
        let Some((vs, vc, profile)) = self.vehicle else {
            return;
        };
        if sysid != vs {
            self.link
                .stats
                .wrong_sysid
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            return;
        }
        // State and commands only from the autopilot component: a VIO or
        // mocap companion on the same system also sends ODOMETRY (to PX4).
        if compid != vc {
            return;
        }
        let gaps = self.seq.record(h.sequence);
        if gaps > 0 {
            self.link
                .stats
                .sequence_gaps
                .fetch_add(gaps, std::sync::atomic::Ordering::Relaxed);
        }
        match m {
            MavMessage::ODOMETRY(o) => self.on_odometry(&o, profile, (vs, vc), t_recv).await,
            MavMessage::HIGHRES_IMU(i) => self.assembler.on_highres_imu(&i),
            MavMessage::EXTENDED_SYS_STATE(e) => {
                self.assembler.on_extended_sys_state(&e);
                self.st.landed = Some(e.landed_state);
            }
            MavMessage::TIMESYNC(t) => {
                let now_ns = self.wall0.elapsed().as_nanos() as i64 + 1;
                if let Some(a) = timesync_answer(&t, now_ns, (vs, vc)) {
                    self.link.send(vs, &a).await;
                }
            }
            MavMessage::HEARTBEAT(hb) => {
                let _ = self.events.send(VehicleEvent::Heartbeat(hb));
            }
            MavMessage::COMMAND_ACK(a) => {
                let _ = self.events.send(VehicleEvent::Ack(a));
            }
            MavMessage::PARAM_VALUE(p) => {
                let _ = self.events.send(VehicleEvent::Param(p));
            }
            MavMessage::STATUSTEXT(s) => {
                tracing::info!(text = %char_array_str(&s.text[..]), "vehicle says");
            }
            _ => {}
        }
    }
}
