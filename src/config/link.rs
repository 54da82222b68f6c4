//! The `link:` section: vehicle and ground-station URLs, stream and telemetry rates.

use serde::{Deserialize, Serialize};

use irl_core::config::{count, non_negative_max, positive_max, ConfigError};

use super::signing::SigningConfig;

/// `link:` section of the daemon configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Vehicle link URL, any the `mavlink` crate takes. PX4 SITL's onboard
    /// link: `udpin:0.0.0.0:14540`; a serial TELEM port: `serial:/dev/ttyAMA0:921600`.
    pub url: String,
    /// Optional ground-station link that receives the daemon's telemetry too
    /// (e.g. `udpout:192.168.1.10:14550`).
    pub gcs_url: Option<String>,
    /// System id of the vehicle to fly; 0 = the first autopilot heard.
    pub vehicle_sysid: u8,
    /// Component id of the autopilot (1 on PX4 and ArduPilot).
    pub vehicle_compid: u8,
    /// State stream rate requested with SET_MESSAGE_INTERVAL (Hz, vehicle clock).
    pub stream_rate_hz: f64,
    /// Warn when the measured ODOMETRY rate is below this fraction of the request.
    pub min_rate_fraction: f64,
    /// Telemetry (NAMED_VALUE_FLOAT, `irl_w`) rate to vehicle and GCS (Hz of
    /// vehicle time, so a lockstep SITL shows every learning step).
    pub telemetry_rate_hz: f64,
    /// The vehicle is lost when nothing (no frame of its autopilot, any
    /// message) arrives for this long (s, wall clock).
    pub heartbeat_timeout_s: f64,
    /// Where the vehicle state comes from: `auto` = ODOMETRY on PX4 (and
    /// LOCAL_POSITION_NED + ATTITUDE_QUATERNION if PX4 refuses ODOMETRY),
    /// LOCAL_POSITION_NED + ATTITUDE_QUATERNION on ArduPilot (which has no
    /// ODOMETRY); or one of them forced.
    pub state_source: StateSourceConfig,
    /// Which body rates of the setpoint the autopilot gets as feed-forward
    /// (the rest are masked out in SET_ATTITUDE_TARGET.type_mask). `auto`:
    /// PX4 `yaw` (with roll/pitch rates given PX4 publishes them as a second
    /// rate setpoint beside its attitude controller's, measured on PX4 SIH),
    /// ArduPilot `none` (its attitude input shaping makes its own); `all`
    /// for the bundled SITL's inner loop, the paper's (46)-(51).
    pub body_rates: BodyRatesConfig,
    /// SCHED_FIFO priority (1-99) the control thread asks for, so a busy
    /// companion computer cannot delay a setpoint; 0 = ordinary scheduling.
    /// Refused (no CAP_SYS_NICE, no `LimitRTPRIO`): nice -10, else as is.
    pub realtime_priority: u8,
    /// While the daemon runs, ask the kernel (PM QoS, `/dev/cpu_dma_latency`,
    /// as cyclictest does) to keep every CPU out of idle states that take
    /// longer than this to wake (us; 0 = poll, never halt). Shortens the
    /// wake-ups a setpoint's send causes, at the cost of idle power; `null`
    /// (default) = the kernel's choice. Needs write access to the device
    /// (root, or a udev rule); refused, it is logged and the run goes on.
    pub cpu_dma_latency_us: Option<u32>,
    /// MAVLink 2 message signing on both links; `null` (default) = off.
    pub signing: Option<SigningConfig>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            url: "udpin:0.0.0.0:14540".into(),
            gcs_url: None,
            vehicle_sysid: 0,
            vehicle_compid: 1,
            stream_rate_hz: 100.0,
            min_rate_fraction: 0.8,
            telemetry_rate_hz: 4.0,
            heartbeat_timeout_s: 3.0,
            realtime_priority: 10,
            state_source: StateSourceConfig::Auto,
            body_rates: BodyRatesConfig::Auto,
            signing: None,
            cpu_dma_latency_us: None,
        }
    }
}

impl LinkConfig {
    /// Checks ranges; `p` is the key path of this section (`link`).
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        let bad = |k: &str, r: String| ConfigError::Invalid {
            key: format!("{p}.{k}"),
            reason: r,
        };
        check_url(&self.url).map_err(|r| bad("url", r))?;
        if let Some(g) = &self.gcs_url {
            check_url(g).map_err(|r| bad("gcs_url", r))?;
        }
        let key = |k: &str| format!("{p}.{k}");
        positive_max(&key("stream_rate_hz"), self.stream_rate_hz, 1000.0, "Hz")?;
        non_negative_max(&key("min_rate_fraction"), self.min_rate_fraction, 1.0, "")?;
        positive_max(
            &key("telemetry_rate_hz"),
            self.telemetry_rate_hz,
            50.0,
            "Hz",
        )?;
        // 0 = off.
        count(
            &key("realtime_priority"),
            self.realtime_priority.into(),
            0,
            99,
        )?;
        positive_max(
            &key("heartbeat_timeout_s"),
            self.heartbeat_timeout_s,
            60.0,
            "s",
        )?;
        // At most 1 s.
        if let Some(us) = self.cpu_dma_latency_us {
            count(&key("cpu_dma_latency_us"), us as usize, 0, 1_000_000)?;
        }
        if let Some(s) = &self.signing {
            s.validate(&format!("{p}.signing"))?;
        }
        Ok(())
    }
}

/// `link.body_rates`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyRatesConfig {
    /// By autopilot (see `LinkConfig::body_rates`).
    Auto,
    /// Roll, pitch and yaw rates.
    All,
    /// The yaw rate only.
    Yaw,
    /// None: attitude and thrust only.
    None,
}

/// `link.state_source`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateSourceConfig {
    /// By autopilot, with the fallback (see `LinkConfig::state_source`).
    Auto,
    /// ODOMETRY only.
    Odometry,
    /// LOCAL_POSITION_NED + ATTITUDE_QUATERNION, joined on `time_boot_ms`.
    LocalPosition,
}

/// Refuses URLs the `mavlink` crate would refuse, with the reason, at config
/// time instead of at connect time.
pub fn check_url(url: &str) -> Result<(), String> {
    let Some((proto, rest)) = url.split_once(':') else {
        return Err(format!("`{url}` is not PROTOCOL:ADDRESS"));
    };
    match proto {
        "udpin" | "udpout" | "udpbcast" | "tcpin" | "tcpout" => {
            let Some((host, port)) = rest.rsplit_once(':') else {
                return Err(format!("`{url}`: expected {proto}:HOST:PORT"));
            };
            if host.is_empty() || port.parse::<u16>().is_err() {
                return Err(format!(
                    "`{url}`: expected {proto}:HOST:PORT with a port 0-65535"
                ));
            }
            Ok(())
        }
        "serial" => {
            let Some((dev, baud)) = rest.rsplit_once(':') else {
                return Err(format!("`{url}`: expected serial:DEVICE:BAUD"));
            };
            if dev.is_empty() || baud.parse::<u32>().is_err() {
                return Err(format!("`{url}`: expected serial:DEVICE:BAUD"));
            }
            Ok(())
        }
        _ => Err(format!(
            "`{proto}` is not one of udpin, udpout, udpbcast, tcpin, tcpout, serial"
        )),
    }
}
