//! The daemon against the bundled SITL over real UDP on 127.0.0.1 (port 0):
//! the full paper mission in lockstep, the same against the `irl-sitl`
//! binary at --speed 10 (the suite's end-to-end run in real time: two
//! processes, the daemon's control thread), SIGTERM hand-back and resume
//! after kill -9 (the daemon as a process, waits on what the SITL sees, no
//! fixed sleeps), and the take-off in simulated time (a paused clock).
//! Release mode: `cargo test --release --test daemon_sitl`.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use irl_pilot::config::Config;
use irl_pilot::daemon::{self, Outcome, RunOptions};
use irl_pilot::demo::{self, DemoClock, DemoOptions};
use irl_sitl::server::{self, ClockMode, ServerOptions};
use irl_sitl::vehicle::Mode;

mod common;
use common::{
    checkpoint, daemon_config, lockstep_paper_sitl, root, signal, sitl_binary, sitl_in_process,
    spawn_daemon, wait_for,
};
use tokio::sync::watch;

/// The closed-loop tests each run a SITL and a daemon against wall-clock
/// limits; on a 2-core CI machine several at once starve each other, so they
/// take turns.
static CLOSED_LOOP: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The learning core's tolerances: actor linear weights within 1%,
/// quadratic actor terms below 0.005, critic within 2%.
fn assert_learned_within_tolerance(summary: &serde_json::Value) {
    let (actor, quad, critic) = demo::weight_errors(summary);
    assert!(
        actor <= 0.01,
        "actor {:.3}% off: {summary:#}",
        actor * 100.0
    );
    assert!(quad < 0.005, "quadratic actor term {quad}");
    assert!(critic <= 0.02, "critic {:.3}% off", critic * 100.0);
    let sw = summary["learned"]["switched_at_s"]
        .as_f64()
        .expect("switched");
    assert!(sw <= 15.0, "switched at {sw} s of flight");
}

/// Largest relative error of the linear actor weights of `axis` (0 x, 1 y, 2 z).
fn actor_axis_error(summary: &serde_json::Value, axis: usize) -> f64 {
    let l = &summary["learned"]["actor"][axis];
    let o = &summary["optimal"]["actor"][axis];
    (0..2)
        .map(|i| {
            let (l, o) = (l[i].as_f64().unwrap(), o[i].as_f64().unwrap());
            ((l - o) / o).abs()
        })
        .fold(0.0, f64::max)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn paper_mission_in_lockstep_over_udp() {
    let _turn = CLOSED_LOOP.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let opts = DemoOptions {
        scenario: Some(root().join("sitl/scenarios/paper.yaml")),
        config: Some(root().join("config/paper.yaml")),
        out: dir.path().to_path_buf(),
        clock: DemoClock::Lockstep,
        progress: false,
        ..Default::default()
    };
    let t0 = Instant::now();
    let r = demo::run(&opts).await.unwrap();
    let wall = t0.elapsed().as_secs_f64();
    assert!(wall <= 30.0, "the paper mission took {wall:.1} s wall");
    assert_eq!(r.daemon.outcome, Outcome::Completed);
    assert!(
        r.daemon.flight_time_s >= 200.0,
        "{}",
        r.daemon.flight_time_s
    );
    assert_learned_within_tolerance(&r.daemon.summary);
    // One setpoint per state, none dropped, at the requested 100 Hz.
    let hz = r.daemon.state_rate_hz.unwrap();
    assert!((hz - 100.0).abs() < 1.0, "{hz}");
    assert!(r.daemon.setpoints_sent as f64 >= 0.99 * 100.0 * r.daemon.flight_time_s);
    assert_eq!(r.daemon.states_dropped, 0);
    assert!(r.daemon.failsafes.is_empty(), "{:?}", r.daemon.failsafes);
    // The learned policy costs what the optimum costs, the behaviour more.
    let c = &r.daemon.summary["cost"];
    let (b, l, o) = (
        c["behaviour"].as_f64().unwrap(),
        c["learned"].as_f64().unwrap(),
        c["optimal"].as_f64().unwrap(),
    );
    assert!(l <= 1.01 * o, "learned {l} vs optimal {o}");
    assert!(b >= 1.1 * o, "behaviour {b} vs optimal {o}");
    // Tracking with the learned policy on the figure-8.
    assert!(r.learned_rmse_m.unwrap() < 0.05, "{:?}", r.learned_rmse_m);
    // summary.json says so itself (what the tools read): the learned phase
    // tracks better than the behaviour policy under probing noise, and the
    // optimum it is judged against is the one for the mass in use.
    let t = &r.daemon.summary["tracking"];
    let (tb, tl) = (
        t["behaviour_rms_m"].as_f64().unwrap(),
        t["learned_rms_m"].as_f64().unwrap(),
    );
    assert!(tl < 0.05 && tl < tb, "learned {tl} m, behaviour {tb} m");
    let o = &r.daemon.summary["optimal_for_mass_in_use"];
    assert_eq!(o["mass_kg"], r.daemon.summary["flight"]["mass_estimate_kg"]);
    // Q = R = I, kappa 10: K2/kappa = sqrt(2 m + 1) / 10 at the estimate.
    let m = o["mass_kg"].as_f64().unwrap();
    let k2 = o["actor"][0][1].as_f64().unwrap();
    assert!(
        ((2.0 * m + 1.0).sqrt() / 10.0 - k2).abs() < 1e-9,
        "{k2} at {m} kg"
    );
    // Records and figures.
    for f in [
        "summary.json",
        "flight.jsonl",
        "checkpoint.json",
        "trajectory_top.png",
        "trajectory_3d.svg",
        "position.png",
        "velocity.svg",
        "weights.png",
        "cost.png",
        "mass.svg",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    for k in [
        "/learned/actor",
        "/learned/critic",
        "/learned/converged_at_s",
        "/learned/switched_at_s",
        "/learned/iterations",
        "/optimal/actor",
        "/optimal/critic",
        "/cost/behaviour",
        "/cost/learned",
        "/cost/optimal",
        "/cost/px4_default",
    ] {
        assert!(s.pointer(k).is_some_and(|v| !v.is_null()), "{k} missing");
    }
}

struct Sitl {
    child: Child,
    addr: String,
}

impl Drop for Sitl {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spawn_sitl(args: &[&str]) -> Sitl {
    let mut child = Command::new(sitl_binary())
        .args(["--scenario"])
        .arg(root().join("sitl/scenarios/paper.yaml"))
        .args(["--link", "udpin:127.0.0.1:0"])
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // "link udpin:127.0.0.1:0 bound at 127.0.0.1:PORT"
    let addr = line.trim().rsplit(' ').next().unwrap().to_string();
    assert!(addr.starts_with("127.0.0.1:"), "{line}");
    Sitl { child, addr }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn against_the_sitl_binary_at_speed_10() {
    let _turn = CLOSED_LOOP.lock().await;
    let sitl = spawn_sitl(&["--speed", "10"]);
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Config::from_file(root().join("config/paper.yaml")).unwrap();
    cfg.link.url = format!("udpout:{}", sitl.addr);
    cfg.mission.duration_s = 25.0; // 2.5 s wall; learning switches within ~6 s
    cfg.records.dir = dir.path().to_path_buf();
    let (_tx, rx) = watch::channel(false);
    let t0 = Instant::now();
    let r = daemon::run(cfg, RunOptions::new(rx)).await.unwrap();
    assert_eq!(r.outcome, Outcome::Completed);
    assert!(t0.elapsed() < Duration::from_secs(20));
    assert!(r.flight_time_s >= 25.0);
    // Free-running, a setpoint acts 1-3 ms of vehicle time after its state
    // (wall latency x 10) with jitter. The core's total-force regression
    // (m v~' from measured p, v) is immune to that delay: all three axes
    // within the core's tolerances (actor 1%, critic 2%).
    for axis in 0..3 {
        let e = actor_axis_error(&r.summary, axis);
        assert!(e <= 0.01, "axis {axis}: actor {:.3}% off", e * 100.0);
    }
    assert_learned_within_tolerance(&r.summary);
    assert!(r.failsafes.is_empty(), "{:?}", r.failsafes);
    // Free-running: every state is answered; the link counted nothing bad.
    assert!(r.setpoints_sent as f64 >= 0.95 * 100.0 * r.flight_time_s);
    assert_eq!(r.link.malformed, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_hands_back_saves_and_exits_zero() {
    let _turn = CLOSED_LOOP.lock().await;
    let sitl = sitl_in_process("paper.yaml", ClockMode::Speed(4.0), 4.0).await;
    let dir = tempfile::tempdir().unwrap();
    let cfg = daemon_config(dir.path(), &sitl.local_addrs()[0].to_string());
    let mut child = spawn_daemon(&cfg, false);
    wait_for("offboard", 15.0, || sitl.status().mode == Mode::Offboard).await;
    // Flying: the vehicle has acted on 50 more of its setpoints.
    let n0 = sitl.stats().proto.setpoints;
    wait_for("50 setpoints in OFFBOARD", 15.0, || {
        sitl.stats().proto.setpoints >= n0 + 50
    })
    .await;
    signal(&child, "-TERM");
    let t0 = Instant::now();
    let status = child.wait().unwrap();
    assert!(status.success(), "exit {status:?}");
    assert!(t0.elapsed() < Duration::from_secs(5));
    // Handed back to hold while the stream was still running: no offboard-loss failsafe.
    let st = sitl.status();
    assert_eq!(st.mode, Mode::AutoLoiter, "{st:?}");
    assert!(!st.failsafe, "{st:?}");
    let ck = checkpoint(dir.path()).expect("checkpoint");
    assert_eq!(ck["reason"], "shutdown");
    assert!(dir.path().join("summary.json").exists());
    let log = irl_pilot::record::read_flight_log(&dir.path().join("flight.jsonl")).unwrap();
    assert!(
        matches!(log.last(), Some(irl_pilot::record::FlightRecord::Event { kind, .. }) if *kind == irl_pilot::record::EventKind::End)
    );
    sitl.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resume_after_kill_9_keeps_what_was_learned() {
    let _turn = CLOSED_LOOP.lock().await;
    // Lockstep: learning and the switch take ~0.1 s of wall time; after the
    // kill the SITL times out of lockstep and runs on at 5x.
    let sitl = lockstep_paper_sitl().await;
    let dir = tempfile::tempdir().unwrap();
    let cfg = daemon_config(dir.path(), &sitl.local_addrs()[0].to_string());
    let mut child = spawn_daemon(&cfg, false);
    // The checkpoint written at the switch to the learned policy.
    wait_for("switch checkpoint", 30.0, || {
        checkpoint(dir.path()).is_some_and(|c| c["reason"] == "switch")
    })
    .await;
    let before = checkpoint(dir.path()).unwrap();
    signal(&child, "-KILL");
    let _ = child.wait();
    let learned = before["controller"]["learned"].clone();
    assert!(learned.is_object(), "{before:#}");
    assert_eq!(before["controller"]["phase"], "learned");

    // The vehicle lost its stream and fell back to hold by itself.
    wait_for("vehicle failsafe", 10.0, || {
        sitl.status().mode != Mode::Offboard
    })
    .await;
    let mut child = spawn_daemon(&cfg, true);
    wait_for("offboard again", 15.0, || {
        sitl.status().mode == Mode::Offboard
    })
    .await;
    // The resumed flight: 80 states answered in OFFBOARD.
    let n0 = sitl.stats().proto.setpoints;
    wait_for("80 setpoints after the resume", 15.0, || {
        sitl.stats().proto.setpoints >= n0 + 80
    })
    .await;
    signal(&child, "-TERM");
    assert!(child.wait().unwrap().success());
    let after = checkpoint(dir.path()).unwrap();
    assert_eq!(after["reason"], "shutdown");
    // Nothing learned was lost, and the resumed flight flew it at once.
    assert_eq!(after["controller"]["learned"], learned);
    assert_eq!(after["controller"]["phase"], "learned");
    let log = irl_pilot::record::read_flight_log(&dir.path().join("flight.jsonl")).unwrap();
    let resumed_at = log
        .iter()
        .position(|r| matches!(r, irl_pilot::record::FlightRecord::Event { text, .. } if text.contains("(resume)")))
        .expect("resume start in the log");
    let phases: Vec<irl_pilot::controller::Phase> = log[resumed_at..]
        .iter()
        .filter_map(|r| match r {
            irl_pilot::record::FlightRecord::State { phase, .. } => Some(*phase),
            _ => None,
        })
        .collect();
    assert!(!phases.is_empty());
    assert!(
        phases
            .iter()
            .all(|p| *p == irl_pilot::controller::Phase::Learned),
        "{phases:?}"
    );
    sitl.shutdown().await;
}

/// Take-off from the ground to an altitude other than the
/// vehicle's MIS_TAKEOFF_ALT (2.5 m in the SITL). PX4 reads NAV_TAKEOFF's
/// param7 as AMSL, so the daemon sets MIS_TAKEOFF_ALT and sends NaN; the
/// vehicle must reach the configured 3.7 m before offboard. Simulated time
/// (a paused clock: `RunOptions::on_callers_runtime`).
#[tokio::test(start_paused = true)]
async fn takes_off_from_the_ground_to_the_configured_altitude() {
    let _turn = CLOSED_LOOP.lock().await;
    let yaml = std::fs::read_to_string(root().join("sitl/scenarios/paper.yaml")).unwrap();
    let ground = yaml.replace(
        "airborne: true\n  position_ned_m: [0.0, 1.0, -0.5]",
        "airborne: false\n  position_ned_m: [0.0, 1.0, 0.0]",
    );
    assert_ne!(ground, yaml, "scenario edit applied");
    let scenario = irl_sitl::Scenario::from_yaml_str(&ground).unwrap();
    let sitl = server::spawn(
        scenario,
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock: ClockMode::Speed(1.0),
            seed: 1,
            idle_speed: 1.0,
        },
    )
    .await
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = irl_pilot::config::Config::from_file(root().join("config/paper.yaml")).unwrap();
    cfg.link.url = format!("udpout:{}", sitl.local_addrs()[0]);
    cfg.mission.arm_and_takeoff = true;
    cfg.mission.takeoff_altitude_m = 3.7;
    cfg.mission.duration_s = 2.0;
    cfg.records.dir = dir.path().to_path_buf();
    let (_stop, rx) = tokio::sync::watch::channel(false);
    let h = tokio::spawn(irl_pilot::daemon::run(
        cfg,
        RunOptions::on_callers_runtime(rx),
    ));
    wait_for("offboard", 20.0, || sitl.status().mode == Mode::Offboard).await;
    let z = sitl.truth().pos_ned_m[2];
    assert!(
        (z + 3.7).abs() < 0.4,
        "offboard entered at {:.2} m, wanted 3.7 m",
        -z
    );
    let report = tokio::time::timeout(Duration::from_secs(20), h)
        .await
        .expect("mission ends")
        .unwrap()
        .unwrap();
    assert_eq!(report.outcome, Outcome::Completed, "{:?}", report.outcome);
    sitl.shutdown().await;
}
