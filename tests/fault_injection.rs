//! Fault injection, daemon against the bundled SITL over UDP on 127.0.0.1:
//! a bad radio (loss, jitter that reorders, duplicates: the SITL's own
//! `link_faults`, seeded) and link cuts, both in simulated time (a paused
//! tokio clock drives the SITL, its link faults and the daemon's timers in
//! this process: the flights run as fast as the CPU allows, the same way on
//! a loaded machine); a stranger fuzzing the daemon's port and SIGKILLs at
//! random moments (half of them inside the shutdown checkpoint or summary
//! write), both against the daemon as a process in real time. What each case
//! does and the figures: docs/reliability.md. Longer runs than CI's, from
//! the environment: `IRL_FAULT_SECONDS` (bad radio, default the paper's
//! 200 s of flight), `IRL_FAULT_KILLS` (default 20).
//! Release mode: `cargo test --release --test fault_injection`.

use std::time::{Duration, Instant};

use irl_pilot::config::Config;
use irl_pilot::daemon::{self, Outcome, RunOptions};
use irl_pilot::record::{read_flight_log, FlightRecord};
use irl_sitl::server::ClockMode;
use irl_sitl::vehicle::Mode;
use rand::{Rng, SeedableRng};
use tokio::sync::watch;

mod common;
use common::{
    checkpoint, daemon_config, lockstep_paper_sitl, root, signal, sitl_in_process, spawn_daemon,
    wait_for,
};

/// The flights in real time take turns (a 2-core machine); the simulated
/// ones take a turn too, so as not to slow the real-time ones down.
static CLOSED_LOOP: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn env_or(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// 30 % of the frames lost in each direction, 0-50 ms of jitter (frames
/// overtake each other), 5 % duplicated, from the first second, in
/// simulated time: the daemon finds the vehicle, enters OFFBOARD, learns,
/// switches and completes its mission with no failsafe; the link counters
/// see it.
#[tokio::test(start_paused = true)]
async fn bad_radio_learns_switches_and_completes() {
    let _turn = CLOSED_LOOP.lock().await;
    let seconds = env_or("IRL_FAULT_SECONDS", 200.0);
    let paper = std::fs::read_to_string(root().join("sitl/scenarios/paper.yaml")).unwrap();
    let scenario = format!(
        "{paper}\nlink_faults: {{loss: 0.3, delay_ms: 0, jitter_ms: 50, duplicate: 0.05}}\n"
    );
    let sitl = sitl_in_process(&scenario, ClockMode::Speed(1.0), 1.0).await;
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Config::from_file(root().join("config/paper.yaml")).unwrap();
    cfg.link.url = format!("udpout:{}", sitl.local_addrs()[0]);
    cfg.mission.duration_s = seconds;
    cfg.records.dir = dir.path().to_path_buf();
    let (_stop, rx) = watch::channel(false);
    let (t0, wall) = (tokio::time::Instant::now(), Instant::now());
    let r = daemon::run(cfg, RunOptions::on_callers_runtime(rx))
        .await
        .unwrap();
    let took = t0.elapsed().as_secs_f64();
    let stats = sitl.stats();
    let sim_s = sitl.sim_time_us() as f64 * 1e-6;
    sitl.shutdown().await;
    let events: Vec<String> = read_flight_log(&dir.path().join("flight.jsonl"))
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            FlightRecord::Event { t_s, text, .. } => Some(format!("{t_s:.2} {text}")),
            _ => None,
        })
        .collect();
    assert_eq!(
        r.outcome,
        Outcome::Completed,
        "{:?}\n{events:#?}",
        r.failsafes
    );
    assert!(r.failsafes.is_empty(), "{:?}", r.failsafes);
    assert!(r.flight_time_s >= seconds, "{}", r.flight_time_s);
    // Simulated time: the SITL's clock and the daemon's ran together (it
    // flew on the vehicle's time, not ahead of or behind it), and finding
    // the vehicle through the bad radio took less than 30 s of it.
    assert!(took < seconds + 30.0, "{took} s of simulated time");
    assert!(
        (sim_s - took).abs() < 1.0,
        "SITL at {sim_s} s, clock at {took} s"
    );
    let switched = r.summary["learned"]["switched_at_s"].as_f64();
    assert!(
        switched.is_some_and(|s| s <= 20.0),
        "switched at {switched:?} s"
    );
    let (actor, quad, _) = irl_pilot::demo::weight_errors(&r.summary);
    assert!(actor <= 0.03, "actor {:.2}% off", actor * 100.0);
    assert!(quad <= 0.01, "quadratic actor term {quad}");
    // The faults were there: about 30 % of the vehicle's frames missing,
    // the SITL dropped as many of ours and duplicated and delayed some.
    let seen = r.link.received as f64;
    let gaps = r.link.sequence_gaps as f64;
    assert!((0.2..0.4).contains(&(gaps / (seen + gaps))), "{:?}", r.link);
    assert!(
        stats.rx_fault_dropped > 0 && stats.tx_duplicated > 0 && stats.tx_delayed > 0,
        "{stats:?}"
    );
    eprintln!(
        "bad radio {seconds} s (simulated, {:.1} s wall): switched at {:.1} s, actor {:.3}% off, \
         received {}, gaps {}, SITL dropped {} of ours, duplicated {}",
        wall.elapsed().as_secs_f64(),
        switched.unwrap(),
        actor * 100.0,
        r.link.received,
        r.link.sequence_gaps,
        stats.rx_fault_dropped,
        stats.tx_duplicated
    );
}

fn temp_files(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let n = e.ok()?.file_name().to_string_lossy().into_owned();
            n.contains(".tmp-").then_some(n)
        })
        .collect()
}

/// SIGKILL at random moments of a learned flight, every other one after a
/// SIGTERM the moment the shutdown checkpoint's (or summary's) temp file
/// appears, inside the write: after every kill the checkpoint is complete and holds
/// the learned weights, the next start removes the killed run's temp file,
/// and every resumed flight flies the learned policy from its first state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_at_random_moments_loses_nothing() {
    let _turn = CLOSED_LOOP.lock().await;
    let kills = env_or("IRL_FAULT_KILLS", 20.0) as usize;
    let sitl = lockstep_paper_sitl().await;
    let dir = tempfile::tempdir().unwrap();
    let cfg = daemon_config(dir.path(), &sitl.local_addrs()[0].to_string());
    let mut child = spawn_daemon(&cfg, false);
    wait_for("switch checkpoint", 30.0, || {
        checkpoint(dir.path()).is_some_and(|c| c["reason"] == "switch")
    })
    .await;
    let learned = checkpoint(dir.path()).unwrap()["controller"]["learned"].clone();
    assert!(learned.is_object());

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (mut mid_write, mut after_term) = (0, 0);
    for i in 0..kills {
        if i % 2 == 1 {
            // SIGTERM: the hand-back, then the shutdown checkpoint and the
            // summary are written (temp file, fsync, rename). The kill
            // follows the moment a temp file shows.
            signal(&child, "-TERM");
            after_term += 1;
            let t0 = Instant::now();
            while temp_files(dir.path()).is_empty()
                && child.try_wait().unwrap().is_none()
                && t0.elapsed() < Duration::from_secs(5)
            {
                std::hint::spin_loop();
            }
        } else {
            tokio::time::sleep(Duration::from_millis(rng.random_range(0..1500))).await;
        }
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(child.id() as libc::pid_t, libc::SIGKILL);
        }
        let _ = child.wait();
        if !temp_files(dir.path()).is_empty() {
            mid_write += 1;
        }
        let ck = checkpoint(dir.path()).expect("a complete checkpoint after every kill");
        assert_eq!(ck["controller"]["learned"], learned, "kill {i}");
        assert_eq!(
            ck["controller"]["phase"], "learned",
            "kill {i}: checkpoint written for {}",
            ck["reason"]
        );
        // The vehicle's own offboard-loss failsafe, then the resumed daemon
        // takes it back: started, so the killed run's temp file is gone.
        wait_for("vehicle failsafe", 10.0, || {
            sitl.status().mode != Mode::Offboard
        })
        .await;
        child = spawn_daemon(&cfg, true);
        wait_for("resumed daemon in OFFBOARD", 15.0, || {
            sitl.status().mode == Mode::Offboard
        })
        .await;
        assert!(
            temp_files(dir.path()).is_empty(),
            "{:?}",
            temp_files(dir.path())
        );
    }
    signal(&child, "-TERM");
    assert!(child.wait().unwrap().success());
    sitl.shutdown().await;
    let ck = checkpoint(dir.path()).unwrap();
    assert_eq!(ck["controller"]["learned"], learned);

    // Every resumed flight: the learned policy from its first state on.
    let log = read_flight_log(&dir.path().join("flight.jsonl")).unwrap();
    let mut resumes = 0;
    let mut phase_ok = true;
    let mut in_resume = false;
    for r in &log {
        match r {
            FlightRecord::Event { text, .. } if text.contains("(resume)") => {
                resumes += 1;
                in_resume = true;
            }
            FlightRecord::State { phase, .. } if in_resume => {
                phase_ok &= *phase == irl_pilot::controller::Phase::Learned;
            }
            _ => {}
        }
    }
    assert_eq!(resumes, kills, "one resumed start per kill");
    assert!(
        phase_ok,
        "a resumed flight flew something else than the learned policy"
    );
    eprintln!("{kills} SIGKILLs: {after_term} after SIGTERM, {mid_write} inside a checkpoint or summary write");
}

/// One fuzzed datagram's worth of frames: random bytes; CRC-valid MAVLink 2
/// frames with random ids and payloads from other systems; COMMAND_LONG to
/// the daemon's component 191 with random contents; frames with the
/// vehicle's ids and a broken CRC; MAVLink 1 garbage.
fn fuzz_frame(rng: &mut impl Rng, out: &mut Vec<u8>) {
    use mavlink::Message;
    let v2 = |out: &mut Vec<u8>, sys: u8, comp: u8, id: u32, payload: &[u8], break_crc: bool| {
        let start = out.len();
        out.extend_from_slice(&[0xFD, payload.len() as u8, 0, 0, 0, sys, comp]);
        out.extend_from_slice(&id.to_le_bytes()[..3]);
        out.extend_from_slice(payload);
        let extra = mavlink::dialects::common::MavMessage::extra_crc(id);
        let crc = mavlink::calculate_crc(&out[start + 1..], extra) ^ u16::from(break_crc);
        out.extend_from_slice(&crc.to_le_bytes());
    };
    let mut payload = vec![0u8; rng.random_range(0..=255)];
    rng.fill(&mut payload[..]);
    let foreign = rng.random_range(2..=254u8);
    match rng.random_range(0..5) {
        0 => out.extend_from_slice(&payload),
        1 => {
            // Ids the dialect knows (HEARTBEAT, ODOMETRY, COMMAND_ACK, ...)
            // as often as any.
            let ids = [0u32, 1, 22, 30, 31, 32, 33, 76, 77, 105, 245, 253, 331];
            let id = if rng.random_bool(0.5) {
                ids[rng.random_range(0..ids.len())]
            } else {
                rng.random_range(0..20_000)
            };
            v2(out, foreign, rng.random(), id, &payload, false)
        }
        2 => {
            let mut cmd = [0u8; 33];
            rng.fill(&mut cmd[..]);
            cmd[31] = rng.random_range(0..3); // target system: 0, 1 or ours? any
            cmd[32] = 191;
            v2(out, foreign, 190, 76, &cmd, false)
        }
        3 => v2(out, 1, 1, rng.random_range(0..400), &payload, true),
        _ => {
            out.extend_from_slice(&[0xFE, payload.len() as u8, 0, 1, 1, 0]);
            out.extend_from_slice(&payload);
            out.extend_from_slice(&[0, 0]);
        }
    }
}

/// A free UDP port on 127.0.0.1 (bound, read, released).
fn free_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// A stranger on the daemon's `udpin` port while it flies: `IRL_FUZZ_FRAMES`
/// (default 10^5) fuzzed frames, and HEARTBEATs with the vehicle's own ids
/// saying MANUAL. The flight is unaffected (learns, switches, completes, no
/// failsafe), everything is counted, the daemon's replies stay with the
/// vehicle (pinned), and its memory stays flat.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stranger_fuzzing_and_spoofing_the_link_changes_nothing() {
    let _turn = CLOSED_LOOP.lock().await;
    let frames = env_or("IRL_FUZZ_FRAMES", 100_000.0) as u64;
    let port = free_port();
    let scenario = std::fs::read_to_string(root().join("sitl/scenarios/paper.yaml")).unwrap();
    let sitl = irl_sitl::server::spawn(
        irl_sitl::Scenario::from_yaml_str(&scenario).unwrap(),
        irl_sitl::server::ServerOptions {
            links: vec![format!("udpout:127.0.0.1:{port}")],
            clock: ClockMode::Speed(4.0),
            seed: 1,
            idle_speed: 4.0,
        },
    )
    .await
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Config::from_file(root().join("config/paper.yaml")).unwrap();
    cfg.link.url = format!("udpin:127.0.0.1:{port}");
    // 20 s of wall time at 4x, or as long as the fuzzing (10^4 frames/s) lasts.
    cfg.mission.duration_s = 80.0f64.max(frames as f64 / 10_000.0 * 4.0 + 20.0);
    cfg.records.dir = dir.path().to_path_buf();
    let path = dir.path().join("daemon.yaml");
    std::fs::write(&path, serde_yaml::to_string(&cfg).unwrap()).unwrap();
    let mut child = spawn_daemon(&path, false);
    wait_for("offboard", 15.0, || sitl.status().mode == Mode::Offboard).await;

    let pid = child.id();
    let stranger = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let (sent, rss) = tokio::task::spawn_blocking(move || {
        use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut spoof = Vec::new();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 1 << 16, // MANUAL
            mavtype: mavlink::dialects::common::MavType::MAV_TYPE_QUADROTOR,
            autopilot: mavlink::dialects::common::MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: mavlink::dialects::common::MavModeFlag::from_bits_truncate(129),
            system_status: mavlink::dialects::common::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let header = mavlink::MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        mavlink::write_v2_msg(&mut spoof, header, &hb).unwrap();
        let (mut sent, mut rss) = (0u64, Vec::new());
        let t0 = Instant::now();
        let mut buf = Vec::with_capacity(1500);
        while sent < frames {
            buf.clear();
            while buf.len() < 900 && sent < frames {
                fuzz_frame(&mut rng, &mut buf);
                sent += 1;
            }
            if sent % 500 < 8 {
                buf.extend_from_slice(&spoof);
            }
            let _ = stranger.send_to(&buf, ("127.0.0.1", port));
            if sent % 20_000 < 8 {
                rss.push(rss_kib(pid));
            }
            // About 10^4 frames a second, within the flight.
            let due = Duration::from_secs_f64(sent as f64 / 10_000.0);
            if let Some(w) = due.checked_sub(t0.elapsed()) {
                std::thread::sleep(w);
            }
        }
        (sent, rss)
    })
    .await
    .unwrap();
    let status = tokio::task::spawn_blocking(move || child.wait().unwrap())
        .await
        .unwrap();
    let vehicle = sitl.status();
    sitl.shutdown().await;
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    let f = &summary["flight"];
    assert!(status.success(), "exit {status:?}: {f}");
    assert_eq!(f["outcome"]["outcome"], "completed", "{f}");
    assert_eq!(f["failsafes"], serde_json::json!([]), "{f}");
    assert!(!vehicle.failsafe, "{vehicle:?}");
    let (actor, quad, _) = irl_pilot::demo::weight_errors(&summary);
    assert!(actor <= 0.01 && quad < 0.005, "actor {actor}, quad {quad}");
    let link = &f["vehicle_link"];
    // Every kind was seen and dropped: undecodable frames, other systems,
    // the vehicle's ids from the stranger's address.
    for k in ["malformed", "wrong_sysid", "foreign_peer"] {
        assert!(
            link[k].as_u64().unwrap() > 100,
            "{k}: {sent} fuzzed: {link}"
        );
    }
    let (first, last) = (rss[0], *rss.last().unwrap());
    assert!(
        last < first + 4096,
        "RSS grew from {first} to {last} kB while fuzzed: {rss:?}"
    );
    eprintln!("fuzz: {sent} frames, RSS {rss:?} kB, link {link}");
}

/// Link cuts of 0.5 s, 2 s and 10 s (the SITL's link dead both ways), in
/// simulated time (the daemon's stale-state timer and the vehicle's
/// offboard-loss timer on the same paused clock), with the vehicle's offboard-loss action Hold
/// (COM_OBL_RC_ACT 5, as docs/autopilots.md recommends) and
/// `mission.reengage` on. The vehicle fails safe by itself (2 s, 10 s: in
/// AUTO.LOITER with its failsafe flag before the link returns); the daemon
/// hands back on the stale state, stays up, and re-engages with the policy
/// it had each time the stream returns: no re-learning, no other failsafe,
/// the mission completes.
#[tokio::test(start_paused = true)]
async fn link_cuts_fail_safe_and_reengage_the_same_policy() {
    let _turn = CLOSED_LOOP.lock().await;
    let paper = std::fs::read_to_string(root().join("sitl/scenarios/paper.yaml")).unwrap();
    let cuts = [(20.0, 0.5), (35.0, 2.0), (50.0, 10.0)];
    let mut events = String::from("events:\n");
    for (at, len) in cuts {
        events += &format!(
            "  - {{at_s: {at}, link: 0, link_faults: {{loss: 1.0}}}}\n  - {{at_s: {}, link: 0, link_faults: {{loss: 0.0}}}}\n",
            at + len
        );
    }
    let scenario = format!("{paper}\npx4: {{com_obl_rc_act: 5}}\n{events}");
    let sitl = std::sync::Arc::new(sitl_in_process(&scenario, ClockMode::Speed(1.0), 1.0).await);
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Config::from_file(root().join("config/paper.yaml")).unwrap();
    cfg.link.url = format!("udpout:{}", sitl.local_addrs()[0]);
    cfg.mission.duration_s = 75.0;
    cfg.mission.reengage = true;
    cfg.records.dir = dir.path().to_path_buf();
    // The vehicle's mode and failsafe flag, sampled every 20 ms (sim time).
    let samples = std::sync::Arc::new(std::sync::Mutex::new(Vec::<(f64, Mode, bool)>::new()));
    let watcher = {
        let (sitl, samples) = (sitl.clone(), samples.clone());
        tokio::spawn(async move {
            loop {
                let st = sitl.status();
                let t = sitl.sim_time_us() as f64 * 1e-6;
                samples.lock().unwrap().push((t, st.mode, st.failsafe));
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
    };
    let (_stop, rx) = watch::channel(false);
    let r = daemon::run(cfg, RunOptions::on_callers_runtime(rx))
        .await
        .unwrap();
    watcher.abort();
    let samples = samples.lock().unwrap().clone();
    // The vehicle failed safe by itself in each cut longer than COM_OF_LOSS_T.
    for (at, len) in cuts.iter().filter(|c| c.1 > 1.5) {
        assert!(
            samples
                .iter()
                .any(|&(t, m, f)| t > *at && t < at + len && m == Mode::AutoLoiter && f),
            "no failsafe hold in the {len} s cut at {at} s"
        );
    }
    let log = read_flight_log(&dir.path().join("flight.jsonl")).unwrap();
    let texts: Vec<(f64, String)> = log
        .iter()
        .filter_map(|e| match e {
            FlightRecord::Event { t_s, text, .. } => Some((*t_s, text.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(r.outcome, Outcome::Completed, "{texts:#?}");
    let reengaged = texts
        .iter()
        .filter(|(_, t)| t.contains("re-engaging"))
        .count();
    let stale = r
        .failsafes
        .iter()
        .filter(|f| **f == irl_pilot::failsafe::TriggerName::StateStale)
        .count();
    assert_eq!(
        stale,
        r.failsafes.len(),
        "only stale-state failsafes: {:?}",
        r.failsafes
    );
    // The 2 s and 10 s cuts always outlast the 0.5 s stale timeout; the
    // 0.5 s cut may or may not (it is the timeout itself).
    assert!((2..=3).contains(&stale), "{:?}\n{texts:#?}", r.failsafes);
    assert_eq!(reengaged, stale, "every hand-back re-engaged\n{texts:#?}");
    assert_eq!(
        r.summary["relearn"],
        serde_json::json!([]),
        "no re-learning"
    );
    assert!(r.summary["learned"]["switched_at_s"].as_f64().unwrap() < 20.0);
    // Learned before the first cut, flown after the last: the same policy.
    let phases_after: Vec<_> = log
        .iter()
        .filter_map(|e| match e {
            FlightRecord::State { t_s, phase, .. } if *t_s > 62.0 => Some(*phase),
            _ => None,
        })
        .collect();
    assert!(!phases_after.is_empty());
    assert!(
        phases_after
            .iter()
            .all(|p| *p == irl_pilot::controller::Phase::Learned),
        "{phases_after:?}"
    );
    let status = sitl.status();
    assert!(
        !status.failsafe,
        "the last re-engagement cleared it: {status:?}"
    );
    eprintln!(
        "link cuts {cuts:?}: {stale} stale hand-backs, {reengaged} re-engagements; events: {:?}",
        texts
            .iter()
            .filter(|(_, t)| t.contains("engag")
                || t.contains("hand back")
                || t.contains("failsafe"))
            .collect::<Vec<_>>()
    );
}
