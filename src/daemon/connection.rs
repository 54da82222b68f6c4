//! One MAVLink connection with the daemon's identity, and its counters.
//!
//! Every transport the `mavlink` crate knows is accepted (`udpin:`, `udpout:`,
//! `tcpin:`, `tcpout:`, `serial:PORT:BAUD`). The crate drops frames whose CRC
//! does not match inside its decoder; what reaches us is counted: frames
//! that decode to no message of the dialect here, frames from other systems
//! and sequence gaps in the pilot (`crate::pilot::vehicle`).
//!
//! `udpin:` is our own socket (the crate's replies go to whoever sent
//! last): the vehicle's peer is pinned to the address of its first
//! heartbeat ([`Link::pin_vehicle`], `crate::link::pin`), frames with its
//! ids from other addresses are dropped and counted, and everything is sent
//! to the pinned peer only.
//!
//! With `link.signing`, every frame sent is signed and every frame received
//! is checked first; refused frames are counted and never reach the pilot.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use mavlink::dialects::common::MavMessage;
use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, MavHeader, Message};
use serde::{Deserialize, Serialize};

use crate::link::pin::PeerPin;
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
    /// Frames with the vehicle's ids from another address than its pinned
    /// one (`udpin`), dropped.
    pub foreign_peer: AtomicU64,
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
    /// Frames with the vehicle's ids from another address (`udpin`), dropped.
    pub foreign_peer: u64,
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
            foreign_peer: self.foreign_peer.load(Ordering::Relaxed),
            unsigned_refused: self.unsigned_refused.load(Ordering::Relaxed),
            bad_signature: self.bad_signature.load(Ordering::Relaxed),
            unsigned_accepted: self.unsigned_accepted.load(Ordering::Relaxed),
        }
    }
}

/// One MAVLink endpoint with the daemon's identity.
#[derive(Clone)]
pub struct Link {
    conn: Transport,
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

    /// `msg` as a signed frame with the next timestamp.
    fn sign(&self, header: MavHeader, msg: &MavMessage) -> mavlink::MAVLinkV2MessageRaw {
        let t = self.clock.next(signing::ticks_at(SystemTime::now()));
        signing::sign(header, msg, &self.key, self.link_id, t)
    }
}

#[derive(Clone)]
enum Transport {
    Mav(Arc<Connection>),
    UdpIn(Arc<UdpIn>),
}

/// A `udpin` socket with the vehicle's peer pinned.
struct UdpIn {
    sock: tokio::net::UdpSocket,
    st: Mutex<UdpInState>,
}

#[derive(Default)]
struct UdpInState {
    /// Frames of the last datagram not yet handed out.
    pending: VecDeque<(MavHeader, MavMessage, SocketAddr)>,
    /// Where the last frame handed out came from.
    last_from: Option<SocketAddr>,
    /// The ids of the last frame handed out.
    last_ids: Option<(u8, u8)>,
    pin: PeerPin,
    seq: u8,
}

/// The largest datagram read (a UDP payload over Ethernet is <= 1472 bytes;
/// a router may pack several frames).
const DATAGRAM_MAX: usize = 8192;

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
        Self::open_with(url, None).await
    }

    /// Opens a link that signs and checks every frame when `signing` is given.
    pub async fn open_with(url: &str, signing: Option<LinkSigning>) -> Result<Self, LinkError> {
        check_url(url).map_err(|r| LinkError::Open {
            url: url.into(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, r),
        })?;
        let open_err = |source| LinkError::Open {
            url: url.into(),
            source,
        };
        let conn = if let Some(addr) = url.strip_prefix("udpin:") {
            let sock = tokio::net::UdpSocket::bind(addr).await.map_err(open_err)?;
            Transport::UdpIn(Arc::new(UdpIn {
                sock,
                st: Mutex::new(UdpInState::default()),
            }))
        } else {
            let c = mavlink::connect_async::<MavMessage>(url)
                .await
                .map_err(open_err)?;
            Transport::Mav(Arc::new(c))
        };
        Ok(Self {
            conn,
            stats: Arc::new(LinkStats::default()),
            url: url.into(),
            signing: signing.map(Arc::new),
        })
    }

    /// The URL this link was opened with.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The local address of a `udpin` link (tests bind port 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.conn {
            Transport::UdpIn(u) => u.sock.local_addr().ok(),
            Transport::Mav(_) => None,
        }
    }

    /// Pins the vehicle's peer (`udpin`) to where the last frame came from,
    /// when that frame had the vehicle's `ids`; call once the pilot has
    /// chosen the vehicle (on its first heartbeat). True once pinned.
    pub fn pin_vehicle(&self, ids: (u8, u8)) -> bool {
        let Transport::UdpIn(u) = &self.conn else {
            return true;
        };
        let mut st = u.st.lock().expect("link state");
        if st.pin.pinned().is_some() {
            return true;
        }
        match (st.last_ids, st.last_from) {
            (Some(last), Some(from)) if last == ids => {
                st.pin.pin(ids, from);
                tracing::info!(peer = %from, "vehicle peer pinned");
                true
            }
            _ => false,
        }
    }

    /// True when the last frame came from the pinned vehicle peer (`udpin`;
    /// always on the other transports, which have one peer).
    pub fn last_from_vehicle_peer(&self) -> bool {
        match &self.conn {
            Transport::Mav(_) => true,
            Transport::UdpIn(u) => {
                let st = u.st.lock().expect("link state");
                st.pin.pinned().is_some() && st.pin.pinned() == st.last_from
            }
        }
    }

    /// Receives the next frame. Parse failures are counted and reported as
    /// [`Received::Malformed`]; transport failures end the link.
    pub async fn recv(&self) -> Result<Received, LinkError> {
        let conn = match &self.conn {
            Transport::Mav(c) => c,
            Transport::UdpIn(u) => return self.recv_udpin(u).await,
        };
        if let Some(s) = &self.signing {
            return match conn.recv_raw().await {
                Ok(raw) => Ok(match self.checked(s, &raw) {
                    Some((h, m)) => {
                        self.stats.received.fetch_add(1, Ordering::Relaxed);
                        Received::Message(h, m)
                    }
                    None => Received::Malformed,
                }),
                Err(e) => self.read_error(e),
            };
        }
        match conn.try_recv().await {
            Ok((h, m)) => {
                self.stats.received.fetch_add(1, Ordering::Relaxed);
                Ok(Received::Message(h, m))
            }
            Err(e) => self.read_error(e),
        }
    }

    /// A raw frame through the signature check, then decoded; `None` when
    /// refused or undecodable (counted).
    fn checked(&self, s: &LinkSigning, raw: &MAVLinkMessageRaw) -> Option<(MavHeader, MavMessage)> {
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
            return None;
        }
        let header = MavHeader {
            system_id: raw.system_id(),
            component_id: raw.component_id(),
            sequence: raw.sequence(),
        };
        match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
            Ok(m) => Some((header, m)),
            Err(_) => {
                self.stats.malformed.fetch_add(1, Ordering::Relaxed);
                None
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

    /// The next frame of a pinned `udpin` link: a datagram is read whole
    /// and its frames handed out one at a time; a frame with the vehicle's
    /// ids from another address than the pinned one is dropped and counted.
    async fn recv_udpin(&self, u: &UdpIn) -> Result<Received, LinkError> {
        loop {
            {
                let mut st = u.st.lock().expect("link state");
                while let Some((h, m, from)) = st.pending.pop_front() {
                    let Ok(sys) = u8::try_from(h.system_id) else {
                        // Not a system id anyone has: the pilot counts it.
                        st.last_ids = None;
                        st.last_from = Some(from);
                        return Ok(Received::Message(h, m));
                    };
                    if !st.pin.admit(from, sys, h.component_id) {
                        self.stats.foreign_peer.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    st.last_ids = Some((sys, h.component_id));
                    st.last_from = Some(from);
                    self.stats.received.fetch_add(1, Ordering::Relaxed);
                    return Ok(Received::Message(h, m));
                }
            }
            let mut buf = [0u8; DATAGRAM_MAX];
            let (n, from) = match u.sock.recv_from(&mut buf).await {
                Ok(r) => r,
                Err(e) => match e.kind() {
                    std::io::ErrorKind::ConnectionRefused
                    | std::io::ErrorKind::ConnectionReset
                    | std::io::ErrorKind::Interrupted
                    | std::io::ErrorKind::WouldBlock => return Ok(Received::Malformed),
                    _ => {
                        return Err(LinkError::Closed {
                            url: self.url.clone(),
                            reason: e.to_string(),
                        })
                    }
                },
            };
            let mut reader = mavlink::MavlinkReader::new(&buf[..n]);
            let mut frames = Vec::new();
            let mut malformed = 0;
            loop {
                let next = match &self.signing {
                    Some(s) => reader
                        .read_any_raw_message::<MavMessage>()
                        .map(|raw| self.checked(s, &raw)),
                    None => reader.read_any_message::<MavMessage>().map(Some),
                };
                match next {
                    Ok(Some((h, m))) => frames.push((h, m, from)),
                    Ok(None) => {} // refused by the signature check (counted)
                    Err(mavlink::error::MessageReadError::Parse(_)) => malformed += 1,
                    Err(mavlink::error::MessageReadError::Io(_)) => break,
                }
            }
            if malformed > 0 {
                self.stats.malformed.fetch_add(malformed, Ordering::Relaxed);
            }
            if frames.is_empty() {
                return Ok(Received::Malformed);
            }
            u.st.lock().expect("link state").pending.extend(frames);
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
        let sent = match &self.conn {
            Transport::Mav(c) => match &self.signing {
                Some(s) => {
                    header.sequence = s.sequence.fetch_add(1, Ordering::Relaxed);
                    let raw = s.sign(header, msg);
                    c.send_raw(&MAVLinkMessageRaw::V2(raw)).await.map(|_| ())
                }
                None => c.send(&header, msg).await.map(|_| ()),
            },
            Transport::UdpIn(u) => {
                let dest = {
                    let mut st = u.st.lock().expect("link state");
                    st.seq = st.seq.wrapping_add(1);
                    header.sequence = st.seq;
                    st.pin.destination(st.last_from)
                };
                match dest {
                    // No peer yet: nobody to send to (as the crate's udpin).
                    None => Err(mavlink::error::MessageWriteError::Io(std::io::Error::new(
                        std::io::ErrorKind::NotConnected,
                        "no peer yet",
                    ))),
                    Some(to) => {
                        let mut b = Vec::with_capacity(300);
                        let encoded = match &self.signing {
                            Some(s) => {
                                b.extend_from_slice(s.sign(header, msg).raw_bytes());
                                Ok(())
                            }
                            None => mavlink::write_v2_msg(&mut b, header, msg).map(|_| ()),
                        };
                        match encoded {
                            Ok(()) => u
                                .sock
                                .send_to(&b, to)
                                .await
                                .map(|_| ())
                                .map_err(mavlink::error::MessageWriteError::Io),
                            Err(e) => Err(e),
                        }
                    }
                }
            }
        };
        match sent {
            Ok(()) => {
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
