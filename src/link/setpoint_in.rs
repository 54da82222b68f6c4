//! The user's position setpoints as they arrive: SET_POSITION_TARGET_LOCAL_NED
//! addressed to the daemon (its system, component 191), read as PX4 reads
//! them (<https://docs.px4.io/main/en/flight_modes/offboard.html>): each
//! `type_mask` bit that is set, or a NaN, leaves that value out; position,
//! velocity, acceleration, yaw and yaw rate each used when given. Only the
//! local NED frame is flown (the frame the vehicle's state is in).

use mavlink::dialects::common::{MavFrame, MavMessage, PositionTargetTypemask};
use nalgebra::Vector3;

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
    /// A frame other than MAV_FRAME_LOCAL_NED.
    Frame(MavFrame),
    /// Nothing in it to fly (all of position, velocity and acceleration left out).
    Empty,
}

/// A SET_POSITION_TARGET_LOCAL_NED for us (system `our_sysid`, or 0, and
/// component 191): the setpoint, or why it is refused. `None`: not such a
/// message, or not for us.
pub fn parse(m: &MavMessage, our_sysid: u8) -> Option<Result<UserSetpoint, Refused>> {
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = m else {
        return None;
    };
    if !((d.target_system == our_sysid || d.target_system == 0)
        && d.target_component == COMPANION_COMPONENT_ID)
    {
        return None;
    }
    if d.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
        return Some(Err(Refused::Frame(d.coordinate_frame)));
    }
    let mask = d.type_mask;
    let take = |bit: PositionTargetTypemask, v: f32| -> Option<f64> {
        (!mask.contains(bit) && v.is_finite()).then_some(f64::from(v))
    };
    use PositionTargetTypemask as M;
    let sp = UserSetpoint {
        pos_ned_m: [
            take(M::POSITION_TARGET_TYPEMASK_X_IGNORE, d.x),
            take(M::POSITION_TARGET_TYPEMASK_Y_IGNORE, d.y),
            take(M::POSITION_TARGET_TYPEMASK_Z_IGNORE, d.z),
        ],
        vel_ned_mps: [
            take(M::POSITION_TARGET_TYPEMASK_VX_IGNORE, d.vx),
            take(M::POSITION_TARGET_TYPEMASK_VY_IGNORE, d.vy),
            take(M::POSITION_TARGET_TYPEMASK_VZ_IGNORE, d.vz),
        ],
        acc_ned_mps2: [
            take(M::POSITION_TARGET_TYPEMASK_AX_IGNORE, d.afx),
            take(M::POSITION_TARGET_TYPEMASK_AY_IGNORE, d.afy),
            take(M::POSITION_TARGET_TYPEMASK_AZ_IGNORE, d.afz),
        ],
        yaw_ned_rad: take(M::POSITION_TARGET_TYPEMASK_YAW_IGNORE, d.yaw),
        yaw_rate_radps: take(M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, d.yaw_rate),
        time_boot_ms: d.time_boot_ms,
    };
    let any = |a: &[Option<f64>; 3]| a.iter().any(Option::is_some);
    if !(any(&sp.pos_ned_m) || any(&sp.vel_ned_mps) || any(&sp.acc_ned_mps2)) {
        return Some(Err(Refused::Empty));
    }
    Some(Ok(sp))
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
        let sp = parse(&msg(mask, MavFrame::MAV_FRAME_LOCAL_NED, 1, 191), 1)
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
        assert!(parse(&msg(all, MavFrame::MAV_FRAME_LOCAL_NED, 1, 1), 1).is_none());
        assert!(parse(&msg(all, MavFrame::MAV_FRAME_LOCAL_NED, 2, 191), 1).is_none());
        assert!(parse(&msg(all, MavFrame::MAV_FRAME_LOCAL_NED, 0, 191), 1).is_some());
        assert_eq!(
            parse(&msg(all, MavFrame::MAV_FRAME_BODY_FRD, 1, 191), 1),
            Some(Err(Refused::Frame(MavFrame::MAV_FRAME_BODY_FRD)))
        );
        let none = PositionTargetTypemask::from_bits_truncate(0b0000_0001_1111_1111);
        assert_eq!(
            parse(&msg(none, MavFrame::MAV_FRAME_LOCAL_NED, 1, 191), 1),
            Some(Err(Refused::Empty))
        );
    }
}
