//! What a run is given (RunOptions) and what it returns (RunReport, Outcome, DaemonError).

use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use tokio::sync::watch;

use crate::failsafe::TriggerName;
use crate::link::profile::Autopilot;
use crate::pilot::Outcome;

use super::connection::{LinkCounts, LinkError};
use crate::record::RecordError;

/// Errors that stop the daemon before or outside the mission.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Records could not be written or the checkpoint read.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The controller refused its configuration or checkpoint.
    #[error("controller: {0}")]
    Controller(String),
    /// The daemon refused to start (records directory unusable, a refused
    /// checkpoint that cannot be moved aside): `irl-pilot run` exits 3,
    /// which the systemd unit does not restart.
    #[error("refused to start: {0}")]
    StartRefused(String),
}

/// Options of one run.
pub struct RunOptions {
    /// Start from the checkpoint in `records.dir` with the learned policy
    /// under monitoring.
    pub resume: bool,
    /// Set to `true` to stop (hand back, save, flush).
    pub shutdown: watch::Receiver<bool>,
    /// Tell systemd READY / WATCHDOG / STOPPING (only when run by systemd).
    pub sd_notify: bool,
    /// The true mass, for the flight log (in-process SITL only).
    pub truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>,
    /// Lockstep SITL only: run each policy-iteration solve inline, so its
    /// result lands on the state after its request in every run (the
    /// simulator waits for the answer anyway) and a seeded lockstep flight
    /// is the same flight every time. Never on a vehicle: there the solve
    /// stays on a blocking thread, off the control path.
    pub solve_inline: bool,
    /// The vehicle link and the pilot on a thread of their own (SCHED_FIFO
    /// when allowed), never behind anything else. Off only for a lockstep
    /// SITL in the same process (the demo), which waits for each setpoint.
    pub control_thread: bool,
}

impl RunOptions {
    /// Options with a shutdown channel that is never triggered.
    pub fn new(shutdown: watch::Receiver<bool>) -> Self {
        Self {
            resume: false,
            shutdown,
            sd_notify: false,
            truth_mass_kg: None,
            solve_inline: false,
            control_thread: true,
        }
    }

    /// Options for a run on the caller's runtime: the control loop as a
    /// task of it (no thread of its own) and each solve inline. What a
    /// lockstep SITL in the same process needs, and a test on a paused
    /// tokio clock (`#[tokio::test(start_paused = true)]`): the in-process
    /// SITL, its link faults, the daemon's timers and the test's waits then
    /// share one simulated clock that runs as fast as the CPU allows (a
    /// thread of its own would bring a runtime whose clock runs in real
    /// time; a solve elsewhere would let the paused clock run on while it
    /// computes). Never on a vehicle.
    pub fn on_callers_runtime(shutdown: watch::Receiver<bool>) -> Self {
        Self {
            solve_inline: true,
            control_thread: false,
            ..Self::new(shutdown)
        }
    }
}

/// Latency of the control path inside the daemon (frame decoded -> setpoint
/// handed to the socket), microseconds.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Samples.
    pub count: u64,
    /// Median, us.
    pub p50_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// Maximum, us.
    pub max_us: f64,
}

/// Control-path latencies in fixed memory (an HDR histogram, 3 significant
/// digits, 0.1 us to 100 s), however long the flight: a sample per state
/// in a `Vec` grew 4 bytes at every state (35 MB over a day at 100 Hz).
pub struct LatencyHistogram(hdrhistogram::Histogram<u64>);

impl LatencyHistogram {
    /// Empty.
    pub fn new() -> Self {
        // 100 ns units up to 100 s: bounds that are always valid.
        Self(hdrhistogram::Histogram::new_with_bounds(1, 1_000_000_000, 3).expect("valid bounds"))
    }

    /// One latency.
    pub fn record(&mut self, d: std::time::Duration) {
        let ticks = (d.as_nanos() / 100).clamp(1, 1_000_000_000) as u64;
        self.0.saturating_record(ticks);
    }

    /// p50, p99 and max, us.
    pub fn stats(&self) -> LatencyStats {
        let h = &self.0;
        if h.is_empty() {
            return LatencyStats::default();
        }
        let us = |t: u64| t as f64 * 0.1;
        LatencyStats {
            count: h.len(),
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            max_us: us(h.max()),
        }
    }
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyStats {
    /// Percentiles (nearest rank) of latency samples, us.
    pub fn of(mut samples: Vec<f32>) -> Self {
        if samples.is_empty() {
            return Self::default();
        }
        samples.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| samples[((samples.len() - 1) as f64 * f).round() as usize] as f64;
        Self {
            count: samples.len() as u64,
            p50_us: q(0.5),
            p99_us: q(0.99),
            max_us: samples[samples.len() - 1] as f64,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunReport {
    /// How it ended.
    pub outcome: Outcome,
    /// The autopilot found.
    pub autopilot: Option<Autopilot>,
    /// Vehicle time under the learning controller, s.
    pub flight_time_s: f64,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// States dropped as invalid or uninterpretable.
    pub states_dropped: u64,
    /// Measured ODOMETRY rate, Hz (vehicle clock).
    pub state_rate_hz: Option<f64>,
    /// Vehicle-link counters.
    pub link: LinkCounts,
    /// Failsafes that fired.
    pub failsafes: Vec<TriggerName>,
    /// Control-path latency inside the daemon.
    pub latency: LatencyStats,
    /// The summary written to `summary.json`.
    pub summary: serde_json::Value,
    /// Path of the checkpoint written at the end.
    pub checkpoint: PathBuf,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_percentiles() {
        let s = LatencyStats::of((1..=100).map(|x| x as f32).collect());
        assert_eq!(s.count, 100);
        assert_eq!(s.p50_us, 51.0);
        assert_eq!(s.p99_us, 99.0);
        assert_eq!(s.max_us, 100.0);
    }

    #[test]
    fn the_histogram_agrees_with_the_samples() {
        let mut h = LatencyHistogram::new();
        for x in 1..=100u64 {
            h.record(std::time::Duration::from_micros(x));
        }
        let s = h.stats();
        assert_eq!(s.count, 100);
        // 3 significant digits.
        assert!((s.p50_us - 50.0).abs() <= 0.1, "{s:?}");
        assert!((s.p99_us - 99.0).abs() <= 0.1, "{s:?}");
        assert!((s.max_us - 100.0).abs() <= 0.1, "{s:?}");
        // A million more: the counts array is allocated once, at its bounds.
        let slots = h.0.distinct_values();
        for _ in 0..1_000_000 {
            h.record(std::time::Duration::from_micros(37));
        }
        assert_eq!(h.stats().count, 1_000_100);
        assert!(h.0.distinct_values() <= slots + 1);
    }
}
