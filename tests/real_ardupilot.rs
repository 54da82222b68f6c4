//! The daemon beside the real ArduCopter SITL, as a user
//! following docs/autopilots.md deploys it: the shipped
//! `config/ardupilot.yaml` with only the link URL (SERIAL1), the records
//! directory and a shorter mission changed; `GUID_OPTIONS` 8 set from the
//! ground-station port like a user sets it in a GCS. The daemon arms (its
//! refusals retried until the EKF uses GPS), takes off in GUIDED, enters
//! GUIDED_NOGPS, learns, switches, flies the figure-8, hands back to GUIDED.
//!
//! Needs the peer: `IRL_PEERS_DIR` (default `../shared/peers` from the
//! repository root) must hold `arducopter/run.sh`; without it the test
//! skips and says so (fails under `IRL_REQUIRE_PEERS=1`). ArduCopter instance 2 (SERIAL0 tcp 5780, SERIAL1 tcp
//! 5782), in real time (`-s 1`): the numbers asserted are the targets in
//! docs/autopilots.md at the speed a vehicle flies; the whole run is about 100 s
//! wall (40 s of it the SITL's EKF waiting for GPS).

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavParamType, COMMAND_LONG_DATA, LOCAL_POSITION_NED_DATA, PARAM_SET_DATA,
};
use mavlink::{MavConnection, MavHeader, MavlinkVersion, MessageData};

use irl_testkit::peers;
use peers::Group;

const INSTANCE: u16 = 2;
/// Flight time in GUIDED_NOGPS (vehicle s): switch <= 15 s, then learned.
const MISSION_S: f64 = 30.0;
/// Watched after the daemon exits (vehicle s).
const WATCH_S: f64 = 10.0;

/// What the ground-station port (SERIAL0) saw.
#[derive(Default)]
struct Seen {
    /// (time_boot_ms, z down m) of every LOCAL_POSITION_NED.
    lpn: Vec<(u32, f32)>,
    guid_options: Option<f32>,
    mode: Option<u32>,
}

type Conn = Arc<mavlink::Connection<MavMessage>>;

fn send(c: &Conn, m: MavMessage) {
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let _ = c.send(&h, &m);
}

fn command(cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: cmd,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

fn wait_for(what: &str, secs: u64, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "{what}: not within {secs} s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `IRL_AP_SIGNED=1`: the same flight with MAVLink 2 signing set up on the
/// vehicle and `link.signing` on (an evaluation run, not CI's).
fn signed() -> bool {
    std::env::var("IRL_AP_SIGNED").is_ok_and(|v| v == "1")
}

const SIGNING_KEY_HEX: &str = "c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5c5";

/// The shipped config, changed only in url, records dir and duration (and
/// signing with `IRL_AP_SIGNED`).
fn config(records: &Path) -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/ardupilot.yaml");
    let mut v: serde_yaml::Value = serde_yaml::from_str(&std::fs::read_to_string(path).unwrap())
        .expect("config/ardupilot.yaml");
    let url = format!("tcpout:127.0.0.1:{}", 5762 + 10 * INSTANCE);
    v["link"]["url"] = url.into();
    v["records"]["dir"] = records.to_str().unwrap().into();
    v["mission"]["duration_s"] = MISSION_S.into();
    if signed() {
        let key = records.join("signing.key");
        std::fs::write(&key, SIGNING_KEY_HEX).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        let mut s = serde_yaml::Mapping::new();
        s.insert("key_file".into(), key.to_str().unwrap().into());
        v["link"]["signing"] = serde_yaml::Value::Mapping(s);
    }
    serde_yaml::to_string(&v).unwrap()
}

fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn daemon_learns_and_hands_back_beside_arducopter() {
    let Some(run_sh) = peers::run_sh("arducopter") else {
        return;
    };
    let work = tempfile::tempdir().unwrap();
    let records = work.path().join("records");
    std::fs::create_dir_all(&records).unwrap();
    let _sitl = Group::spawn(
        Command::new(&run_sh)
            .args(["-I", &INSTANCE.to_string(), "-s", "1", "-w"])
            .arg(work.path().join("sitl"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
        "ArduCopter",
    );

    // The ground station on SERIAL0 (the SITL waits for it before it runs).
    let gcs_url = format!("tcpout:127.0.0.1:{}", 5760 + 10 * INSTANCE);
    let t = Instant::now();
    let mut conn = loop {
        match mavlink::connect::<MavMessage>(&gcs_url) {
            Ok(c) => break c,
            Err(e) if t.elapsed() < Duration::from_secs(30) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(e) => panic!("ArduCopter SERIAL0 {gcs_url}: {e}"),
        }
    };
    conn.set_protocol_version(MavlinkVersion::V2);
    let conn: Conn = Arc::new(conn);
    let seen = Arc::new(Mutex::new(Seen::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let reader = {
        let (conn, seen, stop) = (conn.clone(), seen.clone(), stop.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                let Ok((h, m)) = conn.recv() else {
                    std::thread::sleep(Duration::from_millis(10));
                    continue;
                };
                let mut s = seen.lock().unwrap();
                match m {
                    MavMessage::LOCAL_POSITION_NED(p) => s.lpn.push((p.time_boot_ms, p.z)),
                    MavMessage::PARAM_VALUE(p)
                        if p.param_id.to_str().ok() == Some("GUID_OPTIONS") =>
                    {
                        s.guid_options = Some(p.param_value)
                    }
                    MavMessage::HEARTBEAT(hb) if h.component_id == 1 => {
                        s.mode = Some(hb.custom_mode)
                    }
                    _ => {}
                }
            }
        })
    };
    // As a user does in the GCS: GUID_OPTIONS 8 (thrust as thrust), and the
    // position at 10 Hz on this port to watch the hand-back.
    let mut id = [0u8; 16];
    id[..12].copy_from_slice(b"GUID_OPTIONS");
    let t = Instant::now();
    while seen.lock().unwrap().guid_options != Some(8.0) {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "GUID_OPTIONS 8 not echoed"
        );
        send(
            &conn,
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 8.0,
                target_system: 1,
                target_component: 1,
                param_id: id.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_INT8,
            }),
        );
        send(
            &conn,
            command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                LOCAL_POSITION_NED_DATA::ID as f32,
                100_000.0,
            ),
        );
        std::thread::sleep(Duration::from_millis(500));
    }

    // A position estimate first (LOCAL_POSITION_NED flows once the EKF has
    // its origin), as a user starts the daemon once the GCS shows the
    // vehicle's position; the daemon retries arming until the EKF uses GPS.
    let lpn_interval = command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        LOCAL_POSITION_NED_DATA::ID as f32,
        100_000.0,
    );
    let mut n = 0u32;
    wait_for("LOCAL_POSITION_NED on SERIAL0", 90, || {
        n += 1;
        if n % 20 == 0 {
            send(&conn, lpn_interval.clone());
        }
        !seen.lock().unwrap().lpn.is_empty()
    });

    if signed() {
        // As MAVProxy's `signing setup`: the key and the signing time, on SERIAL0.
        let mut key = [0u8; 32];
        for (i, b) in key.iter_mut().enumerate() {
            *b = u8::from_str_radix(&SIGNING_KEY_HEX[2 * i..2 * i + 2], 16).unwrap();
        }
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_micros() as u64;
        send(
            &conn,
            MavMessage::SETUP_SIGNING(mavlink::dialects::common::SETUP_SIGNING_DATA {
                initial_timestamp: (now - 1_420_070_400_000_000) / 10,
                target_system: 1,
                target_component: 1,
                secret_key: key,
            }),
        );
        std::thread::sleep(Duration::from_millis(500));
    }

    // The daemon, with the shipped config.
    let cfg_path = work.path().join("ardupilot-sitl.yaml");
    std::fs::File::create(&cfg_path)
        .unwrap()
        .write_all(config(&records).as_bytes())
        .unwrap();
    let log = std::fs::File::create(work.path().join("daemon.log")).unwrap();
    let mut daemon = Group::spawn(
        Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
            .arg("run")
            .arg("--config")
            .arg(&cfg_path)
            .stdout(log.try_clone().unwrap())
            .stderr(log),
        "irl-pilot",
    );
    let t = Instant::now();
    let status = loop {
        if let Some(s) = daemon.0.try_wait().unwrap() {
            break s;
        }
        if t.elapsed() > Duration::from_secs(150) {
            let log = std::fs::read_to_string(work.path().join("daemon.log")).unwrap_or_default();
            panic!("daemon still running after 150 s; log:\n{log}");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let log = std::fs::read_to_string(work.path().join("daemon.log")).unwrap_or_default();
    let tail: String = log.lines().rev().take(30).collect::<Vec<_>>().join("\n");
    assert!(
        status.success(),
        "daemon exited {status}; log (last lines, reversed):\n{tail}"
    );

    // Hand-back: altitude held for WATCH_S of vehicle time.
    let end_ms = seen
        .lock()
        .unwrap()
        .lpn
        .last()
        .expect("no LOCAL_POSITION_NED")
        .0;
    wait_for("LOCAL_POSITION_NED after the hand-back", 60, || {
        seen.lock()
            .unwrap()
            .lpn
            .last()
            .is_some_and(|&(t, _)| t as f64 >= end_ms as f64 + WATCH_S * 1e3)
    });
    let (z_band, mode) = {
        let s = seen.lock().unwrap();
        let z: Vec<f32> = s
            .lpn
            .iter()
            .filter(|&&(t, _)| t >= end_ms)
            .map(|&(_, z)| z)
            .collect();
        let z0 = z[0];
        let dev = z.iter().map(|&x| (x - z0).abs()).fold(0.0f32, f32::max);
        (dev, s.mode)
    };
    stop.store(true, Ordering::Relaxed);
    drop(reader);

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(records.join("summary.json")).unwrap())
            .unwrap();
    let flight = &summary["flight"];
    let learned = &summary["learned"];
    let link = &flight["vehicle_link"];
    eprintln!("vehicle link: {link}");
    if signed() {
        assert!(link["received"].as_u64().unwrap() > 1000, "{link}");
        assert_eq!(link["bad_signature"], 0, "{link}");
        assert_eq!(link["unsigned_refused"], 0, "{link}");
    }
    let mass = flight["mass_estimate_kg"].as_f64().unwrap();
    let cfg: irl_pilot::config::Config =
        irl_pilot::config::Config::from_yaml_str(&config(&records)).unwrap();
    let c = &cfg.controller.cost;
    let opt = irl_core::lqr::ideal_weights(mass, c.q_position, c.q_velocity, c.r, c.kappa_n);
    let actor: Vec<Vec<f64>> = learned["actor"]
        .as_array()
        .unwrap()
        .iter()
        .map(f64s)
        .collect();
    let rel_err = (0..3)
        .flat_map(|i| (0..2).map(move |j| (i, j)))
        .map(|(i, j)| (actor[i][j] - opt.actor[i][j]).abs() / opt.actor[i][j])
        .fold(0.0, f64::max);
    let quad = actor
        .iter()
        .flat_map(|a| a[2..].iter())
        .fold(0.0f64, |m, x| m.max(x.abs()));
    let latency = &flight["control_latency_us"];
    eprintln!(
        "ArduCopter SITL -s 1: switched {} s after GUIDED_NOGPS, actor rel err {rel_err:.4} \
         (mass in use {mass:.4} kg), quadratic max {quad:.4}, hand-back |dz| max {z_band:.3} m \
         in mode {mode:?}, latency p50/p99/max {}/{}/{} us",
        learned["switched_at_s"].as_f64().unwrap_or(f64::NAN),
        latency["p50_us"],
        latency["p99_us"],
        latency["max_us"]
    );
    assert_eq!(flight["outcome"]["outcome"], "completed", "{flight}");
    let switched = learned["switched_at_s"].as_f64();
    assert!(
        switched.is_some_and(|t| t <= 15.0),
        "not switched within 15 s of GUIDED_NOGPS: {learned}"
    );
    assert!(
        rel_err <= 0.03,
        "actor {actor:?} vs optimum {:?}",
        opt.actor
    );
    assert!(quad <= 0.01, "quadratic actor terms up to {quad}");
    assert_eq!(flight["failsafes"], serde_json::json!([]), "{flight}");
    assert_eq!(
        summary["relearn"],
        serde_json::json!([]),
        "re-learned at constant mass"
    );
    assert!(
        z_band <= 0.3,
        "altitude moved {z_band} m after the hand-back"
    );
    assert_eq!(mode, Some(4), "not in GUIDED after the hand-back");

    // The learned policy on the figure-8, from 2 s after the switch to the
    // hand-back: measured 0.009 m over 150 s missions (ap_eval.py), where
    // ArduCopter's own position controller flies the same figure-8 at
    // 0.024 m (own_controller_figure8.py); 0.019 m before the
    // velocity-offset filter.
    let log = peers::flight_log(&records.join("flight.jsonl"));
    let event_t = |kind: &str, text: &str| {
        log.iter()
            .find(|r| {
                r["type"] == "event"
                    && r["kind"] == kind
                    && r["text"].as_str().is_some_and(|t| t.contains(text))
            })
            .and_then(|r| r["t_s"].as_f64())
    };
    let switch = event_t("switch", "").expect("switch event");
    let end = event_t("statustext", "mission complete").expect("mission end event");
    let rms = peers::learned_tracking_rms_m(&log, switch + 2.0, end);
    eprintln!("figure-8 RMS of the learned policy {rms:.4} m");
    assert!(rms <= 0.02, "learned figure-8 RMS {rms:.4} m");
}
