//! Where the vehicle's local NED frame is on the earth: its origin
//! (GPS_GLOBAL_ORIGIN) and its home's altitude (HOME_POSITION, the zero of
//! MAV_FRAME_GLOBAL_RELATIVE_ALT). A setpoint in latitude and longitude and
//! a `.plan` are placed with it. Neither stack streams GPS_GLOBAL_ORIGIN to
//! a companion by default; both answer MAV_CMD_REQUEST_MESSAGE for it.

use mavlink::dialects::common::{MavCmd, MavMessage, COMMAND_LONG_DATA};
use nalgebra::Vector3;

use crate::geo::GeoPoint;

use super::profile::command_long;

/// GPS_GLOBAL_ORIGIN's message id.
pub const GPS_GLOBAL_ORIGIN_ID: u32 = 49;
/// HOME_POSITION's message id.
pub const HOME_POSITION_ID: u32 = 242;

/// The vehicle's geodetic frame as far as it has told it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GeoFrame {
    /// The local frame's origin: GPS_GLOBAL_ORIGIN, else HOME_POSITION moved
    /// back by home's local position.
    pub origin: Option<GeoPoint>,
    /// `origin` is the vehicle's GPS_GLOBAL_ORIGIN (not derived from home).
    pub origin_reported: bool,
    /// Home's altitude above mean sea level, m.
    pub home_amsl_m: Option<f64>,
}

impl GeoFrame {
    /// Takes GPS_GLOBAL_ORIGIN or HOME_POSITION; true if the frame moved.
    pub fn update(&mut self, m: &MavMessage) -> bool {
        let before = *self;
        match m {
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                self.origin = Some(GeoPoint::from_mavlink(o.latitude, o.longitude, o.altitude));
                self.origin_reported = true;
            }
            MavMessage::HOME_POSITION(h) => {
                let home = GeoPoint::from_mavlink(h.latitude, h.longitude, h.altitude);
                self.home_amsl_m = Some(home.alt_amsl_m);
                if !self.origin_reported {
                    // Home is at (x, y, z) in the local frame: the origin is
                    // that far back from it.
                    let local = Vector3::new(f64::from(h.x), f64::from(h.y), f64::from(h.z));
                    self.origin = Some(home.at_ned(&-local));
                }
            }
            _ => return false,
        }
        *self != before
    }

    /// The ids still to ask for: the origin until the vehicle has reported
    /// it, home until heard.
    pub fn missing(&self) -> impl Iterator<Item = u32> {
        [
            (!self.origin_reported).then_some(GPS_GLOBAL_ORIGIN_ID),
            self.home_amsl_m.is_none().then_some(HOME_POSITION_ID),
        ]
        .into_iter()
        .flatten()
    }
}

/// MAV_CMD_REQUEST_MESSAGE for `message_id`, to `target` (system, component).
pub fn request_message(target: (u8, u8), message_id: u32) -> COMMAND_LONG_DATA {
    command_long(
        target,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [message_id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{GPS_GLOBAL_ORIGIN_DATA, HOME_POSITION_DATA};

    fn home(x: f32, y: f32, z: f32) -> MavMessage {
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: 473_977_420,
            longitude: 85_455_940,
            altitude: 490_000,
            x,
            y,
            z,
            ..Default::default()
        })
    }

    #[test]
    fn home_gives_the_origin_until_the_vehicle_reports_its_own() {
        let mut g = GeoFrame::default();
        assert_eq!(g.missing().collect::<Vec<_>>(), [49, 242]);
        // Home 10 m north and 2 m below the local origin.
        assert!(g.update(&home(10.0, 0.0, 2.0)));
        let o = g.origin.unwrap();
        let home_pt = GeoPoint::from_mavlink(473_977_420, 85_455_940, 490_000);
        let ned = o.ned_of(&home_pt);
        assert!((ned - Vector3::new(10.0, 0.0, 2.0)).norm() < 1e-6, "{ned}");
        assert_eq!(o.alt_amsl_m, 492.0, "home 2 m below the origin");
        assert_eq!(g.home_amsl_m, Some(490.0));
        assert_eq!(g.missing().collect::<Vec<_>>(), [49]);
        // The vehicle's own origin wins, and a later home does not move it.
        let origin = MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude: 473_977_000,
            longitude: 85_455_000,
            altitude: 488_000,
            time_usec: 0,
        });
        assert!(g.update(&origin));
        assert!(!g.update(&home(10.0, 0.0, 2.0)), "nothing moved");
        assert_eq!(g.origin.unwrap().lat_deg, 47.3977);
        assert!(g.origin_reported);
        assert_eq!(g.missing().count(), 0);
    }

    #[test]
    fn the_request_names_the_message_id_in_param1() {
        let c = request_message((1, 1), GPS_GLOBAL_ORIGIN_ID);
        assert_eq!(c.command, MavCmd::MAV_CMD_REQUEST_MESSAGE);
        assert_eq!(
            (c.param1, c.target_system, c.target_component),
            (49.0, 1, 1)
        );
    }
}
