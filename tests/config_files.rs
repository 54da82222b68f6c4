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
    // The paper's config stays the literal reproduction; the PX4 one is
    // tuned beside real PX4 SIH (tests/real_px4.rs, docs/autopilots.md):
    // smoother and external-force observer on, stiffer cost weights.
    let paper = Config::from_file(root().join("config/paper.yaml")).unwrap();
    // ArduPilot (docs/autopilots.md): the paper's learner with the smoother
    // and 5 s of data before the first solve (steadier quadratic terms).
    let mut learner = paper.controller.learner.clone();
    learner.min_data_s = 5.0;
    learner.smoother = ap.controller.learner.smoother.clone();
    assert!(learner.smoother.enabled);
    assert_eq!(ap.controller.learner, learner);
    assert!(ap.mission.arm_and_takeoff);
    assert_eq!(paper.controller.cost.q_position, 1.0);
    assert!(!paper.controller.learner.smoother.enabled);
    assert!(!paper.controller.outer_loop.disturbance_observer.enabled);
    assert!(px4.controller.learner.smoother.enabled);
    assert!(px4.controller.outer_loop.disturbance_observer.enabled);
    assert_eq!(px4.controller.cost.q_position, 16.0);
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
    let e =
        refused("link:\n  signing:\n    key_file: k\n    vehicle_link_id: 3\n    gcs_link_id: 3\n");
    assert!(e.contains("link.signing.gcs_link_id"), "{e}");
    let e = refused("link:\n  signing:\n    key_file: k\n    timestamp_file: ../t\n");
    assert!(e.contains("link.signing.timestamp_file"), "{e}");
    let e = refused("link:\n  signing:\n    vehicle_link_id: 1\n");
    assert!(e.contains("key_file"), "{e}");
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

/// A blank, truncated-to-nothing or comment-only file is
/// refused instead of flying every default; `{}` still means the defaults.
#[test]
fn empty_and_comment_only_files_are_refused() {
    for text in [
        "",
        "\n  \n",
        "# irl-pilot\n# nothing else\n",
        "---\n...\n",
        "~\n",
    ] {
        let e = refused(text);
        assert!(e.contains("no key"), "{text:?}: {e}");
    }
    assert!(Config::from_yaml_str("{}").is_ok());
    // Through the file path and the CLI too.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("empty.yaml");
    std::fs::write(&p, "# truncated\n").unwrap();
    let e = Config::from_file(&p).unwrap_err().to_string();
    assert!(e.contains("no key"), "{e}");
}

/// Values once accepted by mistake, and an upper bound on every duration,
/// mass, count and rate, each refused with its key path.
#[test]
fn absurd_magnitudes_are_refused_with_the_key_path() {
    for (yaml, key) in [
        ("mission:\n  duration_s: 1e308\n", "mission.duration_s"),
        ("mission:\n  duration_s: 86401\n", "mission.duration_s"),
        ("mission:\n  vehicle_timeout_s: 1e9\n", "mission.vehicle_timeout_s"),
        ("mission:\n  takeoff_altitude_m: 1e4\n", "mission.takeoff_altitude_m"),
        ("controller:\n  vehicle:\n    mass_kg: 1e300\n", "controller.vehicle.mass_kg"),
        ("controller:\n  vehicle:\n    mass_kg: 1121\n", "controller.vehicle.mass_kg"),
        ("controller:\n  vehicle:\n    gravity_mps2: 98\n", "controller.vehicle.gravity_mps2"),
        (
            "controller:\n  learner:\n    max_policy_iterations: 4000000000\n",
            "controller.learner.max_policy_iterations",
        ),
        (
            "controller:\n  learner:\n    convergence_consecutive: 1000000\n",
            "controller.learner.convergence_consecutive",
        ),
        ("controller:\n  learner:\n    max_window_s: 1e6\n", "controller.learner.max_window_s"),
        ("controller:\n  cost:\n    r: 1e300\n", "controller.cost.r"),
        (
            "controller:\n  behaviour:\n    k_position_n_per_m: 1e9\n",
            "controller.behaviour.k_position_n_per_m",
        ),
        (
            "controller:\n  reference:\n    kind: hover\n    position_enu_m: [0, 0, 1e7]\n    anchor: start\n",
            "controller.reference.position_enu_m[2]",
        ),
        (
            "controller:\n  mass_estimator:\n    mass_ratio_max: 1e300\n",
            "controller.mass_estimator.mass_ratio_max",
        ),
        (
            "controller:\n  mass_change:\n    rearm_s: 1e300\n",
            "controller.mass_change.rearm_s",
        ),
        ("link:\n  stream_rate_hz: 1001\n", "link.stream_rate_hz"),
        ("records:\n  log_rate_hz: 1e6\n", "records.log_rate_hz"),
        ("failsafe:\n  state_timeout_s: 1e308\n", "failsafe.state_timeout_s"),
        ("failsafe:\n  max_invalid_states: 4000000000\n", "failsafe.max_invalid_states"),
        ("failsafe:\n  max_weight_abs: 1e300\n", "failsafe.max_weight_abs"),
        ("records:\n  checkpoint_file: summary.json\n", "records.checkpoint_file"),
    ] {
        let e = refused(yaml);
        assert!(e.contains(key), "{yaml}: {e}");
    }
    // The bounds are inclusive and the shipped values far inside them.
    assert!(Config::from_yaml_str("mission:\n  duration_s: 86400\n").is_ok());
    assert!(Config::from_yaml_str("controller:\n  vehicle:\n    mass_kg: 100\n    hover_thrust_norm: 0.5\n  cost:\n    kappa_n: 10\n").is_ok());
}

/// 200 kB of `[` (over a minute of CPU in serde_yaml before this check:
/// docs/daemon.md, "Configuration") and other pathological texts are refused in well under a
/// second, before serde_yaml sees them; the size cap holds.
#[test]
fn pathological_yaml_is_refused_quickly() {
    use irl_pilot::config::{MAX_CONFIG_BYTES, MAX_FLOW_DEPTH};
    let cases = [
        ("200 kB of [", "[".repeat(200_000)),
        (
            "60 kB of [ under a key",
            format!("link: {}", "[".repeat(60_000)),
        ),
        (
            "60 kB of nested {a:",
            format!("a: {}", "{a: ".repeat(15_000)),
        ),
        (
            "depth 33",
            format!(
                "a: {}{}\n",
                "[".repeat(MAX_FLOW_DEPTH + 1),
                "]".repeat(MAX_FLOW_DEPTH + 1)
            ),
        ),
        // Brackets hidden from a naive scanner behind comments: still
        // bounded by the total count of openers.
        ("[ # ] lines", "a: [ # ]\n".repeat(6_000)),
        (
            "too large",
            format!("# {}\n{{}}\n", "x".repeat(MAX_CONFIG_BYTES)),
        ),
    ];
    for (name, text) in &cases {
        let t0 = std::time::Instant::now();
        let e = refused(text);
        let dt = t0.elapsed();
        assert!(dt.as_secs_f64() < 0.2, "{name}: {dt:?}");
        assert!(!e.is_empty(), "{name}");
    }
    // A file over the cap is not even read whole.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.yaml");
    std::fs::write(&p, "[".repeat(200_000)).unwrap();
    let t0 = std::time::Instant::now();
    let e = Config::from_file(&p).unwrap_err().to_string();
    assert!(
        t0.elapsed().as_secs_f64() < 0.2 && e.contains("bytes"),
        "{e}"
    );
    // What a config needs still parses: a list of lists, comments with
    // brackets, quoted brackets.
    let ok = "# [see docs]\ncontroller:\n  reference:\n    kind: waypoints\n    points_enu_m: [[0, 0, 1], [1, 0, 1]]\n    max_speed_mps: 1\n    max_accel_mps2: 1\n    dwell_s: 0\n    anchor: start\nrecords:\n  dir: \"out[1]\"\n";
    Config::from_yaml_str(ok).unwrap();
}

/// `run` refuses a bad configuration with exit status 3, which the unit
/// does not restart (a crash, 1, would be restarted every 2 s forever).
#[test]
fn run_refuses_a_bad_config_with_exit_3() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in [
        ("empty.yaml", "# cut here\n"),
        ("bad.yaml", "mission:\n  duration_s: 1e308\n"),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
            .args(["run", "--resume", "--config"])
            .arg(&p)
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{name}: {err}");
        assert!(err.contains("refused to start"), "{err}");
    }
}

/// `check-config` refuses a `.plan` with an item the daemon does not fly,
/// naming the item's index and command id; the shipped example passes.
#[test]
fn check_config_refuses_a_plan_item_it_cannot_fly() {
    let dir = tempfile::tempdir().unwrap();
    let good = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/plans/five_waypoints.plan"
    );
    let mut plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(good).unwrap()).unwrap();
    // DO_CHANGE_SPEED (178) as item 2.
    plan["mission"]["items"][2]["command"] = 178.into();
    let bad = dir.path().join("bad.plan");
    std::fs::write(&bad, plan.to_string()).unwrap();
    let yaml =
        |file: &str| format!("controller:\n  reference:\n    kind: plan\n    file: {file}\n");
    let e = refused(&yaml(bad.to_str().unwrap()));
    assert!(
        e.contains("controller.reference.file")
            && e.contains("mission item 2")
            && e.contains("command 178"),
        "{e}"
    );
    assert!(Config::from_yaml_str(&yaml(good)).is_ok());
    let cfg = dir.path().join("c.yaml");
    std::fs::write(&cfg, yaml(bad.to_str().unwrap())).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .arg("check-config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("mission item 2: command 178"), "{text}");
}
