//! MAVLink as the daemon speaks it, pure encoding and decoding (no sockets:
//! those are the shell's, `crate::daemon::connection`): autopilot profiles,
//! state assembly, setpoints, outgoing telemetry, sequence gaps, TIMESYNC.

pub mod pin;
pub mod profile;
pub mod setpoint;
pub mod state;
pub mod telemetry;

use mavlink::dialects::common::{MavMessage, TIMESYNC_DATA};

pub use profile::{Autopilot, HandBack};

pub use crate::config::{check_url, LinkConfig};

/// Tracks the autopilot's sequence numbers to count missing frames.
#[derive(Debug, Default, Clone, Copy)]
pub struct SequenceTracker {
    last: Option<u8>,
}

impl SequenceTracker {
    /// Records a sequence number; returns how many frames were skipped.
    pub fn record(&mut self, seq: u8) -> u64 {
        let gap = match self.last {
            Some(last) => seq.wrapping_sub(last).wrapping_sub(1) as u64,
            None => 0,
        };
        self.last = Some(seq);
        // A duplicate or reordered frame shows as a gap of ~255: not a loss.
        if gap > 128 {
            0
        } else {
            gap
        }
    }
}

/// The answer to a TIMESYNC request (tc1 == 0), or `None` for a response.
/// `now_ns` is the daemon's own monotonic clock.
pub fn timesync_answer(req: &TIMESYNC_DATA, now_ns: i64, from: (u8, u8)) -> Option<MavMessage> {
    if req.tc1 != 0 {
        return None;
    }
    Some(MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: now_ns,
        ts1: req.ts1,
        target_system: from.0,
        target_component: from.1,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_are_checked_with_a_reason() {
        for ok in [
            "udpin:0.0.0.0:14540",
            "udpout:127.0.0.1:0",
            "tcpout:10.0.0.2:5760",
            "tcpin:0.0.0.0:5760",
            "serial:/dev/ttyAMA0:921600",
        ] {
            assert!(check_url(ok).is_ok(), "{ok}");
        }
        for bad in [
            "udp:1.2.3.4:5",
            "udpin:0.0.0.0",
            "udpin:0.0.0.0:99999",
            "serial:/dev/x",
            "14540",
        ] {
            assert!(check_url(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn sequence_gaps_count_losses_not_duplicates() {
        let mut s = SequenceTracker::default();
        assert_eq!(s.record(250), 0);
        assert_eq!(s.record(251), 0);
        assert_eq!(s.record(254), 2);
        assert_eq!(s.record(1), 2); // wraps: 255, 0 missing
        assert_eq!(s.record(1), 0); // duplicate
    }

    #[test]
    fn timesync_answers_requests_only() {
        let req = TIMESYNC_DATA {
            tc1: 0,
            ts1: 42,
            target_system: 0,
            target_component: 0,
        };
        let Some(MavMessage::TIMESYNC(a)) = timesync_answer(&req, 1000, (1, 1)) else {
            panic!()
        };
        assert_eq!((a.tc1, a.ts1, a.target_system), (1000, 42, 1));
        let resp = TIMESYNC_DATA { tc1: 5, ..req };
        assert!(timesync_answer(&resp, 1000, (1, 1)).is_none());
    }
}
