//! The monitor's end of the ground-station link. A `udpin` socket hears
//! every daemon that sends to it (each from its own address, or all through
//! one router) and answers each system at the address it last spoke from;
//! any other URL is one peer through the `mavlink` crate. With a key, the
//! commands are signed and frames that fail the check are refused.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use mavlink::dialects::common::MavMessage;
use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, MavHeader, Message};

use crate::link::signing::{self, SecretKey, SigningClock, Verifier};

/// The monitor's identity on the link: a ground station
/// (MAV_COMP_ID_MISSIONPLANNER of system 255), as QGroundControl.
pub const MONITOR_SYSTEM_ID: u8 = 255;
/// Component id of the monitor.
pub const MONITOR_COMPONENT_ID: u8 = 190;
/// Link id in the monitor's signatures.
pub const MONITOR_LINK_ID: u8 = 3;

/// What one receive produced. Not boxed: frames go one at a time through
/// a channel and a heap allocation each would be all the work there is.
#[allow(clippy::large_enum_variant)]
pub enum Frame {
    /// A decoded frame and its size on the wire.
    Message(MavHeader, MavMessage, usize),
    /// Refused by the signature check (system id of the sender).
    Refused(u8),
    /// Did not decode; keep reading.
    Malformed,
}

/// Signing for the monitor: its key, clock and the check of what arrives.
pub struct MonitorSigning {
    key: SecretKey,
    clock: SigningClock,
    verifier: Verifier,
}

impl MonitorSigning {
    /// Signs with `key`; accepts only frames signed with it.
    pub fn new(key: SecretKey) -> Self {
        Self {
            verifier: Verifier::new(&key, false),
            clock: SigningClock::start(signing::ticks_at(SystemTime::now()), None),
            key,
        }
    }
}

enum Transport {
    UdpIn(tokio::net::UdpSocket),
    Mav(Box<mavlink::AsyncConnection<MavMessage>>),
}

/// The monitor's link.
pub struct MonitorLink {
    transport: Transport,
    signing: Option<MonitorSigning>,
    /// Where each system last spoke from (`udpin`).
    peers: Mutex<HashMap<u8, SocketAddr>>,
    /// Frames of the last datagram not yet handed out.
    pending: Mutex<std::collections::VecDeque<Frame>>,
    sequence: AtomicU8,
}

impl MonitorLink {
    /// Opens `url` (`udpin:ADDR:PORT`, `udpout:`, `tcpout:`, `serial:`...).
    pub async fn open(url: &str, signing: Option<MonitorSigning>) -> anyhow::Result<Arc<Self>> {
        crate::config::check_url(url).map_err(|r| anyhow::anyhow!("{url}: {r}"))?;
        let transport = match url.strip_prefix("udpin:") {
            Some(addr) => Transport::UdpIn(
                tokio::net::UdpSocket::bind(addr)
                    .await
                    .map_err(|e| anyhow::anyhow!("cannot listen on {url}: {e}"))?,
            ),
            None => Transport::Mav(Box::new(
                mavlink::connect_async::<MavMessage>(url)
                    .await
                    .map_err(|e| anyhow::anyhow!("cannot open {url}: {e}"))?,
            )),
        };
        Ok(Arc::new(Self {
            transport,
            signing,
            peers: Mutex::default(),
            pending: Mutex::default(),
            sequence: AtomicU8::new(0),
        }))
    }

    /// The local address of a `udpin` link.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::UdpIn(s) => s.local_addr().ok(),
            Transport::Mav(_) => None,
        }
    }

    /// Where system `sysid` last spoke from (`udpin`).
    pub fn peer(&self, sysid: u8) -> Option<SocketAddr> {
        self.peers.lock().expect("peers").get(&sysid).copied()
    }

    /// The next frame. Transport errors end the link.
    pub async fn recv(&self) -> anyhow::Result<Frame> {
        match &self.transport {
            Transport::Mav(c) => Ok(match c.recv_raw().await {
                Ok(raw) => self.decode(&raw),
                Err(mavlink::error::MessageReadError::Parse(_)) => Frame::Malformed,
                Err(mavlink::error::MessageReadError::Io(e)) => match e.kind() {
                    std::io::ErrorKind::ConnectionRefused
                    | std::io::ErrorKind::ConnectionReset
                    | std::io::ErrorKind::WouldBlock
                    | std::io::ErrorKind::Interrupted => Frame::Malformed,
                    _ => return Err(e.into()),
                },
            }),
            Transport::UdpIn(sock) => loop {
                if let Some(f) = self.pending.lock().expect("pending").pop_front() {
                    return Ok(f);
                }
                let mut buf = [0u8; 8192];
                let (n, from) = match sock.recv_from(&mut buf).await {
                    Ok(r) => r,
                    Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                    Err(e) => return Err(e.into()),
                };
                let mut reader = mavlink::MavlinkReader::new(&buf[..n]);
                let mut frames = Vec::new();
                loop {
                    match reader.read_any_raw_message::<MavMessage>() {
                        Ok(raw) => {
                            if let Ok(sys) = u8::try_from(raw.system_id()) {
                                self.peers.lock().expect("peers").insert(sys, from);
                            }
                            frames.push(self.decode(&raw));
                        }
                        Err(mavlink::error::MessageReadError::Parse(_)) => {
                            frames.push(Frame::Malformed)
                        }
                        Err(mavlink::error::MessageReadError::Io(_)) => break,
                    }
                }
                self.pending.lock().expect("pending").extend(frames);
            },
        }
    }

    fn decode(&self, raw: &MAVLinkMessageRaw) -> Frame {
        let sysid = u8::try_from(raw.system_id()).unwrap_or(0);
        if let Some(s) = &self.signing {
            if !s.verifier.check(raw).accepted() {
                return Frame::Refused(sysid);
            }
        }
        let header = MavHeader {
            system_id: raw.system_id(),
            component_id: raw.component_id(),
            sequence: raw.sequence(),
        };
        let bytes = match raw {
            MAVLinkMessageRaw::V1(r) => r.raw_bytes().len(),
            MAVLinkMessageRaw::V2(r) => r.raw_bytes().len(),
        };
        match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
            Ok(m) => Frame::Message(header, m, bytes),
            Err(_) => Frame::Malformed,
        }
    }

    /// Sends `msg` to system `sysid` as the monitor; signed with a key.
    pub async fn send(&self, sysid: u8, msg: &MavMessage) -> anyhow::Result<()> {
        let header = MavHeader {
            system_id: u32::from(MONITOR_SYSTEM_ID),
            component_id: MONITOR_COMPONENT_ID,
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed),
        };
        let bytes = match &self.signing {
            Some(s) => {
                let t = s.clock.next(signing::ticks_at(SystemTime::now()));
                signing::sign(header, msg, &s.key, MONITOR_LINK_ID, t)
                    .raw_bytes()
                    .to_vec()
            }
            None => {
                let mut b = Vec::with_capacity(64);
                mavlink::write_v2_msg(&mut b, header, msg)?;
                b
            }
        };
        match &self.transport {
            Transport::UdpIn(sock) => {
                let to = self
                    .peer(sysid)
                    .ok_or_else(|| anyhow::anyhow!("system {sysid} not heard yet"))?;
                sock.send_to(&bytes, to).await?;
            }
            Transport::Mav(c) => {
                let mut r = mavlink::MavlinkReader::new(&bytes[..]);
                let raw = r.read_any_raw_message::<MavMessage>()?;
                c.send_raw(&raw).await?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::telemetry;

    #[tokio::test]
    async fn a_udpin_monitor_hears_every_message_kind_and_answers_the_sender() {
        let link = MonitorLink::open("udpin:127.0.0.1:0", None).await.unwrap();
        let to = link.local_addr().unwrap();
        let daemon = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let h = MavHeader {
            system_id: 7,
            component_id: 191,
            sequence: 3,
        };
        let msgs = [
            telemetry::named_value(1000, "irl_phase", 2.0),
            telemetry::weights_array(1_000_000, &[0.25; 24]),
            telemetry::heartbeat(mavlink::dialects::common::MavState::MAV_STATE_ACTIVE),
        ];
        for m in &msgs {
            let mut b = Vec::new();
            mavlink::write_v2_msg(&mut b, h, m).unwrap();
            daemon.send_to(&b, to).await.unwrap();
        }
        for want in &msgs {
            match link.recv().await.unwrap() {
                Frame::Message(got_h, got, bytes) => {
                    assert_eq!(got_h.system_id, 7);
                    assert_eq!(got.message_id(), want.message_id());
                    assert!(bytes > 12, "{bytes}");
                }
                _ => panic!("not decoded: {want:?}"),
            }
        }
        link.send(7, &telemetry::named_value(0, "x", 1.0))
            .await
            .unwrap();
        let mut buf = [0u8; 300];
        let (n, _) = daemon.recv_from(&mut buf).await.unwrap();
        let mut r = mavlink::MavlinkReader::new(&buf[..n]);
        let (back_h, _) = r.read_any_message::<MavMessage>().unwrap();
        assert_eq!(
            (back_h.system_id, back_h.component_id),
            (255, MONITOR_COMPONENT_ID)
        );
        assert!(
            link.send(8, &msgs[0]).await.is_err(),
            "system 8 never spoke"
        );
    }
}
