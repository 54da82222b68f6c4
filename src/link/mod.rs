//! MAVLink shell: connections, identity, autopilot profiles, stream rates,
//! state assembly and outgoing telemetry.
//!
//! Every transport the `mavlink` crate knows is accepted (`udpin:`, `udpout:`,
//! `tcpin:`, `tcpout:`, `serial:PORT:BAUD`). The crate drops frames whose CRC
//! does not match inside its decoder; what reaches us is counted here: frames
//! from other systems, frames that decode to no message of the dialect, and
//! sequence gaps (lost or corrupted frames) of the vehicle's autopilot.

pub mod profile;
pub mod rate;
pub mod setpoint;
pub mod state;
pub mod telemetry;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mavlink::dialects::common::{MavMessage, TIMESYNC_DATA};
use mavlink::{AsyncMavConnection, MavHeader};
use serde::{Deserialize, Serialize};

pub use profile::{Autopilot, HandBack};

pub use crate::config::{check_url, LinkConfig};

/// The async connection type used for every link.
pub type Connection = mavlink::AsyncConnection<MavMessage>;

/// Counters of what arrived on a link, readable from any task.
#[derive(Debug, Default)]
pub struct LinkStats {
    /// Frames decoded into a dialect message.
    pub received: AtomicU64,
    /// Frames with a valid CRC that the dialect could not decode (bad enum, size...).
    pub malformed: AtomicU64,
    /// Messages from a system id other than the vehicle's, ignored.
    pub wrong_sysid: AtomicU64,
    /// Frames missing from the autopilot's sequence (lost or dropped for CRC).
    pub sequence_gaps: AtomicU64,
    /// Messages sent.
    pub sent: AtomicU64,
    /// Send errors.
    pub send_errors: AtomicU64,
}

/// A snapshot of [`LinkStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkCounts {
    /// Frames decoded into a dialect message.
    pub received: u64,
    /// Frames with a valid CRC that did not decode.
    pub malformed: u64,
    /// Messages from other system ids, ignored.
    pub wrong_sysid: u64,
    /// Frames missing from the autopilot's sequence.
    pub sequence_gaps: u64,
    /// Messages sent.
    pub sent: u64,
    /// Send errors.
    pub send_errors: u64,
}

impl LinkStats {
    /// Current values.
    pub fn snapshot(&self) -> LinkCounts {
        LinkCounts {
            received: self.received.load(Ordering::Relaxed),
            malformed: self.malformed.load(Ordering::Relaxed),
            wrong_sysid: self.wrong_sysid.load(Ordering::Relaxed),
            sequence_gaps: self.sequence_gaps.load(Ordering::Relaxed),
            sent: self.sent.load(Ordering::Relaxed),
            send_errors: self.send_errors.load(Ordering::Relaxed),
        }
    }
}

/// One MAVLink endpoint with the daemon's identity.
#[derive(Clone)]
pub struct Link {
    conn: Arc<Connection>,
    /// What arrived and left on this link.
    pub stats: Arc<LinkStats>,
    url: String,
}

/// Errors opening or using a link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The URL could not be opened.
    #[error("cannot open MAVLink link `{url}`: {source}")]
    Open {
        /// The URL.
        url: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The transport closed or failed for good (TCP peer gone, serial unplugged).
    #[error("MAVLink link `{url}` failed: {reason}")]
    Closed {
        /// The URL.
        url: String,
        /// Why.
        reason: String,
    },
}

/// What a receive produced. Not boxed: one message at a time moves
/// through the control path and a heap allocation per frame would cost more.
#[allow(clippy::large_enum_variant)]
pub enum Received {
    /// A decoded message.
    Message(MavHeader, MavMessage),
    /// A frame that did not decode (counted); keep reading.
    Malformed,
}

impl Link {
    /// Opens a link (any URL the `mavlink` crate takes).
    pub async fn open(url: &str) -> Result<Self, LinkError> {
        check_url(url).map_err(|r| LinkError::Open {
            url: url.into(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, r),
        })?;
        let conn = mavlink::connect_async::<MavMessage>(url)
            .await
            .map_err(|source| LinkError::Open {
                url: url.into(),
                source,
            })?;
        Ok(Self {
            conn: Arc::new(conn),
            stats: Arc::new(LinkStats::default()),
            url: url.into(),
        })
    }

    /// The URL this link was opened with.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Receives the next frame. Parse failures are counted and reported as
    /// [`Received::Malformed`]; transport failures end the link.
    pub async fn recv(&self) -> Result<Received, LinkError> {
        match self.conn.try_recv().await {
            Ok((h, m)) => {
                self.stats.received.fetch_add(1, Ordering::Relaxed);
                Ok(Received::Message(h, m))
            }
            Err(mavlink::error::MessageReadError::Parse(_)) => {
                self.stats.malformed.fetch_add(1, Ordering::Relaxed);
                Ok(Received::Malformed)
            }
            Err(mavlink::error::MessageReadError::Io(e)) => match e.kind() {
                // UDP reports ICMP "port unreachable" on the next read; a peer
                // that is not up yet is not a reason to stop.
                std::io::ErrorKind::ConnectionRefused
                | std::io::ErrorKind::ConnectionReset
                | std::io::ErrorKind::Interrupted
                | std::io::ErrorKind::WouldBlock
                    if self.url.starts_with("udp") =>
                {
                    Ok(Received::Malformed)
                }
                _ => Err(LinkError::Closed {
                    url: self.url.clone(),
                    reason: e.to_string(),
                }),
            },
        }
    }

    /// Sends one message as (sysid, component 191). Errors are counted and
    /// logged, never fatal: a telemetry send must not stop the control loop.
    pub async fn send(&self, sysid: u8, msg: &MavMessage) -> bool {
        let header = MavHeader {
            system_id: sysid as u32,
            component_id: telemetry::COMPANION_COMPONENT_ID,
            sequence: 0,
        };
        match self.conn.send(&header, msg).await {
            Ok(_) => {
                self.stats.sent.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(e) => {
                self.stats.send_errors.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(url = %self.url, error = %e, "send failed");
                false
            }
        }
    }
}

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
