//! MAVLink 2 message signing, the parts the signing spec leaves to the
//! application (<https://mavlink.io/en/guide/message_signing.html>): the
//! secret key, a signing clock that never repeats a timestamp (across links,
//! frames and restarts), and the check of incoming frames with a verdict
//! the shell counts. The SHA-256 signature and the per-stream replay check
//! are the `mavlink` crate's (`calculate_signature`, `SigningData`).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, SigningData};

/// Seconds from the Unix epoch to 2015-01-01, the signing epoch.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;

/// A signing lease covers this many signing ticks (10 us each): 60 s.
pub const LEASE_TICKS: u64 = 6_000_000;

/// The 32-byte shared secret. `Debug` never shows it.
#[derive(Clone, PartialEq, Eq)]
pub struct SecretKey([u8; 32]);

impl std::fmt::Debug for SecretKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SecretKey(..)")
    }
}

impl SecretKey {
    /// From 64 hex digits (surrounding white space ignored), the form
    /// `openssl rand -hex 32` writes.
    pub fn from_hex(text: &str) -> Result<Self, String> {
        let t = text.trim();
        if t.len() != 64 {
            return Err(format!(
                "expected 64 hex digits (32 bytes), got {} characters",
                t.len()
            ));
        }
        let mut key = [0u8; 32];
        for (i, byte) in key.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&t[2 * i..2 * i + 2], 16)
                .map_err(|_| format!("not hex at character {}", 2 * i + 1))?;
        }
        if key.iter().all(|&b| b == 0) {
            // An all-zero key disables signing on ArduPilot.
            return Err("the all-zero key means \"signing off\" to ArduPilot".into());
        }
        Ok(Self(key))
    }

    /// The raw bytes.
    pub fn bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

/// A wall-clock time in signing ticks: 10 us units since 2015-01-01 UTC.
pub fn ticks_at(t: SystemTime) -> u64 {
    let unix = t.duration_since(UNIX_EPOCH).unwrap_or(Duration::ZERO);
    let since = unix.saturating_sub(Duration::from_secs(SIGNING_EPOCH_UNIX_S));
    (since.as_micros() / 10) as u64
}

/// The daemon's signing clock, shared by its links: the wall clock in
/// signing ticks, but strictly increasing from frame to frame and never
/// behind the lease persisted by an earlier run.
#[derive(Debug)]
pub struct SigningClock {
    /// The last timestamp handed out.
    last: AtomicU64,
    /// The end of the lease on disk: no timestamp beyond it may be used
    /// before a new lease is written.
    lease_end: AtomicU64,
}

impl SigningClock {
    /// Starts at `now_ticks` or after the lease an earlier run persisted,
    /// whichever is later. The caller persists [`Self::lease_to_write`]
    /// before the first frame is signed.
    pub fn start(now_ticks: u64, persisted_lease: Option<u64>) -> Self {
        let first = now_ticks.max(persisted_lease.unwrap_or(0));
        Self {
            last: AtomicU64::new(first),
            lease_end: AtomicU64::new(first),
        }
    }

    /// The next timestamp: after every earlier one, and at least `now_ticks`.
    pub fn next(&self, now_ticks: u64) -> u64 {
        let prev = self
            .last
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |l| {
                Some(l.saturating_add(1).max(now_ticks))
            })
            .unwrap_or(0);
        prev.saturating_add(1).max(now_ticks)
    }

    /// The lease end to persist now, if the clock is within half a lease of
    /// the current one (or no lease is written yet); then [`Self::leased`].
    pub fn lease_to_write(&self) -> Option<u64> {
        let last = self.last.load(Ordering::Acquire);
        let end = self.lease_end.load(Ordering::Acquire);
        (last + LEASE_TICKS / 2 >= end).then(|| last + LEASE_TICKS)
    }

    /// Records that `end` is on disk.
    pub fn leased(&self, end: u64) {
        self.lease_end.fetch_max(end, Ordering::AcqRel);
    }

    /// Whether timestamps have run past the lease on disk (renewals failing).
    pub fn beyond_lease(&self) -> bool {
        self.last.load(Ordering::Acquire) > self.lease_end.load(Ordering::Acquire)
    }
}

/// Encodes `msg` as a signed MAVLink 2 frame: link id, timestamp and the
/// 48-bit signature over the key and the frame.
pub fn sign(
    header: MavHeader,
    msg: &MavMessage,
    key: &SecretKey,
    link_id: u8,
    timestamp: u64,
) -> MAVLinkV2MessageRaw {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_for_signing(header, msg);
    *raw.signature_link_id_mut() = link_id;
    raw.signature_timestamp_bytes_mut()
        .copy_from_slice(&timestamp.to_le_bytes()[..6]);
    let mut value = [0u8; 6];
    raw.calculate_signature(key.bytes(), &mut value);
    raw.signature_value_mut().copy_from_slice(&value);
    raw
}

/// What the check made of an incoming frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with our key, timestamp newer than the stream's last.
    Signed,
    /// Unsigned (or MAVLink 1) and `allow_unsigned` is on.
    UnsignedAccepted,
    /// Unsigned (or MAVLink 1): refused.
    UnsignedRefused,
    /// Signed, but not with our key, or a replayed / too old timestamp.
    BadSignature,
}

impl Verdict {
    /// Whether the frame may be acted on.
    pub fn accepted(self) -> bool {
        matches!(self, Self::Signed | Self::UnsignedAccepted)
    }
}

/// The check of one link's incoming frames; keeps that link's streams'
/// last timestamps (replay protection).
pub struct Verifier {
    data: SigningData,
    allow_unsigned: bool,
}

impl Verifier {
    /// A verifier for frames signed with `key`.
    pub fn new(key: &SecretKey, allow_unsigned: bool) -> Self {
        let config = mavlink::SigningConfig::new(*key.bytes(), 0, false, false);
        Self {
            data: SigningData::from_config(config),
            allow_unsigned,
        }
    }

    /// The verdict on one frame (CRC already checked by the decoder).
    pub fn check(&self, raw: &MAVLinkMessageRaw) -> Verdict {
        match raw {
            MAVLinkMessageRaw::V1(_) => self.unsigned(),
            MAVLinkMessageRaw::V2(v2) => {
                if v2.incompatibility_flags() & mavlink::consts::v2::IFLAG_SIGNED == 0 {
                    self.unsigned()
                } else if self.data.verify_signature(v2) {
                    Verdict::Signed
                } else {
                    Verdict::BadSignature
                }
            }
        }
    }

    fn unsigned(&self) -> Verdict {
        if self.allow_unsigned {
            Verdict::UnsignedAccepted
        } else {
            Verdict::UnsignedRefused
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::HEARTBEAT_DATA;

    fn key(b: u8) -> SecretKey {
        SecretKey::from_hex(&format!("{b:02x}").repeat(32)).unwrap()
    }

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    fn header(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: seq,
        }
    }

    #[test]
    fn keys_are_64_hex_digits_and_never_zero() {
        assert!(SecretKey::from_hex(&"ab".repeat(32)).is_ok());
        assert!(SecretKey::from_hex(&format!(" {}\n", "AB".repeat(32))).is_ok());
        assert!(SecretKey::from_hex(&"ab".repeat(31))
            .unwrap_err()
            .contains("64 hex digits"));
        assert!(SecretKey::from_hex(&"zz".repeat(32))
            .unwrap_err()
            .contains("not hex"));
        assert!(SecretKey::from_hex(&"00".repeat(32)).is_err());
        assert_eq!(format!("{:?}", key(7)), "SecretKey(..)");
    }

    #[test]
    fn ticks_count_10_us_since_2015() {
        let t = UNIX_EPOCH + Duration::from_secs(SIGNING_EPOCH_UNIX_S + 2);
        assert_eq!(ticks_at(t), 200_000);
        assert_eq!(ticks_at(UNIX_EPOCH), 0);
    }

    #[test]
    fn the_clock_never_repeats_and_never_goes_behind_the_lease() {
        let c = SigningClock::start(1_000, Some(5_000));
        assert_eq!(c.next(1_000), 5_001);
        assert_eq!(c.next(1_000), 5_002);
        assert_eq!(c.next(9_000), 9_000);
        assert_eq!(c.next(8_000), 9_001);
        // A lease is due at once, then not until half of it is used.
        let end = c.lease_to_write().unwrap();
        assert_eq!(end, 9_001 + LEASE_TICKS);
        c.leased(end);
        assert!(c.lease_to_write().is_none());
        assert!(!c.beyond_lease());
        c.next(9_001 + LEASE_TICKS / 2);
        assert!(c.lease_to_write().is_some());
        c.next(end + 1);
        assert!(c.beyond_lease());
    }

    #[test]
    fn a_signed_frame_verifies_once_and_any_change_is_refused() {
        let k = key(0x42);
        let v = Verifier::new(&k, false);
        // A new stream must be no more than a minute older than the clock.
        let t0 = ticks_at(SystemTime::now());
        let raw = sign(header(0), &heartbeat(), &k, 3, t0);
        assert_eq!(raw.signature_link_id(), 3);
        assert_eq!(raw.signature_timestamp(), t0);
        assert_eq!(v.check(&MAVLinkMessageRaw::V2(raw)), Verdict::Signed);
        // The same frame again: a replay.
        assert_eq!(v.check(&MAVLinkMessageRaw::V2(raw)), Verdict::BadSignature);
        // A newer timestamp signed with another key.
        let other = sign(header(1), &heartbeat(), &key(0x43), 3, t0 + 2);
        assert_eq!(
            v.check(&MAVLinkMessageRaw::V2(other)),
            Verdict::BadSignature
        );
        // One payload byte changed after signing.
        let mut bent = sign(header(2), &heartbeat(), &k, 3, t0 + 3);
        // STX, length, 2 flags, seq, sysid, compid, 3 id bytes: the payload at 10.
        bent.as_mut_slice()[10] ^= 1;
        assert_eq!(v.check(&MAVLinkMessageRaw::V2(bent)), Verdict::BadSignature);
        // A newer, intact frame still passes.
        let next = sign(header(3), &heartbeat(), &k, 3, t0 + 4);
        assert_eq!(v.check(&MAVLinkMessageRaw::V2(next)), Verdict::Signed);
        // A new stream (another link id) stamped two minutes ago: too old.
        let stale = sign(header(4), &heartbeat(), &k, 4, t0 - 12_000_000);
        assert_eq!(
            v.check(&MAVLinkMessageRaw::V2(stale)),
            Verdict::BadSignature
        );
    }

    #[test]
    fn unsigned_frames_are_refused_unless_allowed() {
        let k = key(0x42);
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(header(0), &heartbeat());
        let raw = MAVLinkMessageRaw::V2(raw);
        assert_eq!(
            Verifier::new(&k, false).check(&raw),
            Verdict::UnsignedRefused
        );
        assert_eq!(
            Verifier::new(&k, true).check(&raw),
            Verdict::UnsignedAccepted
        );
        assert!(!Verdict::UnsignedRefused.accepted());
        assert!(Verdict::UnsignedAccepted.accepted());
    }
}
