//! `irl-pilot`: command-line entry point. Thin: parse, init tracing, call the library.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "irl-pilot", version, about = "Learning outer-loop controller for PX4 / ArduPilot companions")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fly the learning core in-process against the bundled SITL plant and
    /// compare behaviour, learned, closed-form optimal and PX4-default policies.
    Compare {
        /// Controller configuration (YAML).
        #[arg(long, default_value = "config/paper.yaml")]
        config: PathBuf,
        /// SITL scenario (YAML).
        #[arg(long, default_value = "sitl/scenarios/paper.yaml")]
        scenario: PathBuf,
        /// Output directory for summary.json.
        #[arg(long, default_value = "irl-out/compare")]
        out: PathBuf,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match cli.command {
        Command::Compare { config, scenario, out } => {
            let _ = (config, scenario, out);
            anyhow::bail!("compare: not wired yet")
        }
    }
}
