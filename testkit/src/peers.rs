//! What the tests that fly the real stacks of `../shared/peers` share:
//! where the peers are (or that they are not: [`prereq`]), and their processes in a group of their own that
//! is stopped on drop, so a failing test leaves nothing running.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::Duration;

use crate::prereq;

/// The peer's `run.sh` (`px4-sitl` or `arducopter`), or `None` when it is
/// not there: the test then returns, having said loudly that it skipped
/// (fails under `IRL_REQUIRE_PEERS=1`, as in CI). See [`prereq`].
pub fn run_sh(peer: &str) -> Option<PathBuf> {
    prereq::peer(peer)
}

/// kill(2) with the signal named as the `kill` program takes it ("-TERM",
/// "-KILL", "-INT", "-HUP"); a negative `pid` is a process group. No `kill`
/// program is needed on PATH (a machine with only Rust may have none).
pub fn kill(pid: i32, sig: &str) -> std::io::Result<()> {
    let n = match sig.trim_start_matches('-') {
        "TERM" => libc::SIGTERM,
        "KILL" => libc::SIGKILL,
        "INT" => libc::SIGINT,
        "HUP" => libc::SIGHUP,
        other => panic!("signal {other}: not one the tests send"),
    };
    // SAFETY: kill(2) takes no pointers.
    if unsafe { libc::kill(pid, n) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// A child in its own process group; the whole group gets SIGTERM, then
/// SIGKILL after 5 s, on drop.
pub struct Group(pub Child, pub &'static str);

impl Group {
    /// Starts `cmd` as the leader of a new process group.
    pub fn spawn(cmd: &mut Command, what: &'static str) -> Group {
        let child = cmd
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {what}: {e}"));
        Group(child, what)
    }

    /// `kill SIG -- -pgid`.
    pub fn signal(&self, sig: &str) {
        let _ = kill(-(self.0.id() as i32), sig);
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        if let Ok(Some(_)) = self.0.try_wait() {
            return;
        }
        self.signal("-TERM");
        for _ in 0..50 {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        eprintln!("{} ignored SIGTERM: SIGKILL", self.1);
        self.signal("-KILL");
        let _ = self.0.wait();
    }
}

/// 3-D RMS of the flight log's state records (position minus reference,
/// NED) with `from_s <= t_s < to_s`.
pub fn learned_tracking_rms_m(log: &[serde_json::Value], from_s: f64, to_s: f64) -> f64 {
    let errors: Vec<f64> = log
        .iter()
        .filter(|r| r["type"] == "state")
        .filter(|r| {
            let t = r["t_s"].as_f64().unwrap();
            (from_s..to_s).contains(&t)
        })
        .filter_map(|r| {
            let p = r["pos_ned_m"].as_array()?;
            let q = r["ref_ned_m"].as_array()?;
            let e2: f64 = p
                .iter()
                .zip(q)
                .map(|(a, b)| (a.as_f64().unwrap() - b.as_f64().unwrap()).powi(2))
                .sum();
            Some(e2)
        })
        .collect();
    assert!(errors.len() > 100, "{} state records", errors.len());
    (errors.iter().sum::<f64>() / errors.len() as f64).sqrt()
}

/// The daemon's flight log (`flight.jsonl`), one JSON value per record.
pub fn flight_log(path: &Path) -> Vec<serde_json::Value> {
    use std::io::BufRead;
    std::io::BufReader::new(std::fs::File::open(path).unwrap())
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect()
}
