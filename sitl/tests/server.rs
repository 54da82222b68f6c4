//! The MAVLink server over loopback UDP: PX4 onboard-link behaviour, bad
//! input, link faults, and the lockstep clock.

#![allow(deprecated)]

use irl_sitl::link::{decode_datagram, encode};
use irl_sitl::server::{self, ClockMode, ServerHandle, ServerOptions};
use irl_sitl::vehicle::Mode;
use irl_sitl::Scenario;
use mavlink::dialects::common::*;
use mavlink::MavHeader;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::time::{timeout, Instant};

fn scenario(name: &str) -> Scenario {
    Scenario::from_file(format!(
        "{}/scenarios/{name}.yaml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

struct Client {
    sock: UdpSocket,
    peer: SocketAddr,
    seq: u8,
    buf: Vec<u8>,
}

impl Client {
    async fn new(peer: SocketAddr) -> Client {
        Client {
            sock: UdpSocket::bind("127.0.0.1:0").await.unwrap(),
            peer,
            seq: 0,
            buf: vec![0; 65536],
        }
    }

    async fn send(&mut self, msg: &MavMessage) {
        let mut out = Vec::new();
        encode(
            MavHeader {
                system_id: 1,
                component_id: 191,
                sequence: self.seq,
            },
            msg,
            &mut out,
        );
        self.seq = self.seq.wrapping_add(1);
        self.sock.send_to(&out, self.peer).await.unwrap();
    }

    async fn send_raw(&mut self, bytes: &[u8]) {
        self.sock.send_to(bytes, self.peer).await.unwrap();
    }

    /// Receive until `f` returns Some, within `wall`.
    async fn until<T>(
        &mut self,
        wall: Duration,
        mut f: impl FnMut(&MavHeader, &MavMessage) -> Option<T>,
    ) -> Option<T> {
        let deadline = Instant::now() + wall;
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            let (n, _) = timeout(left, self.sock.recv_from(&mut self.buf))
                .await
                .ok()?
                .ok()?;
            for (h, m) in decode_datagram(&self.buf[..n]).messages {
                if let Some(t) = f(&h, &m) {
                    return Some(t);
                }
            }
        }
    }

    async fn command(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }))
        .await;
        self.until(Duration::from_secs(2), |_, m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
            _ => None,
        })
        .await
        .expect("no COMMAND_ACK")
    }

    async fn heartbeat(&mut self) {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
        .await;
    }

    async fn setpoint(&mut self, time_boot_ms: u32, q: [f32; 4], thrust: f32) {
        self.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms,
            q,
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            thrust_body: [0.0; 3],
        }))
        .await;
    }
}

async fn start(sc: Scenario, clock: ClockMode) -> (ServerHandle, Client) {
    let h = server::spawn(
        sc,
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock,
            seed: 1,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let addr = h.local_addrs()[0];
    assert_ne!(addr.port(), 0);
    let mut c = Client::new(addr).await;
    c.heartbeat().await;
    (h, c)
}

const OFFBOARD: [f32; 7] = [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0];

#[tokio::test]
async fn udpout_speaks_first_with_a_px4_heartbeat() {
    let listener = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let h = server::spawn(
        Scenario::from_yaml_str("px4: {system_id: 7}").unwrap(),
        ServerOptions {
            links: vec![format!("udpout:127.0.0.1:{port}")],
            clock: ClockMode::Speed(5.0),
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let mut buf = vec![0; 65536];
    let deadline = Instant::now() + Duration::from_secs(3);
    let hb = loop {
        let (n, _) = timeout(deadline - Instant::now(), listener.recv_from(&mut buf))
            .await
            .expect("no heartbeat")
            .unwrap();
        if let Some((hd, MavMessage::HEARTBEAT(hb))) = decode_datagram(&buf[..n])
            .messages
            .into_iter()
            .find(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        {
            break (hd, hb);
        }
    };
    let (hd, hb) = hb;
    assert_eq!((hd.system_id, hd.component_id), (7, 1));
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    // as PX4 SITL boots: AUTO.LOITER, custom + auto + guided + stabilize
    assert_eq!(hb.base_mode.bits(), 29);
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
    assert_eq!(hb.custom_mode, 4 << 16 | 3 << 24, "AUTO.LOITER");
    h.shutdown().await;
}

#[tokio::test]
async fn offboard_entry_rule_climb_and_loss_failsafe() {
    let sc = Scenario::from_yaml_str("{}").unwrap(); // paper vehicle on the ground
    let hover = sc.hover_thrust_norm() as f32;
    let (h, mut c) = start(sc, ClockMode::Speed(10.0)).await;
    // disarmed, PX4 accepts any mode (then refuses to arm without a signal)
    assert_eq!(
        c.command(MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).await,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert_eq!(
        c.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]
        )
        .await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(h.status().armed);
    // armed: OFFBOARD needs a setpoint younger than COM_OF_LOSS_T
    assert_eq!(
        c.command(MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD).await,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    let level = [1.0, 0.0, 0.0, 0.0];
    c.setpoint((h.sim_time_us() / 1000) as u32, level, 0.0)
        .await;
    assert_eq!(
        c.command(MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(h.status().mode, Mode::Offboard);
    // climb at 1.2 x hover for 1 s sim, then hover
    stream_for(&h, &mut c, 1000, |_| 1.2 * hover).await;
    let z_climb = h.truth().pos_ned_m[2];
    assert!(z_climb < -0.3, "did not climb: {z_climb}");
    let vz = h.truth().vel_ned_mps[2];
    // brake then hover: thrust below hover until vertical speed is ~0
    stream_for(&h, &mut c, 3000, |h| {
        let v = h.truth().vel_ned_mps[2];
        hover * (1.0 + (v as f32) * 0.3).clamp(0.5, 1.5)
    })
    .await;
    let m = h.truth();
    assert!(
        vz < -0.5 && m.vel_ned_mps[2].abs() < 0.3,
        "vz {vz} then {:?}",
        m.vel_ned_mps
    );
    assert!(!m.landed && m.pos_ned_m[2] < -0.5);
    // stop streaming: COM_OF_LOSS_T (1 s sim = 0.1 s wall) later the failsafe holds position
    let text = c
        .until(Duration::from_secs(2), |_, m| match m {
            MavMessage::STATUSTEXT(s)
                if s.text.to_str().unwrap_or("").contains("offboard lost") =>
            {
                Some((s.severity, s.text.to_str().unwrap().to_string()))
            }
            _ => None,
        })
        .await
        .expect("no failsafe STATUSTEXT");
    assert_eq!(text.0, MavSeverity::MAV_SEVERITY_CRITICAL, "{}", text.1);
    let st = h.status();
    assert_eq!(st.mode, Mode::Position);
    assert!(st.failsafe && st.armed);
    let hb = c
        .until(Duration::from_secs(2), |_, m| match m {
            MavMessage::HEARTBEAT(hb) => Some(hb.clone()),
            _ => None,
        })
        .await
        .unwrap();
    assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL);
    assert!(hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    // the hold controller keeps it in the air near where the link was lost
    tokio::time::sleep(Duration::from_millis(300)).await;
    let m = h.truth();
    assert!(!m.landed && m.pos_ned_m[2] < -0.3, "{m:?}");
    // land: AUTO.LAND, touch down, auto-disarm
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let t3 = Instant::now();
    while h.status().armed && t3.elapsed() < Duration::from_secs(3) {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let st = h.status();
    assert!(st.landed && !st.armed, "{st:?}");
    h.shutdown().await;
}

#[tokio::test]
async fn takeoff_climbs_to_the_altitude_then_loiters() {
    let (h, mut c) = start(
        Scenario::from_yaml_str("{}").unwrap(),
        ClockMode::Speed(20.0),
    )
    .await;
    // disarmed, PX4 accepts the take-off (a mode change); nothing moves until armed
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(h.status().mode, Mode::AutoTakeoff);
    assert!(h.status().landed && !h.status().armed);
    assert_eq!(
        c.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
        .await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        c.command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0]
        )
        .await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let t = Instant::now();
    while h.status().mode != Mode::AutoLoiter && t.elapsed() < Duration::from_secs(3) {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(h.status().mode, Mode::AutoLoiter);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let z = h.truth().pos_ned_m[2];
    assert!((z + 3.0).abs() < 0.15, "loiter altitude {z}");
    // disarm in the air is refused without force
    assert_eq!(
        c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7])
            .await,
        MavResult::MAV_RESULT_DENIED
    );
    h.shutdown().await;
}

#[tokio::test]
async fn message_interval_up_to_250_hz_in_sim_time() {
    let (h, mut c) = start(scenario("paper"), ClockMode::Speed(4.0)).await;
    assert_eq!(
        c.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [331.0, 4000.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
        .await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mut stamps = Vec::new();
    c.until(Duration::from_secs(3), |_, m| {
        if let MavMessage::ODOMETRY(o) = m {
            stamps.push(o.time_usec);
            assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
            assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
        }
        (stamps.len() >= 500).then_some(())
    })
    .await
    .expect("too few ODOMETRY");
    let span = (stamps[499] - stamps[100]) as f64 * 1e-6;
    let hz = 399.0 / span;
    assert!((hz - 250.0).abs() < 2.0, "ODOMETRY at {hz} Hz");
    assert_eq!(
        c.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [9999.0, 4000.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
        .await,
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        c.command(MavCmd::MAV_CMD_DO_REPOSITION, [0.0; 7]).await,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    h.shutdown().await;
}

#[tokio::test]
async fn bad_input_is_counted_and_dropped() {
    let (h, mut c) = start(scenario("paper"), ClockMode::Speed(2.0)).await;
    c.send_raw(&[0xFD, 9, 0, 0, 0, 1, 1, 0, 0]).await; // truncated
    c.send_raw(b"hello, vehicle").await; // garbage
                                         // a NaN setpoint and a non-unit one
    c.setpoint(0, [f32::NAN, 0.0, 0.0, 0.0], 0.5).await;
    c.setpoint(0, [0.5, 0.0, 0.0, 0.0], 0.5).await;
    // addressed to system 9: ignored, no ack
    c.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 0.0,
        target_system: 9,
        target_component: 1,
        ..Default::default()
    }))
    .await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let s = h.stats();
    assert_eq!(s.rx_malformed, 2, "{s:?}");
    assert_eq!(s.proto.rejected_setpoints, 2, "{s:?}");
    assert_eq!(s.proto.wrong_target, 1, "{s:?}");
    assert_eq!(s.proto.setpoints, 0);
    // still alive and flying its hold
    assert!(h.status().armed);
    assert!(h.truth().pos_ned_m[2] < -0.4);
    h.shutdown().await;
}

#[tokio::test]
async fn link_faults_drop_and_duplicate_at_the_configured_rates() {
    let sc = Scenario::from_yaml_str(
        "link_faults: {loss: 0.3, duplicate: 0.2}\nevents:\n  - {at_s: 1000, link_faults: {loss: 0}}\n",
    )
    .unwrap();
    let (h, mut c) = start(sc, ClockMode::Speed(20.0)).await;
    // 30% of our frames are lost too: say it a few times, ignore the acks
    for _ in 0..6 {
        c.heartbeat().await;
        c.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 331.0,
            param2: 1000.0,
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }))
        .await;
    }
    let mut n = 0;
    c.until(Duration::from_secs(2), |_, m| {
        if matches!(m, MavMessage::ODOMETRY(_)) {
            n += 1;
        }
        None::<()>
    })
    .await;
    let s = h.stats();
    let sent = s.tx_frames as f64;
    let dropped = s.tx_fault_dropped as f64;
    let loss = dropped / (dropped + sent - s.tx_duplicated as f64);
    assert!((loss - 0.3).abs() < 0.03, "loss {loss} {s:?}");
    let dup = s.tx_duplicated as f64 / (sent - s.tx_duplicated as f64);
    assert!((dup - 0.2).abs() < 0.03, "dup {dup}");
    assert!(n > 1000, "{n} odometry");
    h.shutdown().await;
}

/// A deterministic companion: answers each ODOMETRY with a setpoint computed
/// only from it. Returns the truth after `sim_s` of simulated flight.
async fn lockstep_flight(seed: u64, sim_s: f64) -> (Vec<[f32; 8]>, u64, f64) {
    let h = server::spawn(
        scenario("realistic"),
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock: ClockMode::Lockstep {
                timeout: Duration::from_millis(500),
            },
            seed,
            idle_speed: 1.0,
        },
    )
    .await
    .unwrap();
    let mut c = Client::new(h.local_addrs()[0]).await;
    c.heartbeat().await;
    let hover = 1.121 * 9.80665 / 22.0;
    let wall = Instant::now();
    c.setpoint(0, [1.0, 0.0, 0.0, 0.0], hover as f32).await;
    let mut offboard_sent = false;
    let mut seen = Vec::new();
    loop {
        let got = c
            .until(Duration::from_secs(2), |_, m| match m {
                MavMessage::ODOMETRY(o) => Some(o.clone()),
                _ => None,
            })
            .await
            .expect("no odometry");
        seen.push([
            got.time_usec as f32 * 1e-6,
            got.x,
            got.y,
            got.z,
            got.vx,
            got.q[1],
            got.q[2],
            got.q[3],
        ]);
        if got.time_usec as f64 * 1e-6 >= sim_s {
            break;
        }
        // simple altitude hold from the state alone (deterministic)
        let vz_ned = got.vz as f64; // level: body z ~ NED down
        let thrust = hover * (1.0 + 0.5 * (got.z as f64 + 2.0) + 0.5 * vz_ned);
        let pitch = -0.05f64;
        let q = [
            (pitch / 2.0).cos() as f32,
            0.0,
            (pitch / 2.0).sin() as f32,
            0.0,
        ];
        // commands first: whatever precedes the answering setpoint acts at the same instant
        if !offboard_sent && got.time_usec > 1_500_000 {
            offboard_sent = true;
            c.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 1.0,
                param2: 6.0,
                command: MavCmd::MAV_CMD_DO_SET_MODE,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            }))
            .await;
        }
        c.setpoint(
            (got.time_usec / 1000) as u32,
            q,
            thrust.clamp(0.0, 1.0) as f32,
        )
        .await;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let stats = h.stats();
    assert_eq!(h.status().mode, Mode::Offboard);
    h.shutdown().await;
    assert_eq!(stats.lockstep_timeouts, 0, "{stats:?}");
    (seen, stats.lockstep_answers, wall_s)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_is_reproducible_and_fast() {
    let (a, answers, wall) = lockstep_flight(3, 6.0).await;
    let (b, _, _) = lockstep_flight(3, 6.0).await;
    assert!(answers > 150, "{answers} answers");
    // same seed + lockstep = same flight, bit for bit, state for state
    let tail = |v: &Vec<[f32; 8]>| v.iter().filter(|s| s[0] > 0.5).cloned().collect::<Vec<_>>();
    assert!(tail(&a).len() > 150);
    assert_eq!(tail(&a), tail(&b));
    let (c, _, _) = lockstep_flight(4, 6.0).await;
    assert_ne!(tail(&a), tail(&c), "another seed, other gusts and noise");
    // the flight went somewhere: nose down 0.05 rad -> north
    let last = a.last().unwrap();
    assert!(last[4] > 0.05, "{last:?}");
    assert!(
        wall < 6.0,
        "lockstep slower than real time: {wall} s for 6 s"
    );
}

#[tokio::test]
async fn lockstep_waits_for_the_answer_then_times_out() {
    let h = server::spawn(
        scenario("paper"),
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock: ClockMode::Lockstep {
                timeout: Duration::from_millis(300),
            },
            seed: 0,
            idle_speed: 1.0,
        },
    )
    .await
    .unwrap();
    let mut c = Client::new(h.local_addrs()[0]).await;
    c.heartbeat().await;
    // one setpoint engages lockstep, then silence
    c.setpoint(0, [1.0, 0.0, 0.0, 0.0], 0.5).await;
    let mut last = 0;
    c.until(Duration::from_millis(150), |_, m| {
        if let MavMessage::ODOMETRY(o) = m {
            last = last.max(o.time_usec);
        }
        None::<()>
    })
    .await;
    // unanswered: the clock stopped at the next ODOMETRY instant (33.3 ms later)
    let t = h.sim_time_us();
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(h.sim_time_us(), t, "clock moved without an answer");
    assert!(
        t > last && t <= last + 34_000,
        "stopped at {t}, last ODOMETRY {last}"
    );
    tokio::time::sleep(Duration::from_millis(700)).await;
    // two timeouts released lockstep; now free-running at real time
    let s = h.stats();
    assert_eq!(s.lockstep_timeouts, 2, "{s:?}");
    assert!(h.sim_time_us() > t + 100_000);
    h.shutdown().await;
}

#[tokio::test]
async fn several_links_have_their_own_streams() {
    let h = server::spawn(
        scenario("paper"),
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into(), "udpin:127.0.0.1:0".into()],
            clock: ClockMode::Speed(5.0),
            seed: 0,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let addrs = h.local_addrs();
    assert_eq!(addrs.len(), 2);
    assert_ne!(addrs[0], addrs[1]);
    let mut a = Client::new(addrs[0]).await;
    let mut b = Client::new(addrs[1]).await;
    a.heartbeat().await;
    b.heartbeat().await;
    assert_eq!(
        a.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [32.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
        .await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let (na, nb) = (count_local_pos(&mut a).await, count_local_pos(&mut b).await);
    assert_eq!(na, 0, "link 0 turned LOCAL_POSITION_NED off");
    // 30 Hz sim at 5x for 0.4 s wall ~ 60
    assert!(nb > 40, "link 1 keeps the default rate: {nb}");
    h.shutdown().await;
}

async fn count_local_pos(c: &mut Client) -> usize {
    let mut n = 0;
    c.until(Duration::from_millis(400), |_, m| {
        if matches!(m, MavMessage::LOCAL_POSITION_NED(_)) {
            n += 1;
        }
        None::<()>
    })
    .await;
    n
}

#[tokio::test]
async fn link_delay_holds_frames_back_by_the_configured_time() {
    // 80 ms of simulation time at 2x = 40 ms wall
    let sc = Scenario::from_yaml_str("link_faults: {delay_ms: 80}\n").unwrap();
    let (h, mut c) = start(sc, ClockMode::Speed(2.0)).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    let t0 = Instant::now();
    let r = c
        .command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await;
    let dt = t0.elapsed();
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        dt >= Duration::from_millis(39) && dt < Duration::from_millis(150),
        "ack after {dt:?}"
    );
    assert!(h.stats().tx_delayed > 0);
    h.shutdown().await;
    let (h, mut c) = start(scenario("paper"), ClockMode::Speed(2.0)).await;
    let t0 = Instant::now();
    c.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
    .await;
    assert!(
        t0.elapsed() < Duration::from_millis(30),
        "clean link ack after {:?}",
        t0.elapsed()
    );
    h.shutdown().await;
}

/// Stream level setpoints every 2 ms wall for `sim_ms` of simulation time.
async fn stream_for(
    h: &ServerHandle,
    c: &mut Client,
    sim_ms: u64,
    thrust: impl Fn(&ServerHandle) -> f32,
) {
    let end = h.sim_time_us() + sim_ms * 1000;
    let wall_limit = Instant::now() + Duration::from_secs(10);
    while h.sim_time_us() < end {
        assert!(Instant::now() < wall_limit, "the SITL clock stalled");
        c.setpoint(
            (h.sim_time_us() / 1000) as u32,
            [1.0, 0.0, 0.0, 0.0],
            thrust(h),
        )
        .await;
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}
