//! QGroundControl `.plan` files (<https://docs.qgroundcontrol.com/master/en/qgc-dev-guide/file_formats/plan.html>)
//! for `controller.reference.kind: plan`: the mission's waypoint items with
//! their altitudes and hold times, a take-off item (the daemon's own
//! take-off flies it) and a land item (the daemon's hand-back, to LAND),
//! converted to the local NED frame whose origin is the plan's planned home
//! position (where PX4 and ArduPilot put the local origin: the arming
//! point). Anything else is refused with its index and command id.

use std::path::Path;

use serde::Deserialize;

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
/// Mean Earth radius, m (the flat-Earth conversion over a plan's few km).
const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// One place to fly to, local NED from the planned home.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanWaypoint {
    /// Position, NED m.
    pub pos_ned_m: [f64; 3],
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
    /// The waypoints, in order.
    pub waypoints: Vec<PlanWaypoint>,
    /// The plan ends with a land item: hand back to LAND after the last.
    pub land_at_end: bool,
    /// An inclusion geofence polygon, local NE m (empty: none).
    pub fence_ne_m: Vec<[f64; 2]>,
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
    let home = f.mission.planned_home;
    let ne = |lat: f64, lon: f64| -> [f64; 2] {
        let (lat0, lon0) = (home[0].to_radians(), home[1].to_radians());
        [
            (lat.to_radians() - lat0) * EARTH_RADIUS_M,
            (lon.to_radians() - lon0) * EARTH_RADIUS_M * lat0.cos(),
        ]
    };
    let mut plan = Plan {
        waypoints: Vec::new(),
        land_at_end: false,
        fence_ne_m: Vec::new(),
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
        let position = || -> Result<[f64; 3], String> {
            let (lat, lon, alt) = match (p(4), p(5), p(6)) {
                (Some(a), Some(b), Some(c)) => (a, b, c),
                _ => {
                    return Err(format!(
                        "mission item {i}: command {} without a position",
                        it.command
                    ))
                }
            };
            let up = match it.frame {
                FRAME_GLOBAL_RELATIVE_ALT => alt,
                FRAME_GLOBAL => alt - home[2],
                other => {
                    return Err(format!(
                        "mission item {i}: command {} in frame {other} (only 0 global and 3 relative altitude)",
                        it.command
                    ))
                }
            };
            let [n, e] = ne(lat, lon);
            Ok([n, e, -up])
        };
        match it.command {
            NAV_WAYPOINT | NAV_LOITER_TIME => {
                let acceptance = if it.command == NAV_WAYPOINT {
                    p(1).filter(|a| *a > 0.0).unwrap_or(DEFAULT_ACCEPTANCE_M)
                } else {
                    DEFAULT_ACCEPTANCE_M
                };
                plan.waypoints.push(PlanWaypoint {
                    pos_ned_m: position()?,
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
            plan.fence_ne_m = poly.polygon.iter().map(|v| ne(v[0], v[1])).collect();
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
    fn waypoints_convert_to_local_ned_from_the_planned_home() {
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
        let p = parse(&t).unwrap();
        assert_eq!(p.waypoints.len(), 2);
        let a = p.waypoints[0];
        assert!((a.pos_ned_m[0] - 10.0).abs() < 0.01, "{a:?}");
        assert!(a.pos_ned_m[1].abs() < 1e-6 && a.pos_ned_m[2] == -3.0);
        assert_eq!((a.hold_s, a.acceptance_m, a.index), (2.0, 0.5, 1));
        let b = p.waypoints[1];
        assert!((b.pos_ned_m[1] - 10.0).abs() < 0.02, "{b:?}");
        assert!((b.pos_ned_m[2] + 12.0).abs() < 1e-9);
        assert_eq!(b.acceptance_m, DEFAULT_ACCEPTANCE_M);
        assert!(p.land_at_end);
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
