//! `irl-pilot bench`'s machine floor: the control thread's set-up (its own
//! OS thread and current-thread runtime, the same priority and PM QoS
//! request) and vehicle link, answering every ODOMETRY with a level hover
//! setpoint, with no pilot behind it. Its latency, over the same window as
//! the daemon's (frame decoded -> setpoint sent), is what the kernel, the
//! scheduler and (on a VM) the hypervisor cost; what the daemon measures
//! above it is the daemon's.

use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavMessage, MavState};

use super::connection::{Link, Received};
use super::options::{LatencyHistogram, LatencyStats};
use crate::link::profile::Autopilot;
use crate::link::{setpoint, telemetry};

/// What the probe measured.
#[derive(Debug, Clone, Copy)]
pub struct FloorStats {
    /// Frame decoded -> setpoint sent, after the first second.
    pub latency: LatencyStats,
    /// Setpoints sent.
    pub setpoints: u64,
}

/// Runs the probe against the vehicle at `url` for `seconds` (the first
/// second not measured) and returns its latency; the thread is set up as
/// the daemon's control thread with `realtime_priority` and
/// `cpu_dma_latency_us`.
pub async fn floor_probe(
    url: String,
    realtime_priority: u8,
    cpu_dma_latency_us: Option<u32>,
    seconds: f64,
) -> Result<FloorStats, String> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::Builder::new()
        .name("irl-floor".into())
        .spawn(move || {
            let _qos = super::realtime::control_path_thread(realtime_priority, cpu_dma_latency_us);
            let r = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| e.to_string())
                .and_then(|rt| rt.block_on(probe(&url, seconds)));
            let _ = tx.send(r);
        })
        .map_err(|e| e.to_string())?;
    rx.await.map_err(|e| e.to_string())?
}

async fn probe(url: &str, seconds: f64) -> Result<FloorStats, String> {
    let link = Link::open(url).await.map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    let end = t0 + Duration::from_secs_f64(seconds);
    let measured_from = t0 + Duration::from_secs(1);
    let mut hist = LatencyHistogram::new();
    let mut setpoints = 0u64;
    // The vehicle talks once it has heard us; a heartbeat a second, as the daemon.
    let mut heartbeat = tokio::time::interval(Duration::from_secs(1));
    let mask = Autopilot::Px4.type_mask(crate::config::BodyRatesConfig::Auto);
    while Instant::now() < end {
        tokio::select! {
            biased;
            r = link.recv() => {
                if let Received::Message(h, MavMessage::ODOMETRY(o)) = r.map_err(|e| e.to_string())? {
                    let t = Instant::now();
                    let sp = setpoint::hold_setpoint((o.time_usec / 1000) as u32, 0.0, 0.5);
                    let target = (h.system_id as u8, h.component_id);
                    link.send(target.0, &setpoint::set_attitude_target(&sp, mask, target)).await;
                    setpoints += 1;
                    if t >= measured_from {
                        hist.record(t.elapsed());
                    }
                }
            }
            _ = heartbeat.tick() => {
                link.send(1, &telemetry::heartbeat(MavState::MAV_STATE_ACTIVE)).await;
            }
        }
    }
    Ok(FloorStats {
        latency: hist.stats(),
        setpoints,
    })
}
