//! The `irl-sitl` binary: `--help` documents every flag; bad input is refused
//! with the reason; it binds the links it is given and reports them.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_irl-sitl");

#[test]
fn help_documents_every_flag() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--scenario",
        "--link",
        "--speed",
        "--lockstep",
        "--lockstep-timeout-ms",
        "--seed",
        "14540",
        "14550",
        "udpin",
        "udpout",
    ] {
        assert!(help.contains(flag), "--help lacks {flag}:\n{help}");
    }
}

#[test]
fn a_bad_scenario_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.yaml");
    std::fs::write(&p, "vehicle:\n  mass_kg: -2\n").unwrap();
    let out = Command::new(BIN)
        .arg("--scenario")
        .arg(&p)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("vehicle.mass_kg"), "{err}");
}

#[test]
fn speed_and_lockstep_conflict_and_bad_links_are_refused() {
    let sc = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.yaml");
    let out = Command::new(BIN)
        .args(["--scenario", sc, "--speed", "2", "--lockstep"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let out = Command::new(BIN)
        .args(["--scenario", sc, "--link", "tcpin:0.0.0.0:5760"])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("only udpin: and udpout:"));
}

#[test]
fn reports_the_bound_port_on_stdout() {
    let sc = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.yaml");
    let mut child = Command::new(BIN)
        .args(["--scenario", sc, "--link", "udpin:127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let _ = child.kill();
    let _ = child.wait();
    let addr: std::net::SocketAddr = line.trim().rsplit(' ').next().unwrap().parse().unwrap();
    assert!(
        line.starts_with("link udpin:127.0.0.1:0 bound at "),
        "{line}"
    );
    assert_ne!(addr.port(), 0);
}
