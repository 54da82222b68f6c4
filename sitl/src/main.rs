//! `irl-sitl`: run the simulated PX4 quadrotor on UDP links.

use anyhow::Context;
use clap::Parser;
use irl_sitl::server::{self, ClockMode, ServerOptions};
use irl_sitl::Scenario;
use std::time::Duration;

/// A simulated PX4 quadrotor (the paper's rigid-body model and attitude
/// controller) that speaks MAVLink 2 on its onboard link like PX4 SITL.
///
/// Connect a companion to udp 127.0.0.1:14540 (e.g. `udpin:0.0.0.0:14540`)
/// and QGroundControl to 14550, as with PX4 SITL.
#[derive(Debug, Parser)]
#[command(name = "irl-sitl", version, about, long_about)]
struct Cli {
    /// Scenario YAML (vehicle, motors, wind, noise, events), e.g. sitl/scenarios/paper.yaml.
    #[arg(long, value_name = "FILE")]
    scenario: std::path::PathBuf,

    /// A MAVLink link, repeatable. `udpout:IP:PORT` sends to a listener
    /// (the SITL speaks first); `udpin:IP:PORT` listens and replies to the
    /// last sender (port 0 = pick a free port; the bound port is logged).
    /// Default: udpout:127.0.0.1:14540 (companion) and udpout:127.0.0.1:14550
    /// (ground station), as PX4 SITL.
    #[arg(long = "link", value_name = "URL")]
    links: Vec<String>,

    /// Free-run at X times real time (default 1).
    #[arg(long, value_name = "X", conflicts_with = "lockstep")]
    speed: Option<f64>,

    /// Lockstep with the companion: while it streams SET_ATTITUDE_TARGET,
    /// simulation time advances only when each ODOMETRY has been answered
    /// by a setpoint stamped with its time_boot_ms (or the timeout passes).
    #[arg(long)]
    lockstep: bool,

    /// Lockstep: wall-clock time to wait for an answer before going on, ms.
    #[arg(long, value_name = "MS", default_value_t = 500, requires = "lockstep")]
    lockstep_timeout_ms: u64,

    /// Seed of the gusts, sensor noise and link faults (same seed, same run).
    #[arg(long, value_name = "N", default_value_t = 0)]
    seed: u64,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    // Logs on stderr; stdout carries only the "link URL bound at ADDR" lines.
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let scenario = Scenario::from_file(&cli.scenario)
        .with_context(|| format!("loading scenario {}", cli.scenario.display()))?;
    let mut opts = ServerOptions {
        seed: cli.seed,
        ..Default::default()
    };
    if !cli.links.is_empty() {
        opts.links = cli.links.clone();
    }
    opts.clock = if cli.lockstep {
        ClockMode::Lockstep {
            timeout: Duration::from_millis(cli.lockstep_timeout_ms),
        }
    } else {
        ClockMode::Speed(cli.speed.unwrap_or(1.0))
    };
    let handle = server::spawn(scenario, opts.clone()).await?;
    for (url, addr) in opts.links.iter().zip(handle.local_addrs()) {
        tracing::info!(%url, local = %addr, "link bound");
        println!("link {url} bound at {addr}");
    }
    wait_for_signal().await?;
    let stats = handle.stats();
    handle.shutdown().await;
    tracing::info!(?stats, "shut down");
    Ok(())
}

/// Ctrl-C or (on Unix) SIGTERM.
async fn wait_for_signal() -> anyhow::Result<()> {
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .context("installing the SIGTERM handler")?;
        tokio::select! {
            r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C")?,
            _ = term.recv() => {}
        }
        Ok(())
    }
    #[cfg(not(unix))]
    {
        tokio::signal::ctrl_c().await.context("waiting for Ctrl-C")
    }
}
