//! `irl-pilot bench` end to end, short: the daemon as a child process
//! reaches OFFBOARD on the scripted PX4 stand-in and answers its states,
//! then the floor probe (the control thread's set-up with no pilot) answers
//! a fresh stand-in; the JSON report holds both. No latency bound is
//! asserted here (that is the benchmark's number, not a test's): only that
//! each figure was measured and is self-consistent.

use std::process::Command;

#[test]
fn bench_measures_the_daemon_and_the_machine_floor() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    let status = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["bench", "--seconds", "2", "--out"])
        .arg(&out)
        .env("RUST_LOG", "warn")
        .status()
        .unwrap();
    assert!(status.success());
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    // 2 s at 100 Hz, every state answered.
    assert!(r["samples"].as_u64().unwrap() >= 150, "{r}");
    assert!(f("answered_fraction") >= 0.95, "{r}");
    for who in ["daemon", "floor"] {
        let (p50, p99, max) = (
            f(&format!("{who}_p50_us")),
            f(&format!("{who}_p99_us")),
            f(&format!("{who}_max_us")),
        );
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{who}: {r}");
    }
    // The default is the vehicle configs' PM QoS request.
    assert_eq!(r["cpu_dma_latency_us"], 0, "{r}");
    // CPU time comes in 10 ms clock ticks: a 2 s run of a few us per state
    // may read 0 (seen on a fresh clone); never negative or NaN.
    assert!(f("peak_rss_mb") > 1.0 && f("cpu_percent") >= 0.0, "{r}");
}

#[test]
fn bench_refuses_a_bad_pm_qos_value_by_name() {
    let out = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["bench", "--cpu-dma-latency-us", "soon"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--cpu-dma-latency-us") && err.contains("none"),
        "{err}"
    );
}

/// `bench --setpoints-hz 50`: a ground station streams the user's
/// SET_POSITION_TARGET_LOCAL_NED to the daemon's ground-station link while
/// it flies (`reference.kind: external`): the shell hands them to the pilot
/// (before, it forwarded only commands) and the states are still answered.
#[test]
fn user_setpoints_on_the_ground_station_link_reach_the_pilot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    let status = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["bench", "--seconds", "2", "--setpoints-hz", "50", "--out"])
        .arg(&out)
        .env("RUST_LOG", "warn")
        .status()
        .unwrap();
    assert!(status.success());
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(r["setpoints_hz"], 50.0, "{r}");
    // 2 s measured plus the second before: about 150 at 50 Hz.
    let taken = r["setpoints_accepted"].as_u64().unwrap();
    assert!(taken >= 80, "{r}");
    assert!(r["answered_fraction"].as_f64().unwrap() >= 0.95, "{r}");
}
