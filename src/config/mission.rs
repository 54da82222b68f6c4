//! The `mission:` configuration section and its range checks.

use serde::{Deserialize, Serialize};

use irl_core::config::ConfigError;

/// `mission:` section of the daemon configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionConfig {
    /// Arm and take off with the autopilot's own take-off mode before
    /// entering offboard. Off: wait until someone else has it in the air.
    pub arm_and_takeoff: bool,
    /// Take-off altitude above the take-off point (m).
    pub takeoff_altitude_m: f64,
    /// Give up when no vehicle heartbeat is heard for this long at start (s, wall).
    pub vehicle_timeout_s: f64,
    /// Stream setpoints for this long before asking for offboard (s, vehicle
    /// clock; PX4 accepts OFFBOARD once one fresh setpoint has arrived, the
    /// margin lets the vehicle settle on the hold setpoints first).
    pub stream_before_offboard_s: f64,
    /// Give up entering offboard after this long (s, wall).
    pub offboard_timeout_s: f64,
    /// Give up waiting for take-off after this long (s, vehicle clock).
    pub takeoff_timeout_s: f64,
    /// Flight under the learning controller, from offboard entry (s, vehicle clock).
    pub duration_s: f64,
    /// Where the vehicle goes at the end of the mission and on shutdown.
    pub hand_back: HandBack,
    /// Hover thrust: `vehicle` reads MPC_THR_HOVER (PX4), `config` uses the
    /// controller's configured value.
    pub hover_thrust: HoverThrustSource,
    /// Who puts the vehicle under the learning controller: `daemon` asks
    /// for OFFBOARD / GUIDED_NOGPS itself and hands back at the end; `pilot`
    /// never commands a mode: it streams hold setpoints while airborne and
    /// flies while the pilot has the vehicle in OFFBOARD / GUIDED_NOGPS.
    pub engage: Engage,
    /// After a stale-state hand-back (`engage: daemon`), take the vehicle
    /// again when the state stream returns, if it is still in the mode the
    /// daemon handed back to. Off by default: a failsafe stays final unless
    /// the operator asked otherwise.
    pub reengage: bool,
    /// With `controller.reference.kind: external`: every user target is
    /// clamped to this fence (and announced).
    pub geofence: super::setpoints::GeofenceConfig,
    /// With `controller.reference.kind: external`: whose setpoints are
    /// flown; any other is dropped and counted.
    pub setpoint_sources: Vec<super::setpoints::SetpointSource>,
}

/// Who engages the learning controller; see [`MissionConfig::engage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Engage {
    /// The daemon commands OFFBOARD / GUIDED_NOGPS and the hand-back mode.
    Daemon,
    /// The pilot switches the mode on the radio; the daemon commands none.
    Pilot,
}

/// Where the hover thrust (the thrust model's anchor) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HoverThrustSource {
    /// The controller configuration.
    Config,
    /// The vehicle's MPC_THR_HOVER parameter (PX4); falls back to config.
    Vehicle,
}

impl Default for MissionConfig {
    fn default() -> Self {
        Self {
            arm_and_takeoff: false,
            takeoff_altitude_m: 2.0,
            vehicle_timeout_s: 30.0,
            stream_before_offboard_s: 1.0,
            offboard_timeout_s: 10.0,
            takeoff_timeout_s: 30.0,
            duration_s: 200.0,
            hand_back: HandBack::Hold,
            hover_thrust: HoverThrustSource::Vehicle,
            engage: Engage::Daemon,
            reengage: false,
            geofence: super::setpoints::GeofenceConfig::default(),
            setpoint_sources: super::setpoints::default_sources(),
        }
    }
}

impl MissionConfig {
    /// Checks ranges; `p` is the key path of this section.
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        use irl_core::config::limits::MAX_DURATION_S;
        let within = |k: &str, x: f64, max: f64, unit: &str| {
            irl_core::config::positive_max(&format!("{p}.{k}"), x, max, unit)
        };
        // 500 m above the take-off point is far above any legal ceiling.
        within("takeoff_altitude_m", self.takeoff_altitude_m, 500.0, "m")?;
        within("vehicle_timeout_s", self.vehicle_timeout_s, 3600.0, "s")?;
        within(
            "stream_before_offboard_s",
            self.stream_before_offboard_s,
            60.0,
            "s",
        )?;
        within("offboard_timeout_s", self.offboard_timeout_s, 600.0, "s")?;
        within("takeoff_timeout_s", self.takeoff_timeout_s, 3600.0, "s")?;
        within("duration_s", self.duration_s, MAX_DURATION_S, "s")?;
        self.geofence.validate(&format!("{p}.geofence"))?;
        if self.engage == Engage::Pilot && self.arm_and_takeoff {
            return Err(ConfigError::Invalid {
                key: format!("{p}.arm_and_takeoff"),
                reason: "must be false with `engage: pilot` (the daemon commands no mode)".into(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mission_config_names_bad_keys() {
        let m = MissionConfig {
            duration_s: -1.0,
            ..Default::default()
        };
        let e = m.validate("mission").unwrap_err().to_string();
        assert!(e.contains("mission.duration_s"), "{e}");
    }

    #[test]
    fn engage_pilot_never_takes_off() {
        let m = MissionConfig {
            engage: Engage::Pilot,
            arm_and_takeoff: true,
            ..Default::default()
        };
        let e = m.validate("mission").unwrap_err().to_string();
        assert!(e.contains("mission.arm_and_takeoff"), "{e}");
        let yaml = "engage: pilot\nreengage: true\n";
        let m: MissionConfig = serde_yaml::from_str(yaml).unwrap();
        assert_eq!((m.engage, m.reengage), (Engage::Pilot, true));
        assert!(m.validate("mission").is_ok());
        assert!(serde_yaml::from_str::<MissionConfig>("engage: radio\n").is_err());
    }
}

/// Where the vehicle goes when the daemon hands it back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HandBack {
    /// Hold position with no stick input: PX4 AUTO.LOITER, ArduPilot GUIDED
    /// (not LOITER, which follows the throttle stick: with no radio it
    /// descends at full pilot speed: docs/autopilots.md, "Numbers behind the
    /// settings").
    /// Refused by the autopilot (no position estimate): land instead.
    Hold,
    /// Land where it is (PX4 AUTO.LAND, ArduPilot LAND).
    Land,
}
