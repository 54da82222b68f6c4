//! Links: PX4-style URLs, UDP sockets, MAVLink 2 framing with counting of
//! bad frames, and fault injection (loss, delay, jitter, duplication).

use crate::scenario::LinkFaults;
use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, Message};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::net::SocketAddr;

/// How a link finds its peer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkMode {
    /// Bind here; reply to whoever spoke last (PX4 SITL's `-u`).
    UdpIn,
    /// Send to this address from an ephemeral local port (PX4 SITL's `-o`).
    UdpOut,
}

/// A parsed link URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkUrl {
    pub mode: LinkMode,
    pub addr: SocketAddr,
}

/// A link URL that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("link `{url}`: {reason}")]
    BadUrl { url: String, reason: String },
    #[error("link `{url}`: cannot bind: {source}")]
    Bind {
        url: String,
        #[source]
        source: std::io::Error,
    },
}

impl LinkUrl {
    /// `udpin:ADDR:PORT` or `udpout:ADDR:PORT` (also `udpin://ADDR:PORT`).
    pub fn parse(url: &str) -> Result<LinkUrl, LinkError> {
        let bad = |reason: &str| LinkError::BadUrl {
            url: url.to_string(),
            reason: reason.to_string(),
        };
        let (scheme, rest) = url
            .split_once(':')
            .ok_or_else(|| bad("expected udpin:ADDR:PORT or udpout:ADDR:PORT"))?;
        let rest = rest.trim_start_matches("//");
        let mode = match scheme {
            "udpin" => LinkMode::UdpIn,
            "udpout" | "udp" => LinkMode::UdpOut,
            _ => return Err(bad("only udpin: and udpout: links are supported")),
        };
        let addr: SocketAddr = rest
            .parse()
            .map_err(|_| bad("address must be IP:PORT, e.g. 127.0.0.1:14540"))?;
        if mode == LinkMode::UdpOut && addr.port() == 0 {
            return Err(bad("udpout needs a destination port"));
        }
        Ok(LinkUrl { mode, addr })
    }
}

/// Result of splitting one datagram into frames.
#[derive(Debug, Default)]
pub struct Decoded {
    pub messages: Vec<(MavHeader, MavMessage)>,
    /// Bytes that were not a valid frame (bad magic, truncated, bad CRC, bad payload).
    pub malformed: u64,
    /// CRC-valid frames of a message id outside the common dialect.
    pub unknown: u64,
    /// MAVLink 1 frames (this vehicle speaks MAVLink 2 only).
    pub v1: u64,
}

const V2_MAGIC: u8 = 0xFD;
const V1_MAGIC: u8 = 0xFE;
const V2_HEADER: usize = 10;

/// Split a datagram into MAVLink 2 frames, checking each CRC and decoding the
/// payload. Garbage is skipped to the next magic byte and counted once per run.
pub fn decode_datagram(buf: &[u8]) -> Decoded {
    let mut out = Decoded::default();
    let mut i = 0;
    let mut in_garbage = false;
    while i < buf.len() {
        match buf[i] {
            V2_MAGIC if buf.len() - i >= V2_HEADER + 2 => {
                let len = buf[i + 1] as usize;
                let signed = buf[i + 2] & 0x01 != 0;
                let total = V2_HEADER + len + 2 + if signed { 13 } else { 0 };
                if buf.len() - i < total {
                    out.malformed += 1;
                    break;
                }
                let mut raw = MAVLinkV2MessageRaw::new();
                raw.as_mut_slice()[..total].copy_from_slice(&buf[i..i + total]);
                let id = raw.message_id();
                if MavMessage::default_message_from_id(id).is_none() {
                    out.unknown += 1;
                } else if !raw.has_valid_crc::<MavMessage>() {
                    out.malformed += 1;
                } else {
                    match MavMessage::parse(mavlink::MavlinkVersion::V2, id, raw.payload()) {
                        Ok(msg) => out.messages.push((
                            MavHeader {
                                system_id: raw.system_id(),
                                component_id: raw.component_id(),
                                sequence: raw.sequence(),
                            },
                            msg,
                        )),
                        Err(_) => out.malformed += 1,
                    }
                }
                i += total;
                in_garbage = false;
            }
            V1_MAGIC if buf.len() - i >= 8 => {
                let total = 6 + buf[i + 1] as usize + 2;
                out.v1 += 1;
                i += total.min(buf.len() - i);
                in_garbage = false;
            }
            _ => {
                if !in_garbage {
                    out.malformed += 1;
                    in_garbage = true;
                }
                i += 1;
            }
        }
    }
    out
}

/// Encode one MAVLink 2 frame.
pub fn encode(header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
    out.clear();
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg(out, header, msg);
}

/// What the fault injector decided for one outgoing frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fate {
    /// Copies to send (0 = lost, 2 = duplicated).
    pub copies: u8,
    /// Delay before sending, in ms of simulation time.
    pub delay_ms: f64,
}

/// Draw the fate of an outgoing frame.
pub fn outgoing_fate(f: &LinkFaults, rng: &mut ChaCha8Rng) -> Fate {
    if f.is_clean() {
        return Fate {
            copies: 1,
            delay_ms: 0.0,
        };
    }
    if f.loss > 0.0 && rng.random::<f64>() < f.loss {
        return Fate {
            copies: 0,
            delay_ms: 0.0,
        };
    }
    let copies = if f.duplicate > 0.0 && rng.random::<f64>() < f.duplicate {
        2
    } else {
        1
    };
    let jitter = if f.jitter_ms > 0.0 {
        rng.random::<f64>() * f.jitter_ms
    } else {
        0.0
    };
    Fate {
        copies,
        delay_ms: f.delay_ms + jitter,
    }
}

/// Whether an incoming datagram is lost.
pub fn incoming_lost(f: &LinkFaults, rng: &mut ChaCha8Rng) -> bool {
    f.loss > 0.0 && rng.random::<f64>() < f.loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavAutopilot, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};

    fn heartbeat_frame() -> Vec<u8> {
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let mut v = Vec::new();
        encode(
            MavHeader {
                system_id: 1,
                component_id: 191,
                sequence: 7,
            },
            &msg,
            &mut v,
        );
        v
    }

    #[test]
    fn urls_parse_and_bad_ones_say_why() {
        let u = LinkUrl::parse("udpin:127.0.0.1:0").unwrap();
        assert_eq!(u.mode, LinkMode::UdpIn);
        assert_eq!(u.addr.port(), 0);
        assert_eq!(
            LinkUrl::parse("udpout://127.0.0.1:14540").unwrap().mode,
            LinkMode::UdpOut
        );
        for bad in [
            "tcpin:1.2.3.4:5",
            "udpin:localhost",
            "udpout:127.0.0.1:0",
            "x",
        ] {
            assert!(LinkUrl::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn frames_round_trip_and_garbage_is_counted() {
        let hb = heartbeat_frame();
        let mut dgram = hb.clone();
        dgram.extend_from_slice(&[1, 2, 3]);
        let mut corrupt = hb.clone();
        let n = corrupt.len();
        corrupt[n - 3] ^= 0xFF; // payload byte: CRC fails
        dgram.extend_from_slice(&corrupt);
        dgram.extend_from_slice(&hb);
        let d = decode_datagram(&dgram);
        assert_eq!(d.messages.len(), 2);
        assert_eq!(d.malformed, 2);
        let (h, m) = &d.messages[0];
        assert_eq!((h.system_id, h.component_id, h.sequence), (1, 191, 7));
        assert!(matches!(m, MavMessage::HEARTBEAT(_)));
        // truncated
        assert_eq!(decode_datagram(&hb[..hb.len() - 1]).malformed, 1);
    }

    #[test]
    fn random_bytes_never_panic_and_are_counted() {
        use rand::{Rng, SeedableRng};
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let hb = heartbeat_frame();
        let mut total_bad = 0;
        for k in 0..20_000 {
            let n = rng.random_range(0..300);
            let mut d: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            if k % 3 == 0 {
                // a valid frame with random bytes flipped
                d = hb.clone();
                let i = rng.random_range(0..d.len());
                d[i] ^= rng.random_range(1..=255u8);
            }
            let r = decode_datagram(&d);
            total_bad += r.malformed + r.unknown + r.v1;
            // CRC-16 catches every single-byte error: a damaged frame is never accepted
            if k % 3 == 0 {
                assert!(r.messages.is_empty(), "accepted a damaged frame: {d:?}");
            }
        }
        assert!(total_bad > 19_000);
    }

    #[test]
    fn fault_rates_are_what_was_asked() {
        use rand::SeedableRng;
        let f = LinkFaults {
            loss: 0.2,
            delay_ms: 10.0,
            jitter_ms: 4.0,
            duplicate: 0.1,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut lost, mut dup, mut max_d, mut min_d) = (0, 0, 0.0f64, f64::MAX);
        for _ in 0..100_000 {
            let fate = outgoing_fate(&f, &mut rng);
            match fate.copies {
                0 => lost += 1,
                2 => dup += 1,
                _ => {}
            }
            if fate.copies > 0 {
                max_d = max_d.max(fate.delay_ms);
                min_d = min_d.min(fate.delay_ms);
            }
        }
        assert!((lost as f64 / 1e5 - 0.2).abs() < 0.01);
        assert!((dup as f64 / 8e4 - 0.1).abs() < 0.01);
        assert!(min_d >= 10.0 && max_d <= 14.0 && max_d > 13.9);
    }
}
