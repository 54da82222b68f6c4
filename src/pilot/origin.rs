//! The origin room: with a user's reference (`kind: external` or `plan`)
//! the pilot asks the vehicle where its local frame is on the earth
//! (GPS_GLOBAL_ORIGIN, HOME_POSITION) until it has said, so a global
//! setpoint or a `.plan` can be placed; it takes either whenever it comes
//! and records where the frame is.

use std::time::Duration;

use mavlink::dialects::common::MavMessage;

use crate::config::{Config, ReferenceConfig};
use crate::link::origin;
use crate::record::EventKind;

use super::out::Out;
use super::status::Status;

/// Asked this often at first (a vehicle without a GPS fix yet answers
/// FAILED or nothing), then every [`SLOW_PERIOD`].
const FAST_PERIOD: Duration = Duration::from_secs(1);
const SLOW_PERIOD: Duration = Duration::from_secs(10);
/// Tries at [`FAST_PERIOD`].
const FAST_TRIES: u32 = 10;

pub(crate) struct Origin {
    wanted: bool,
    next_ask: Duration,
    asked: u32,
}

impl Origin {
    pub(crate) fn new(cfg: &Config) -> Self {
        Self {
            wanted: matches!(
                cfg.controller.reference,
                ReferenceConfig::External { .. } | ReferenceConfig::Plan { .. }
            ),
            next_ask: Duration::ZERO,
            asked: 0,
        }
    }

    /// A message from the vehicle: GPS_GLOBAL_ORIGIN or HOME_POSITION
    /// updates the frame, and a frame that moved is recorded.
    pub(crate) fn on_message(&self, m: &MavMessage, st: &mut Status, out: &mut Out) {
        if !st.geo.update(m) {
            return;
        }
        if let Some(o) = st.geo.origin {
            let from = if st.geo.origin_reported {
                "GPS_GLOBAL_ORIGIN"
            } else {
                "HOME_POSITION"
            };
            out.record(
                st.vehicle_time_s(),
                EventKind::Reference,
                format!(
                    "vehicle origin {:.7} {:.7}, {:.2} m AMSL ({from}); home {}",
                    o.lat_deg,
                    o.lon_deg,
                    o.alt_amsl_m,
                    st.geo
                        .home_amsl_m
                        .map_or("not heard".into(), |h| format!("{h:.2} m AMSL")),
                ),
            );
        }
    }

    /// Asks for what is missing, once the vehicle is known.
    pub(crate) fn poll(&mut self, now: Duration, st: &Status, out: &mut Out) {
        let Some((sys, comp, _)) = st.vehicle else {
            return;
        };
        if !self.wanted || now < self.next_ask {
            return;
        }
        let mut any = false;
        for id in st.geo.missing() {
            any = true;
            let cmd = origin::request_message((sys, comp), id);
            out.vehicle(MavMessage::COMMAND_LONG(cmd));
        }
        if !any {
            self.wanted = false;
            return;
        }
        self.asked += 1;
        let period = if self.asked < FAST_TRIES {
            FAST_PERIOD
        } else {
            SLOW_PERIOD
        };
        self.next_ask = now + period;
    }
}
