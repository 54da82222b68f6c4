//! Conformance with real PX4: the same client script
//! (`tests/conformance/client.py`, pymavlink) runs against PX4 SITL with SIH
//! physics and against irl-sitl (`scenarios/px4-sih.yaml`, in-process, real
//! time) at the same time, and `tests/conformance/compare.py` prints the
//! comparison table (heartbeat fields and mode numbers, base_mode and
//! system_status per phase, SYS_STATUS sensor bits, landed states, the stream
//! set and default rates on the onboard link, parameter types and values,
//! COMMAND_ACK results, the OFFBOARD entry and loss behaviour) and fails on
//! any difference not documented in docs/sitl.md.
//!
//! Needs a Python for pymavlink (`target/py-venv`) and the PX4 peer:
//! `IRL_PEERS_DIR` (default `../shared/peers` from the repository root) must
//! hold `px4-sitl/run.sh`; without either the test skips and says so (fails
//! under `IRL_REQUIRE_PEERS=1` / `IRL_REQUIRE_PYTHON=1`: `testkit/src/prereq.rs`).
//! PX4 instance `IRL_PX4_INSTANCE` (default 5; onboard link udp 14540+N).
//! Wall time about 50 s (PX4 runs in real time). The table is printed and
//! written to `target/tmp/conformance-px4-sih.md` (or `IRL_CONFORMANCE_TABLE`).

mod common;
use irl_sitl::server::{self, ClockMode, ServerOptions};
use irl_sitl::Scenario;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The PX4 process; SIGTERM (then SIGKILL) on drop, so a failing test does
/// not leave it running.
struct Px4(Child);

impl Drop for Px4 {
    fn drop(&mut self) {
        let pid = self.0.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        for _ in 0..30 {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn run_client(python: &Path, port: u16, out: &Path) -> std::thread::JoinHandle<(bool, String)> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/conformance/client.py");
    let (python, out) = (python.to_path_buf(), out.to_path_buf());
    std::thread::spawn(move || {
        let o = Command::new(python)
            .arg(script)
            .args(["--port", &port.to_string()])
            .stderr(Stdio::piped())
            .output()
            .expect("running python3");
        std::fs::write(&out, &o.stdout).unwrap();
        (
            o.status.success(),
            format!(
                "{}{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            ),
        )
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn irl_sitl_behaves_like_px4_sih() {
    let Some(run_sh) = common::peer("px4-sitl") else {
        return;
    };
    let Some(python) = common::python() else {
        return;
    };
    let instance: u16 = std::env::var("IRL_PX4_INSTANCE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let work = tempfile::tempdir().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let px4_json = dir.path().join("px4.json");
    let sitl_json = dir.path().join("sitl.json");

    // the clients listen first (udpin), like a companion beside PX4 SITL
    let px4_client = run_client(&python, 14540 + instance, &px4_json);
    let free = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let sitl_port = free.local_addr().unwrap().port();
    drop(free);
    let sitl_client = run_client(&python, sitl_port, &sitl_json);
    std::thread::sleep(Duration::from_millis(500));

    let px4 = Px4(Command::new(&run_sh)
        .args(["-i", &instance.to_string()])
        .arg("-w")
        .arg(work.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", run_sh.display())));
    let scenario = Scenario::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/px4-sih.yaml"
    ))
    .unwrap();
    let h = server::spawn(
        scenario,
        ServerOptions {
            links: vec![format!("udpout:127.0.0.1:{sitl_port}")],
            clock: ClockMode::Speed(1.0),
            seed: 1,
            ..Default::default()
        },
    )
    .await
    .unwrap();

    let (px4_ok, px4_out) = tokio::task::spawn_blocking(move || px4_client.join().unwrap())
        .await
        .unwrap();
    drop(px4);
    let (sitl_ok, sitl_out) = tokio::task::spawn_blocking(move || sitl_client.join().unwrap())
        .await
        .unwrap();
    h.shutdown().await;
    assert!(px4_ok, "client against PX4 failed:\n{px4_out}");
    assert!(sitl_ok, "client against irl-sitl failed:\n{sitl_out}");

    let cmp = Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/conformance/compare.py"
        ))
        .arg(&px4_json)
        .arg(&sitl_json)
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&cmp.stdout);
    println!("irl-sitl vs PX4 SIH (PX4 instance {instance}):\n{table}");
    // CI prints it from here (cargo captures a passing test's stdout)
    let dst = std::env::var("IRL_CONFORMANCE_TABLE").unwrap_or_else(|_| {
        concat!(env!("CARGO_TARGET_TMPDIR"), "/conformance-px4-sih.md").to_string()
    });
    std::fs::write(&dst, table.as_bytes()).unwrap();
    assert!(
        cmp.status.success(),
        "irl-sitl differs from PX4 SIH:\n{table}\n{}",
        String::from_utf8_lossy(&cmp.stderr)
    );
}
