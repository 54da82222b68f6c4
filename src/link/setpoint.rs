//! SET_ATTITUDE_TARGET from the core's setpoint: q FRD->NED (w, x, y, z),
//! body-rate feed-forward in FRD, normalised collective thrust, stamped with
//! the time of the state it answers.

use mavlink::dialects::common::{AttitudeTargetTypemask, MavMessage, SET_ATTITUDE_TARGET_DATA};

use crate::state::AttitudeSetpoint;

/// Encodes a setpoint for the vehicle `target` (sysid, compid); `type_mask`
/// says which body rates the autopilot is to use
/// (`Autopilot::type_mask`).
pub fn set_attitude_target(
    sp: &AttitudeSetpoint,
    type_mask: AttitudeTargetTypemask,
    target: (u8, u8),
) -> MavMessage {
    let q = sp.q_ned_frd.quaternion();
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: sp.time_boot_ms,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        body_roll_rate: sp.body_rates_frd_radps.x as f32,
        body_pitch_rate: sp.body_rates_frd_radps.y as f32,
        body_yaw_rate: sp.body_rates_frd_radps.z as f32,
        thrust: sp.thrust_norm.clamp(0.0, 1.0) as f32,
        target_system: target.0,
        target_component: target.1,
        type_mask,
        thrust_body: [0.0; 3],
    })
}

/// A level, yaw-holding hover setpoint: what the daemon streams before the
/// vehicle is in offboard (PX4 needs the stream to accept OFFBOARD and
/// ignores its content outside it).
pub fn hold_setpoint(time_boot_ms: u32, yaw_rad: f64, hover_thrust_norm: f64) -> AttitudeSetpoint {
    AttitudeSetpoint {
        time_boot_ms,
        q_ned_frd: nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
        body_rates_frd_radps: nalgebra::Vector3::zeros(),
        thrust_norm: hover_thrust_norm,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn encodes_wxyz_rates_and_stamp() {
        // 10 degrees nose-down pitch about body y, FRD -> NED.
        let q = UnitQuaternion::from_euler_angles(0.0, -10f64.to_radians(), 0.0);
        let sp = AttitudeSetpoint {
            time_boot_ms: 123_456,
            q_ned_frd: q,
            body_rates_frd_radps: Vector3::new(0.1, -0.2, 0.3),
            thrust_norm: 0.6,
        };
        let MavMessage::SET_ATTITUDE_TARGET(m) =
            set_attitude_target(&sp, AttitudeTargetTypemask::empty(), (1, 1))
        else {
            panic!()
        };
        assert_eq!(m.time_boot_ms, 123_456);
        let half = (-5f64).to_radians();
        assert!((m.q[0] as f64 - half.cos()).abs() < 1e-6);
        assert!(m.q[1].abs() < 1e-7 && m.q[3].abs() < 1e-7);
        assert!(
            (m.q[2] as f64 - half.sin()).abs() < 1e-6,
            "pitch lives in q.y"
        );
        assert_eq!(
            [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate],
            [0.1, -0.2, 0.3]
        );
        assert_eq!(m.thrust, 0.6);
        assert!(
            m.type_mask.is_empty(),
            "attitude, rates and thrust all used"
        );
    }

    #[test]
    fn hold_setpoint_is_level_with_the_given_yaw() {
        let sp = hold_setpoint(5, 1.0, 0.4);
        let (r, p, y) = sp.q_ned_frd.euler_angles();
        assert!(r.abs() < 1e-12 && p.abs() < 1e-12 && (y - 1.0).abs() < 1e-12);
        assert_eq!(sp.thrust_norm, 0.4);
    }
}
