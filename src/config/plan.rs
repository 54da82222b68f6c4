//! QGroundControl `.plan` files (<https://docs.qgroundcontrol.com/master/en/qgc-dev-guide/file_formats/plan.html>)
//! for `controller.reference.kind: plan`: the mission's waypoint items with
//! their altitudes and hold times, a take-off item (the daemon's own
//! take-off flies it) and a land item (the daemon's hand-back, to LAND).
//! Read as latitude, longitude and altitude; placed in the local NED frame
//! at the take-over ([`Plan::placed`]) with the vehicle's GPS_GLOBAL_ORIGIN
//! and home, or, when the vehicle has not said them, with the plan's
//! planned home at the local origin (where PX4 and ArduPilot put it: the
//! arming point). Anything else is refused with its index and command id.

use std::path::Path;

use serde::Deserialize;

use crate::geo::GeoPoint;

/// MAV_CMD_NAV_WAYPOINT.
const NAV_WAYPOINT: u16 = 16;
/// MAV_CMD_NAV_LOITER_TIME (a waypoint with a hold time in param1).
const NAV_LOITER_TIME: u16 = 19;
/// MAV_CMD_NAV_LAND.
const NAV_LAND: u16 = 21;
/// MAV_CMD_NAV_TAKEOFF.
const NAV_TAKEOFF: u16 = 22;
/// MAV_FRAME_GLOBAL (altitude above mean sea level).
const FRAME_GLOBAL: u8 = 0;
/// MAV_FRAME_GLOBAL_RELATIVE_ALT (altitude above home): QGC's default.
const FRAME_GLOBAL_RELATIVE_ALT: u8 = 3;
/// Acceptance radius when the item gives none, m.
pub const DEFAULT_ACCEPTANCE_M: f64 = 0.3;

/// Where a plan item is: latitude and longitude, and an altitude above
/// mean sea level or above home.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanSpot {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude, m: above home if `above_home`, else above mean sea level.
    pub alt_m: f64,
    /// The item's frame is MAV_FRAME_GLOBAL_RELATIVE_ALT.
    pub above_home: bool,
}

/// One place to fly to, as the plan gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanWaypoint {
    /// Where.
    pub at: PlanSpot,
    /// Time to hold there once reached, s.
    pub hold_s: f64,
    /// Reached when the vehicle is this close, m.
    pub acceptance_m: f64,
    /// The item's index in the plan (for the words).
    pub index: usize,
}

/// A plan as the daemon flies it.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The plan's planned home (QGC's `plannedHomePosition`), AMSL.
    pub planned_home: GeoPoint,
    /// The waypoints, in order.
    pub waypoints: Vec<PlanWaypoint>,
    /// The plan ends with a land item: hand back to LAND after the last.
    pub land_at_end: bool,
    /// An inclusion geofence polygon, latitude and longitude in degrees
    /// (empty: none).
    pub fence_lat_lon_deg: Vec<[f64; 2]>,
}

/// How a plan was placed in the local frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// With the vehicle's origin (and home, for altitudes above home).
    VehicleOrigin,
    /// The vehicle said nothing: the planned home at the local origin.
    PlannedHome,
}

/// A waypoint in the local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalWaypoint {
    /// Position, NED m.
    pub pos_ned_m: [f64; 3],
    /// Time to hold there once reached, s.
    pub hold_s: f64,
    /// Reached when the vehicle is this close, m.
    pub acceptance_m: f64,
    /// The item's index in the plan.
    pub index: usize,
}

/// A plan placed in the local frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedPlan {
    /// The waypoints, NED.
    pub waypoints: Vec<LocalWaypoint>,
    /// The inclusion fence, local NE m (empty: none).
    pub fence_ne_m: Vec<[f64; 2]>,
    /// How it was placed.
    pub placement: Placement,
}

impl Plan {
    /// The plan in the local NED frame whose origin is `origin` (the
    /// vehicle's GPS_GLOBAL_ORIGIN) with home at `home_amsl_m`; without an
    /// origin, the planned home is the local origin.
    pub fn placed(&self, origin: Option<GeoPoint>, home_amsl_m: Option<f64>) -> PlacedPlan {
        let (o, home, placement) = match origin {
            Some(o) => (
                o,
                home_amsl_m.unwrap_or(o.alt_amsl_m),
                Placement::VehicleOrigin,
            ),
            None => (
                self.planned_home,
                self.planned_home.alt_amsl_m,
                Placement::PlannedHome,
            ),
        };
        let ned = |s: &PlanSpot| -> [f64; 3] {
            let [n, e] = o.ne_of(s.lat_deg, s.lon_deg);
            let amsl = if s.above_home {
                s.alt_m + home
            } else {
                s.alt_m
            };
            [n, e, o.alt_amsl_m - amsl]
        };
        PlacedPlan {
            waypoints: self
                .waypoints
                .iter()
                .map(|w| LocalWaypoint {
                    pos_ned_m: ned(&w.at),
                    hold_s: w.hold_s,
                    acceptance_m: w.acceptance_m,
                    index: w.index,
                })
                .collect(),
            fence_ne_m: self
                .fence_lat_lon_deg
                .iter()
                .map(|v| o.ne_of(v[0], v[1]))
                .collect(),
            placement,
        }
    }
}

#[derive(Deserialize)]
struct File {
    #[serde(rename = "fileType")]
    file_type: String,
    mission: Mission,
    #[serde(rename = "geoFence", default)]
    geofence: Option<GeoFence>,
}

#[derive(Deserialize)]
struct Mission {
    items: Vec<serde_json::Value>,
    #[serde(rename = "plannedHomePosition")]
    planned_home: [f64; 3],
}

#[derive(Deserialize, Default)]
struct GeoFence {
    #[serde(default)]
    polygons: Vec<Polygon>,
}

#[derive(Deserialize)]
struct Polygon {
    polygon: Vec<[f64; 2]>,
    #[serde(default = "yes")]
    inclusion: bool,
}

fn yes() -> bool {
    true
}

#[derive(Deserialize)]
struct SimpleItem {
    command: u16,
    frame: u8,
    params: Vec<Option<f64>>,
}

/// Reads and converts `path`; the error names the item and why.
pub fn load(path: &Path) -> Result<Plan, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Converts the text of a `.plan` file.
pub fn parse(text: &str) -> Result<Plan, String> {
    let f: File =
        serde_json::from_str(text).map_err(|e| format!("not a QGroundControl plan: {e}"))?;
    if f.file_type != "Plan" {
        return Err(format!("fileType is {:?}, not \"Plan\"", f.file_type));
    }
    let [lat, lon, alt] = f.mission.planned_home;
    let mut plan = Plan {
        planned_home: GeoPoint {
            lat_deg: lat,
            lon_deg: lon,
            alt_amsl_m: alt,
        },
        waypoints: Vec::new(),
        land_at_end: false,
        fence_lat_lon_deg: Vec::new(),
    };
    for (i, raw) in f.mission.items.iter().enumerate() {
        let kind = raw.get("type").and_then(|t| t.as_str()).unwrap_or("");
        if kind != "SimpleItem" {
            return Err(format!(
                "mission item {i}: a {kind:?} item is not supported (only simple items: waypoint 16, loiter time 19, land 21, take-off 22)"
            ));
        }
        let it: SimpleItem =
            serde_json::from_value(raw.clone()).map_err(|e| format!("mission item {i}: {e}"))?;
        if plan.land_at_end {
            return Err(format!(
                "mission item {i}: command {} after the land item",
                it.command
            ));
        }
        let p = |k: usize| it.params.get(k).copied().flatten();
        let position = || -> Result<PlanSpot, String> {
            let (lat, lon, alt) = match (p(4), p(5), p(6)) {
                (Some(a), Some(b), Some(c)) => (a, b, c),
                _ => {
                    return Err(format!(
                        "mission item {i}: command {} without a position",
                        it.command
                    ))
                }
            };
            let above_home = match it.frame {
                FRAME_GLOBAL_RELATIVE_ALT => true,
                FRAME_GLOBAL => false,
                other => {
                    return Err(format!(
                        "mission item {i}: command {} in frame {other} (only 0 global and 3 relative altitude)",
                        it.command
                    ))
                }
            };
            Ok(PlanSpot {
                lat_deg: lat,
                lon_deg: lon,
                alt_m: alt,
                above_home,
            })
        };
        match it.command {
            NAV_WAYPOINT | NAV_LOITER_TIME => {
                let acceptance = if it.command == NAV_WAYPOINT {
                    p(1).filter(|a| *a > 0.0).unwrap_or(DEFAULT_ACCEPTANCE_M)
                } else {
                    DEFAULT_ACCEPTANCE_M
                };
                plan.waypoints.push(PlanWaypoint {
                    at: position()?,
                    hold_s: p(0).unwrap_or(0.0).max(0.0),
                    acceptance_m: acceptance,
                    index: i,
                });
            }
            // The daemon's own take-off flies it (mission.arm_and_takeoff).
            NAV_TAKEOFF => {}
            NAV_LAND => plan.land_at_end = true,
            other => {
                return Err(format!(
                    "mission item {i}: command {other} is not supported (waypoint 16, loiter time 19, land 21, take-off 22)"
                ))
            }
        }
    }
    if plan.waypoints.is_empty() {
        return Err("the plan has no waypoint".into());
    }
    if let Some(g) = f.geofence {
        let inclusions: Vec<&Polygon> = g.polygons.iter().filter(|p| p.inclusion).collect();
        if g.polygons.iter().any(|p| !p.inclusion) || inclusions.len() > 1 {
            return Err("geoFence: one inclusion polygon is supported (no exclusions)".into());
        }
        if let Some(poly) = inclusions.first() {
            if poly.polygon.len() < 3 {
                return Err("geoFence: a polygon needs at least 3 points".into());
            }
            plan.fence_lat_lon_deg = poly.polygon.clone();
        }
    }
    Ok(plan)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan_text(items: &str) -> String {
        format!(
            r#"{{"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {{"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
              "plannedHomePosition": [47.3977419, 8.5455938, 488.0],
              "items": [{items}]}},
            "geoFence": {{"version": 2, "circles": [], "polygons": []}},
            "rallyPoints": {{"version": 2, "points": []}}}}"#
        )
    }

    fn item(cmd: u16, frame: u8, params: &str) -> String {
        format!(
            r#"{{"type": "SimpleItem", "autoContinue": true, "command": {cmd}, "doJumpId": 1, "frame": {frame}, "params": [{params}]}}"#
        )
    }

    #[test]
    fn without_the_vehicles_origin_waypoints_are_placed_from_the_planned_home() {
        let t = plan_text(
            &[
                item(22, 3, "0, 0, 0, null, 47.3977419, 8.5455938, 3"),
                // 10 m north at 3 m, hold 2 s, acceptance 0.5 m.
                item(16, 3, "2, 0.5, 0, null, 47.39783183, 8.5455938, 3"),
                // 10 m east, 500 m above sea level = 12 m above home.
                item(16, 0, "0, 0, 0, null, 47.3977419, 8.54572666, 500"),
                item(21, 3, "0, 0, 0, null, 47.3977419, 8.5455938, 0"),
            ]
            .join(","),
        );
        let plan = parse(&t).unwrap();
        let p = plan.placed(None, None);
        assert_eq!(p.placement, Placement::PlannedHome);
        assert_eq!(p.waypoints.len(), 2);
        let a = p.waypoints[0];
        assert!((a.pos_ned_m[0] - 10.0).abs() < 0.01, "{a:?}");
        assert!(a.pos_ned_m[1].abs() < 1e-6 && a.pos_ned_m[2] == -3.0);
        assert_eq!((a.hold_s, a.acceptance_m, a.index), (2.0, 0.5, 1));
        let b = p.waypoints[1];
        assert!((b.pos_ned_m[1] - 10.0).abs() < 0.02, "{b:?}");
        assert!((b.pos_ned_m[2] + 12.0).abs() < 1e-9);
        assert_eq!(b.acceptance_m, DEFAULT_ACCEPTANCE_M);
        assert!(plan.land_at_end);
        // The vehicle's origin 10 m south of the planned home and 2 m
        // below it, home 1 m above the origin: every waypoint 10 m further
        // north; "3 m above home" is 4 m above the origin; 500 m AMSL is
        // 14 m above it.
        let origin = GeoPoint {
            lat_deg: 47.3977419 - 10.0 / 111_194.93,
            lon_deg: 8.5455938,
            alt_amsl_m: 486.0,
        };
        let v = plan.placed(Some(origin), Some(487.0));
        assert_eq!(v.placement, Placement::VehicleOrigin);
        let (a, b) = (v.waypoints[0], v.waypoints[1]);
        assert!((a.pos_ned_m[0] - 20.0).abs() < 0.01, "{a:?}");
        assert!((a.pos_ned_m[2] + 4.0).abs() < 1e-9, "{a:?}");
        assert!((b.pos_ned_m[0] - 10.0).abs() < 0.01, "{b:?}");
        assert!((b.pos_ned_m[1] - 10.0).abs() < 0.02, "{b:?}");
        assert!((b.pos_ned_m[2] + 14.0).abs() < 1e-9, "{b:?}");
    }

    #[test]
    fn an_unsupported_item_is_refused_with_its_index_and_command() {
        let t = plan_text(
            &[
                item(16, 3, "0, 0, 0, null, 47.39783183, 8.5455938, 3"),
                item(178, 2, "1, 5, -1, 0, 0, 0, 0"),
            ]
            .join(","),
        );
        let e = parse(&t).unwrap_err();
        assert!(
            e.contains("mission item 1") && e.contains("command 178"),
            "{e}"
        );
        let survey = plan_text(r#"{"type": "ComplexItem", "complexItemType": "survey"}"#);
        assert!(parse(&survey).unwrap_err().contains("mission item 0"));
        assert!(parse(&plan_text("")).unwrap_err().contains("no waypoint"));
    }
}
