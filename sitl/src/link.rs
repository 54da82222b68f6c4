//! Links: PX4-style URLs, UDP sockets, MAVLink 2 framing with counting of
//! bad frames, and fault injection (loss, delay, jitter, duplication).

use crate::scenario::LinkFaults;
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, Message};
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
                let f = &buf[i..i + total];
                let id = u32::from_le_bytes([f[7], f[8], f[9], 0]);
                let crc_end = V2_HEADER + len;
                let crc = u16::from_le_bytes([f[crc_end], f[crc_end + 1]]);
                if MavMessage::default_message_from_id(id).is_none() {
                    out.unknown += 1;
                } else if crc != x25_crc(&f[1..crc_end], MavMessage::extra_crc(id)) {
                    out.malformed += 1;
                } else {
                    match MavMessage::parse(mavlink::MavlinkVersion::V2, id, &f[V2_HEADER..crc_end])
                    {
                        Ok(msg) => out.messages.push((
                            MavHeader {
                                system_id: f[5] as u32,
                                component_id: f[6],
                                sequence: f[4],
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

/// MAVLink's checksum (CRC-16/MCRF4XX, "X.25") over `data` then `extra`.
/// The `crc` crate's 16-way sliced table: the byte-wise CRC of the frames
/// was the largest user-space cost of a lockstep round trip after the physics.
pub fn x25_crc(data: &[u8], extra: u8) -> u16 {
    let mut d = X25.digest();
    d.update(data);
    d.update(&[extra]);
    d.finalize()
}

const X25: crc::Crc<u16, crc::Table<16>> =
    crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_MCRF4XX);

/// Encode one MAVLink 2 frame (unsigned, trailing zero bytes of the payload
/// truncated, as MAVLink 2 requires).
pub fn encode(header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
    out.clear();
    out.resize(V2_HEADER + 255 + 2, 0);
    let len = msg.ser(
        mavlink::MavlinkVersion::V2,
        &mut out[V2_HEADER..V2_HEADER + 255],
    );
    let id = msg.message_id();
    out[0] = V2_MAGIC;
    out[1] = len as u8;
    out[2] = 0; // incompatibility flags: unsigned
    out[3] = 0;
    out[4] = header.sequence;
    out[5] = header.system_id as u8;
    out[6] = header.component_id;
    out[7..10].copy_from_slice(&id.to_le_bytes()[..3]);
    let crc = x25_crc(&out[1..V2_HEADER + len], MavMessage::extra_crc(id));
    out[V2_HEADER + len..V2_HEADER + len + 2].copy_from_slice(&crc.to_le_bytes());
    out.truncate(V2_HEADER + len + 2);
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
    fn encode_matches_the_mavlink_crate_byte_for_byte() {
        use mavlink::dialects::common::*;
        let msgs = [
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 0x0304_0000,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: MavModeFlag::from_bits_retain(29),
                system_status: MavState::MAV_STATE_STANDBY,
                mavlink_version: 3,
            }),
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: 123_456,
                roll: 0.1,
                pitch: -0.2,
                yaw: 3.0,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.0,
            }),
            MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_DO_SET_MODE,
                result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                progress: 0,
                result_param2: 0,
                target_system: 1,
                target_component: 191,
            }),
        ];
        // against the crate's CRC over every length 0..300
        let data: Vec<u8> = (0..300u32).map(|i| (i * 7 + 3) as u8).collect();
        for n in 0..data.len() {
            assert_eq!(
                x25_crc(&data[..n], 0x5A),
                mavlink::calculate_crc(&data[..n], 0x5A),
                "length {n}"
            );
        }
        let mut odo = ODOMETRY_DATA {
            time_usec: 987_654_321,
            x: 1.0,
            q: [1.0, 0.0, 0.0, 0.0],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            quality: 100,
            ..Default::default()
        };
        odo.pose_covariance[0] = f32::NAN;
        let msgs: Vec<MavMessage> = msgs
            .into_iter()
            .chain([MavMessage::ODOMETRY(odo)])
            .collect();
        for (k, m) in msgs.iter().enumerate() {
            let h = MavHeader {
                system_id: 7,
                component_id: 1,
                sequence: 200 + k as u8,
            };
            let mut ours = Vec::new();
            encode(h, m, &mut ours);
            let mut theirs = Vec::new();
            mavlink::write_v2_msg(&mut theirs, h, m).unwrap();
            assert_eq!(ours, theirs, "{m:?}");
            let d = decode_datagram(&ours);
            assert_eq!(d.messages.len(), 1);
            assert_eq!(
                format!("{:?}", d.messages[0].1),
                format!("{m:?}"),
                "NaN-safe comparison"
            );
            assert_eq!(d.messages[0].0.sequence, 200 + k as u8);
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
