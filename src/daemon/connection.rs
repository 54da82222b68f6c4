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

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use mavlink::dialects::common::MavMessage;
use mavlink::{AsyncMavConnection, MavHeader};
use serde::{Deserialize, Serialize};

use crate::link::pin::PeerPin;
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
        match conn.try_recv().await {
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
            let mut malformed = false;
            loop {
                match reader.read_any_message::<MavMessage>() {
                    Ok((h, m)) => frames.push((h, m, from)),
                    Err(mavlink::error::MessageReadError::Parse(_)) => malformed = true,
                    Err(mavlink::error::MessageReadError::Io(_)) => break,
                }
            }
            if malformed {
                self.stats.malformed.fetch_add(1, Ordering::Relaxed);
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
            Transport::Mav(c) => c.send(&header, msg).await.map(|_| ()),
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
                        match mavlink::write_v2_msg(&mut b, header, msg) {
                            Ok(_) => u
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
