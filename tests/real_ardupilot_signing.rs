//! MAVLink 2 signing against real ArduCopter SITL (`../shared/peers`, or
//! `IRL_PEERS_DIR`), instance 4 (`IRL_AP_SIGNING_INSTANCE`): a ground
//! station sets up signing on the vehicle (SETUP_SIGNING on SERIAL0), then
//! the daemon, with the shipped `config/ardupilot.yaml` and `link.signing`
//! on, connects to the companion port SERIAL1 three times:
//! - the right key: every frame from ArduPilot verifies, ArduPilot answers
//!   the daemon's signed parameter reads and stream requests (COMMAND_LONG);
//! - a wrong key: every ArduPilot frame is refused and counted, none acted on;
//! - no signing: ArduPilot ignores the daemon's unsigned requests (the
//!   parameter read is never answered).
//!
//! The vehicle stays on the ground (`mission.arm_and_takeoff` off), so each
//! run ends by itself. Wall time about 35 s. Skips (loudly) without the
//! peer or a Python for pymavlink: `testkit/src/prereq.rs`.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use irl_pilot::config::{Config, SigningConfig};

use irl_testkit::peers;
use peers::Group;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

struct Run {
    summary: serde_json::Value,
    log: String,
}

/// The daemon with the shipped ArduPilot config, changed only in the link
/// URL, the records directory, signing and how long it waits.
fn run_daemon(port: u16, dir: &Path, signing: Option<SigningConfig>) -> Run {
    let mut c = Config::from_file(repo().join("config/ardupilot.yaml")).unwrap();
    c.link.url = format!("tcpout:127.0.0.1:{port}");
    c.link.signing = signing;
    c.records.dir = dir.join("records");
    // On the ground throughout: this test is about the link, not a flight.
    c.mission.arm_and_takeoff = false;
    c.mission.vehicle_timeout_s = 8.0;
    c.mission.takeoff_timeout_s = 6.0;
    let cfg = dir.join("config.yaml");
    std::fs::write(&cfg, serde_yaml::to_string(&c).unwrap()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["run", "--config"])
        .arg(&cfg)
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let summary = std::fs::read_to_string(c.records.dir.join("summary.json")).unwrap_or_else(|e| {
        panic!(
            "no summary.json ({e}):\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    Run {
        summary: serde_json::from_str(&summary).unwrap(),
        log: format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    }
}

fn signing(key_file: &Path) -> SigningConfig {
    SigningConfig {
        key_file: key_file.to_path_buf(),
        vehicle_link_id: 1,
        gcs_link_id: 2,
        allow_unsigned: false,
        timestamp_file: "signing-timestamp".into(),
    }
}

fn key_file(dir: &Path, name: &str, hex: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, hex).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

#[test]
fn signed_companion_link_with_real_ardupilot() {
    let Some(run_sh) = peers::run_sh("arducopter") else {
        return;
    };
    // The ground station that sets signing up is pymavlink.
    let Some(python) = irl_testkit::prereq::python() else {
        return;
    };
    let instance: u16 = std::env::var("IRL_AP_SIGNING_INSTANCE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let (serial0, serial1) = (5760 + 10 * instance, 5762 + 10 * instance);
    let work = tempfile::tempdir().unwrap();
    // Five times real time: the EKF has its origin after ~8 s of wall time.
    let _ap = Group::spawn(
        Command::new(&run_sh)
            .args(["-I", &instance.to_string(), "-s", "5", "-w"])
            .arg(work.path().join("ap"))
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
        "ArduCopter",
    );
    let key = "a7".repeat(32);
    let setup = Command::new(&python)
        .arg(repo().join("tests/ardupilot/setup_signing.py"))
        .args([&serial0.to_string(), &key])
        .output()
        .expect("running the venv's python");
    assert!(
        String::from_utf8_lossy(&setup.stdout).contains("READY"),
        "signing setup on ArduCopter failed: {}{}",
        String::from_utf8_lossy(&setup.stdout),
        String::from_utf8_lossy(&setup.stderr)
    );

    // The right key: everything verifies, ArduPilot obeys.
    let d = tempfile::tempdir().unwrap();
    let good = run_daemon(
        serial1,
        d.path(),
        Some(signing(&key_file(d.path(), "k", &key))),
    );
    let f = &good.summary["flight"];
    let link = &f["vehicle_link"];
    assert!(
        link["received"].as_u64().unwrap() > 300,
        "{link}\n{}",
        good.log
    );
    assert_eq!(link["bad_signature"], 0, "{link}");
    assert_eq!(link["unsigned_refused"], 0, "{link}");
    assert!(
        f["state_rate_hz"].as_f64().unwrap_or(0.0) > 20.0,
        "ArduPilot streams what the signed SET_MESSAGE_INTERVAL asked: {f}"
    );
    // Read over the signed link: GUID_OPTIONS (checked) and MOT_THST_HOVER.
    assert!(good.log.contains("MOT_THST_HOVER 0.390"), "{}", good.log);
    // Every signed SET_MESSAGE_INTERVAL (COMMAND_LONG) was ACKed ACCEPTED.
    assert!(
        !good.log.contains("not accepted") && !good.log.contains("no answer to"),
        "ArduPilot answers the signed commands: {}",
        good.log
    );
    assert!(
        f["outcome"]["reason"]
            .as_str()
            .unwrap_or("")
            .contains("on the ground"),
        "{f}"
    );

    // A wrong key: nothing from the vehicle is believed.
    let d = tempfile::tempdir().unwrap();
    let bad = run_daemon(
        serial1,
        d.path(),
        Some(signing(&key_file(d.path(), "k", &"5e".repeat(32)))),
    );
    let f = &bad.summary["flight"];
    let link = &f["vehicle_link"];
    assert_eq!(link["received"], 0, "{link}");
    assert!(link["bad_signature"].as_u64().unwrap() > 300, "{link}");
    assert_eq!(f["outcome"]["reason"], "no autopilot heartbeat", "{f}");

    // No signing: the daemon hears ArduPilot, ArduPilot ignores the daemon.
    let d = tempfile::tempdir().unwrap();
    let unsigned = run_daemon(serial1, d.path(), None);
    let f = &unsigned.summary["flight"];
    assert!(f["vehicle_link"]["received"].as_u64().unwrap() > 100, "{f}");
    assert!(
        !unsigned.log.contains("MOT_THST_HOVER 0.390"),
        "{}",
        unsigned.log
    );
    // (The streams the first run asked for still run: ArduPilot keeps them.)
    assert_eq!(
        f["outcome"]["reason"], "GUID_OPTIONS could not be read",
        "unsigned parameter reads are ignored: {f}"
    );
    assert_eq!(f["setpoints_sent"], 0, "{f}");
}
