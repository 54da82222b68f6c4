//! A scripted PX4 stand-in for protocol tests and the latency benchmark.
//!
//! It is not a simulator (that is `irl-sitl`): it hovers at a fixed point,
//! publishes ODOMETRY / EXTENDED_SYS_STATE / HEARTBEAT on the wall clock,
//! answers commands like PX4 (OFFBOARD refused until a setpoint stream has run
//! for about a second), records everything the daemon sends, and can be told
//! to misbehave: stop the state stream, leave offboard, send garbage or
//! messages from another system. It uses the `mavlink` crate's sans-IO codec
//! on a plain UDP socket, not the daemon's link code.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavEstimatorType, MavFrame, MavLandedState, MavMessage, MavModeFlag,
    MavParamType, MavResult, MavState, MavType, MavVtolState, COMMAND_ACK_DATA,
    EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, ODOMETRY_DATA, PARAM_VALUE_DATA,
    SET_ATTITUDE_TARGET_DATA,
};
use mavlink::{MavHeader, MavlinkVersion};
use tokio::net::UdpSocket;

use crate::link::profile::px4;

/// What the fake vehicle saw and did.
#[derive(Debug, Default, Clone)]
pub struct FakeLog {
    /// SET_ATTITUDE_TARGETs received: (wall time since start, message).
    pub setpoints: Vec<(Duration, SET_ATTITUDE_TARGET_DATA)>,
    /// COMMAND_LONGs received and the result sent: (wall, command, param2, result).
    pub commands: Vec<(Duration, MavCmd, f32, MavResult)>,
    /// STATUSTEXTs received.
    pub texts: Vec<String>,
    /// Companion heartbeats received: (sysid, compid, type).
    pub heartbeats: Vec<(u32, u8, MavType)>,
    /// NAMED_VALUE_FLOAT names received.
    pub named_values: Vec<String>,
    /// DEBUG_FLOAT_ARRAY names received.
    pub arrays: Vec<String>,
    /// Round-trip latency samples: ODOMETRY sent -> its SET_ATTITUDE_TARGET
    /// received, microseconds.
    pub rtt_us: Vec<f64>,
    /// ODOMETRY messages published.
    pub odometry_sent: u64,
    /// TIMESYNC answers received.
    pub timesync_answers: u64,
}

/// Knobs the test turns while the vehicle runs.
#[derive(Debug, Clone)]
pub struct FakeControl {
    /// Publish ODOMETRY.
    pub odometry: bool,
    /// Current custom_mode (PX4 encoding).
    pub custom_mode: u32,
    /// Armed.
    pub armed: bool,
    /// Position published, NED m.
    pub pos_ned_m: [f32; 3],
    /// Publish NaN velocity.
    pub nan_state: bool,
    /// Publish HEARTBEAT.
    pub heartbeat: bool,
}

struct Shared {
    log: FakeLog,
    ctl: FakeControl,
    peer: Option<SocketAddr>,
    stream_start: Option<Instant>,
    last_setpoint: Option<Instant>,
    odom_sent_at: std::collections::HashMap<u32, Instant>,
}

/// A running fake vehicle.
pub struct FakeVehicle {
    sock: Arc<UdpSocket>,
    shared: Arc<Mutex<Shared>>,
    start: Instant,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    /// Its address (give the daemon `udpout:<addr>`).
    pub addr: SocketAddr,
}

fn encode(sysid: u8, compid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::with_capacity(300);
    let h = MavHeader {
        system_id: sysid as u32,
        component_id: compid,
        sequence: seq,
    };
    let _ = mavlink::write_v2_msg(&mut buf, h, msg);
    buf
}

impl FakeVehicle {
    /// Starts on 127.0.0.1:0, publishing ODOMETRY at `rate_hz` (wall clock)
    /// once the daemon has spoken, hovering at 1.5 m, PX4 in POSCTL, armed.
    pub async fn start(rate_hz: f64) -> std::io::Result<Self> {
        let sock = Arc::new(UdpSocket::bind("127.0.0.1:0").await?);
        let addr = sock.local_addr()?;
        let shared = Arc::new(Mutex::new(Shared {
            log: FakeLog::default(),
            ctl: FakeControl {
                odometry: true,
                custom_mode: px4::custom_mode(px4::MAIN_POSCTL, 0),
                armed: true,
                pos_ned_m: [0.0, 0.0, -1.5],
                nan_state: false,
                heartbeat: true,
            },
            peer: None,
            stream_start: None,
            last_setpoint: None,
            odom_sent_at: Default::default(),
        }));
        let start = Instant::now();
        let seq = Arc::new(std::sync::atomic::AtomicU8::new(0));
        let rx = tokio::spawn(Self::rx_loop(
            sock.clone(),
            shared.clone(),
            start,
            seq.clone(),
        ));
        let tx = tokio::spawn(Self::tx_loop(
            sock.clone(),
            shared.clone(),
            start,
            rate_hz,
            seq,
        ));
        Ok(Self {
            sock,
            shared,
            start,
            tasks: vec![rx, tx],
            addr,
        })
    }

    /// The daemon URL for this vehicle.
    pub fn url(&self) -> String {
        format!("udpout:{}", self.addr)
    }

    /// A copy of the log.
    pub fn log(&self) -> FakeLog {
        self.shared.lock().unwrap().log.clone()
    }

    /// Changes the knobs.
    pub fn control(&self, f: impl FnOnce(&mut FakeControl)) {
        f(&mut self.shared.lock().unwrap().ctl)
    }

    /// The knobs.
    pub fn state(&self) -> FakeControl {
        self.shared.lock().unwrap().ctl.clone()
    }

    /// Wall time since start.
    pub fn elapsed(&self) -> Duration {
        self.start.elapsed()
    }

    /// Sends raw bytes to the daemon (malformed-frame tests).
    pub async fn send_raw(&self, bytes: &[u8]) {
        let peer = self.shared.lock().unwrap().peer;
        if let Some(p) = peer {
            let _ = self.sock.send_to(bytes, p).await;
        }
    }

    /// Sends a message as another system/component.
    pub async fn send_as(&self, sysid: u8, compid: u8, msg: &MavMessage) {
        let bytes = encode(sysid, compid, 0, msg);
        self.send_raw(&bytes).await;
    }

    /// A hovering ODOMETRY at `time_us` (for injection tests).
    pub fn odometry(time_us: u64, pos: [f32; 3], vel: [f32; 3]) -> MavMessage {
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: time_us,
            x: pos[0],
            y: pos[1],
            z: pos[2],
            q: [1.0, 0.0, 0.0, 0.0],
            vx: vel[0],
            vy: vel[1],
            vz: vel[2],
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.0,
            pose_covariance: [f32::NAN; 21],
            velocity_covariance: [f32::NAN; 21],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            reset_counter: 0,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE,
            quality: 100,
        })
    }

    async fn tx_loop(
        sock: Arc<UdpSocket>,
        shared: Arc<Mutex<Shared>>,
        start: Instant,
        rate_hz: f64,
        seq: Arc<std::sync::atomic::AtomicU8>,
    ) {
        let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut n: u64 = 0;
        let hb_every = (rate_hz / 5.0).max(1.0) as u64; // 5 Hz heartbeats: quick tests
        loop {
            tick.tick().await;
            n += 1;
            let now = start.elapsed();
            let time_us = now.as_micros() as u64 + 1_000_000;
            let (peer, msgs) = {
                let mut s = shared.lock().unwrap();
                let Some(peer) = s.peer else { continue };
                let mut msgs = Vec::new();
                // PX4 leaves OFFBOARD when the setpoint stream stops (COM_OF_LOSS_T 1 s).
                if px4::main_mode(s.ctl.custom_mode) == px4::MAIN_OFFBOARD
                    && s.last_setpoint
                        .is_some_and(|t| t.elapsed() > Duration::from_secs(1))
                {
                    s.ctl.custom_mode = px4::custom_mode(px4::MAIN_AUTO, px4::SUB_LOITER);
                }
                if n % hb_every == 0 && s.ctl.heartbeat {
                    msgs.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                        custom_mode: s.ctl.custom_mode,
                        mavtype: MavType::MAV_TYPE_QUADROTOR,
                        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                        base_mode: if s.ctl.armed {
                            MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                        } else {
                            MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                        },
                        system_status: MavState::MAV_STATE_ACTIVE,
                        mavlink_version: 3,
                    }));
                    msgs.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                        vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                        landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
                    }));
                }
                if s.ctl.odometry {
                    let v = if s.ctl.nan_state { f32::NAN } else { 0.0 };
                    msgs.push(Self::odometry(time_us, s.ctl.pos_ned_m, [v, 0.0, 0.0]));
                    s.log.odometry_sent += 1;
                    s.odom_sent_at
                        .insert((time_us / 1000) as u32, Instant::now());
                }
                (peer, msgs)
            };
            for m in msgs {
                let q = seq.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let _ = sock.send_to(&encode(1, 1, q, &m), peer).await;
            }
        }
    }

    async fn rx_loop(
        sock: Arc<UdpSocket>,
        shared: Arc<Mutex<Shared>>,
        start: Instant,
        seq: Arc<std::sync::atomic::AtomicU8>,
    ) {
        let mut buf = vec![0u8; 2048];
        loop {
            let Ok((n, from)) = sock.recv_from(&mut buf).await else {
                return;
            };
            let t_recv = Instant::now();
            let mut reader = mavlink::MavlinkReader::new(&buf[..n]);
            let mut replies = Vec::new();
            while let Ok((h, msg)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                let mut s = shared.lock().unwrap();
                s.peer = Some(from);
                let now = start.elapsed();
                match msg {
                    MavMessage::HEARTBEAT(hb) => {
                        s.log
                            .heartbeats
                            .push((h.system_id, h.component_id, hb.mavtype))
                    }
                    MavMessage::SET_ATTITUDE_TARGET(sp) => {
                        if let Some(t) = s.odom_sent_at.remove(&sp.time_boot_ms) {
                            s.log.rtt_us.push((t_recv - t).as_secs_f64() * 1e6);
                        }
                        if s.odom_sent_at.len() > 1000 {
                            s.odom_sent_at.clear();
                        }
                        let stale = s
                            .last_setpoint
                            .is_none_or(|t| t.elapsed() > Duration::from_millis(500));
                        if stale {
                            s.stream_start = Some(Instant::now());
                        }
                        s.last_setpoint = Some(Instant::now());
                        s.log.setpoints.push((now, sp));
                    }
                    MavMessage::COMMAND_LONG(c) => {
                        let result = match c.command {
                            MavCmd::MAV_CMD_DO_SET_MODE => {
                                let main = c.param2 as u32;
                                let sub = c.param3 as u32;
                                let streaming = s
                                    .stream_start
                                    .is_some_and(|t| t.elapsed() > Duration::from_millis(900))
                                    && s.last_setpoint
                                        .is_some_and(|t| t.elapsed() < Duration::from_millis(500));
                                if main == px4::MAIN_OFFBOARD && !streaming {
                                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                                } else {
                                    s.ctl.custom_mode = px4::custom_mode(main, sub);
                                    MavResult::MAV_RESULT_ACCEPTED
                                }
                            }
                            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                            | MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                                MavResult::MAV_RESULT_ACCEPTED
                            }
                            _ => MavResult::MAV_RESULT_UNSUPPORTED,
                        };
                        s.log.commands.push((now, c.command, c.param2, result));
                        replies.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                            command: c.command,
                            result,
                            progress: 0,
                            result_param2: 0,
                            target_system: h.system_id as u8,
                            target_component: h.component_id,
                        }));
                    }
                    MavMessage::PARAM_REQUEST_READ(p) => {
                        replies.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                            param_value: 0.42,
                            param_count: 1,
                            param_index: 0,
                            param_id: p.param_id,
                            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                        }));
                    }
                    MavMessage::STATUSTEXT(t) => s
                        .log
                        .texts
                        .push(crate::link::telemetry::char_array_str(&t.text[..])),
                    MavMessage::NAMED_VALUE_FLOAT(v) => s
                        .log
                        .named_values
                        .push(crate::link::telemetry::char_array_str(&v.name[..])),
                    MavMessage::DEBUG_FLOAT_ARRAY(a) => s
                        .log
                        .arrays
                        .push(crate::link::telemetry::char_array_str(&a.name[..])),
                    MavMessage::TIMESYNC(t) if t.tc1 != 0 => s.log.timesync_answers += 1,
                    _ => {}
                }
            }
            for r in replies {
                let q = seq.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let _ = sock.send_to(&encode(1, 1, q, &r), from).await;
            }
        }
    }

    /// Sends a TIMESYNC request as PX4 does.
    pub async fn send_timesync_request(&self) {
        let m = MavMessage::TIMESYNC(mavlink::dialects::common::TIMESYNC_DATA {
            tc1: 0,
            ts1: 123_456_789,
            target_system: 0,
            target_component: 0,
        });
        self.send_as(1, 1, &m).await;
    }
}

impl Drop for FakeVehicle {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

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
    /// Daemon CPU time / wall time, percent of one core.
    pub cpu_percent: f64,
    /// Daemon peak resident set (VmHWM), MB.
    pub peak_rss_mb: f64,
}

impl BenchReport {
    /// A human-readable table.
    pub fn table(&self) -> String {
        format!(
            "irl-pilot bench: {:.0} Hz state, {:.0} s, {} round trips ({:.1}% answered)\n\
             state -> setpoint round trip (upper bound of daemon latency): p50 {:.0} us, p99 {:.0} us, max {:.0} us   (target p99 <= 200 us)\n\
             inside the daemon (frame decoded -> setpoint sent): p50 {:.1} us, p99 {:.1} us\n\
             daemon CPU: {:.2}% of one core   (target <= 2%)\n\
             daemon peak RSS: {:.1} MB   (target 20 MB)",
            self.rate_hz,
            self.seconds,
            self.samples,
            self.answered_fraction * 100.0,
            self.rtt_p50_us,
            self.rtt_p99_us,
            self.rtt_max_us,
            self.daemon_p50_us,
            self.daemon_p99_us,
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

/// Runs `irl-pilot run` (this executable) as a child process against a
/// [`FakeVehicle`] on loopback and measures it.
pub async fn run_bench(seconds: f64, rate_hz: f64) -> Result<BenchReport, BenchError> {
    let fake = FakeVehicle::start(rate_hz).await?;
    let dir = std::env::temp_dir().join(format!("irl-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let cfg_path = dir.join("bench.yaml");
    std::fs::write(
        &cfg_path,
        format!(
            "controller:\n  reference: {{kind: hover, position_enu_m: [0, 0, 0], anchor: start}}\n\
             link: {{url: \"{}\", stream_rate_hz: {rate_hz}}}\n\
             mission: {{duration_s: 1000000, hover_thrust: config}}\n\
             records: {{dir: \"{}\", flight_log: true}}\n",
            fake.url(),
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
    let t0 = Instant::now();
    loop {
        if px4::main_mode(fake.state().custom_mode) == px4::MAIN_OFFBOARD {
            break;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            return Err(BenchError::Setup(
                "daemon did not enter OFFBOARD in 20 s".into(),
            ));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_secs(1)).await;
    let before = fake.log();
    let (cpu0, _) = proc_usage(pid).unwrap_or((0.0, 0));
    let w0 = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let (cpu1, hwm_kb) = proc_usage(pid).unwrap_or((0.0, 0));
    let wall = w0.elapsed().as_secs_f64();
    let after = fake.log();
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
    let _ = child.wait();
    let inner = std::fs::read(dir.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .map(|v| v["flight"]["control_latency_us"].clone())
        .unwrap_or_default();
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
        cpu_percent: (cpu1 - cpu0) / wall * 100.0,
        peak_rss_mb: hwm_kb as f64 / 1024.0,
    })
}
