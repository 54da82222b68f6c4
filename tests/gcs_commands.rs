//! The ground-station link answers: pymavlink (an independent MAVLink
//! implementation) plays QGroundControl against a running daemon flying the
//! `irl-sitl` binary, sends the documented command set to component 191
//! and checks each COMMAND_ACK and its effect. Release mode:
//! `cargo test --release --test gcs_commands`.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use irl_pilot::config::Config;
use irl_pilot::daemon::{self, Outcome, RunOptions};
use tokio::sync::watch;

use common::{root, sitl_binary};

/// Kills the SITL however the test ends.
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_commands_the_daemon_over_the_gcs_link() {
    let Some(python) = common::python() else {
        return;
    };
    let mut child = Command::new(sitl_binary())
        .args(["--scenario"])
        .arg(root().join("sitl/scenarios/paper.yaml"))
        .args(["--link", "udpin:127.0.0.1:0", "--speed", "2"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let sitl = Killed(child);
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    // "link udpin:127.0.0.1:0 bound at 127.0.0.1:PORT"
    let sitl_addr = line.trim().rsplit(' ').next().unwrap().to_string();
    assert!(sitl_addr.starts_with("127.0.0.1:"), "{line}");

    let mut py = Command::new(&python)
        .arg(root().join("tests/pymavlink/gcs_commands.py"))
        .arg("60")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(py.stdout.take().unwrap());
    let mut l = String::new();
    out.read_line(&mut l).unwrap();
    let port: u16 = l.trim().strip_prefix("PORT ").unwrap().parse().unwrap();

    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Config::from_file(root().join("config/paper.yaml")).unwrap();
    cfg.link.url = format!("udpout:{sitl_addr}");
    cfg.link.gcs_url = Some(format!("udpout:127.0.0.1:{port}"));
    cfg.mission.duration_s = 1000.0;
    cfg.records.dir = dir.path().to_path_buf();
    let (_tx, rx) = watch::channel(false);
    let h = tokio::spawn(daemon::run(cfg, RunOptions::new(rx)));
    let report = tokio::task::spawn_blocking(move || {
        let mut l = String::new();
        out.read_line(&mut l).unwrap();
        let _ = py.wait();
        l
    })
    .await
    .unwrap();
    let run = tokio::time::timeout(std::time::Duration::from_secs(30), h).await;
    drop(sitl);
    let r: serde_json::Value =
        serde_json::from_str(&report).unwrap_or_else(|e| panic!("{e}: {report}"));
    assert!(r["error"].is_null(), "{r}");
    // The daemon: the vehicle's system id, component 191.
    assert_eq!(r["daemon"][1], 191, "{r}");
    let acks: Vec<(String, i64)> = r["acks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            (
                a[0].as_str().unwrap().to_string(),
                a[1].as_i64().unwrap_or(-1),
            )
        })
        .collect();
    // MAV_RESULT: 0 ACCEPTED, 2 DENIED, 3 UNSUPPORTED.
    let want = [
        ("takeoff", 3),
        ("pause", 0),
        ("resume", 0),
        ("bad_pause", 2),
        ("relearn", 0),
        ("hand_back", 0),
    ];
    let want: Vec<(String, i64)> = want.iter().map(|(n, x)| (n.to_string(), *x)).collect();
    assert_eq!(acks, want, "{r}");
    // Each ACK is addressed to the ground station that sent the command.
    for a in r["acks"].as_array().unwrap() {
        assert_eq!(a[2], serde_json::json!([255, 190]), "{r}");
    }
    let texts: Vec<&str> = r["texts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    for want in [
        "IRL: learning paused (ground station)",
        "IRL: learning resumed (ground station)",
        "IRL: re-learning (ground station)",
        "IRL: hand back to Hold (ground station)",
        "IRL: hand back to Hold accepted",
    ] {
        assert!(texts.contains(&want), "{want}: {texts:?}");
    }
    let report = run.expect("the daemon ended").unwrap().unwrap();
    assert_eq!(report.outcome, Outcome::Commanded);
    assert!(report.failsafes.is_empty(), "{:?}", report.failsafes);
}
