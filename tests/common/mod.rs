//! What the daemon tests share: the daemon as a process beside the bundled
//! SITL in-process, waiting on either without fixed sleeps, and the check
//! for the Python client some of them drive (`prereq`).
#![allow(dead_code)] // each test file uses a part

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use irl_pilot::config::Config;
use irl_sitl::server::{self, ClockMode, ServerOptions};

pub use irl_testkit::prereq;

pub mod lockstep;

/// The repository root.
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The `irl-sitl` binary next to this test's `irl-pilot` (built on demand).
pub fn sitl_binary() -> PathBuf {
    let me = PathBuf::from(env!("CARGO_BIN_EXE_irl-pilot"));
    let p = me.with_file_name("irl-sitl");
    if !p.exists() {
        let profile = if me.to_string_lossy().contains("/release/") {
            vec!["--release"]
        } else {
            vec![]
        };
        let st = Command::new(env!("CARGO"))
            .args(["build", "-p", "irl-sitl", "--bin", "irl-sitl"])
            .args(profile)
            .current_dir(root())
            .status()
            .unwrap();
        assert!(st.success());
    }
    p
}

/// `config/paper.yaml` on `udpout:addr`, a mission of a day, records in `dir`;
/// written to `dir/daemon.yaml`.
pub fn daemon_config(dir: &Path, addr: &str) -> PathBuf {
    let mut cfg = Config::from_file(root().join("config/paper.yaml")).unwrap();
    cfg.link.url = format!("udpout:{addr}");
    cfg.link.heartbeat_timeout_s = 3.0;
    cfg.mission.duration_s = 86_400.0; // the upper bound: a day
    cfg.records.dir = dir.to_path_buf();
    let p = dir.join("daemon.yaml");
    std::fs::write(&p, serde_yaml::to_string(&cfg).unwrap()).unwrap();
    p
}

/// `irl-pilot run --config cfg [--resume]`, output discarded.
pub fn spawn_daemon(cfg: &Path, resume: bool) -> Child {
    let mut c = Command::new(env!("CARGO_BIN_EXE_irl-pilot"));
    c.args(["run", "--config"]).arg(cfg);
    if resume {
        c.arg("--resume");
    }
    c.env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Polls `f` every 20 ms; fails the test after `timeout_s`.
pub async fn wait_for(what: &str, timeout_s: f64, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed().as_secs_f64() < timeout_s, "timed out: {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// `kill SIG pid`.
pub fn signal(child: &Child, sig: &str) {
    irl_testkit::peers::kill(child.id() as i32, sig).unwrap();
}

/// `dir/checkpoint.json`, if it is there and parses.
pub fn checkpoint(dir: &Path) -> Option<serde_json::Value> {
    serde_json::from_slice(&std::fs::read(dir.join("checkpoint.json")).ok()?).ok()
}

/// The paper scenario in lockstep (200 ms timeout; 5x real time when the
/// companion is silent, e.g. killed): learning and the switch take ~0.1 s.
pub async fn lockstep_paper_sitl() -> server::ServerHandle {
    sitl_in_process(
        "paper.yaml",
        ClockMode::Lockstep {
            timeout: Duration::from_millis(200),
        },
        5.0,
    )
    .await
}

/// The bundled SITL in this process on `udpin:127.0.0.1:0`, `scenario`
/// (path under `sitl/scenarios`, or YAML text when it has a newline).
pub async fn sitl_in_process(
    scenario: &str,
    clock: ClockMode,
    idle_speed: f64,
) -> server::ServerHandle {
    let scenario = if scenario.contains('\n') {
        irl_sitl::Scenario::from_yaml_str(scenario).unwrap()
    } else {
        irl_sitl::Scenario::from_file(root().join("sitl/scenarios").join(scenario)).unwrap()
    };
    server::spawn(
        scenario,
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock,
            seed: 1,
            idle_speed,
        },
    )
    .await
    .unwrap()
}

/// A Python with pymavlink (the pinned packages, in `target/py-venv`), or
/// `None` when there can be none: the test then returns, having said
/// loudly that it skipped (fails under `IRL_REQUIRE_PYTHON=1`, as in CI).
pub fn python() -> Option<PathBuf> {
    prereq::python()
}
