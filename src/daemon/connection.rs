//! One MAVLink connection with the daemon's identity, and its counters.
//!
//! Every transport the `mavlink` crate knows is accepted (`udpin:`, `udpout:`,
//! `tcpin:`, `tcpout:`, `serial:PORT:BAUD`). The crate drops frames whose CRC
//! does not match inside its decoder; what reaches us is counted: frames
//! that decode to no message of the dialect here, frames from other systems
//! and sequence gaps in the pilot (`crate::pilot::vehicle`).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mavlink::dialects::common::MavMessage;
use mavlink::{AsyncMavConnection, MavHeader};
use serde::{Deserialize, Serialize};

use crate::link::{check_url, telemetry};

/// The async connection type used for every link.
pub type Connection = mavlink::AsyncConnection<MavMessage>;

/// Counters of what arrived on a link, readable from any task.
#[derive(Debug, Default)]
pub struct LinkStats {
    /// Frames decoded into a dialect message.
    pub received: AtomicU64,
    /// Frames with a valid CRC that the dialect could not decode (bad enum, size...).
    pub malformed: AtomicU64,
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
            // Counted by the pilot, which knows the vehicle.
            wrong_sysid: 0,
            sequence_gaps: 0,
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
