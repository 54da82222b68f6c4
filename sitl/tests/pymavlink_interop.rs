//! pymavlink (an independent MAVLink implementation) flies the in-process
//! server: heartbeat fields, a 100 Hz message interval, MPC_THR_HOVER, arming,
//! the OFFBOARD entry rule, a climb and hover on attitude/thrust setpoints,
//! and the offboard-loss failsafe. Needs a Python for pymavlink (made in
//! `target/py-venv` on first use; skipped loudly without: `testkit/src/prereq.rs`).

mod common;
use irl_sitl::server::{self, ClockMode, ServerOptions};
use irl_sitl::vehicle::Mode;
use irl_sitl::Scenario;
use std::process::Command;

const SPEED: f64 = 4.0;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_flies_the_sitl() {
    let Some(python) = common::python() else {
        return;
    };
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.yaml");
    let mut scenario = Scenario::from_file(path).unwrap();
    // start on the ground, disarmed, as a real vehicle would
    scenario.initial.airborne = false;
    scenario.initial.position_ned_m = [0.0, 0.0, 0.0];
    let hover = scenario.hover_thrust_norm();
    let mass = scenario.vehicle.mass_kg;
    let h = server::spawn(
        scenario,
        ServerOptions {
            links: vec!["udpin:127.0.0.1:0".into()],
            clock: ClockMode::Speed(SPEED),
            seed: 1,
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let port = h.local_addrs()[0].port();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/pymavlink/interop.py");
    let out = tokio::task::spawn_blocking(move || {
        Command::new(&python)
            .arg(script)
            .args(["--port", &port.to_string()])
            .args(["--speed", &SPEED.to_string()])
            .args(["--hover", &format!("{hover:.6}")])
            .args(["--mass", &format!("{mass}")])
            .env("MAVLINK20", "1")
            .env("MAVLINK_DIALECT", "common")
            .output()
            .expect("running python3")
    })
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "pymavlink script failed ({:?})\n--- stdout\n{stdout}\n--- stderr\n{stderr}",
        out.status.code()
    );
    assert!(stdout.contains("all pymavlink checks passed"), "{stdout}");
    // what pymavlink saw matches the vehicle's own view
    let st = h.status();
    assert_eq!(st.mode, Mode::Position);
    assert!(st.failsafe && st.armed && !st.landed, "{st:?}");
    let s = h.stats();
    assert_eq!(
        s.rx_malformed + s.rx_unknown + s.rx_v1,
        0,
        "pymavlink frames rejected: {s:?}"
    );
    assert!(s.proto.setpoints > 50, "{s:?}");
    assert_eq!(s.proto.rejected_setpoints, 0);
    h.shutdown().await;
}
