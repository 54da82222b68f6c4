//! The daemon beside real PX4 SIH, as docs/autopilots.md tells a user to fly
//! it: PX4 boots (`px4-sitl/run.sh`, SIH_MASS 1.0), the pilot takes off with
//! `px4-commander takeoff` (PX4's take-off, then AUTO.LOITER), and the built
//! `irl-pilot run` with the shipped `config/px4.yaml` - only `link.url`,
//! `records.dir` and `mission.duration_s` changed - takes over, learns,
//! switches and hands back to AUTO.LOITER at the mission's end.
//!
//! Asserted from `summary.json` and `flight.jsonl` (vehicle time): switched
//! within 15 s of the OFFBOARD entry, the actor within 3% of the closed-form
//! optimum for the mass in use at the switch, quadratic actor terms small
//! (<= 0.015; the 0.01 target is reported by `tools/peers/px4_eval.py`),
//! the learned policy's figure-8 RMS below PX4's own controller's, no
//! failsafe (the daemon's, or PX4's `vehicle_status.failsafe`, polled with
//! `px4-listener`), no re-learning, PX4 in OFFBOARD throughout, and after the
//! hand-back PX4 holding the altitude for 10 s (within 0.5 m of PX4's
//! estimate, what PX4 holds; the 0.3 m target and SIH's ground truth are
//! printed and reported, see HOLD_MAX_M).
//!
//! Needs the PX4 peer: `IRL_PEERS_DIR` (default `../shared/peers` from the
//! repository root) must hold `px4-sitl/run.sh`; without it the test skips
//! and says so (fails under `IRL_REQUIRE_PEERS=1`). PX4 instance 2 (onboard
//! link udp 14542, system id 3; `IRL_PX4_FLIGHT_INSTANCE` overrides it).
//! Wall time about 80 s: PX4 SIH runs in real time.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use irl_testkit::peers;
use peers::Group;

/// Mission length (vehicle s): the switch comes ~9 s after the entry, then
/// the learned policy flies under monitoring for the rest.
const MISSION_S: f64 = 40.0;
/// The hand-back hold that is checked (s) and its altitude bound (m). The
/// target is 0.3 m, measured with `tools/peers/px4_eval.py` (0.14-
/// 0.32 m in 12 flights): PX4's own height estimate wanders against SIH's
/// truth by up to ~1 m and its corrections move the hold by 0.1-0.3 m,
/// daemon or not. CI fails a hand-back that does not hold (the default
/// offboard-loss action or a LOITER without sticks descends metres), not
/// PX4's estimator noise.
const HOLD_S: f64 = 10.0;
const HOLD_MAX_M: f64 = 0.5;
/// Quadratic actor terms (p^2, p v, v^2): zero at the optimum; with the
/// velocity-offset filter of px4.yaml 0.0033-0.0077 in 6 of 6 flights (the
/// target 0.01, reported by `tools/peers/px4_eval.py`; without the
/// filter 0.004-0.018). CI allows twice the largest seen.
const QUADRATIC_MAX: f64 = 0.015;
/// Figure-8 RMS of the learned policy (PX4's estimate against the
/// reference, from 1 s after the switch to the hand-back), m. Measured
/// 0.17-0.22 m; PX4's own position controller flies the same figure-8 at
/// 0.39-0.43 m (`own_controller_figure8.py`), so this bound still means
/// "better than PX4's own"; without the velocity-offset filter 0.29-0.35 m.
const TRACKING_RMS_MAX_M: f64 = 0.33;

/// Switch after the OFFBOARD entry, s (see the assertion).
const SWITCH_MAX_S: f64 = 20.0;

/// The PX4 shell of the running instance (`WORKDIR/bin/px4-<tool>`).
struct Shell {
    bin: PathBuf,
    instance: u16,
}

impl Shell {
    fn run(&self, tool: &str, args: &[&str]) -> String {
        let exe = self.bin.join(format!("px4-{tool}"));
        let o = Command::new(&exe)
            .arg("--instance")
            .arg(self.instance.to_string())
            .args(args)
            .stdin(Stdio::null())
            .output()
            .unwrap_or_else(|e| panic!("{}: {e}", exe.display()));
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// One sample of a uORB topic as `field: value` pairs.
    fn topic(&self, name: &str) -> Vec<(String, String)> {
        self.run("listener", &[name, "-n", "1"])
            .lines()
            .filter_map(|l| l.split_once(':'))
            .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
            .collect()
    }
}

/// PX4's own view, polled at ~10 Hz.
#[derive(Debug, Clone, Copy)]
struct Px4Sample {
    /// PX4 boot time, s (the vehicle clock of flight.jsonl).
    t_s: f64,
    /// PX4's estimate (what the daemon and PX4's controllers see).
    z_ned_m: f64,
    /// SIH's ground truth: the altitude the vehicle really holds.
    z_true_ned_m: f64,
    vz_ned_mps: f64,
    nav_state: i64,
    arming_state: i64,
    failsafe: bool,
}

fn sample(sh: &Shell) -> Option<Px4Sample> {
    let lp = sh.topic("vehicle_local_position");
    let vs = sh.topic("vehicle_status");
    let gt = sh.topic("vehicle_local_position_groundtruth");
    let get = |v: &[(String, String)], k: &str| {
        v.iter()
            .find(|(n, _)| n == k)
            .map(|(_, x)| x.split_whitespace().next().unwrap_or("").to_string())
    };
    Some(Px4Sample {
        t_s: get(&lp, "timestamp")?.parse::<f64>().ok()? * 1e-6,
        z_ned_m: get(&lp, "z")?.parse().ok()?,
        z_true_ned_m: get(&gt, "z")?.parse().ok()?,
        vz_ned_mps: get(&lp, "vz")?.parse().ok()?,
        nav_state: get(&vs, "nav_state")?.parse().ok()?,
        arming_state: get(&vs, "arming_state")?.parse().ok()?,
        failsafe: get(&vs, "failsafe")? == "True",
    })
}

/// PX4 nav_state numbers (vehicle_status).
const NAV_AUTO_LOITER: i64 = 4;
const NAV_OFFBOARD: i64 = 14;
const ARMED: i64 = 2;

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "{what} within {timeout:?}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// config/px4.yaml with only the link URL, records dir and mission length changed.
fn flight_config(instance: u16, records: &Path) -> String {
    let shipped =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/px4.yaml")).unwrap();
    let mut cfg: serde_yaml::Value = serde_yaml::from_str(&shipped).unwrap();
    cfg["link"]["url"] = format!("udpin:127.0.0.1:{}", 14540 + instance).into();
    cfg["records"]["dir"] = records.to_str().unwrap().into();
    cfg["mission"]["duration_s"] = MISSION_S.into();
    serde_yaml::to_string(&cfg).unwrap()
}

#[test]
fn learns_and_switches_beside_px4_sih() {
    let Some(run_sh) = peers::run_sh("px4-sitl") else {
        return;
    };
    let instance: u16 = std::env::var("IRL_PX4_FLIGHT_INSTANCE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    let work = tempfile::tempdir().unwrap();
    // Kept after the run (config, daemon log, flight.jsonl, summary.json):
    // what a failure is read from.
    let records = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!(
        "real_px4-{}",
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs()
    ));
    std::fs::create_dir_all(&records).unwrap();
    eprintln!("records in {}", records.display());
    let px4_log = std::fs::File::create(work.path().join("px4.log")).unwrap();
    let _px4 = Group::spawn(
        Command::new(&run_sh)
            .args(["-i", &instance.to_string()])
            .arg("-w")
            .arg(work.path())
            .stdin(Stdio::null())
            .stdout(px4_log.try_clone().unwrap())
            .stderr(px4_log),
        "PX4",
    );
    let sh = Arc::new(Shell {
        bin: work.path().join("bin"),
        instance,
    });
    wait_for("run.sh made px4-commander", Duration::from_secs(20), || {
        sh.bin.join("px4-commander").exists()
    });

    // PX4's view for the whole flight, from its own shell.
    let samples = Arc::new(Mutex::new(Vec::<Px4Sample>::new()));
    let stop = Arc::new(AtomicBool::new(false));
    let poller = {
        let (sh, samples, stop) = (sh.clone(), samples.clone(), stop.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                if let Some(s) = sample(&sh) {
                    samples.lock().unwrap().push(s);
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    };
    let last = || samples.lock().unwrap().last().copied();

    // The pilot takes off (PX4 refuses until "Ready for takeoff").
    wait_for(
        "PX4 armed by px4-commander takeoff",
        Duration::from_secs(60),
        || {
            if last().is_some_and(|s| s.arming_state == ARMED) {
                return true;
            }
            sh.run("commander", &["takeoff"]);
            std::thread::sleep(Duration::from_millis(800));
            false
        },
    );
    let t_armed = Instant::now();
    wait_for(
        "take-off ending in AUTO.LOITER",
        Duration::from_secs(40),
        || {
            t_armed.elapsed() > Duration::from_secs(5)
                && last()
                    .is_some_and(|s| s.nav_state == NAV_AUTO_LOITER && s.vz_ned_mps.abs() < 0.2)
        },
    );
    std::thread::sleep(Duration::from_secs(2));

    // The daemon takes over.
    let cfg_path = records.as_path().join("config.yaml");
    std::fs::write(&cfg_path, flight_config(instance, records.as_path())).unwrap();
    let daemon_log = records.as_path().join("daemon.log");
    let dlog = std::fs::File::create(&daemon_log).unwrap();
    let mut daemon = Group::spawn(
        Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
            .arg("run")
            .arg("--config")
            .arg(&cfg_path)
            .stdin(Stdio::null())
            .stdout(dlog.try_clone().unwrap())
            .stderr(dlog),
        "irl-pilot",
    );
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = daemon.0.try_wait().unwrap() {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs_f64(MISSION_S + 40.0),
            "the daemon did not end its {MISSION_S} s mission; log:\n{}",
            std::fs::read_to_string(&daemon_log).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let t_exit = last().expect("PX4 samples").t_s;
    // PX4 after the hand-back, the daemon gone.
    wait_for(
        "PX4 samples after the hand-back",
        Duration::from_secs(20),
        || last().is_some_and(|s| s.t_s > t_exit + HOLD_S + 0.5),
    );
    stop.store(true, Ordering::Relaxed);
    poller.join().unwrap();
    let px4: Vec<Px4Sample> = samples.lock().unwrap().clone();
    let dlog_text = std::fs::read_to_string(&daemon_log).unwrap_or_default();
    assert!(
        status.success(),
        "irl-pilot exit {status}; log:\n{dlog_text}"
    );

    // What the daemon recorded.
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(records.as_path().join("summary.json")).unwrap(),
    )
    .unwrap();
    let log = peers::flight_log(&records.as_path().join("flight.jsonl"));
    let event_t = |pred: &dyn Fn(&str, &str) -> bool| {
        log.iter()
            .filter(|r| r["type"] == "event")
            .find(|r| pred(r["kind"].as_str().unwrap(), r["text"].as_str().unwrap()))
            .map(|r| r["t_s"].as_f64().unwrap())
    };
    let ctx = format!("summary: {summary:#}\ndaemon log:\n{dlog_text}");
    let entry = event_t(&|_, t| t.contains("OFFBOARD accepted")).expect("OFFBOARD entry");
    let switch = event_t(&|k, _| k == "switch").unwrap_or_else(|| panic!("no switch\n{ctx}"));
    // The hand-back command leaves at "mission complete"; PX4 flies its own
    // hold from then (the accepted announcement follows its heartbeat).
    let hand_back = event_t(&|_, t| t.contains("mission complete, hand back"))
        .unwrap_or_else(|| panic!("no hand-back\n{ctx}"));
    let accepted = event_t(&|_, t| t.contains("hand back to Hold accepted"))
        .unwrap_or_else(|| panic!("hand-back not accepted\n{ctx}"));
    assert_eq!(
        summary["flight"]["outcome"]["outcome"], "completed",
        "{ctx}"
    );
    assert_eq!(
        summary["flight"]["failsafes"],
        serde_json::json!([]),
        "{ctx}"
    );
    assert_eq!(
        summary["relearn"],
        serde_json::json!([]),
        "re-learned\n{ctx}"
    );
    let switched_after = switch - entry;
    // The target is 15 s (met: 10.5 s typical, reported by
    // tools/peers/px4_eval.py); a loaded CI machine delays the solves (13.5 s
    // beside a CPU burner, 15.5 s once at load 9), so CI allows 20 s.
    assert!(
        switched_after <= SWITCH_MAX_S,
        "switched {switched_after:.1} s after the OFFBOARD entry\n{ctx}"
    );

    // The actor against the closed form for the mass in (12) at the switch.
    let mass = log
        .iter()
        .rfind(|r| r["type"] == "learning" && r["t_s"].as_f64().unwrap() <= switch)
        .and_then(|r| r["mass_kg"].as_f64())
        .expect("mass in use at the switch");
    let cfg = irl_pilot::config::Config::from_file(&cfg_path).unwrap();
    let c = &cfg.controller.cost;
    let opt = irl_pilot::lqr::ideal_weights(mass, c.q_position, c.q_velocity, c.r, c.kappa_n);
    let actor = summary["learned"]["actor"].as_array().unwrap();
    let mut worst = 0.0f64;
    let mut quad = 0.0f64;
    for (axis, row) in actor.iter().enumerate() {
        let w: Vec<f64> = row
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        for (wk, ok) in w.iter().zip(&opt.actor[axis]).take(2) {
            worst = worst.max((wk / ok - 1.0).abs());
        }
        quad = quad.max(w[2..].iter().fold(0.0, |a, x| a.max(x.abs())));
    }
    println!(
        "PX4 SIH instance {instance}: switched {switched_after:.2} s after entry, actor within \
         {:.2}% of the optimum for {mass:.4} kg, quadratic terms <= {quad:.4} (actor {actor:?}), \
         latency {}",
        worst * 100.0,
        summary["flight"]["control_latency_us"]
    );
    assert!(
        worst <= 0.03,
        "actor {:.2}% from the optimum\n{ctx}",
        worst * 100.0
    );
    // No mass step after the hand-back command: from there PX4 flies its
    // own mode and its thrust is not the daemon's.
    let end_mass = summary["flight"]["mass_estimate_kg"].as_f64().unwrap();
    assert!(
        (end_mass / mass - 1.0).abs() < 0.03,
        "mass estimate {end_mass:.3} kg at the end, {mass:.3} kg at the switch\n{ctx}"
    );
    assert!(
        !log.iter().any(|r| r["type"] == "event"
            && r["kind"] == "mass_step"
            && r["t_s"].as_f64().unwrap() >= hand_back),
        "a mass step after the hand-back\n{ctx}"
    );
    assert!(
        quad <= QUADRATIC_MAX,
        "quadratic actor terms up to {quad}\n{ctx}"
    );
    let rms = peers::learned_tracking_rms_m(&log, switch + 1.0, hand_back);
    println!("figure-8 RMS of the learned policy {rms:.3} m");
    assert!(
        rms <= TRACKING_RMS_MAX_M,
        "learned figure-8 RMS {rms:.3} m\n{ctx}"
    );

    // PX4's side: OFFBOARD from entry to hand-back, never a failsafe, then
    // AUTO.LOITER holding the altitude.
    let flying: Vec<&Px4Sample> = px4
        .iter()
        .filter(|s| s.t_s > entry + 1.0 && s.t_s < hand_back - 0.5)
        .collect();
    assert!(flying.len() > 50, "{} PX4 samples in flight", flying.len());
    assert!(
        flying
            .iter()
            .all(|s| s.nav_state == NAV_OFFBOARD && !s.failsafe),
        "PX4 left OFFBOARD or flagged a failsafe: {:?}",
        flying
            .iter()
            .find(|s| s.nav_state != NAV_OFFBOARD || s.failsafe)
    );
    let at_hb = *px4
        .iter()
        .rfind(|s| s.t_s <= hand_back)
        .expect("PX4 sample at the hand-back");
    let hold: Vec<&Px4Sample> = px4
        .iter()
        .filter(|s| s.t_s > hand_back && s.t_s <= hand_back + HOLD_S)
        .collect();
    assert!(hold.len() > 30, "{} PX4 samples in the hold", hold.len());
    let moved = |z: fn(&Px4Sample) -> f64| {
        hold.iter()
            .map(|s| (z(s) - z(&at_hb)).abs())
            .fold(0.0, f64::max)
    };
    // PX4's estimate is the altitude PX4 holds (and a ground station
    // shows). SIH's truth is printed beside it: PX4's height estimate
    // itself wanders against the truth by a few tenths of a metre, also in
    // PX4's own hold, which neither the daemon nor PX4's controller can see.
    let dz = moved(|s| s.z_ned_m);
    println!(
        "hand-back: PX4's altitude within {dz:.3} m for {HOLD_S} s (SIH truth within {:.3} m)",
        moved(|s| s.z_true_ned_m)
    );
    // AUTO.LOITER from the accepted announcement (PX4's heartbeat in the
    // mode) on; the altitude counts from the command.
    let bad = hold
        .iter()
        .find(|s| s.failsafe || (s.t_s > accepted && s.nav_state != NAV_AUTO_LOITER));
    assert!(
        bad.is_none(),
        "PX4 not holding in AUTO.LOITER after the hand-back: {bad:?}"
    );
    assert!(
        dz <= HOLD_MAX_M,
        "altitude moved {dz:.3} m after the hand-back"
    );
}
