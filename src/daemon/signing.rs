//! The shell's side of MAVLink 2 signing: reading the key file (refused
//! if anyone but the service user can read it), the signing clock's lease
//! in `records.dir`, and one [`LinkSigning`] per link.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use crate::config::SigningConfig;
use crate::link::signing::{ticks_at, SecretKey, SigningClock, LEASE_TICKS};
use crate::record;

use super::connection::LinkSigning;
use super::options::DaemonError;

/// How often the lease is checked (it is renewed when half used: 30 s).
pub(super) const RENEW_EVERY: Duration = Duration::from_secs(5);

/// Signing for the daemon's links: one key, one clock.
pub(super) struct Signing {
    key: SecretKey,
    cfg: SigningConfig,
    clock: Arc<SigningClock>,
    lease_path: PathBuf,
}

impl Signing {
    /// Reads the key and the lease of an earlier run, and writes the first
    /// lease before any frame is signed. Every refusal names the file.
    pub(super) fn start(cfg: &SigningConfig, records_dir: &Path) -> Result<Self, DaemonError> {
        let key = read_key(&cfg.key_file).map_err(DaemonError::StartRefused)?;
        let lease_path = records_dir.join(&cfg.timestamp_file);
        let persisted = match std::fs::read_to_string(&lease_path) {
            Ok(t) => Some(t.trim().parse::<u64>().map_err(|_| {
                DaemonError::StartRefused(format!(
                    "link.signing: {} does not hold a signing timestamp; remove it only if the \
                     system clock is right",
                    lease_path.display()
                ))
            })?),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => {
                return Err(DaemonError::StartRefused(format!(
                    "link.signing: {}: {e}",
                    lease_path.display()
                )))
            }
        };
        let now = ticks_at(SystemTime::now());
        // A lease runs up to LEASE_TICKS ahead of the clock by design.
        if let Some(p) = persisted.filter(|&p| p > now + LEASE_TICKS) {
            tracing::warn!(
                behind_s = (p - now - LEASE_TICKS) as f64 * 1e-5,
                "system clock is behind the last signing lease: signing from the lease"
            );
        }
        let s = Self {
            key,
            cfg: cfg.clone(),
            clock: Arc::new(SigningClock::start(now, persisted)),
            lease_path,
        };
        s.renew()
            .map_err(|e| DaemonError::StartRefused(format!("link.signing: {e}")))?;
        Ok(s)
    }

    /// Signing for the vehicle link.
    pub(super) fn vehicle(&self) -> LinkSigning {
        self.link(self.cfg.vehicle_link_id)
    }

    /// Signing for the ground-station link.
    pub(super) fn gcs(&self) -> LinkSigning {
        self.link(self.cfg.gcs_link_id)
    }

    fn link(&self, id: u8) -> LinkSigning {
        LinkSigning::new(
            self.key.clone(),
            id,
            self.clock.clone(),
            self.cfg.allow_unsigned,
        )
    }

    /// Writes a new lease when the clock has used half of the current one.
    pub(super) fn renew(&self) -> Result<(), String> {
        if let Some(end) = self.clock.lease_to_write() {
            record::write_atomic(&self.lease_path, format!("{end}\n").as_bytes())
                .map_err(|e| e.to_string())?;
            self.clock.leased(end);
        }
        if self.clock.beyond_lease() {
            return Err(format!(
                "signing timestamps ran past the lease in {}",
                self.lease_path.display()
            ));
        }
        Ok(())
    }

    /// Renews the lease every [`RENEW_EVERY`] until dropped (aborted).
    pub(super) fn spawn_renewal(self: Arc<Self>) -> tokio::task::JoinHandle<()> {
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(RENEW_EVERY);
            loop {
                tick.tick().await;
                if let Err(e) = self.renew() {
                    tracing::error!(error = %e, "signing lease");
                }
            }
        })
    }
}

/// The secret key from its file: 64 hex digits, readable by its owner only.
fn read_key(path: &Path) -> Result<SecretKey, String> {
    let shown = path.display();
    let meta =
        std::fs::metadata(path).map_err(|e| format!("link.signing.key_file {shown}: {e}"))?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(format!(
            "link.signing.key_file {shown} is readable by others (mode {mode:03o}): \
             `chmod 600 {shown}`"
        ));
    }
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("link.signing.key_file {shown}: {e}"))?;
    SecretKey::from_hex(&text).map_err(|e| format!("link.signing.key_file {shown}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(dir: &Path, mode: u32) -> SigningConfig {
        let key_file = dir.join("key");
        std::fs::write(&key_file, "5a".repeat(32)).unwrap();
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(mode)).unwrap();
        SigningConfig {
            key_file,
            vehicle_link_id: 1,
            gcs_link_id: 2,
            allow_unsigned: false,
            timestamp_file: "signing-timestamp".into(),
        }
    }

    #[test]
    fn a_key_others_can_read_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let err = match Signing::start(&cfg(d.path(), 0o644), d.path()) {
            Err(DaemonError::StartRefused(r)) => r,
            other => panic!("expected a refusal, got {:?}", other.map(|_| ())),
        };
        assert!(
            err.contains("mode 644") && err.contains("chmod 600"),
            "{err}"
        );
        assert!(Signing::start(&cfg(d.path(), 0o600), d.path()).is_ok());
    }

    #[test]
    fn the_lease_is_written_before_signing_and_a_restart_starts_after_it() {
        let d = tempfile::tempdir().unwrap();
        let c = cfg(d.path(), 0o600);
        let lease_path = d.path().join("signing-timestamp");
        // An earlier run leased timestamps an hour ahead of the clock.
        let ahead = ticks_at(SystemTime::now()) + 360_000_000;
        std::fs::write(&lease_path, format!("{ahead}\n")).unwrap();
        let s = Signing::start(&c, d.path()).unwrap();
        let first = s.clock.next(ticks_at(SystemTime::now()));
        assert!(first > ahead, "{first} must be after the lease {ahead}");
        let on_disk: u64 = std::fs::read_to_string(&lease_path)
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        assert!(on_disk > first, "the new lease {on_disk} covers {first}");
        // A file that is not a timestamp is refused, not ignored.
        std::fs::write(&lease_path, "garbage").unwrap();
        assert!(Signing::start(&c, d.path()).is_err());
    }
}
