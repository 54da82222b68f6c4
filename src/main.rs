//! `irl-pilot`: command-line entry point. Thin: parse, init tracing, call the library.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "irl-pilot",
    version,
    about = "Learning outer-loop controller for PX4 / ArduPilot companions"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fly the learning core in-process against the bundled SITL plant and
    /// compare behaviour, learned, closed-form optimal and PX4-default policies.
    #[cfg(feature = "sim")]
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
        /// State / setpoint rate, Hz.
        #[arg(long, default_value_t = 50.0)]
        rate_hz: f64,
        /// Fresh initial error on each axis (north, east, up), m.
        #[arg(long, default_value_t = 0.5)]
        initial_error_m: f64,
        /// Length of each evaluation flight, s.
        #[arg(long, default_value_t = 20.0)]
        eval_s: f64,
        /// SITL noise / gust seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Also compare least squares with the gradient law (39) on one
        /// behaviour + probing flight of this many seconds (paper: 100).
        #[arg(long)]
        gradient_window_s: Option<f64>,
    },
    /// Run the companion daemon beside PX4 / ArduPilot (what systemd starts).
    Run {
        /// Configuration (YAML): controller, link, mission, failsafe, records.
        #[arg(long)]
        config: PathBuf,
        /// Vehicle link URL, overrides `link.url` (udpin:, udpout:, tcpin:,
        /// tcpout:, serial:DEV:BAUD).
        #[arg(long)]
        link: Option<String>,
        /// Ground-station link URL, overrides `link.gcs_url`.
        #[arg(long)]
        gcs: Option<String>,
        /// Start from the checkpoint in `records.dir` with the learned
        /// policy under monitoring.
        #[arg(long)]
        resume: bool,
    },
    /// Fly the whole mission against the bundled SITL on loopback UDP:
    /// progress bar, summary, DIR/summary.json, DIR/flight.jsonl, figures.
    #[cfg(feature = "sim")]
    Demo {
        /// SITL scenario (YAML); default: the paper's, built in.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Daemon configuration (YAML); default: config/paper.yaml, built in.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "irl-out")]
        out: PathBuf,
        /// Lockstep clock (the default): the SITL advances with the daemon.
        #[arg(long, conflicts_with = "speed")]
        lockstep: bool,
        /// Free-running SITL at this multiple of real time.
        #[arg(long)]
        speed: Option<f64>,
        /// Ground-station link for the daemon's telemetry (e.g. udpout:127.0.0.1:14550).
        #[arg(long)]
        gcs: Option<String>,
        /// Mission length, s of flight (default: the config's
        /// mission.duration_s, extended to 40 s past the scenario's last event).
        #[arg(long)]
        duration: Option<f64>,
        /// SITL noise / turbulence seed: in lockstep the same seed flies the
        /// same flight, bit for bit (a CI seed's failure reproduces).
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Watch the daemons learn: a live dashboard of their ground-station
    /// telemetry, one panel per system id; keys send re-learn, pause and
    /// hand back (docs/monitor.md).
    #[cfg(feature = "monitor")]
    Monitor {
        /// The ground-station link the daemons send to (their
        /// `link.gcs_url`), or a router's (`tcpout:127.0.0.1:5760`).
        #[arg(default_value = "udpin:0.0.0.0:14550")]
        url: String,
        /// Sign the commands with this key file (64 hex digits, the
        /// daemon's `link.signing.key_file`) and show only signed frames.
        #[arg(long)]
        signing_key: Option<PathBuf>,
        /// Print the panels as plain text after `--for` seconds and exit.
        #[arg(long)]
        once: bool,
        /// How long `--once` listens, s (the optimum `irl_wopt` comes every 5 s).
        #[arg(long = "for", default_value_t = 6.0)]
        for_s: f64,
        /// With `--once`: send this command and wait for its COMMAND_ACK.
        #[arg(long, value_enum)]
        command: Option<irl_pilot::monitor::Action>,
        /// The system id `--command` goes to (default: the first daemon heard).
        #[arg(long)]
        sysid: Option<u8>,
    },
    /// Write the figures and one self-contained report.html from a records
    /// directory (a real flight's or the demo's): summary, event timeline,
    /// tracking error per phase, the weights per policy iteration.
    #[cfg(feature = "report")]
    Report {
        /// Records directory (flight.jsonl, summary.json).
        dir: PathBuf,
    },
    /// Check a configuration file; prints the refused key and the reason.
    CheckConfig {
        /// Configuration (YAML).
        file: PathBuf,
    },
    /// Measure the daemon: state-to-setpoint latency, CPU share, peak RSS,
    /// against a scripted vehicle on loopback.
    Bench {
        /// Measurement time, s.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// State rate, Hz.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Busy threads competing for the CPU during the measurement
        /// (one per core: `--load 2` on a 2-core board); 0 = quiet.
        #[arg(long, default_value_t = 0)]
        load: usize,
        /// Run the daemon with `link.cpu_dma_latency_us` = N (PM QoS: no
        /// idle state slower than N us to wake; needs /dev/cpu_dma_latency),
        /// or `none`. The default, 0, is what config/px4.yaml and
        /// config/ardupilot.yaml hold.
        #[arg(long, default_value = "0", value_parser = parse_cpu_dma_latency)]
        cpu_dma_latency_us: CpuDmaLatency,
        /// Stream the user's SET_POSITION_TARGET_LOCAL_NED to the daemon's
        /// ground-station link at this rate (`reference.kind: external`), Hz.
        #[arg(long, default_value_t = 0.0)]
        setpoints_hz: f64,
        /// Write the results as JSON here.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// `bench --cpu-dma-latency-us`: microseconds, or `none`.
#[derive(Debug, Clone, Copy)]
struct CpuDmaLatency(Option<u32>);

fn parse_cpu_dma_latency(s: &str) -> Result<CpuDmaLatency, String> {
    match s {
        "none" => Ok(CpuDmaLatency(None)),
        _ => s
            .parse::<u32>()
            .map(|us| CpuDmaLatency(Some(us)))
            .map_err(|e| format!("microseconds or `none`: {e}")),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    init_logging(&cli.command);
    match cli.command {
        #[cfg(feature = "sim")]
        Command::Compare {
            config,
            scenario,
            out,
            rate_hz,
            initial_error_m,
            eval_s,
            seed,
            gradient_window_s,
        } => {
            let opts = irl_pilot::compare::CompareOptions {
                state_rate_hz: rate_hz,
                initial_error_m,
                eval_duration_s: eval_s,
                seed,
                gradient_window_s,
                ..Default::default()
            };
            let (_, table) = irl_pilot::compare::run_files(&config, &scenario, &out, &opts)?;
            print!("{table}");
            Ok(())
        }
        Command::Run {
            config,
            link,
            gcs,
            resume,
        } => run_daemon(config, link, gcs, resume),
        #[cfg(feature = "sim")]
        Command::Demo {
            scenario,
            config,
            out,
            lockstep: _,
            speed,
            gcs,
            duration,
            seed,
        } => run_demo(irl_pilot::demo::DemoOptions {
            scenario,
            config,
            out,
            clock: match speed {
                Some(x) => irl_pilot::demo::DemoClock::Speed(x),
                None => irl_pilot::demo::DemoClock::Lockstep,
            },
            gcs,
            progress: true,
            duration_s: duration,
            seed,
            ..Default::default()
        }),
        #[cfg(feature = "report")]
        Command::Report { dir } => report(&dir),
        Command::CheckConfig { file } => check_config(&file),
        #[cfg(feature = "monitor")]
        Command::Monitor {
            url,
            signing_key,
            once,
            for_s,
            command,
            sysid,
        } => {
            if !(for_s.is_finite() && for_s > 0.0) {
                anyhow::bail!("--for: must be a positive number of seconds, got {for_s}");
            }
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            rt.block_on(irl_pilot::monitor::run(
                irl_pilot::monitor::MonitorOptions {
                    url,
                    key_file: signing_key,
                    once,
                    duration: std::time::Duration::from_secs_f64(for_s),
                    command,
                    sysid,
                },
            ))
        }
        Command::Bench {
            seconds,
            rate,
            load,
            cpu_dma_latency_us,
            setpoints_hz,
            out,
        } => {
            if !(setpoints_hz.is_finite() && (0.0..=1000.0).contains(&setpoints_hz)) {
                anyhow::bail!("--setpoints-hz: 0 to 1000, got {setpoints_hz}");
            }
            let rt = tokio::runtime::Runtime::new()?;
            let r = rt.block_on(irl_pilot::bench::run_bench(
                seconds,
                rate,
                load,
                cpu_dma_latency_us.0,
                setpoints_hz,
            ))?;
            println!("{}", r.table());
            if let Some(p) = out {
                std::fs::write(&p, serde_json::to_string_pretty(&r)?)?;
            }
            Ok(())
        }
    }
}

/// Logs to stderr, `RUST_LOG` or `info`; `compare` at `warn`: it flies the
/// daemon's pilot in-process, and that mission's log is not its output.
fn init_logging(command: &Command) {
    #[cfg(feature = "sim")]
    let quiet = matches!(command, Command::Compare { .. });
    #[cfg(not(feature = "sim"))]
    let quiet = {
        let _ = command;
        false
    };
    // The monitor's screen is the terminal: only errors, and after it.
    #[cfg(feature = "monitor")]
    let quiet_monitor = matches!(command, Command::Monitor { .. });
    #[cfg(not(feature = "monitor"))]
    let quiet_monitor = false;
    let default_filter = if quiet_monitor {
        "error"
    } else if quiet {
        "warn"
    } else {
        "info"
    };
    irl_pilot::logging::init(default_filter);
}

/// `irl-pilot demo`: the mission against the in-process SITL, the report.
#[cfg(feature = "sim")]
fn run_demo(opts: irl_pilot::demo::DemoOptions) -> Result<()> {
    let rt = irl_pilot::demo::runtime(opts.clock)?;
    let r = rt.block_on(irl_pilot::demo::run(&opts))?;
    print!("{}", irl_pilot::demo::format_report(&r, &opts.out));
    Ok(())
}

/// `irl-pilot report DIR`: the figures and report.html, from the records alone.
#[cfg(feature = "report")]
fn report(dir: &std::path::Path) -> Result<()> {
    let flight = irl_pilot::report::load(dir)?;
    let files = irl_pilot::report::write(&flight, None)?;
    println!(
        "wrote {} files to {}; open {}",
        files.len(),
        dir.display(),
        dir.join(irl_pilot::report::REPORT_FILE).display()
    );
    Ok(())
}

/// `irl-pilot check-config FILE`: parse and range-check, say what it flies.
fn check_config(file: &std::path::Path) -> Result<()> {
    let cfg = irl_pilot::config::Config::from_file(file)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    println!(
        "{}: ok (link {}, mission {} s, records in {})",
        file.display(),
        cfg.link.url,
        cfg.mission.duration_s,
        cfg.records.dir.display()
    );
    Ok(())
}

/// Exit status of `irl-pilot run` when the mission was aborted (no vehicle,
/// offboard or take-off refused...): distinct from a crash (1), so systemd
/// (`RestartPreventExitStatus=2`) does not retry a refused take-off every
/// `RestartSec`; a crash or a watchdog kill is still restarted.
const EXIT_MISSION_ABORTED: i32 = 2;

/// Exit status of `irl-pilot run` when it refuses to start: the
/// configuration is unreadable or refused, the records directory is
/// unusable, or a refused checkpoint cannot be moved aside. A retry would
/// only repeat the refusal, so the unit does not restart it either
/// (`RestartPreventExitStatus=2 3`); a crash (1) still is.
const EXIT_START_REFUSED: i32 = 3;

fn refuse_start(reason: impl std::fmt::Display) -> ! {
    tracing::error!(%reason, "refused to start");
    eprintln!("Error: refused to start: {reason}");
    std::process::exit(EXIT_START_REFUSED)
}

/// `irl-pilot run`: the daemon until the mission ends or SIGTERM/SIGINT.
fn run_daemon(
    config: PathBuf,
    link: Option<String>,
    gcs: Option<String>,
    resume: bool,
) -> Result<()> {
    let mut cfg = irl_pilot::config::Config::from_file(&config)
        .unwrap_or_else(|e| refuse_start(format!("{}: {e}", config.display())));
    if let Some(l) = link {
        cfg.link.url = l;
    }
    if gcs.is_some() {
        cfg.link.gcs_url = gcs;
    }
    if let Err(e) = cfg.validate() {
        refuse_start(e);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let mut opts = irl_pilot::daemon::RunOptions::new(rx);
    opts.resume = resume;
    opts.sd_notify = std::env::var_os("NOTIFY_SOCKET").is_some();
    let report = match rt.block_on(irl_pilot::daemon::run_until_signal(cfg, opts)) {
        Ok(r) => r,
        Err(irl_pilot::daemon::DaemonError::StartRefused(reason)) => {
            drop(rt);
            refuse_start(reason)
        }
        Err(e) => return Err(e.into()),
    };
    tracing::info!(outcome = ?report.outcome, flight_time_s = report.flight_time_s, "done");
    println!("{}", serde_json::to_string_pretty(&report.summary)?);
    match report.outcome {
        irl_pilot::daemon::Outcome::Aborted { reason } => {
            // Everything is written and flushed by now.
            eprintln!("Error: mission aborted: {reason}");
            drop(rt);
            std::process::exit(EXIT_MISSION_ABORTED)
        }
        _ => Ok(()),
    }
}
