//! MAVLink as the daemon speaks it, pure encoding and decoding (no sockets:
//! those are the shell's, `crate::daemon::connection`): autopilot profiles,
//! state assembly, setpoints, outgoing telemetry, sequence gaps, TIMESYNC.

pub mod origin;
pub mod pin;
pub mod profile;
pub mod setpoint;
pub mod setpoint_in;
pub mod signing;
pub mod state;
pub mod telemetry;

use mavlink::dialects::common::{MavMessage, TIMESYNC_DATA};

pub use profile::{Autopilot, HandBack};

pub use crate::config::{check_url, LinkConfig};

/// Tracks the autopilot's sequence numbers to count missing frames on a
/// link that may reorder and duplicate them: a frame that arrives late
/// (behind the highest seen) was counted missing when its successor came,
/// and is taken back; a second copy counts nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct SequenceTracker {
    highest: Option<u8>,
    /// Bit i: frame `highest - i` arrived (the last 128).
    seen: u128,
}

impl SequenceTracker {
    /// Records a sequence number; returns the change in the count of
    /// missing frames (+n: n skipped, -1: a late one arrived, 0 otherwise).
    pub fn record(&mut self, seq: u8) -> i64 {
        let Some(highest) = self.highest else {
            self.highest = Some(seq);
            self.seen = 1;
            return 0;
        };
        let ahead = seq.wrapping_sub(highest);
        if ahead == 0 {
            return 0;
        }
        if ahead < 128 {
            self.seen = (self.seen << ahead) | 1;
            self.highest = Some(seq);
            return ahead as i64 - 1;
        }
        let behind = highest.wrapping_sub(seq) as u32;
        let bit = 1u128 << behind.min(127);
        if behind < 128 && self.seen & bit == 0 {
            self.seen |= bit;
            -1
        } else {
            0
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
    fn sequence_gaps_count_losses_not_duplicates_or_late_frames() {
        let mut s = SequenceTracker::default();
        assert_eq!(s.record(250), 0);
        assert_eq!(s.record(251), 0);
        assert_eq!(s.record(254), 2);
        assert_eq!(s.record(1), 2); // wraps: 255, 0 missing
        assert_eq!(s.record(1), 0); // duplicate
        assert_eq!(s.record(0), -1); // late: it was not lost after all
        assert_eq!(s.record(0), 0); // and its copy counts nothing
        assert_eq!(s.record(251), 0); // an old duplicate
                                      // A reordering link loses nothing: net zero over a shuffled run.
        let mut t = SequenceTracker::default();
        let order = [0u8, 2, 1, 3, 5, 4, 4, 6, 9, 7, 8, 10];
        assert_eq!(order.iter().map(|&q| t.record(q)).sum::<i64>(), 0);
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
