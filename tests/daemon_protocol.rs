//! The daemon as a process and on real sockets: malformed frames on the
//! wire, telemetry on the ground-station link, the exit status systemd
//! reads, sd_notify, and pymavlink decoding what it sends; resume checks.
//! The protocol itself (handshake, failsafes, retries) is tested on a fake
//! clock against the Pilot in `pilot_protocol.rs`; the closed loop against
//! the SITL in `daemon_sitl.rs`. No test here sleeps: waits wake on the
//! daemon's own datagrams, with bounds that only a dead daemon reaches.

use std::collections::HashSet;
use std::time::Duration;

use irl_pilot::bench::FakeVehicle;
use irl_pilot::config::{Anchor, Config, ReferenceConfig};
use irl_pilot::daemon::{self, Outcome, RunOptions, RunReport};
use irl_pilot::failsafe::TriggerName;
use irl_pilot::link::profile::px4;
use tokio::sync::watch;

use irl_testkit::prereq;

fn config(fake: &FakeVehicle, dir: &std::path::Path) -> Config {
    let mut c = Config::default();
    c.controller.reference = ReferenceConfig::Hover {
        position_enu_m: [0.0, 0.0, 0.0],
        anchor: Anchor::Start,
    };
    c.link.url = fake.url();
    c.link.telemetry_rate_hz = 20.0;
    c.mission.duration_s = 1000.0;
    c.mission.hover_thrust = daemon::HoverThrustSource::Vehicle;
    c.records.dir = dir.to_path_buf();
    c
}

fn offboard(fake: &FakeVehicle) -> bool {
    px4::main_mode(fake.state().custom_mode) == px4::MAIN_OFFBOARD
}

/// Waits, woken by the daemon's own datagrams, until the stand-in is in
/// OFFBOARD; a generous bound, since a loaded machine only makes it slower.
async fn wait_offboard(fake: &FakeVehicle) {
    let ok = fake
        .wait_until(Duration::from_secs(30), |p| {
            px4::main_mode(p.ctl.custom_mode) == px4::MAIN_OFFBOARD
        })
        .await;
    assert!(ok, "no OFFBOARD within 30 s");
}

/// Waits until the daemon has answered `n` more states: it has then read
/// everything sent to it before them (one socket, in order).
async fn wait_setpoints(fake: &FakeVehicle, n: usize) {
    let n0 = fake.log().setpoints.len();
    let ok = fake
        .wait_until(Duration::from_secs(30), |p| p.log.setpoints.len() >= n0 + n)
        .await;
    assert!(ok, "the daemon stopped answering states");
}

/// Every setpoint answers an ODOMETRY that was sent (stamp = its time).
fn assert_setpoints_answer_states(fake: &FakeVehicle, injected_ms: &HashSet<u32>) {
    let log = fake.log();
    assert!(!log.setpoints.is_empty());
    for (_, sp) in &log.setpoints {
        assert!(
            !injected_ms.contains(&sp.time_boot_ms),
            "answered an injected state stamped {}",
            sp.time_boot_ms
        );
        // The fake stamps from 1 s after its start.
        assert!(sp.time_boot_ms >= 1000, "{}", sp.time_boot_ms);
    }
}

async fn start_daemon(
    cfg: Config,
) -> (
    watch::Sender<bool>,
    tokio::task::JoinHandle<Result<RunReport, daemon::DaemonError>>,
) {
    start_daemon_with(cfg, RunOptions::new).await
}

async fn start_daemon_with(
    cfg: Config,
    opts: fn(watch::Receiver<bool>) -> RunOptions,
) -> (
    watch::Sender<bool>,
    tokio::task::JoinHandle<Result<RunReport, daemon::DaemonError>>,
) {
    let (tx, rx) = watch::channel(false);
    let h = tokio::spawn(daemon::run(cfg, opts(rx)));
    (tx, h)
}

/// HEARTBEAT from (1, 1) whose autopilot byte is 200 (no such MAV_AUTOPILOT),
/// with a correct CRC.
fn bad_enum_heartbeat() -> Vec<u8> {
    use mavlink::dialects::common::*;
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0x0006_0000,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let mut b = Vec::new();
    mavlink::write_v2_msg(
        &mut b,
        mavlink::MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 9,
        },
        &hb,
    )
    .unwrap();
    let len = b[1] as usize;
    assert_eq!(len, 9);
    b[10 + 5] = 200; // payload: custom_mode(4) type(1) autopilot(1) ...
    let crc = mavlink::calculate_crc(&b[1..10 + len], 50); // HEARTBEAT CRC_EXTRA
    b[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    b
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_frames_and_other_systems_are_ignored() {
    let fake = FakeVehicle::start(100.0).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (stop, h) = start_daemon(config(&fake, dir.path())).await;
    wait_offboard(&fake).await;
    let mut injected = HashSet::new();
    for i in 0..50u64 {
        // Garbage, a frame with a broken CRC, a truncated frame.
        fake.send_raw(&[
            0xFD, 0x09, 0x00, 0x00, 0x07, 0x01, 0x01, 0x00, 0x00, 0x00, 0xFF,
        ])
        .await;
        let t_us = 900_000_000 + i * 10_000;
        injected.insert((t_us / 1000) as u32);
        let far = FakeVehicle::odometry(t_us, [100.0, -50.0, -30.0], [15.0, 0.0, 0.0]);
        let mut bytes = Vec::new();
        mavlink::write_v2_msg(
            &mut bytes,
            mavlink::MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 7,
            },
            &far,
        )
        .unwrap();
        let mut corrupt = bytes.clone();
        let n = corrupt.len();
        corrupt[n - 1] ^= 0x5A;
        fake.send_raw(&corrupt).await;
        fake.send_raw(&bytes[..bytes.len() / 2]).await;
        fake.send_raw(b"hello, this is not mavlink at all").await;
        // A CRC-valid frame that does not decode: HEARTBEAT with an
        // autopilot value outside the enum (counted as malformed).
        fake.send_raw(&bad_enum_heartbeat()).await;
        // Valid frames from another system and from a VIO companion.
        fake.send_as(2, 1, &far).await;
        fake.send_as(1, 197, &far).await;
        wait_setpoints(&fake, 1).await;
    }
    wait_setpoints(&fake, 3).await;
    stop.send(true).unwrap();
    let report = h.await.unwrap().unwrap();
    assert_eq!(report.outcome, Outcome::Shutdown, "no failsafe fired");
    assert!(report.failsafes.is_empty(), "{:?}", report.failsafes);
    assert!(report.link.wrong_sysid >= 50, "{:?}", report.link);
    assert!(report.link.malformed >= 50, "{:?}", report.link);
    assert_setpoints_answer_states(&fake, &injected);
    // Still flying level at hover: no setpoint chasing the fake state.
    for (_, sp) in &fake.log().setpoints {
        assert!(sp.q[0] > 0.99, "tilted setpoint {:?}", sp.q);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn telemetry_reaches_the_gcs_link_with_the_vehicle_sysid() {
    let fake = FakeVehicle::start(100.0).await.unwrap();
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&fake, dir.path());
    cfg.link.gcs_url = Some(format!("udpout:{}", gcs.local_addr().unwrap()));
    let (stop, h) = start_daemon(cfg).await;
    wait_offboard(&fake).await;
    let mut seen = std::collections::BTreeSet::new();
    let mut buf = vec![0u8; 2048];
    let t0 = std::time::Instant::now();
    while t0.elapsed() < Duration::from_secs(3) && seen.len() < 4 {
        let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(500), gcs.recv(&mut buf)).await
        else {
            continue;
        };
        let mut r = mavlink::MavlinkReader::new(&buf[..n]);
        while let Ok((hdr, m)) =
            r.read_message::<mavlink::dialects::common::MavMessage>(mavlink::MavlinkVersion::V2)
        {
            assert_eq!((hdr.system_id, hdr.component_id), (1, 191));
            use mavlink::dialects::common::MavMessage as M;
            let name = match m {
                M::HEARTBEAT(_) => "heartbeat".to_string(),
                M::NAMED_VALUE_FLOAT(v) => irl_pilot::link::telemetry::char_array_str(&v.name[..]),
                M::DEBUG_FLOAT_ARRAY(a) => {
                    // Weights in the paper's order: actor x starts at index 9
                    // with the behaviour policy's K1/kappa = 0.1 before any solve.
                    assert!(a.data[9] > 0.0 && a.data[9] < 1.0, "{:?}", &a.data[..24]);
                    irl_pilot::link::telemetry::char_array_str(&a.name[..])
                }
                M::STATUSTEXT(_) => "statustext".to_string(),
                _ => continue,
            };
            if ["heartbeat", "irl_phase", "irl_w", "statustext"].contains(&name.as_str()) {
                seen.insert(name);
            }
        }
    }
    stop.send(true).unwrap();
    h.await.unwrap().unwrap();
    assert_eq!(seen.len(), 4, "GCS saw {seen:?}");
}

/// An aborted mission (here: no vehicle) exits with its
/// own status, 2, which the systemd unit does not restart
/// (RestartPreventExitStatus=2); a crash stays 1 and is restarted.
#[test]
fn aborted_mission_exits_2_and_systemd_does_not_restart_it() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_path = dir.path().join("d.yaml");
    std::fs::write(
        &cfg_path,
        format!(
            "link: {{url: \"udpin:127.0.0.1:0\"}}\nmission: {{vehicle_timeout_s: 0.3}}\n\
             records: {{dir: \"{}\"}}\n",
            dir.path().display()
        ),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["run", "--config", cfg_path.to_str().unwrap()])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("mission aborted: no autopilot heartbeat"),
        "{err}"
    );
    let unit = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systemd/irl-pilot.service"
    ))
    .unwrap();
    let lines: Vec<&str> = unit.lines().map(str::trim).collect();
    assert!(lines.contains(&"Restart=on-failure"));
    assert!(lines.contains(&"RestartPreventExitStatus=2 3"));
}

/// `--resume` (which the systemd unit always passes) does
/// not fly a learned policy for parameters other than the configured ones,
/// nor one the safety gate refuses.
#[test]
fn resume_refuses_a_policy_learned_for_other_parameters() {
    use irl_pilot::controller::{Controller, Phase};
    let cfg = Config::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.yaml"))
        .unwrap()
        .controller;
    let c = &cfg.cost;
    let opt = irl_pilot::lqr::ideal_weights(
        cfg.vehicle.mass_kg,
        c.q_position,
        c.q_velocity,
        c.r,
        c.kappa_n,
    );
    let mut cp = Controller::new(&cfg).unwrap().checkpoint();
    cp.phase = Phase::Learned;
    cp.learned = Some(opt);
    assert_eq!(Controller::resume_refusal(&cfg, &cp), None);
    assert_eq!(
        Controller::resume(&cfg, &cp).unwrap().phase(),
        Phase::Learned
    );
    // Another r, kappa, mass or behaviour policy: learn afresh.
    let mut changed = vec![cfg.clone(), cfg.clone(), cfg.clone(), cfg.clone()];
    changed[0].cost.r *= 2.0;
    changed[1].cost.kappa_n *= 0.8;
    changed[2].vehicle.mass_kg *= 1.3;
    changed[3].behaviour.k_position_n_per_m *= 1.5;
    for other in &changed {
        let why = Controller::resume_refusal(other, &cp).expect("refused");
        assert!(why.contains("other parameters"), "{why}");
        let r = Controller::resume(other, &cp).unwrap();
        assert_ne!(r.phase(), Phase::Learned);
        assert!(r.supervisor().learned().is_none());
    }
    // An older checkpoint without the fingerprint.
    let mut old = cp.clone();
    old.fingerprint = None;
    assert!(Controller::resume_refusal(&cfg, &old).is_some());
    assert_ne!(
        Controller::resume(&cfg, &old).unwrap().phase(),
        Phase::Learned
    );
    // Same parameters, but a policy the gate refuses (negative z gain).
    let mut bad = cp.clone();
    bad.learned.as_mut().unwrap().actor[2][0] = -0.05;
    let why = Controller::resume_refusal(&cfg, &bad).expect("gate refuses");
    assert!(why.contains("safety gate"), "{why}");
    assert_ne!(
        Controller::resume(&cfg, &bad).unwrap().phase(),
        Phase::Learned
    );
}

/// MPC_THR_HOVER is the hover thrust at the nominal mass;
/// after a resume with a payload mass estimate (1.3 x nominal) the thrust
/// slope must still come from the nominal mass, so hovering at the estimate
/// takes 1.3 x MPC_THR_HOVER.
#[test]
fn hover_thrust_anchors_to_the_nominal_mass_after_resume() {
    use irl_pilot::controller::Controller;
    let cfg = Config::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.yaml"))
        .unwrap()
        .controller;
    let mut cp = Controller::new(&cfg).unwrap().checkpoint();
    cp.mass_estimate_kg = 1.3 * cfg.vehicle.mass_kg;
    let mut ctl = Controller::resume(&cfg, &cp).unwrap();
    ctl.set_hover_thrust_norm(0.42);
    assert!(
        (ctl.hover_thrust_norm() - 1.3 * 0.42).abs() < 1e-12,
        "{}",
        ctl.hover_thrust_norm()
    );
    ctl.set_mass_estimate_kg(cfg.vehicle.mass_kg);
    assert!((ctl.hover_thrust_norm() - 0.42).abs() < 1e-12);
}

/// The daemon-side frame path without a SITL. A vehicle
/// 1 m south of its hover reference must be pushed north (the thrust vector
/// R(q_ned_frd) * [0, 0, -T] has a positive north component, i.e. the nose
/// pitches down), one 1 m west pushed east, whatever its yaw; one 1 m below
/// its reference gets more than hover thrust. A sign flip anywhere in
/// NED <-> ENU, FRD <-> FLU or the quaternion fails this.
#[test]
fn frame_path_pushes_toward_the_reference() {
    use irl_pilot::controller::Controller;
    use irl_pilot::state::VehicleState;
    use nalgebra::{UnitQuaternion, Vector3};
    let mut cfg = Config::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.yaml"))
        .unwrap()
        .controller;
    cfg.probing.enabled = false;
    cfg.reference = ReferenceConfig::Hover {
        position_enu_m: [0.0, 0.0, 2.0],
        anchor: Anchor::Absolute,
    };
    let reference_ned = Vector3::new(0.0, 0.0, -2.0);
    let command = |offset_ned: Vector3<f64>, yaw: f64| {
        let mut ctl = Controller::new(&cfg).unwrap();
        let sp = ctl.update(&VehicleState {
            time_us: 1_000_000,
            pos_ned_m: reference_ned + offset_ned,
            vel_ned_mps: Vector3::zeros(),
            q_ned_frd: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            omega_frd_radps: Vector3::zeros(),
            specific_force_frd_mps2: None,
            airborne: true,
        });
        let thrust_ned = sp.q_ned_frd.transform_vector(&Vector3::new(0.0, 0.0, -1.0));
        (thrust_ned, sp.thrust_norm, ctl.hover_thrust_norm())
    };
    for yaw in [0.0, 1.2, -2.5] {
        let (t, _, _) = command(Vector3::new(-1.0, 0.0, 0.0), yaw);
        assert!(
            t.x > 0.01 && t.y.abs() < 1e-9 && t.z < -0.9,
            "south, yaw {yaw}: {t:?}"
        );
        let (t, _, _) = command(Vector3::new(0.0, -1.0, 0.0), yaw);
        assert!(
            t.y > 0.01 && t.x.abs() < 1e-9 && t.z < -0.9,
            "west, yaw {yaw}: {t:?}"
        );
    }
    let (t, thrust, hover) = command(Vector3::new(0.0, 0.0, 1.0), 0.0);
    assert!(thrust > hover + 0.005, "below: {thrust} vs hover {hover}");
    assert!((t - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
    let (_, thrust, hover) = command(Vector3::new(0.0, 0.0, -1.0), 0.0);
    assert!(thrust < hover - 0.005, "above: {thrust} vs hover {hover}");
}

/// Under systemd (NOTIFY_SOCKET, WATCHDOG_USEC/PID) the daemon says READY=1,
/// feeds WATCHDOG=1 from its control loop well within the period, and says
/// STOPPING=1 on SIGTERM before exiting 0. Real time (the daemon as a
/// process), but no fixed wait: it reads the socket until READY, ten
/// watchdog pings and OFFBOARD are there (about 2 s at a 600 ms period),
/// with a bound only a dead daemon reaches.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sd_notify_ready_watchdog_stopping() {
    let fake = FakeVehicle::start(100.0).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let sock_path = dir.path().join("notify.sock");
    let sock = std::os::unix::net::UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let cfg_path = dir.path().join("d.yaml");
    std::fs::write(
        &cfg_path,
        format!(
            "controller:\n  reference: {{kind: hover, position_enu_m: [0, 0, 0], anchor: start}}\n\
             link: {{url: \"{}\"}}\nmission: {{duration_s: 1000}}\nrecords: {{dir: \"{}\"}}\n",
            fake.url(),
            dir.path().display()
        ),
    )
    .unwrap();
    // WATCHDOG_PID must be the daemon's pid: exec from a shell keeps it.
    let mut child = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "WATCHDOG_PID=$$ exec '{}' run --config '{}'",
            env!("CARGO_BIN_EXE_irl-pilot"),
            cfg_path.display()
        ))
        .env("NOTIFY_SOCKET", &sock_path)
        .env("WATCHDOG_USEC", "600000")
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut msgs: Vec<(std::time::Instant, String)> = Vec::new();
    let dogs_in = |msgs: &[(std::time::Instant, String)]| {
        msgs.iter().filter(|m| m.1.contains("WATCHDOG=1")).count()
    };
    let t0 = std::time::Instant::now();
    let mut buf = [0u8; 512];
    while !(msgs.iter().any(|m| m.1.contains("READY=1")) && dogs_in(&msgs) >= 10 && offboard(&fake))
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no READY, 10 watchdog pings and OFFBOARD within 30 s: {msgs:?}"
        );
        if let Ok(n) = sock.recv(&mut buf) {
            msgs.push((
                std::time::Instant::now(),
                String::from_utf8_lossy(&buf[..n]).into(),
            ));
        }
    }
    irl_testkit::peers::kill(child.id() as i32, "-TERM").unwrap();
    let t_term = std::time::Instant::now();
    while t_term.elapsed() < Duration::from_secs(10) {
        if let Ok(n) = sock.recv(&mut buf) {
            msgs.push((
                std::time::Instant::now(),
                String::from_utf8_lossy(&buf[..n]).into(),
            ));
        }
        if msgs.iter().any(|m| m.1.contains("STOPPING=1")) {
            break;
        }
    }
    assert!(child.wait().unwrap().success());
    assert!(msgs.iter().any(|m| m.1.contains("READY=1")), "{msgs:?}");
    assert!(msgs.iter().any(|m| m.1.contains("STOPPING=1")), "{msgs:?}");
    let dogs: Vec<_> = msgs
        .iter()
        .filter(|m| m.1.contains("WATCHDOG=1") && m.0 < t_term)
        .map(|m| m.0)
        .collect();
    assert!(dogs.len() >= 10, "{} watchdog pings", dogs.len());
    for w in dogs.windows(2) {
        assert!(
            w[1] - w[0] < Duration::from_millis(600),
            "gap {:?}",
            w[1] - w[0]
        );
    }
}

/// Runs the daemon for `seconds` against `tests/pymavlink/fake_px4_for_daemon.py`
/// (with `key_hex`: a signed link); the script's JSON report and the daemon's.
/// `None` (the test returns, having said it skipped) without a Python for
/// pymavlink: `prereq::python`.
async fn fly_pymavlink_px4(
    seconds: u32,
    key_hex: Option<&str>,
    edit: impl FnOnce(&mut Config),
) -> Option<(serde_json::Value, RunReport)> {
    let python = prereq::python()?;
    use std::io::{BufRead, BufReader};
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/pymavlink/fake_px4_for_daemon.py"
    );
    let mut args = vec![script.to_string(), seconds.to_string()];
    args.extend(key_hex.map(str::to_string));
    let mut py = std::process::Command::new(&python)
        .args(&args)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", python.display()));
    let mut out = BufReader::new(py.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let port: u16 = line
        .trim()
        .strip_prefix("PORT ")
        .unwrap_or_else(|| panic!("pymavlink not usable: {line:?}"))
        .parse()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut c = Config::default();
    c.controller.reference = ReferenceConfig::Hover {
        position_enu_m: [0.0, 0.0, 0.0],
        anchor: Anchor::Start,
    };
    c.link.url = format!("udpout:127.0.0.1:{port}");
    c.link.stream_rate_hz = 50.0;
    c.link.telemetry_rate_hz = 10.0;
    c.records.dir = dir.path().to_path_buf();
    edit(&mut c);
    let (stop, rx) = watch::channel(false);
    let h = tokio::spawn(daemon::run(c, RunOptions::new(rx)));
    let report = tokio::task::spawn_blocking(move || {
        let mut l = String::new();
        out.read_line(&mut l).unwrap();
        let _ = py.wait();
        l
    })
    .await
    .unwrap();
    // The run may have ended by itself (a failsafe).
    let _ = stop.send(true);
    // The peer is gone by now: the hand-back is retried, then given up.
    let run = tokio::time::timeout(Duration::from_secs(30), h)
        .await
        .expect("the daemon stops within 30 s")
        .unwrap()
        .expect("the daemon's run");
    let r: serde_json::Value =
        serde_json::from_str(&report).unwrap_or_else(|e| panic!("{e}: {report}"));
    Some((r, run))
}

/// pymavlink (an independent MAVLink implementation) plays PX4 and decodes
/// everything the daemon sends: identity, setpoints stamped with the state
/// they answer, telemetry names, the `irl_w` array, the offboard handshake.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_decodes_the_daemon() {
    let Some((r, _)) = fly_pymavlink_px4(4, None, |_| {}).await else {
        return;
    };
    assert_eq!(r["bad"], 0, "{r}");
    let hb = &r["heartbeats"][0];
    // sysid 1, comp 191, ONBOARD_CONTROLLER (18), autopilot INVALID (8), base_mode 0, ACTIVE (4)
    assert_eq!(hb, &serde_json::json!([1, 191, 18, 8, 0, 4]), "{r}");
    assert_eq!(r["offboard"], true, "{r}");
    let n = r["setpoints"].as_u64().unwrap();
    assert!(n > 50, "{r}");
    assert_eq!(
        r["setpoint_stamps_matched"], n,
        "every setpoint carries a state's stamp"
    );
    // PX4 gets attitude, thrust and the yaw rate (roll/pitch rates masked: 3).
    assert_eq!(r["type_masks"], serde_json::json!([3]));
    assert!(r["max_q_norm_err"].as_f64().unwrap() < 1e-6);
    let cmds = r["commands"].as_array().unwrap();
    assert!(
        cmds.iter()
            .any(|c| c[0] == 511 && c[1] == 331.0 && c[2] == 20000.0),
        "{r}"
    );
    for name in ["irl_phase", "irl_iter", "irl_resid", "irl_cost", "irl_mass"] {
        assert!(
            r["named"].as_array().unwrap().iter().any(|v| v == name),
            "{name}: {r}"
        );
    }
    let a = &r["arrays"][0];
    assert_eq!(
        (a[0].as_str(), a[1].as_u64(), a[2].as_u64()),
        (Some("irl_w"), Some(24), Some(58))
    );
    assert!(r["statustexts"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t.as_str().unwrap().contains("OFFBOARD accepted")));
}

/// MAVLink 2 signing checked by pymavlink: with `link.signing`, every frame
/// the daemon sends verifies with the shared key (none unsigned, none bad),
/// the vehicle's signed frames fly it, and the unsigned and wrongly signed
/// HEARTBEATs the script forges (saying MANUAL: believed, they would end the
/// flight) are refused and counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signed_link_verified_by_pymavlink_refuses_forgeries() {
    let key = "3c".repeat(32);
    let (kdir, key_file) = key_file(&key);
    let Some((r, run)) = fly_pymavlink_px4(4, Some(&key), |c| {
        c.link.signing = Some(irl_pilot::config::SigningConfig {
            key_file,
            vehicle_link_id: 1,
            gcs_link_id: 2,
            allow_unsigned: false,
            timestamp_file: "signing-timestamp".into(),
        });
    })
    .await
    else {
        return;
    };
    assert_eq!(r["bad"], 0, "pymavlink refused frames of the daemon: {r}");
    assert_eq!(r["badsig"], 0, "{r}");
    assert!(r["goodsig"].as_u64().unwrap() > 100, "{r}");
    assert_eq!(r["offboard"], true, "{r}");
    assert!(r["setpoints"].as_u64().unwrap() > 50, "{r}");
    let forged = r["forged"].as_u64().unwrap();
    assert!(forged >= 10, "{r}");
    // Half unsigned, half signed with another key: all refused.
    assert_eq!(run.link.unsigned_refused, forged / 2, "{:?}", run.link);
    assert_eq!(run.link.bad_signature, forged / 2, "{:?}", run.link);
    // (The script stops first, so the state goes stale before the stop.)
    assert_eq!(
        run.outcome,
        Outcome::Shutdown,
        "a forged MANUAL must not end the flight"
    );

    // The same with `allow_unsigned`: the unsigned forgery gets through
    // and ends the flight, so the check above can fail.
    let Some((r, run)) = fly_pymavlink_px4(4, Some(&key), |c| {
        c.link.signing = Some(irl_pilot::config::SigningConfig {
            key_file: kdir.path().join("signing.key"),
            vehicle_link_id: 1,
            gcs_link_id: 2,
            allow_unsigned: true,
            timestamp_file: "signing-timestamp".into(),
        });
    })
    .await
    else {
        return;
    };
    assert!(run.link.unsigned_accepted > 0, "{:?} {r}", run.link);
    assert_eq!(
        run.outcome,
        Outcome::Failsafe {
            trigger: TriggerName::OffboardLost
        }
    );
}

/// A signing key file holding `key` (hex), readable by its owner only, as
/// the daemon requires; the directory lives as long as the returned guard.
fn key_file(key: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("signing.key");
    std::fs::write(&path, key).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    (dir, path)
}

/// A daemon checkpoint file for `cfg`, as JSON to edit: the controller's
/// fresh checkpoint, or with the closed-form optimum flying (`learned`).
fn checkpoint_json(cfg: &Config, learned: bool) -> serde_json::Value {
    use irl_pilot::controller::{Controller, Phase};
    let mut cp = Controller::new(&cfg.controller).unwrap().checkpoint();
    if learned {
        let c = &cfg.controller.cost;
        cp.phase = Phase::Learned;
        cp.learned = Some(irl_pilot::lqr::ideal_weights(
            cfg.controller.vehicle.mass_kg,
            c.q_position,
            c.q_velocity,
            c.r,
            c.kappa_n,
        ));
    }
    serde_json::to_value(irl_pilot::record::CheckpointFile {
        version: 1,
        reason: "switch".into(),
        vehicle_time_s: 42.0,
        weights: vec![0.1; 24],
        controller: cp,
    })
    .unwrap()
}

fn files_in(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Every checkpoint field is validated as strictly as
/// the configuration. Each hand-edited or corrupt checkpoint is refused
/// with the field named, and moved aside byte for byte (never left where
/// the run would overwrite it); a valid one resumes and stays in place.
#[test]
fn bad_checkpoints_are_refused_with_the_field_and_moved_aside() {
    use irl_pilot::record::{prepare_resume, Resume};
    let mut cfg =
        Config::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.yaml")).unwrap();
    let good = checkpoint_json(&cfg, true);
    let edit = |ptr: &str, v: serde_json::Value| {
        let mut j = good.clone();
        *j.pointer_mut(ptr).unwrap_or_else(|| panic!("{ptr}")) = v;
        serde_json::to_string_pretty(&j).unwrap()
    };
    let text = serde_json::to_string_pretty(&good).unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "mass 50 kg",
            edit("/controller/mass_estimate_kg", 50.0.into()),
            "controller.mass_estimate_kg",
        ),
        (
            "mass 0",
            edit("/controller/mass_estimate_kg", 0.0.into()),
            "controller.mass_estimate_kg",
        ),
        (
            "behaviour gains -5",
            edit(
                "/controller/behaviour",
                serde_json::json!({"kind": "linear", "k_position": -5.0, "k_velocity": -5.0}),
            ),
            "controller.behaviour.k_position",
        ),
        (
            "behaviour gains 3 (not the configured 1)",
            edit(
                "/controller/behaviour",
                serde_json::json!({"kind": "linear", "k_position": 3.0, "k_velocity": 1.0}),
            ),
            "controller.behaviour.k_position",
        ),
        (
            "behaviour actor with a negative gain",
            edit(
                "/controller/behaviour",
                serde_json::json!({"kind": "actor", "weights": [[0.1, 0.1, 0, 0, 0], [0.1, 0.1, 0, 0, 0], [-0.5, 0.1, 0, 0, 0]]}),
            ),
            "controller.behaviour.weights",
        ),
        // serde_json writes NaN as null; a literal NaN is not JSON at all.
        (
            "NaN learned weight (null)",
            edit("/controller/learned/critic/3", serde_json::Value::Null),
            "controller.learned.critic[3]",
        ),
        (
            "NaN learned weight (literal)",
            text.replacen("\"critic\": [\n", "\"critic\": [\n NaN,", 1),
            "controller.learned.critic[0]",
        ),
        (
            "huge learned weight",
            edit("/controller/learned/actor/1/4", 1e300.into()),
            "controller.learned.actor[1][4]",
        ),
        (
            "huge telemetry weight",
            edit("/weights/7", 5e3.into()),
            "weights[7]",
        ),
        (
            "hover thrust 1.5",
            edit("/controller/hover_thrust_norm", 1.5.into()),
            "controller.hover_thrust_norm",
        ),
        (
            "hover thrust 0",
            edit("/controller/hover_thrust_norm", 0.0.into()),
            "controller.hover_thrust_norm",
        ),
        (
            "version 7",
            edit("/controller/version", 7.into()),
            "controller.version",
        ),
        (
            "fingerprint mass 1e300",
            edit("/controller/fingerprint/mass_kg", 1e300.into()),
            "controller.fingerprint.mass_kg",
        ),
        (
            "vehicle time -1",
            edit("/vehicle_time_s", (-1.0).into()),
            "vehicle_time_s",
        ),
        (
            "reason with a newline",
            edit("/reason", "switch\nFAKE LOG LINE".into()),
            "reason",
        ),
        (
            "unknown field",
            edit(
                "/controller/fingerprint",
                serde_json::json!({"mass_kg": 1.121, "evil": 1}),
            ),
            "controller.fingerprint",
        ),
        (
            "truncated JSON",
            text[..text.len() * 2 / 3].to_string(),
            "controller",
        ),
        ("empty file", String::new(), ""),
    ];
    for (name, bytes, field) in &cases {
        let dir = tempfile::tempdir().unwrap();
        cfg.records.dir = dir.path().to_path_buf();
        let path = cfg.records.checkpoint_path();
        std::fs::write(&path, bytes).unwrap();
        match prepare_resume(&cfg, &path).unwrap() {
            Resume::Rejected { reason, aside, .. } => {
                assert!(reason.contains(field), "{name}: `{field}` not in: {reason}");
                assert!(!path.exists(), "{name}: still in place");
                assert!(
                    aside
                        .file_name()
                        .unwrap()
                        .to_string_lossy()
                        .starts_with("checkpoint.json.rejected-"),
                    "{name}: {}",
                    aside.display()
                );
                assert_eq!(
                    std::fs::read(&aside).unwrap(),
                    bytes.as_bytes(),
                    "{name}: bytes changed"
                );
            }
            other => panic!("{name}: accepted: {other:?}"),
        }
    }
    // The good one resumes its learned policy and stays where it is.
    let dir = tempfile::tempdir().unwrap();
    cfg.records.dir = dir.path().to_path_buf();
    let path = cfg.records.checkpoint_path();
    std::fs::write(&path, &text).unwrap();
    match prepare_resume(&cfg, &path).unwrap() {
        Resume::Valid {
            refused: None,
            aside: None,
            ..
        } => {}
        other => panic!("{other:?}"),
    }
    assert_eq!(files_in(dir.path()), ["checkpoint.json"]);
    // A payload mass within the estimator's bounds is no reason to refuse.
    std::fs::write(
        &path,
        edit("/controller/mass_estimate_kg", (1.3 * 1.121).into()),
    )
    .unwrap();
    assert!(matches!(
        prepare_resume(&cfg, &path).unwrap(),
        Resume::Valid { refused: None, .. }
    ));
    // A policy learned for other parameters is valid but not flown: kept
    // aside too, since the run would overwrite it at its next switch.
    cfg.controller.cost.r *= 2.0;
    match prepare_resume(&cfg, &path).unwrap() {
        Resume::Valid {
            refused: Some(why),
            aside: Some(aside),
            ..
        } => {
            assert!(why.contains("other parameters"), "{why}");
            assert!(aside.exists() && !path.exists());
        }
        other => panic!("{other:?}"),
    }
}

/// A second rejection in the same second never overwrites the first, and
/// the temp files of killed runs are removed (not this process's own, nor
/// anything else).
#[test]
fn moved_aside_files_are_never_overwritten_and_stale_temp_files_go() {
    use irl_pilot::record::{move_aside, remove_stale_temp_files};
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("checkpoint.json");
    let mut aside = Vec::new();
    for i in 0..3 {
        std::fs::write(&p, format!("{i}")).unwrap();
        aside.push(move_aside(&p).unwrap());
    }
    for (i, a) in aside.iter().enumerate() {
        assert_eq!(std::fs::read_to_string(a).unwrap(), format!("{i}"));
    }
    let own = format!(".checkpoint.json.tmp-{}", std::process::id());
    for f in [
        ".checkpoint.json.tmp-4194301",
        ".summary.json.tmp-17",
        own.as_str(),
        ".other.tmp-5",
        "keep.json",
    ] {
        std::fs::write(dir.path().join(f), "x").unwrap();
    }
    let mut removed: Vec<String> =
        remove_stale_temp_files(dir.path(), &["checkpoint.json", "summary.json"])
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
    removed.sort();
    assert_eq!(
        removed,
        [".checkpoint.json.tmp-4194301", ".summary.json.tmp-17"]
    );
    let left = files_in(dir.path());
    assert!(
        left.contains(&own)
            && left.contains(&".other.tmp-5".to_string())
            && left.contains(&"keep.json".to_string()),
        "{left:?}"
    );
}

/// Under systemd, `run --resume` with a corrupt checkpoint
/// and the temp files of killed runs no longer exits 1 (restarted every 2 s
/// forever): the checkpoint is moved aside, the temp files removed, the
/// reason logged, and the run goes on fresh (here to an aborted mission, as
/// no vehicle answers: exit 2, which the unit does not restart).
#[test]
fn corrupt_checkpoint_under_resume_is_moved_aside_not_a_restart_loop() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_path = dir.path().join("d.yaml");
    std::fs::write(
        &cfg_path,
        format!(
            "link: {{url: \"udpin:127.0.0.1:0\"}}\nmission: {{vehicle_timeout_s: 0.3}}\n\
             records: {{dir: \"{}\"}}\n",
            dir.path().display()
        ),
    )
    .unwrap();
    let torn = b"{\n  \"version\": 1,\n  \"reason\": \"switch\",\n  \"vehicle_ti";
    std::fs::write(dir.path().join("checkpoint.json"), torn).unwrap();
    for f in [".checkpoint.json.tmp-4194302", ".summary.json.tmp-4194303"] {
        std::fs::write(dir.path().join(f), "partial").unwrap();
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["run", "--resume", "--config", cfg_path.to_str().unwrap()])
        .env("RUST_LOG", "warn")
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("checkpoint rejected") && err.contains("vehicle_ti"),
        "{err}"
    );
    assert!(
        err.contains("removed the temp file of a killed run"),
        "{err}"
    );
    let files = files_in(dir.path());
    assert!(!files.iter().any(|f| f.contains(".tmp-")), "{files:?}");
    let aside: Vec<_> = files
        .iter()
        .filter(|f| f.starts_with("checkpoint.json.rejected-"))
        .collect();
    assert_eq!(aside.len(), 1, "{files:?}");
    assert_eq!(std::fs::read(dir.path().join(aside[0])).unwrap(), torn);
    let unit = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systemd/irl-pilot.service"
    ))
    .unwrap();
    assert!(unit
        .lines()
        .any(|l| l.trim() == "RestartPreventExitStatus=2 3"));
}

/// The rejection is announced (STATUSTEXT naming the field), the run learns
/// afresh from the configuration, and the checkpoint it writes at shutdown
/// does not overwrite the rejected one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rejected_checkpoint_is_announced_and_kept_while_flying_fresh() {
    let fake = FakeVehicle::start(100.0).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(&fake, dir.path());
    let mut bad = checkpoint_json(&cfg, true);
    bad["controller"]["mass_estimate_kg"] = 50.0.into();
    let bytes = serde_json::to_vec_pretty(&bad).unwrap();
    std::fs::write(cfg.records.checkpoint_path(), &bytes).unwrap();
    let (tx, rx) = watch::channel(false);
    let mut opts = RunOptions::new(rx);
    opts.resume = true;
    let h = tokio::spawn(daemon::run(cfg.clone(), opts));
    wait_offboard(&fake).await;
    wait_setpoints(&fake, 20).await;
    tx.send(true).unwrap();
    let report = h.await.unwrap().unwrap();
    assert_eq!(report.outcome, Outcome::Shutdown);
    let texts = fake.log().texts;
    assert!(
        texts
            .iter()
            .any(|t| t == "IRL: checkpoint rejected (mass_estimate_kg)"),
        "{texts:?}"
    );
    assert!(
        !texts.iter().any(|t| t.contains("resumed learned policy")),
        "{texts:?}"
    );
    let files = files_in(dir.path());
    let aside: Vec<_> = files
        .iter()
        .filter(|f| f.starts_with("checkpoint.json.rejected-"))
        .collect();
    assert_eq!(aside.len(), 1, "{files:?}");
    assert_eq!(std::fs::read(dir.path().join(aside[0])).unwrap(), bytes);
    // The fresh run's own checkpoint: the nominal mass, learning again.
    let fresh: serde_json::Value =
        serde_json::from_slice(&std::fs::read(cfg.records.checkpoint_path()).unwrap()).unwrap();
    assert_eq!(fresh["reason"], "shutdown");
    assert!(
        (fresh["controller"]["mass_estimate_kg"].as_f64().unwrap()
            - cfg.controller.vehicle.mass_kg)
            .abs()
            < 0.5
    );
    assert!(fresh["controller"]["learned"].is_null());
}

/// A daemon on `udpin` (a free port; the vehicle sends first) flying the
/// stand-in, in OFFBOARD: the stand-in, the daemon's address, its records
/// directory, the stop switch and the run. `opts`: `RunOptions::new` (the
/// daemon as deployed, real time) or `RunOptions::on_callers_runtime`
/// (under `start_paused`: simulated time).
async fn udpin_daemon_in_offboard(
    opts: fn(watch::Receiver<bool>) -> RunOptions,
) -> (
    FakeVehicle,
    std::net::SocketAddr,
    tempfile::TempDir,
    watch::Sender<bool>,
    tokio::task::JoinHandle<Result<RunReport, daemon::DaemonError>>,
) {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let daemon_addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let fake = FakeVehicle::start(100.0).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&fake, dir.path());
    cfg.link.url = format!("udpin:{daemon_addr}");
    let (stop, h) = start_daemon_with(cfg, opts).await;
    fake.connect(daemon_addr);
    wait_offboard(&fake).await;
    (fake, daemon_addr, dir, stop, h)
}

/// `udpin`: the vehicle's peer is pinned to the address of its first
/// heartbeat. A stranger sending HEARTBEATs (POSCTL: would be
/// `offboard_lost`) and far-away ODOMETRY with the vehicle's ids is
/// dropped and counted, and gets nothing back (replies used to go to
/// whoever sent last).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpin_pins_the_vehicle_peer_and_drops_spoofed_frames() {
    use mavlink::dialects::common::*;
    let (fake, daemon_addr, _dir, stop, h) = udpin_daemon_in_offboard(RunOptions::new).await;
    let stranger = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let frame = |m: &MavMessage| {
        let mut b = Vec::new();
        let h = mavlink::MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 3,
        };
        mavlink::write_v2_msg(&mut b, h, m).unwrap();
        b
    };
    let hb = frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: px4::custom_mode(px4::MAIN_POSCTL, 0),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    }));
    let mut injected = HashSet::new();
    for i in 0..50u64 {
        let t_us = 900_000_000 + i * 10_000;
        injected.insert((t_us / 1000) as u32);
        let far = frame(&FakeVehicle::odometry(t_us, [3.0, 0.0, -1.5], [0.0; 3]));
        stranger.send_to(&hb, daemon_addr).await.unwrap();
        stranger.send_to(&far, daemon_addr).await.unwrap();
        wait_setpoints(&fake, 1).await;
    }
    wait_setpoints(&fake, 20).await;
    let mut buf = [0u8; 512];
    assert!(
        stranger.try_recv_from(&mut buf).is_err(),
        "the daemon sent to the stranger"
    );
    assert!(offboard(&fake), "a spoofed heartbeat ended the flight");
    stop.send(true).unwrap();
    let report = h.await.unwrap().unwrap();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert!(report.failsafes.is_empty(), "{:?}", report.failsafes);
    assert_eq!(report.link.foreign_peer, 100, "{:?}", report.link);
    assert_eq!(
        report.summary["flight"]["vehicle_link"]["foreign_peer"],
        100
    );
    assert_setpoints_answer_states(&fake, &injected);
}

/// A stranger's commands on a `udpin` link are dropped before the pilot and
/// do not re-arm its tick: with the vehicle silent (link cut) and a flood of
/// COMMAND_LONGs every 2 ms, the pilot's timers still run (heartbeats, the
/// stale-state failsafe's announcement and hand-back keep reaching the
/// vehicle's address). On a paused clock (simulated time: the flood, the
/// daemon's timers and the stand-in's on one clock), so the counts are
/// exact, not bounds loosened for a loaded machine.
#[tokio::test(start_paused = true)]
async fn a_strangers_command_flood_does_not_hold_the_pilots_timers_off() {
    use mavlink::dialects::common::*;
    let (fake, daemon_addr, _dir, stop, h) =
        udpin_daemon_in_offboard(RunOptions::on_callers_runtime).await;
    let stranger = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut cmd = Vec::new();
    mavlink::write_v2_msg(
        &mut cmd,
        mavlink::MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 191,
            command: MavCmd::MAV_CMD_USER_2,
            ..Default::default()
        }),
    )
    .unwrap();
    fake.control(|c| c.link_cut = true);
    let before = fake.datagrams_received();
    let t0 = tokio::time::Instant::now();
    let mut every = tokio::time::interval(Duration::from_millis(2));
    let mut sent = 0u64;
    // 2.5 s of flood.
    for _ in 0..1250 {
        every.tick().await;
        stranger.send_to(&cmd, daemon_addr).await.unwrap();
        sent += 1;
    }
    let flood = t0.elapsed();
    let during = fake.datagrams_received() - before;
    stop.send(true).unwrap();
    let report = h.await.unwrap().unwrap();
    assert!(
        (flood.as_secs_f64() - 2.498).abs() < 0.01,
        "the flood took {flood:?} of the test's clock"
    );
    assert_eq!(
        report.link.foreign_peer, sent,
        "every command of the flood arrived and was dropped: {:?}",
        report.link
    );
    // 2.5 s: heartbeats at 1 Hz (2-3), the failsafe's STATUSTEXT, the
    // hand-back command: 4 at least; one at most if the flood held the
    // tick off.
    assert!(
        during >= 4,
        "{during} datagrams to the vehicle during the flood"
    );
    assert!(
        report.failsafes.contains(&TriggerName::StateStale),
        "{:?}",
        report.failsafes
    );
}

/// `irl-pilot monitor` on a signed ground-station link: every frame the
/// daemon sends passes the monitor's check with the shared key, the
/// monitor's signed command is obeyed and ACKed, and the same command
/// unsigned (from the same address, as a monitor without the key would
/// send it) gets no ACK: the daemon refuses it.
#[cfg(feature = "monitor")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_monitor_signs_its_commands_and_unsigned_ones_are_refused() {
    use irl_pilot::monitor::link::{Frame, MonitorLink, MonitorSigning};
    use irl_pilot::monitor::{command_message, model::Fleet, Action};
    use mavlink::dialects::common::{MavCmd, MavMessage, MavResult};
    let key = "5a".repeat(32);
    let (_kdir, key_file) = key_file(&key);
    let secret = irl_pilot::link::signing::SecretKey::from_hex(&key).unwrap();
    let mon = MonitorLink::open("udpin:127.0.0.1:0", Some(MonitorSigning::new(secret)))
        .await
        .unwrap();
    let gcs = format!("udpout:{}", mon.local_addr().unwrap());
    let watcher = {
        let mon = mon.clone();
        tokio::spawn(async move {
            let start = std::time::Instant::now();
            let mut fleet = Fleet::default();
            let mut refused = 0;
            let mut unsigned_acked = false;
            let mut sent_unsigned: Option<std::time::Instant> = None;
            let plain = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
            while start.elapsed() < Duration::from_secs(7) {
                let Ok(Ok(f)) = tokio::time::timeout(Duration::from_millis(200), mon.recv()).await
                else {
                    continue;
                };
                match f {
                    Frame::Message(h, m, b) => {
                        if let (MavMessage::COMMAND_ACK(a), Some(_)) = (&m, sent_unsigned) {
                            unsigned_acked |= a.command == MavCmd::MAV_CMD_USER_1;
                        }
                        fleet.on_frame(start.elapsed(), &h, &m, b)
                    }
                    Frame::Refused(_) => refused += 1,
                    Frame::Malformed => {}
                }
                let Some(v) = fleet.vehicles.get(&1) else {
                    continue;
                };
                if v.phase().is_some() && v.command.is_none() {
                    mon.send(1, &command_message(1, Action::Pause))
                        .await
                        .unwrap();
                    fleet.sent(start.elapsed(), 1, MavCmd::MAV_CMD_USER_3, 1.0);
                    continue;
                }
                let acked = v.command.as_ref().is_some_and(|c| c.ack.is_some());
                if acked && sent_unsigned.is_none() {
                    // The daemon's address: where the monitor answers it.
                    let daemon = mon.peer(1).unwrap();
                    let mut b = Vec::new();
                    let h = mavlink::MavHeader {
                        system_id: 255,
                        component_id: 190,
                        sequence: 0,
                    };
                    mavlink::write_v2_msg(&mut b, h, &command_message(1, Action::Relearn)).unwrap();
                    plain.send_to(&b, daemon).await.unwrap();
                    sent_unsigned = Some(std::time::Instant::now());
                }
            }
            (fleet, refused, unsigned_acked, sent_unsigned.is_some())
        })
    };
    let Some((_, run)) = fly_pymavlink_px4(6, Some(&key), |c| {
        c.link.gcs_url = Some(gcs);
        c.link.signing = Some(irl_pilot::config::SigningConfig {
            key_file,
            vehicle_link_id: 1,
            gcs_link_id: 2,
            allow_unsigned: false,
            timestamp_file: "signing-timestamp".into(),
        });
    })
    .await
    else {
        watcher.abort();
        return;
    };
    let (fleet, refused, unsigned_acked, sent_unsigned) = watcher.await.unwrap();
    let v = &fleet.vehicles[&1];
    assert!(v.link.frames > 50, "{:?}", v.link);
    assert_eq!(refused, 0, "every daemon frame verifies with the key");
    let c = v.command.as_ref().expect("the pause was sent");
    assert_eq!(c.command, MavCmd::MAV_CMD_USER_3);
    assert_eq!(c.ack.map(|a| a.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(sent_unsigned, "the unsigned command was sent");
    assert!(!unsigned_acked, "an unsigned command must not be obeyed");
    assert_eq!(run.outcome, Outcome::Shutdown);
}
