//! Every shipped configuration loads; bad ones are refused with the key path.

use std::path::Path;
use std::process::Command;

use irl_pilot::config::{Config, ConfigError};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn all_shipped_configs_load_and_validate() {
    let mut n = 0;
    for e in std::fs::read_dir(root().join("config")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "yaml") {
            Config::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 3, "paper, px4, ardupilot");
    let px4 = Config::from_file(root().join("config/px4.yaml")).unwrap();
    assert_eq!(px4.link.url, "udpin:0.0.0.0:14540");
    assert_eq!(px4.link.stream_rate_hz, 100.0);
    let ap = Config::from_file(root().join("config/ardupilot.yaml")).unwrap();
    assert!(ap.link.url.starts_with("serial:"));
    // The controller sections match the paper's except the anchoring.
    let paper = Config::from_file(root().join("config/paper.yaml")).unwrap();
    assert_eq!(px4.controller.cost, paper.controller.cost);
    assert_eq!(ap.controller.learner, paper.controller.learner);
}

fn refused(yaml: &str) -> String {
    match Config::from_yaml_str(yaml) {
        Ok(_) => panic!("accepted:\n{yaml}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_daemon_values_are_refused_with_the_key_path() {
    let e = refused("link:\n  stream_rate_hz: -5\n");
    assert!(e.contains("link.stream_rate_hz"), "{e}");
    let e = refused("link:\n  url: \"udp:1.2.3.4:5\"\n");
    assert!(e.contains("link.url") && e.contains("udp"), "{e}");
    let e = refused("link:\n  gcs_url: \"udpout:10.0.0.1\"\n");
    assert!(e.contains("link.gcs_url"), "{e}");
    let e = refused("mission:\n  duration_s: 0\n");
    assert!(e.contains("mission.duration_s"), "{e}");
    let e = refused("failsafe:\n  tracking_fallback_m: 3\n  tracking_hand_back_m: 2\n");
    assert!(e.contains("failsafe.tracking_hand_back_m"), "{e}");
    let e = refused("records:\n  log_rate_hz: .nan\n");
    assert!(e.contains("records.log_rate_hz"), "{e}");
    let e = refused("controller:\n  probing:\n    monitor_fraction: 1.5\n");
    assert!(e.contains("controller.probing.monitor_fraction"), "{e}");
    assert!(matches!(
        Config::from_yaml_str("mission:\n  duration_s: -1\n"),
        Err(ConfigError::Invalid { key, .. }) if key == "mission.duration_s"
    ));
}

#[test]
fn unknown_and_mistyped_keys_are_refused() {
    let e = refused("link:\n  urll: \"udpin:0.0.0.0:14540\"\n");
    assert!(e.contains("urll"), "{e}");
    let e = refused("mission:\n  hand_back: hover\n");
    assert!(e.contains("hand_back") || e.contains("hover"), "{e}");
    let e = refused("telemetry: {}\n");
    assert!(e.contains("telemetry"), "{e}");
}

#[test]
fn check_config_cli_names_the_key_and_fails() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.yaml");
    std::fs::write(&bad, "failsafe:\n  state_timeout_s: -1\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["check-config"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("failsafe.state_timeout_s"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["check-config"])
        .arg(root().join("config/px4.yaml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
