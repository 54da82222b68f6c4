//! What a test needs from outside Rust, found or skipped in one place, for
//! every test crate of the workspace (the sitl crate's tests include this
//! file by path):
//!
//! - [`peer`]: a real flight stack of `../shared/peers` (or `IRL_PEERS_DIR`);
//! - [`python`]: a Python with the pinned packages of
//!   `testkit/python-requirements.txt`, in a virtual environment of its own
//!   under `target/py-venv`, made on first use (once, whatever runs in
//!   parallel: a lock file orders the test binaries).
//!
//! Missing, the test prints `SKIPPED <test>: <what> (<how to provide it>)` to
//! stderr (past the test harness's capture, so `cargo test` shows it) and
//! returns early. With `IRL_REQUIRE_PEERS=1` (peers) or `IRL_REQUIRE_PYTHON=1`
//! (Python), as `.ci/run` sets both, the test fails instead, naming what is
//! missing.
#![allow(dead_code)] // each test file uses a part

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The pinned packages.
pub const REQUIREMENTS: &str = include_str!("../python-requirements.txt");

/// The workspace root (where `Cargo.lock` is), from the crate being tested.
pub fn repo_root() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors()
        .find(|d| d.join("Cargo.lock").exists())
        .unwrap_or(here)
        .to_path_buf()
}

/// `IRL_PEERS_DIR`, default `../shared/peers` from the repository root.
pub fn peers_dir() -> PathBuf {
    match std::env::var_os("IRL_PEERS_DIR") {
        Some(d) => PathBuf::from(d),
        None => repo_root().join("../shared/peers"),
    }
}

fn required(var: &str) -> bool {
    std::env::var(var).is_ok_and(|v| !v.is_empty() && v != "0")
}

fn test_name() -> String {
    std::thread::current()
        .name()
        .filter(|n| *n != "main")
        .unwrap_or("<test>")
        .to_string()
}

/// The early return of a test whose prerequisite is missing: a loud line
/// on stderr, or a failure when `var` says it is required.
fn missing<T>(var: &str, what: &str) -> Option<T> {
    let name = test_name();
    if required(var) {
        panic!("{name}: {what} ({var} is set: a missing prerequisite is a failure)");
    }
    // Not eprintln!: the harness captures that for a passing test.
    let line = format!("\nSKIPPED {name}: {what} (set {var}=1 to make this a failure)\n");
    let _ = std::io::stderr().write_all(line.as_bytes());
    None
}

/// The peer's `run.sh` (`px4-sitl` or `arducopter`), or `None` after saying
/// the test skipped; panics under `IRL_REQUIRE_PEERS=1`.
pub fn peer(name: &str) -> Option<PathBuf> {
    let p = peers_dir().join(name).join("run.sh");
    if p.exists() {
        return Some(p);
    }
    missing(
        "IRL_REQUIRE_PEERS",
        &format!(
            "{name} peer not found at {}: set IRL_PEERS_DIR to the directory holding \
             {name}/run.sh (default ../shared/peers beside the repository)",
            p.display()
        ),
    )
}

/// The target directory of this test binary (`target/<profile>/deps/<exe>`).
fn target_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(d);
    }
    std::env::current_exe()
        .ok()
        .and_then(|e| e.ancestors().nth(3).map(Path::to_path_buf))
        .filter(|d| d.join("CACHEDIR.TAG").exists())
        .unwrap_or_else(|| repo_root().join("target"))
}

/// A Python with the pinned packages, or `None` after saying the test
/// skipped (no python3, no venv module, pip could not install); panics under
/// `IRL_REQUIRE_PYTHON=1`. `IRL_PYTHON` names an interpreter to use instead
/// (it must have the packages).
pub fn python() -> Option<PathBuf> {
    static VENV: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match VENV.get_or_init(find_or_make_venv) {
        Ok(p) => Some(p.clone()),
        Err(e) => missing("IRL_REQUIRE_PYTHON", e),
    }
}

fn find_or_make_venv() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("IRL_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let target = target_dir();
    let venv = target.join("py-venv");
    let python = venv.join("bin/python");
    let stamp = venv.join("irl-requirements.txt");
    let ready = || std::fs::read_to_string(&stamp).is_ok_and(|s| s == REQUIREMENTS);
    if ready() {
        return Ok(python);
    }
    std::fs::create_dir_all(&target).map_err(|e| format!("{}: {e}", target.display()))?;
    // One maker at a time across the test binaries; the others wait, then
    // find it made.
    let lock = std::fs::File::create(target.join("py-venv.lock"))
        .map_err(|e| format!("py-venv.lock: {e}"))?;
    let _held = Flock::exclusive(&lock);
    if ready() {
        return Ok(python);
    }
    let setup = || {
        format!(
            "the Python packages of the interop tests could not be set up in {}",
            venv.display()
        )
    };
    let _ = std::fs::remove_dir_all(&venv);
    run(
        Command::new("python3").arg("-m").arg("venv").arg(&venv),
        &format!(
            "{}: `python3 -m venv` failed (install python3 and its venv module, e.g. \
             apt-get install python3-venv, or set IRL_PYTHON to a python with {})",
            setup(),
            pins()
        ),
    )?;
    let req = target.join("py-venv.requirements.txt");
    std::fs::write(&req, REQUIREMENTS).map_err(|e| format!("{}: {e}", req.display()))?;
    run(
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "-r",
            ])
            .arg(&req),
        &format!(
            "{}: pip could not install {} (offline? set IRL_PYTHON to a python that has them)",
            setup(),
            pins()
        ),
    )?;
    std::fs::write(&stamp, REQUIREMENTS).map_err(|e| format!("{}: {e}", stamp.display()))?;
    let _ = std::io::stderr()
        .write_all(format!("\nprereq: made {} with {}\n", venv.display(), pins()).as_bytes());
    Ok(python)
}

/// The pins, one line.
fn pins() -> String {
    REQUIREMENTS
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .collect::<Vec<_>>()
        .join(" ")
}

fn run(cmd: &mut Command, what: &str) -> Result<(), String> {
    match cmd.output() {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            let tail: Vec<&str> = err.lines().rev().take(3).collect();
            let tail: Vec<&str> = tail.into_iter().rev().collect();
            Err(format!("{what}: {}", tail.join(" | ")))
        }
        Err(e) => Err(format!("{what}: {e}")),
    }
}

/// flock(2) held until drop.
struct Flock<'a>(&'a std::fs::File);

impl<'a> Flock<'a> {
    fn exclusive(f: &'a std::fs::File) -> Self {
        use std::os::fd::AsRawFd;
        // SAFETY: flock on a file descriptor we own; blocks until granted.
        while unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) } != 0 {
            if std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
                break;
            }
        }
        Flock(f)
    }
}

impl Drop for Flock<'_> {
    fn drop(&mut self) {
        use std::os::fd::AsRawFd;
        // SAFETY: as above.
        unsafe { libc::flock(self.0.as_raw_fd(), libc::LOCK_UN) };
    }
}
