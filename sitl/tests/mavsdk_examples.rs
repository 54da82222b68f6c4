//! MAVSDK-Python (the gRPC API of `mavsdk` 3.x, which MAVSDK-Python's stock
//! examples are written for) flies irl-sitl with the stock examples' API
//! calls, checked step by step (`tests/mavsdk/flights.py`): health_all_ok,
//! telemetry (gps_info, position, home, battery, in_air, landed_state,
//! flight_mode, attitude_euler, altitude), parameters, take-off and land,
//! OFFBOARD velocity NED / body, position NED and attitude setpoints,
//! offboard.stop, auto-disarm. Needs `mavsdk==3.17.4` (its wheel ships
//! mavsdk_server), which `testkit/src/prereq.rs` installs into `target/py-venv` on
//! first use (skipped loudly without a Python; `IRL_MAVSDK_PYTHON`, or
//! `IRL_PYTHON` for all the Python tests, names another interpreter).

use irl_sitl::server::{self, ClockMode, ServerOptions};
use irl_sitl::Scenario;
use std::process::Command;

const SPEED: f64 = 2.0;

mod common;

/// MAVSDK-Python's gRPC API (mavsdk 3.x, what its stock examples use) in `py`.
fn mavsdk_3(py: &std::path::Path) {
    let out = Command::new(py)
        .args([
            "-c",
            "import importlib.metadata as m, sys; v = m.version('mavsdk'); \
             print(v); sys.exit(0 if int(v.split('.')[0]) < 4 else 3)",
        ])
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", py.display()));
    assert!(
        out.status.success(),
        "{} needs MAVSDK-Python's gRPC API (mavsdk 3.x, what its stock examples use) \
         (found: {} {})",
        py.display(),
        String::from_utf8_lossy(&out.stdout).trim(),
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

fn free_port() -> u16 {
    let s = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavsdk_python_flies_the_sitl_like_px4() {
    let py = match std::env::var_os("IRL_MAVSDK_PYTHON") {
        Some(p) => std::path::PathBuf::from(p),
        None => match common::python() {
            Some(p) => p,
            None => return,
        },
    };
    mavsdk_3(&py);
    let scenario = Scenario::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/px4-sih.yaml"
    ))
    .unwrap();
    let udp = {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        s.local_addr().unwrap().port()
    };
    let grpc = free_port();
    let h = server::spawn(
        scenario,
        ServerOptions {
            links: vec![format!("udpout:127.0.0.1:{udp}")],
            clock: ClockMode::Speed(SPEED),
            seed: 1,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/mavsdk/flights.py");
    let out = tokio::task::spawn_blocking(move || {
        Command::new(py)
            .args(["-W", "ignore", script])
            .args(["--port", &udp.to_string()])
            .args(["--grpc-port", &grpc.to_string()])
            .args(["--speed", &SPEED.to_string()])
            .output()
            .expect("running python")
    })
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success() && stdout.contains("all MAVSDK checks passed"),
        "MAVSDK flight failed ({:?})\n--- stdout\n{stdout}\n--- stderr\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    let st = h.status();
    assert!(!st.armed && st.landed, "{st:?}");
    let s = h.stats();
    assert_eq!(s.rx_malformed + s.rx_unknown + s.rx_v1, 0, "{s:?}");
    assert!(s.proto.setpoints > 100, "{s:?}");
    h.shutdown().await;
}
