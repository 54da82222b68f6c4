//! Pinning the vehicle's peer on a `udpin` link: the address its first
//! heartbeat came from (the one that chose the vehicle) is the only one
//! whose frames with the vehicle's ids are read, and the only one the
//! daemon sends to. Without it a stranger's datagram redirects our
//! setpoints, heartbeats and hand-back (replies went to whoever sent last)
//! and a spoofed HEARTBEAT ended the mission as `offboard_lost`. Pure: the
//! transport asks it, per frame.

use std::net::SocketAddr;

/// The pinned peer and what it refused; see the module docs.
#[derive(Debug, Default, Clone)]
pub struct PeerPin {
    vehicle: Option<(u8, u8)>,
    pinned: Option<SocketAddr>,
    /// Frames with the vehicle's ids from another address, dropped.
    pub foreign_peer: u64,
}

impl PeerPin {
    /// True when a frame from `from` with ids (`sysid`, `compid`) may be
    /// read; a frame with the vehicle's ids from another address than the
    /// pinned one is counted and refused. Frames from other ids pass (the
    /// pilot ignores and counts strangers itself).
    pub fn admit(&mut self, from: SocketAddr, sysid: u8, compid: u8) -> bool {
        match (self.vehicle, self.pinned) {
            (Some(v), Some(p)) if v == (sysid, compid) && from != p => {
                self.foreign_peer += 1;
                false
            }
            _ => true,
        }
    }

    /// Pins `from` as the vehicle (`ids`) once; later calls change nothing.
    pub fn pin(&mut self, ids: (u8, u8), from: SocketAddr) -> bool {
        if self.pinned.is_some() {
            return false;
        }
        self.vehicle = Some(ids);
        self.pinned = Some(from);
        true
    }

    /// The pinned address.
    pub fn pinned(&self) -> Option<SocketAddr> {
        self.pinned
    }

    /// Where to send: the pinned peer, else (before the vehicle is heard)
    /// whoever sent last.
    pub fn destination(&self, last_from: Option<SocketAddr>) -> Option<SocketAddr> {
        self.pinned.or(last_from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_with_the_vehicle_ids_come_only_from_the_pinned_peer() {
        let vehicle: SocketAddr = "127.0.0.1:14580".parse().unwrap();
        let stranger: SocketAddr = "127.0.0.1:40000".parse().unwrap();
        let mut p = PeerPin::default();
        // Before the pin: everything passes, replies go to the last sender.
        assert!(p.admit(stranger, 1, 1));
        assert_eq!(p.destination(Some(stranger)), Some(stranger));
        assert!(p.pin((1, 1), vehicle));
        assert!(!p.pin((1, 1), stranger), "pinned once");
        assert!(p.admit(vehicle, 1, 1));
        assert!(!p.admit(stranger, 1, 1), "spoofed vehicle ids");
        assert!(p.admit(stranger, 255, 190), "a GCS: the pilot decides");
        assert_eq!(p.foreign_peer, 1);
        assert_eq!(p.destination(Some(stranger)), Some(vehicle));
    }
}
