//! One MAVLink connection with the daemon's identity, and its counters.
//!
//! Every transport the `mavlink` crate knows is accepted (`udpin:`, `udpout:`,
//! `tcpin:`, `tcpout:`, `serial:PORT:BAUD`). The crate drops frames whose CRC
//! does not match inside its decoder; what reaches us is counted: frames
//! that decode to no message of the dialect here, frames from other systems
//! and sequence gaps in the pilot (`crate::pilot::vehicle`). With
//! `link.signing`, every frame sent is signed and every frame received is
//! checked first; refused frames are counted and never reach the pilot.

use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::SystemTime;

use mavlink::dialects::common::MavMessage;
use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, MavHeader, Message};
use serde::{Deserialize, Serialize};

use crate::link::signing::{self, SecretKey, SigningClock, Verdict, Verifier};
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
    /// Unsigned frames refused (signing on, `allow_unsigned` off).
    pub unsigned_refused: AtomicU64,
    /// Frames with a wrong signature or a replayed timestamp, refused.
    pub bad_signature: AtomicU64,
    /// Unsigned frames accepted (signing on, `allow_unsigned` on).
    pub unsigned_accepted: AtomicU64,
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
    /// Unsigned frames refused (signing on).
    #[serde(default)]
    pub unsigned_refused: u64,
    /// Wrongly signed or replayed frames refused (signing on).
    #[serde(default)]
    pub bad_signature: u64,
    /// Unsigned frames accepted (signing on, `allow_unsigned`).
    #[serde(default)]
    pub unsigned_accepted: u64,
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
            unsigned_refused: self.unsigned_refused.load(Ordering::Relaxed),
            bad_signature: self.bad_signature.load(Ordering::Relaxed),
            unsigned_accepted: self.unsigned_accepted.load(Ordering::Relaxed),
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
    signing: Option<Arc<LinkSigning>>,
}

/// Signing on one link: the key, link id and shared clock for what the
/// daemon sends, the check (with its replay state) for what arrives, and
/// the link's own sequence numbers (signed frames are encoded here, not by
/// the connection).
pub struct LinkSigning {
    key: SecretKey,
    link_id: u8,
    clock: Arc<SigningClock>,
    verifier: Verifier,
    sequence: AtomicU8,
}

impl LinkSigning {
    /// Signing with `key` as link `link_id`; `allow_unsigned` lets
    /// unsigned frames through (counted).
    pub fn new(
        key: SecretKey,
        link_id: u8,
        clock: Arc<SigningClock>,
        allow_unsigned: bool,
    ) -> Self {
        Self {
            verifier: Verifier::new(&key, allow_unsigned),
            key,
            link_id,
            clock,
            sequence: AtomicU8::new(0),
        }
    }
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
    /// A frame not acted on (counted): it did not decode, or the
    /// signature check refused it; keep reading.
    Malformed,
}

impl Link {
    /// Opens a link (any URL the `mavlink` crate takes), unsigned.
    pub async fn open(url: &str) -> Result<Self, LinkError> {
        Self::open_with(url, None).await
    }

    /// Opens a link that signs and checks every frame when `signing` is given.
    pub async fn open_with(url: &str, signing: Option<LinkSigning>) -> Result<Self, LinkError> {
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
            signing: signing.map(Arc::new),
        })
    }

    /// The URL this link was opened with.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Receives the next frame. Parse failures are counted and reported as
    /// [`Received::Malformed`]; transport failures end the link.
    pub async fn recv(&self) -> Result<Received, LinkError> {
        if let Some(s) = &self.signing {
            return match self.conn.recv_raw().await {
                Ok(raw) => Ok(self.checked(s, &raw)),
                Err(e) => self.read_error(e),
            };
        }
        match self.conn.try_recv().await {
            Ok((h, m)) => {
                self.stats.received.fetch_add(1, Ordering::Relaxed);
                Ok(Received::Message(h, m))
            }
            Err(e) => self.read_error(e),
        }
    }

    /// A raw frame through the signature check, then decoded.
    fn checked(&self, s: &LinkSigning, raw: &MAVLinkMessageRaw) -> Received {
        let verdict = s.verifier.check(raw);
        let counter = match verdict {
            Verdict::Signed => None,
            Verdict::UnsignedAccepted => Some(&self.stats.unsigned_accepted),
            Verdict::UnsignedRefused => Some(&self.stats.unsigned_refused),
            Verdict::BadSignature => Some(&self.stats.bad_signature),
        };
        if let Some(c) = counter {
            c.fetch_add(1, Ordering::Relaxed);
        }
        if !verdict.accepted() {
            return Received::Malformed;
        }
        let header = MavHeader {
            system_id: raw.system_id(),
            component_id: raw.component_id(),
            sequence: raw.sequence(),
        };
        match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
            Ok(m) => {
                self.stats.received.fetch_add(1, Ordering::Relaxed);
                Received::Message(header, m)
            }
            Err(_) => {
                self.stats.malformed.fetch_add(1, Ordering::Relaxed);
                Received::Malformed
            }
        }
    }

    /// What a read error means: counted and skipped, or the link's end.
    fn read_error(&self, e: mavlink::error::MessageReadError) -> Result<Received, LinkError> {
        match e {
            mavlink::error::MessageReadError::Parse(_) => {
                self.stats.malformed.fetch_add(1, Ordering::Relaxed);
                Ok(Received::Malformed)
            }
            mavlink::error::MessageReadError::Io(e) => match e.kind() {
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
        let mut header = MavHeader {
            system_id: sysid as u32,
            component_id: telemetry::COMPANION_COMPONENT_ID,
            sequence: 0,
        };
        let sent = match &self.signing {
            Some(s) => {
                header.sequence = s.sequence.fetch_add(1, Ordering::Relaxed);
                let t = s.clock.next(signing::ticks_at(SystemTime::now()));
                let raw = signing::sign(header, msg, &s.key, s.link_id, t);
                self.conn.send_raw(&MAVLinkMessageRaw::V2(raw)).await
            }
            None => self.conn.send(&header, msg).await,
        };
        match sent {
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
