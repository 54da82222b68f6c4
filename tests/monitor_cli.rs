//! `irl-pilot monitor --once` beside `irl-pilot demo --gcs`, both the real
//! binary: the monitor hears the daemon, sends re-learn once the daemon
//! flies and prints the ACK; and the demo's log, not on a terminal, holds
//! no ANSI colour codes.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_irl-pilot");

#[test]
fn once_sends_relearn_to_a_flying_demo_and_prints_the_ack() {
    let mut mon = Command::new(BIN)
        .args(["monitor", "udpin:127.0.0.1:0", "--once", "--for", "20"])
        .args(["--command", "relearn"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(mon.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    let addr = line
        .trim()
        .strip_prefix("monitor: listening on ")
        .unwrap_or_else(|| panic!("{line:?}"))
        .to_string();
    let out = tempfile::tempdir().unwrap();
    let demo = Command::new(BIN)
        .args(["demo", "--speed", "2", "--duration", "12"])
        .args(["--gcs", &format!("udpout:{addr}")])
        .arg("--out")
        .arg(out.path())
        .output()
        .unwrap();
    assert!(demo.status.success(), "{demo:?}");
    let m = mon.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&m.stdout);
    assert!(m.status.success(), "{text}");
    assert!(text.contains("system 1"), "{text}");
    assert!(text.contains("re-learn: ACCEPTED in"), "{text}");
    assert!(text.contains("mass in use 1.121 kg"), "{text}");
    let log = String::from_utf8_lossy(&demo.stderr);
    assert!(log.contains("INFO"), "the demo logs: {log}");
    assert!(
        !log.contains('\u{1b}'),
        "colour codes in a piped log: {log}"
    );
    // The re-learn reached the daemon's flight log.
    let flight = std::fs::read_to_string(out.path().join("flight.jsonl")).unwrap();
    assert!(flight.contains("re-learning (ground station)"), "{flight}");
}
