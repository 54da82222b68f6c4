//! Fault injection, daemon against the bundled SITL over UDP on 127.0.0.1:
//! a bad radio (loss, jitter that reorders, duplicates: the SITL's own
//! `link_faults`, in simulation time, seeded), and SIGKILLs at random moments
//! (some of them inside the shutdown checkpoint write). What each case does
//! and the figures: docs/reliability.md. Longer runs than CI's, from the
//! environment: `IRL_FAULT_SECONDS` (bad radio, default 60 s of real time),
//! `IRL_FAULT_KILLS` (default 20).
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
use common::{checkpoint, daemon_config, root, signal, sitl_in_process, spawn_daemon, wait_for};

/// Closed loops in real time: one at a time on a 2-core machine.
static CLOSED_LOOP: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn env_or(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// 30 % of the frames lost in each direction, 0-50 ms of jitter (frames
/// overtake each other), 5 % duplicated, from the first second, in real
/// time: the daemon finds the vehicle, enters OFFBOARD, learns, switches
/// and completes its mission with no failsafe; the link counters see it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_radio_learns_switches_and_completes() {
    let _turn = CLOSED_LOOP.lock().await;
    let seconds = env_or("IRL_FAULT_SECONDS", 60.0);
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
    let t0 = Instant::now();
    let r = daemon::run(cfg, RunOptions::new(rx)).await.unwrap();
    let stats = sitl.stats();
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
    assert!(t0.elapsed().as_secs_f64() < seconds + 30.0);
    let switched = r.summary["learned"]["switched_at_s"].as_f64();
    assert!(
        switched.is_some_and(|s| s <= 20.0),
        "switched at {switched:?} s"
    );
    let (actor, quad, _) = irl_pilot::demo::weight_errors(&r.summary);
    assert!(actor <= 0.03, "actor {:.2}% off", actor * 100.0);
    assert!(quad <= 0.01, "quadratic actor term {quad}");
    // The faults were there: about 30 % of the vehicle's frames missing,
    // the SITL dropped as many of ours and duplicated some.
    let seen = r.link.received as f64;
    let gaps = r.link.sequence_gaps as f64;
    assert!((0.2..0.4).contains(&(gaps / (seen + gaps))), "{:?}", r.link);
    assert!(
        stats.rx_fault_dropped > 0 && stats.tx_duplicated > 0,
        "{stats:?}"
    );
    eprintln!(
        "bad radio {seconds} s: switched at {:.1} s, actor {:.3}% off, received {}, gaps {}, \
         SITL dropped {} of ours, duplicated {}",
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

/// SIGKILL at random moments of a learned flight, every other one a few
/// milliseconds after a SIGTERM, inside the hand-back and the shutdown
/// checkpoint write: after every kill the checkpoint is complete and holds
/// the learned weights, the next start removes the killed run's temp file,
/// and every resumed flight flies the learned policy from its first state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_at_random_moments_loses_nothing() {
    let _turn = CLOSED_LOOP.lock().await;
    let kills = env_or("IRL_FAULT_KILLS", 20.0) as usize;
    let sitl = sitl_in_process(
        "paper.yaml",
        ClockMode::Lockstep {
            timeout: Duration::from_millis(200),
        },
        5.0,
    )
    .await;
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
            signal(&child, "-TERM");
            after_term += 1;
            tokio::time::sleep(Duration::from_micros(rng.random_range(0..20_000))).await;
        } else {
            tokio::time::sleep(Duration::from_millis(rng.random_range(0..1500))).await;
        }
        signal(&child, "-KILL");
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
