//! The user's position setpoints as they arrive: SET_POSITION_TARGET_LOCAL_NED
//! and SET_POSITION_TARGET_GLOBAL_INT addressed to the daemon (its system,
//! component 191), read as PX4 reads them
//! (<https://docs.px4.io/main/en/flight_modes/offboard.html>): each
//! `type_mask` bit that is set, or a NaN, leaves that value out; position,
//! velocity, acceleration, yaw and yaw rate each used when given. A global
//! position is placed in the vehicle's local NED frame with its
//! GPS_GLOBAL_ORIGIN (`origin::GeoFrame`); its altitude is above mean sea
//! level (MAV_FRAME_GLOBAL, or its old name MAV_FRAME_GLOBAL_INT) or above
//! home (MAV_FRAME_GLOBAL_RELATIVE_ALT, ..._RELATIVE_ALT_INT).
//! Terrain-relative altitudes are refused: the daemon has no terrain model.

use mavlink::dialects::common::{
    MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_GLOBAL_INT_DATA,
};
use nalgebra::Vector3;

use crate::geo::GeoPoint;

use super::origin::GeoFrame;
use super::telemetry::COMPANION_COMPONENT_ID;

/// One user setpoint, NED; `None` where the sender left a value out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UserSetpoint {
    /// Position per axis (north, east, down), m.
    pub pos_ned_m: [Option<f64>; 3],
    /// Velocity per axis, m/s.
    pub vel_ned_mps: [Option<f64>; 3],
    /// Acceleration per axis, m/s^2.
    pub acc_ned_mps2: [Option<f64>; 3],
    /// Yaw, rad (NED: 0 north, clockwise).
    pub yaw_ned_rad: Option<f64>,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: Option<f64>,
    /// Sender's time stamp, ms since its boot.
    pub time_boot_ms: u32,
}

/// Why a setpoint addressed to us is not flown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refused {
    /// A frame this setpoint message cannot be flown in.
    Frame(MavFrame),
    /// Nothing in it to fly (all of position, velocity and acceleration left out).
    Empty,
    /// A global position before the vehicle has said where its local
    /// origin is (GPS_GLOBAL_ORIGIN or HOME_POSITION).
    NoOrigin,
    /// An altitude above home before the vehicle has sent HOME_POSITION.
    NoHome,
}

/// A SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT for us (system
/// `our_sysid`, or 0, and component 191): the setpoint in local NED, or
/// why it is refused. `None`: not such a message, or not for us.
pub fn parse(
    m: &MavMessage,
    our_sysid: u8,
    geo: &GeoFrame,
) -> Option<Result<UserSetpoint, Refused>> {
    let ours = |sys: u8, comp: u8| (sys == our_sysid || sys == 0) && comp == COMPANION_COMPONENT_ID;
    let (mask, pos_ned_m, d) = match m {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)
            if ours(d.target_system, d.target_component) =>
        {
            if d.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
                return Some(Err(Refused::Frame(d.coordinate_frame)));
            }
            let take = taker(d.type_mask);
            use PositionTargetTypemask as M;
            let pos = [
                take(M::POSITION_TARGET_TYPEMASK_X_IGNORE, d.x),
                take(M::POSITION_TARGET_TYPEMASK_Y_IGNORE, d.y),
                take(M::POSITION_TARGET_TYPEMASK_Z_IGNORE, d.z),
            ];
            let rest = [d.vx, d.vy, d.vz, d.afx, d.afy, d.afz, d.yaw, d.yaw_rate];
            (d.type_mask, pos, (rest, d.time_boot_ms))
        }
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(d)
            if ours(d.target_system, d.target_component) =>
        {
            let pos = match global_position_ned(d, geo) {
                Ok(p) => p,
                Err(why) => return Some(Err(why)),
            };
            let rest = [d.vx, d.vy, d.vz, d.afx, d.afy, d.afz, d.yaw, d.yaw_rate];
            (d.type_mask, pos, (rest, d.time_boot_ms))
        }
        _ => return None,
    };
    let take = taker(mask);
    let ([vx, vy, vz, afx, afy, afz, yaw, yaw_rate], time_boot_ms) = d;
    use PositionTargetTypemask as M;
    let sp = UserSetpoint {
        pos_ned_m,
        vel_ned_mps: [
            take(M::POSITION_TARGET_TYPEMASK_VX_IGNORE, vx),
            take(M::POSITION_TARGET_TYPEMASK_VY_IGNORE, vy),
            take(M::POSITION_TARGET_TYPEMASK_VZ_IGNORE, vz),
        ],
        acc_ned_mps2: [
            take(M::POSITION_TARGET_TYPEMASK_AX_IGNORE, afx),
            take(M::POSITION_TARGET_TYPEMASK_AY_IGNORE, afy),
            take(M::POSITION_TARGET_TYPEMASK_AZ_IGNORE, afz),
        ],
        yaw_ned_rad: take(M::POSITION_TARGET_TYPEMASK_YAW_IGNORE, yaw),
        yaw_rate_radps: take(M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, yaw_rate),
        time_boot_ms,
    };
    let any = |a: &[Option<f64>; 3]| a.iter().any(Option::is_some);
    if !(any(&sp.pos_ned_m) || any(&sp.vel_ned_mps) || any(&sp.acc_ned_mps2)) {
        return Some(Err(Refused::Empty));
    }
    Some(Ok(sp))
}

/// A value unless its `type_mask` bit is set or it is not a number.
fn taker(mask: PositionTargetTypemask) -> impl Fn(PositionTargetTypemask, f32) -> Option<f64> {
    move |bit, v| (!mask.contains(bit) && v.is_finite()).then_some(f64::from(v))
}

/// A global setpoint's position in the local NED frame. Latitude and
/// longitude are one horizontal position: given only when both are. The
/// `_INT` frames are deprecated synonyms that senders still use (MAVSDK
/// sends MAV_FRAME_GLOBAL_INT); both autopilots take both.
#[allow(deprecated)]
fn global_position_ned(
    d: &SET_POSITION_TARGET_GLOBAL_INT_DATA,
    geo: &GeoFrame,
) -> Result<[Option<f64>; 3], Refused> {
    use PositionTargetTypemask as M;
    let above_home = match d.coordinate_frame {
        MavFrame::MAV_FRAME_GLOBAL_INT | MavFrame::MAV_FRAME_GLOBAL => false,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT => {
            true
        }
        f => return Err(Refused::Frame(f)),
    };
    let horizontal = !d
        .type_mask
        .intersects(M::POSITION_TARGET_TYPEMASK_X_IGNORE | M::POSITION_TARGET_TYPEMASK_Y_IGNORE);
    let alt = taker(d.type_mask)(M::POSITION_TARGET_TYPEMASK_Z_IGNORE, d.alt);
    if !horizontal && alt.is_none() {
        return Ok([None; 3]);
    }
    let origin = geo.origin.ok_or(Refused::NoOrigin)?;
    let down = match (alt, above_home) {
        (None, _) => None,
        (Some(a), false) => Some(origin.alt_amsl_m - a),
        (Some(a), true) => Some(origin.alt_amsl_m - a - geo.home_amsl_m.ok_or(Refused::NoHome)?),
    };
    let [n, e] = if horizontal {
        let p = GeoPoint::from_mavlink(d.lat_int, d.lon_int, 0);
        origin.ne_of(p.lat_deg, p.lon_deg).map(Some)
    } else {
        [None, None]
    };
    Ok([n, e, down])
}

/// The values given, others from `fallback`, as a vector.
pub fn filled(given: &[Option<f64>; 3], fallback: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        given[0].unwrap_or(fallback.x),
        given[1].unwrap_or(fallback.y),
        given[2].unwrap_or(fallback.z),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::SET_POSITION_TARGET_LOCAL_NED_DATA;

    fn msg(mask: PositionTargetTypemask, frame: MavFrame, sys: u8, comp: u8) -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 1234,
            target_system: sys,
            target_component: comp,
            coordinate_frame: frame,
            type_mask: mask,
            x: 1.0,
            y: -2.0,
            z: -3.0,
            vx: 0.5,
            vy: 0.0,
            vz: f32::NAN,
            afx: 0.1,
            afy: 0.2,
            afz: 0.3,
            yaw: 1.57,
            yaw_rate: 0.0,
        })
    }

    #[test]
    fn the_type_mask_and_nans_leave_values_out_as_px4_does() {
        use PositionTargetTypemask as M;
        // PX4's "position and velocity" mask (acceleration, yaw rate ignored).
        let mask = M::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        let sp = parse(
            &msg(mask, MavFrame::MAV_FRAME_LOCAL_NED, 1, 191),
            1,
            &GeoFrame::default(),
        )
        .unwrap()
        .unwrap();
        assert_eq!(sp.pos_ned_m, [Some(1.0), Some(-2.0), Some(-3.0)]);
        // vz is NaN: left out, as PX4 does.
        assert_eq!(sp.vel_ned_mps, [Some(0.5), Some(0.0), None]);
        assert_eq!(sp.acc_ned_mps2, [None, None, None]);
        assert!((sp.yaw_ned_rad.unwrap() - 1.57).abs() < 1e-6);
        assert_eq!(sp.yaw_rate_radps, None);
        assert_eq!(sp.time_boot_ms, 1234);
    }

    #[test]
    fn only_local_ned_setpoints_for_component_191_are_ours() {
        let all = PositionTargetTypemask::empty();
        assert!(parse(
            &msg(all, MavFrame::MAV_FRAME_LOCAL_NED, 1, 1),
            1,
            &GeoFrame::default()
        )
        .is_none());
        assert!(parse(
            &msg(all, MavFrame::MAV_FRAME_LOCAL_NED, 2, 191),
            1,
            &GeoFrame::default()
        )
        .is_none());
        assert!(parse(
            &msg(all, MavFrame::MAV_FRAME_LOCAL_NED, 0, 191),
            1,
            &GeoFrame::default()
        )
        .is_some());
        assert_eq!(
            parse(
                &msg(all, MavFrame::MAV_FRAME_BODY_FRD, 1, 191),
                1,
                &GeoFrame::default()
            ),
            Some(Err(Refused::Frame(MavFrame::MAV_FRAME_BODY_FRD)))
        );
        let none = PositionTargetTypemask::from_bits_truncate(0b0000_0001_1111_1111);
        assert_eq!(
            parse(
                &msg(none, MavFrame::MAV_FRAME_LOCAL_NED, 1, 191),
                1,
                &GeoFrame::default()
            ),
            Some(Err(Refused::Empty))
        );
    }

    fn global(frame: MavFrame, mask: PositionTargetTypemask, lat_int: i32, alt: f32) -> MavMessage {
        use mavlink::dialects::common::SET_POSITION_TARGET_GLOBAL_INT_DATA as D;
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(D {
            time_boot_ms: 7,
            target_system: 1,
            target_component: 191,
            coordinate_frame: frame,
            type_mask: mask,
            lat_int,
            lon_int: 85_455_940,
            alt,
            vx: 1.0,
            vy: -1.0,
            vz: 0.0,
            ..Default::default()
        })
    }

    /// Origin at Zurich, 488 m AMSL; home 2 m higher.
    fn zurich() -> GeoFrame {
        GeoFrame {
            origin: Some(GeoPoint::from_mavlink(473_977_420, 85_455_940, 488_000)),
            origin_reported: true,
            home_amsl_m: Some(490.0),
        }
    }

    #[test]
    #[allow(deprecated)] // the _INT frames: what MAVSDK sends
    fn a_global_setpoint_lands_in_the_local_frame_north_of_the_origin() {
        use PositionTargetTypemask as M;
        let pv = M::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        // 1e-4 degrees north (11.12 m), 495 m AMSL: 7 m above the origin.
        let m = global(MavFrame::MAV_FRAME_GLOBAL_INT, pv, 473_978_420, 495.0);
        let sp = parse(&m, 1, &zurich()).unwrap().unwrap();
        let [n, e, d] = sp.pos_ned_m.map(Option::unwrap);
        assert!((n - 11.119_49).abs() < 1e-3, "{n}");
        assert!(e.abs() < 1e-6, "{e}");
        assert!((d + 7.0).abs() < 1e-6, "{d}");
        assert_eq!(sp.vel_ned_mps, [Some(1.0), Some(-1.0), Some(0.0)]);
        assert_eq!(sp.time_boot_ms, 7);
        // The frame's current name says the same.
        let m = global(MavFrame::MAV_FRAME_GLOBAL, pv, 473_978_420, 495.0);
        assert_eq!(
            parse(&m, 1, &zurich()).unwrap().unwrap().pos_ned_m[0],
            Some(n)
        );
        // 5 m above home (490 m): 7 m above the origin, as above.
        let m = global(
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            pv,
            473_978_420,
            5.0,
        );
        let sp = parse(&m, 1, &zurich()).unwrap().unwrap();
        assert!((sp.pos_ned_m[2].unwrap() + 7.0).abs() < 1e-6);
        let m = global(
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            pv,
            473_978_420,
            3.0,
        );
        let sp = parse(&m, 1, &zurich()).unwrap().unwrap();
        assert!((sp.pos_ned_m[2].unwrap() + 5.0).abs() < 1e-6);
    }

    #[test]
    #[allow(deprecated)] // the _INT frames: what MAVSDK sends
    fn a_global_position_needs_the_origin_and_an_altitude_above_home_needs_home() {
        use PositionTargetTypemask as M;
        let all = M::empty();
        let m = global(MavFrame::MAV_FRAME_GLOBAL_INT, all, 473_978_420, 495.0);
        assert_eq!(
            parse(&m, 1, &GeoFrame::default()),
            Some(Err(Refused::NoOrigin))
        );
        let no_home = GeoFrame {
            home_amsl_m: None,
            ..zurich()
        };
        let m = global(
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            all,
            473_978_420,
            5.0,
        );
        assert_eq!(parse(&m, 1, &no_home), Some(Err(Refused::NoHome)));
        let m = global(
            MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
            all,
            473_978_420,
            5.0,
        );
        assert_eq!(
            parse(&m, 1, &zurich()),
            Some(Err(Refused::Frame(
                MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
            )))
        );
        // Velocity only: no origin needed.
        let vel = M::POSITION_TARGET_TYPEMASK_X_IGNORE
            | M::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        let m = global(MavFrame::MAV_FRAME_GLOBAL_INT, vel, 0, 0.0);
        let sp = parse(&m, 1, &GeoFrame::default()).unwrap().unwrap();
        assert_eq!(sp.pos_ned_m, [None; 3]);
        assert_eq!(sp.vel_ned_mps[0], Some(1.0));
        // Latitude without longitude is no horizontal position.
        let lat_only = M::POSITION_TARGET_TYPEMASK_Y_IGNORE;
        let m = global(MavFrame::MAV_FRAME_GLOBAL_INT, lat_only, 473_978_420, 495.0);
        let sp = parse(&m, 1, &zurich()).unwrap().unwrap();
        assert_eq!(&sp.pos_ned_m[..2], &[None, None]);
        assert!(sp.pos_ned_m[2].is_some());
    }
}
