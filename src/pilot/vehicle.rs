//! Which system is the vehicle, and which of the link's traffic is its
//! autopilot's: the first autopilot heartbeat (or the configured system id)
//! chooses it; frames from other systems are counted and ignored, and so
//! is anything from another component of the vehicle (a VIO or mocap
//! companion on the same system also sends ODOMETRY, to PX4).

use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;

use crate::config::LinkConfig;
use crate::link::profile::Autopilot;
use crate::link::SequenceTracker;

/// The vehicle: (system id, component id, autopilot).
pub type VehicleId = (u8, u8, Autopilot);

/// The vehicle filter and its counters.
#[derive(Debug)]
pub struct Vehicle {
    want_sysid: u8,
    want_compid: u8,
    id: Option<VehicleId>,
    seq: SequenceTracker,
    /// Frames from other systems, ignored.
    pub wrong_sysid: u64,
    /// Frames missing from the autopilot's sequence (lost, or dropped for CRC), net of late arrivals.
    pub sequence_gaps: u64,
}

impl Vehicle {
    /// A filter for the `link:` section's `vehicle_sysid` / `vehicle_compid`.
    pub fn new(cfg: &LinkConfig) -> Self {
        Self {
            want_sysid: cfg.vehicle_sysid,
            want_compid: cfg.vehicle_compid,
            id: None,
            seq: SequenceTracker::default(),
            wrong_sysid: 0,
            sequence_gaps: 0,
        }
    }

    /// The vehicle, once found.
    pub fn id(&self) -> Option<VehicleId> {
        self.id
    }

    /// The vehicle when this frame is its autopilot's (choosing the vehicle
    /// on its first heartbeat), `None` when it is not ours to read.
    pub fn route(&mut self, h: &MavHeader, m: &MavMessage) -> Option<VehicleId> {
        // mavlink 0.21 carries the system id as u32: an id that does not fit
        // a byte is nobody we talk to (clamping it would make it 255, a GCS).
        let Ok(sysid) = u8::try_from(h.system_id) else {
            self.wrong_sysid += 1;
            return None;
        };
        if self.id.is_none() {
            if let MavMessage::HEARTBEAT(hb) = m {
                let wanted = (self.want_sysid == 0 || sysid == self.want_sysid)
                    && h.component_id == self.want_compid;
                if let Some(ap) = Autopilot::detect(hb).filter(|_| wanted) {
                    tracing::info!(sysid, compid = h.component_id, autopilot = ?ap, "vehicle found");
                    self.id = Some((sysid, h.component_id, ap));
                }
            }
        }
        let id = self.id?;
        if sysid != id.0 {
            self.wrong_sysid += 1;
            return None;
        }
        if h.component_id != id.1 {
            return None;
        }
        self.sequence_gaps = self
            .sequence_gaps
            .saturating_add_signed(self.seq.record(h.sequence));
        Some(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavAutopilot, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};

    fn hb(autopilot: MavAutopilot) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn header(sys: u32, comp: u8, seq: u8) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: comp,
            sequence: seq,
        }
    }

    #[test]
    fn the_first_autopilot_heartbeat_chooses_and_others_are_counted() {
        let mut v = Vehicle::new(&LinkConfig::default());
        // A GCS heartbeat chooses nothing.
        assert!(v
            .route(
                &header(255, 190, 0),
                &hb(MavAutopilot::MAV_AUTOPILOT_INVALID)
            )
            .is_none());
        let px4 = hb(MavAutopilot::MAV_AUTOPILOT_PX4);
        assert_eq!(
            v.route(&header(1, 1, 0), &px4),
            Some((1, 1, Autopilot::Px4))
        );
        assert!(v.route(&header(2, 1, 1), &px4).is_none());
        assert!(v.route(&header(300, 1, 1), &px4).is_none());
        assert_eq!(v.wrong_sysid, 2);
        // Another component of the vehicle: not read, not counted as a stranger.
        assert!(v.route(&header(1, 197, 1), &px4).is_none());
        assert_eq!(v.wrong_sysid, 2);
        // Frames 1..=3 missing.
        assert!(v.route(&header(1, 1, 4), &px4).is_some());
        assert_eq!(v.sequence_gaps, 3);
    }

    #[test]
    fn a_configured_system_id_is_waited_for() {
        let cfg = LinkConfig {
            vehicle_sysid: 3,
            ..LinkConfig::default()
        };
        let mut v = Vehicle::new(&cfg);
        let ap = hb(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert!(v.route(&header(1, 1, 0), &ap).is_none());
        assert_eq!(
            v.route(&header(3, 1, 0), &ap),
            Some((3, 1, Autopilot::Ardupilot))
        );
    }
}
