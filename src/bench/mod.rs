//! `irl-pilot bench`, and the scripted PX4 stand-in it measures against.
//!
//! - [`FakePx4`] (`fake_px4`): the stand-in itself, sans-IO, on a clock it
//!   is given; the protocol tests fly a `Pilot` against it on a fake clock.
//! - [`FakeVehicle`] (`fake_vehicle`): the same stand-in on a UDP socket and
//!   the wall clock, for the benchmark and the socket-level tests.

mod fake_px4;
mod fake_vehicle;

pub use fake_px4::{FakeControl, FakeLog, FakePx4};
pub use fake_vehicle::FakeVehicle;

use std::time::{Duration, Instant};

use crate::link::profile::px4;

/// Percentile of a sample set (nearest rank), or NaN when empty.
pub fn percentile(samples: &[f64], q: f64) -> f64 {
    if samples.is_empty() {
        return f64::NAN;
    }
    let mut v = samples.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// CPU time (user + system, s) and peak RSS (kB) of a process, from /proc.
pub fn proc_usage(pid: u32) -> Option<(f64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = 100.0; // USER_HZ on Linux
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let hwm = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(((utime + stime) / ticks, hwm))
}

/// Results of `irl-pilot bench`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct BenchReport {
    /// State rate, Hz.
    pub rate_hz: f64,
    /// Measurement time, s.
    pub seconds: f64,
    /// Round trips measured.
    pub samples: usize,
    /// Setpoints per ODOMETRY sent during the measurement.
    pub answered_fraction: f64,
    /// ODOMETRY sent -> SET_ATTITUDE_TARGET received at the vehicle, median, us.
    /// Includes two loopback traversals and the vehicle's own receive path:
    /// an upper bound of the daemon's state-to-setpoint latency.
    pub rtt_p50_us: f64,
    /// Same, 99th percentile, us.
    pub rtt_p99_us: f64,
    /// Same, maximum, us.
    pub rtt_max_us: f64,
    /// Inside the daemon: frame decoded -> setpoint handed to the socket,
    /// median over the whole run, us.
    pub daemon_p50_us: f64,
    /// Same, 99th percentile, us.
    pub daemon_p99_us: f64,
    /// Same, maximum, us.
    pub daemon_max_us: f64,
    /// The machine's floor over the same window: the control thread's
    /// set-up and link answering each state with a fixed setpoint, no pilot
    /// (`daemon::floor_probe`), median, us.
    pub floor_p50_us: f64,
    /// Same, 99th percentile, us.
    pub floor_p99_us: f64,
    /// Same, maximum, us.
    pub floor_max_us: f64,
    /// Busy threads that competed for the CPU during the run.
    pub load_threads: usize,
    /// The PM QoS request the daemon (and the floor probe) held, us; None:
    /// none, idle states as the kernel chooses.
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
    /// Daemon CPU time / wall time, percent of one core.
    pub cpu_percent: f64,
    /// Daemon peak resident set (VmHWM), MB.
    pub peak_rss_mb: f64,
    /// SET_POSITION_TARGET_LOCAL_NED streamed to the daemon's ground-station
    /// link during the run (`reference.kind: external`), Hz; 0: none.
    #[serde(default)]
    pub setpoints_hz: f64,
    /// Setpoints the daemon counted as accepted (`setpoints_in`).
    #[serde(default)]
    pub setpoints_accepted: u64,
}

impl BenchReport {
    /// A human-readable table.
    pub fn table(&self) -> String {
        format!(
            "irl-pilot bench: {:.0} Hz state, {:.0} s, {} round trips ({:.1}% answered), {} busy threads, PM QoS {}, user setpoints {:.0} Hz ({} taken)\n\
             state -> setpoint round trip (upper bound of daemon latency): p50 {:.0} us, p99 {:.0} us, max {:.0} us\n\
             inside the daemon (frame decoded -> setpoint sent): p50 {:.1} us, p99 {:.1} us, max {:.1} us   (target p99 <= 100 us quiet, <= 200 us and max <= 2 ms loaded)\n\
             machine floor, same window with no pilot: p50 {:.1} us, p99 {:.1} us, max {:.1} us\n\
             daemon CPU: {:.2}% of one core   (target <= 2%)\n\
             daemon peak RSS: {:.1} MB   (target 20 MB)",
            self.rate_hz,
            self.seconds,
            self.samples,
            self.answered_fraction * 100.0,
            self.load_threads,
            self.cpu_dma_latency_us
                .map_or("none".to_string(), |us| format!("{us} us")),
            self.setpoints_hz,
            self.setpoints_accepted,
            self.rtt_p50_us,
            self.rtt_p99_us,
            self.rtt_max_us,
            self.daemon_p50_us,
            self.daemon_p99_us,
            self.daemon_max_us,
            self.floor_p50_us,
            self.floor_p99_us,
            self.floor_max_us,
            self.cpu_percent,
            self.peak_rss_mb
        )
    }
}

/// Errors of the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// I/O (socket, temp files, child process).
    #[error("bench: {0}")]
    Io(#[from] std::io::Error),
    /// The daemon did not reach offboard.
    #[error("bench: {0}")]
    Setup(String),
}

/// Busy-looping threads until the returned flag is set (a competing load).
fn spawn_load(threads: usize) -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    for i in 0..threads {
        let stop = stop.clone();
        let _ = std::thread::Builder::new()
            .name(format!("irl-bench-load-{i}"))
            .spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            });
    }
    stop
}

/// Runs `irl-pilot run` (this executable) as a child process against a
/// [`FakeVehicle`] on loopback and measures it, then the machine's floor
/// (`daemon::floor_probe`) against a fresh one for as long, with
/// `load_threads` busy threads competing for the CPU throughout (the
/// daemon's latency is then only as good as its scheduling).
pub async fn run_bench(
    seconds: f64,
    rate_hz: f64,
    load_threads: usize,
    cpu_dma_latency_us: Option<u32>,
    setpoints_hz: f64,
) -> Result<BenchReport, BenchError> {
    // The load runs for the daemon's whole life, so every latency sample in
    // its summary was taken under it.
    let load = spawn_load(load_threads);
    let r = async {
        let mut r = measure(
            seconds,
            rate_hz,
            load_threads,
            cpu_dma_latency_us,
            setpoints_hz,
        )
        .await?;
        let f = measure_floor(seconds, rate_hz, cpu_dma_latency_us).await?;
        r.floor_p50_us = f.p50_us;
        r.floor_p99_us = f.p99_us;
        r.floor_max_us = f.max_us;
        Ok(r)
    }
    .await;
    load.store(true, std::sync::atomic::Ordering::Relaxed);
    r
}

/// The floor probe on the daemon's default priority against a fresh
/// stand-in, `seconds` measured after one of warm-up.
async fn measure_floor(
    seconds: f64,
    rate_hz: f64,
    cpu_dma_latency_us: Option<u32>,
) -> Result<crate::daemon::LatencyStats, BenchError> {
    let fake = FakeVehicle::start(rate_hz).await?;
    let priority = crate::config::LinkConfig::default().realtime_priority;
    let f = crate::daemon::floor_probe(fake.url(), priority, cpu_dma_latency_us, seconds + 1.0)
        .await
        .map_err(BenchError::Setup)?;
    if f.setpoints == 0 {
        return Err(BenchError::Setup(
            "floor probe: no state from the stand-in".into(),
        ));
    }
    Ok(f.latency)
}

/// Polls the stand-in until the daemon has it in OFFBOARD (20 s at most;
/// the daemon is killed then).
async fn wait_for_offboard(
    fake: &FakeVehicle,
    child: &mut std::process::Child,
) -> Result<(), BenchError> {
    let t0 = Instant::now();
    while px4::main_mode(fake.state().custom_mode) != px4::MAIN_OFFBOARD {
        if t0.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            return Err(BenchError::Setup(
                "daemon did not enter OFFBOARD in 20 s".into(),
            ));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    Ok(())
}

async fn measure(
    seconds: f64,
    rate_hz: f64,
    load_threads: usize,
    cpu_dma_latency_us: Option<u32>,
    setpoints_hz: f64,
) -> Result<BenchReport, BenchError> {
    let fake = FakeVehicle::start(rate_hz).await?;
    // The ground station that streams the user's setpoints (none at 0 Hz).
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await?;
    let gcs_url = format!("udpout:{}", gcs.local_addr()?);
    let reference = if setpoints_hz > 0.0 {
        "{kind: external, learning: {kind: hover, position_enu_m: [0, 0, 0], anchor: start}}"
    } else {
        "{kind: hover, position_enu_m: [0, 0, 0], anchor: start}"
    };
    let dir = std::env::temp_dir().join(format!("irl-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let cfg_path = dir.join("bench.yaml");
    std::fs::write(
        &cfg_path,
        format!(
            "controller:\n  reference: {reference}\n\
             link: {{url: \"{}\", gcs_url: \"{gcs_url}\", stream_rate_hz: {rate_hz}, cpu_dma_latency_us: {}}}\n\
             mission: {{duration_s: 86400, hover_thrust: config}}\n\
             records: {{dir: \"{}\", flight_log: true}}\n",
            fake.url(),
            cpu_dma_latency_us.map_or("null".to_string(), |us| us.to_string()),
            dir.display()
        ),
    )?;
    let exe = std::env::current_exe()?;
    let mut child = std::process::Command::new(exe)
        .args(["run", "--config"])
        .arg(&cfg_path)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .spawn()?;
    let pid = child.id();
    wait_for_offboard(&fake, &mut child).await?;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let streamer = (setpoints_hz > 0.0).then(|| tokio::spawn(stream_setpoints(gcs, setpoints_hz)));
    let before = fake.log();
    let (cpu0, _) = proc_usage(pid).unwrap_or((0.0, 0));
    let w0 = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let (cpu1, hwm_kb) = proc_usage(pid).unwrap_or((0.0, 0));
    let wall = w0.elapsed().as_secs_f64();
    let after = fake.log();
    // SIGTERM, as systemd stops the daemon (it writes its summary then);
    // through libc, not a `kill` program that a minimal PATH may lack.
    if let Ok(pid) = libc::pid_t::try_from(pid) {
        // SAFETY: kill(2) on the child we spawned; no memory is shared.
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }
    let _ = child.wait();
    if let Some(s) = streamer {
        s.abort();
    }
    let summary = std::fs::read(dir.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .unwrap_or_default();
    let inner = summary["flight"]["control_latency_us"].clone();
    let setpoints_accepted = summary["setpoints_in"]["accepted"].as_u64().unwrap_or(0);
    let _ = std::fs::remove_dir_all(&dir);
    let rtt: Vec<f64> = after.rtt_us[before.rtt_us.len()..].to_vec();
    let sent = (after.odometry_sent - before.odometry_sent).max(1);
    Ok(BenchReport {
        rate_hz,
        seconds: wall,
        samples: rtt.len(),
        answered_fraction: rtt.len() as f64 / sent as f64,
        rtt_p50_us: percentile(&rtt, 0.5),
        rtt_p99_us: percentile(&rtt, 0.99),
        rtt_max_us: percentile(&rtt, 1.0),
        daemon_p50_us: inner["p50_us"].as_f64().unwrap_or(f64::NAN),
        daemon_p99_us: inner["p99_us"].as_f64().unwrap_or(f64::NAN),
        daemon_max_us: inner["max_us"].as_f64().unwrap_or(f64::NAN),
        floor_p50_us: f64::NAN,
        floor_p99_us: f64::NAN,
        floor_max_us: f64::NAN,
        load_threads,
        cpu_dma_latency_us,
        cpu_percent: (cpu1 - cpu0) / wall * 100.0,
        peak_rss_mb: hwm_kb as f64 / 1024.0,
        setpoints_hz,
        setpoints_accepted,
    })
}

/// Streams a user's setpoints (a slow circle, position + velocity) at
/// `hz` to the daemon, at the address its telemetry comes from.
async fn stream_setpoints(gcs: tokio::net::UdpSocket, hz: f64) {
    use mavlink::dialects::common::{
        MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
    };
    let mut buf = [0u8; 512];
    let Ok((_, daemon)) = gcs.recv_from(&mut buf).await else {
        return;
    };
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
    let t0 = Instant::now();
    let mut seq = 0u8;
    loop {
        tick.tick().await;
        let t = t0.elapsed().as_secs_f64();
        let (s, c) = (0.2 * t).sin_cos();
        let m = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: (t * 1e3) as u32,
            target_system: 1,
            target_component: crate::link::telemetry::COMPANION_COMPONENT_ID,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            x: c as f32,
            y: s as f32,
            z: -2.0,
            vx: (-0.2 * s) as f32,
            vy: (0.2 * c) as f32,
            ..Default::default()
        });
        let h = mavlink::MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: seq,
        };
        seq = seq.wrapping_add(1);
        let mut out = Vec::with_capacity(64);
        if mavlink::write_v2_msg(&mut out, h, &m).is_ok() {
            let _ = gcs.send_to(&out, daemon).await;
        }
    }
}
