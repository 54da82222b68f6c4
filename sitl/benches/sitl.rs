//! `cargo bench -p irl-sitl`: plant steps per second, and the lockstep
//! real-time factor against an in-process responder that answers every
//! ODOMETRY with a SET_ATTITUDE_TARGET over loopback UDP.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use irl_sitl::link::{decode_datagram, encode};
use irl_sitl::server::{self, ClockMode, ServerOptions};
use irl_sitl::{Scenario, Sim};
use mavlink::dialects::common::*;
use mavlink::MavHeader;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

fn scenario(name: &str) -> Scenario {
    Scenario::from_file(format!(
        "{}/scenarios/{name}.yaml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn plant(c: &mut Criterion) {
    let mut g = c.benchmark_group("plant");
    g.throughput(Throughput::Elements(1000));
    for name in ["paper", "realistic"] {
        let mut sim = Sim::new(&scenario(name), 1);
        g.bench_function(format!("{name}/1000_steps"), |b| {
            b.iter(|| {
                for _ in 0..1000 {
                    sim.step();
                }
                std::hint::black_box(sim.time_us())
            })
        });
    }
    g.finish();
}

/// Fly `sim_s` seconds in lockstep; returns the wall time it took.
async fn lockstep_run(sim_s: f64, odometry_hz: f64) -> Duration {
    let h = server::spawn(
        scenario("paper"),
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock: ClockMode::Lockstep {
                timeout: Duration::from_millis(500),
            },
            seed: 1,
            idle_speed: 1.0,
        },
    )
    .await
    .unwrap();
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let peer = h.local_addrs()[0];
    let mut seq = 0u8;
    let mut out = Vec::new();
    let mut send = |msg: MavMessage, out: &mut Vec<u8>| {
        encode(
            MavHeader {
                system_id: 1,
                component_id: 191,
                sequence: seq,
            },
            &msg,
            out,
        );
        seq = seq.wrapping_add(1);
    };
    let interval = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 331.0,
        param2: (1e6 / odometry_hz) as f32,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    send(interval, &mut out);
    sock.send_to(&out, peer).await.unwrap();
    let hover = 1.121 * 9.8 / 22.0;
    let setpoint = |t_ms: u32| {
        MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: t_ms,
            q: [1.0, 0.0, 0.0, 0.0],
            thrust: hover,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            ..Default::default()
        })
    };
    send(setpoint(0), &mut out);
    sock.send_to(&out, peer).await.unwrap();
    let mut buf = vec![0u8; 65536];
    let mut t0: Option<(Instant, u64)> = None;
    loop {
        let (n, _) = sock.recv_from(&mut buf).await.unwrap();
        for (_, m) in decode_datagram(&buf[..n]).messages {
            if let MavMessage::ODOMETRY(o) = m {
                send(setpoint((o.time_usec / 1000) as u32), &mut out);
                sock.send_to(&out, peer).await.unwrap();
                let (w0, s0) = *t0.get_or_insert((Instant::now(), o.time_usec));
                if (o.time_usec - s0) as f64 * 1e-6 >= sim_s {
                    let wall = w0.elapsed();
                    let stats = h.stats();
                    assert_eq!(stats.lockstep_timeouts, 0, "{stats:?}");
                    h.shutdown().await;
                    return wall;
                }
            }
        }
    }
}

/// Lockstep runs on two runtimes: `lockstep` on a current-thread runtime
/// (the responder task and the SITL share one thread, as a companion embedded
/// in the same process on its own runtime thread: no cross-thread wake-ups),
/// and `lockstep_mt` on a 2-worker runtime with the responder on the main
/// thread (every round trip wakes a thread on the other core, as a companion
/// in another process does).
fn lockstep_group(c: &mut Criterion, name: &str, rt: tokio::runtime::Runtime) {
    let sim_s = 20.0;
    let mut g = c.benchmark_group(name);
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(5));
    // one element = one simulated second
    g.throughput(Throughput::Elements(sim_s as u64));
    for hz in [30.0, 100.0, 250.0] {
        g.bench_function(format!("odometry_{hz}hz/20_sim_s"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    total += rt.block_on(lockstep_run(sim_s, hz));
                }
                let rtf = sim_s * iters as f64 / total.as_secs_f64();
                eprintln!("{name} ODOMETRY {hz} Hz, 1 kHz physics: real-time factor {rtf:.0}x");
                total
            })
        });
    }
    g.finish();
}

fn lockstep(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    lockstep_group(c, "lockstep", rt);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    lockstep_group(c, "lockstep_mt", rt);
}

criterion_group!(benches, plant, lockstep);
criterion_main!(benches);
