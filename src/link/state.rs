//! Vehicle state from the autopilot's streams: ODOMETRY (pose, body-frame
//! velocity, rates, time) or LOCAL_POSITION_NED + ATTITUDE_QUATERNION joined
//! on their `time_boot_ms` (ArduPilot has no ODOMETRY; it stamps both with
//! the same time, measured on ArduCopter 4.7), HIGHRES_IMU (specific force)
//! and EXTENDED_SYS_STATE (landed state).
//!
//! PX4 sends ODOMETRY with `frame_id = LOCAL_NED` and `child_frame_id =
//! BODY_FRD`: the velocity is in the body frame and is rotated to NED here.

use mavlink::dialects::common::{
    MavFrame, MavLandedState, ATTITUDE_QUATERNION_DATA, EXTENDED_SYS_STATE_DATA, HIGHRES_IMU_DATA,
    LOCAL_POSITION_NED_DATA, ODOMETRY_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::state::VehicleState;

/// Where the states come from (`link.state_source`, decided per vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateSource {
    /// ODOMETRY (PX4).
    Odometry,
    /// LOCAL_POSITION_NED + ATTITUDE_QUATERNION with the same `time_boot_ms`.
    LocalPosition,
}

/// Why a message was not turned into a state.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdometryError {
    /// The pose is not in a local NED frame.
    #[error("ODOMETRY frame_id {0:?} is not LOCAL_NED")]
    PoseFrame(MavFrame),
    /// The velocity frame is neither body FRD nor local NED.
    #[error("ODOMETRY child_frame_id {0:?} is neither BODY_FRD nor LOCAL_NED")]
    VelocityFrame(MavFrame),
    /// The quaternion is NaN or far from unit length.
    #[error("attitude quaternion is not a unit quaternion (norm {0})")]
    Quaternion(f64),
}

/// A HIGHRES_IMU sample is used with an ODOMETRY when it is at most this old
/// (vehicle time).
const IMU_MAX_AGE_US: u64 = 50_000;

/// Combines the latest streams into [`VehicleState`].
#[derive(Debug, Clone, Default)]
pub struct StateAssembler {
    imu: Option<(u64, Vector3<f64>)>,
    landed: Option<MavLandedState>,
    /// The last LOCAL_POSITION_NED not yet joined: (time_boot_ms, p NED, v NED).
    position: Option<(u32, Vector3<f64>, Vector3<f64>)>,
    /// The last ATTITUDE_QUATERNION not yet joined: (time_boot_ms, q FRD->NED, omega FRD).
    attitude: Option<(u32, UnitQuaternion<f64>, Vector3<f64>)>,
}

/// A unit quaternion (w, x, y, z) from a message, or why not.
fn unit_quaternion(w: f32, x: f32, y: f32, z: f32) -> Result<UnitQuaternion<f64>, OdometryError> {
    let q = Quaternion::new(w as f64, x as f64, y as f64, z as f64);
    let norm = q.norm();
    if !norm.is_finite() || (norm - 1.0).abs() > 1e-2 {
        return Err(OdometryError::Quaternion(norm));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

impl StateAssembler {
    /// A fresh assembler.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores the latest specific force (body FRD, m/s^2).
    pub fn on_highres_imu(&mut self, m: &HIGHRES_IMU_DATA) {
        let f = Vector3::new(m.xacc as f64, m.yacc as f64, m.zacc as f64);
        if f.iter().all(|x| x.is_finite()) {
            self.imu = Some((m.time_usec, f));
        }
    }

    /// Stores the landed state.
    pub fn on_extended_sys_state(&mut self, m: &EXTENDED_SYS_STATE_DATA) {
        self.landed = Some(m.landed_state);
    }

    /// The last landed state reported, if any.
    pub fn landed_state(&self) -> Option<MavLandedState> {
        self.landed
    }

    /// True once the vehicle reports being in the air. A vehicle that never
    /// sends EXTENDED_SYS_STATE counts as airborne (`assume_airborne`).
    pub fn airborne(&self, assume_airborne: bool) -> bool {
        match self.landed {
            Some(MavLandedState::MAV_LANDED_STATE_IN_AIR)
            | Some(MavLandedState::MAV_LANDED_STATE_LANDING) => true,
            Some(_) => false,
            None => assume_airborne,
        }
    }

    /// Builds the state of one ODOMETRY. Range and NaN checks of the values
    /// are the failsafe's job; this only refuses frames it cannot interpret.
    pub fn on_odometry(
        &self,
        m: &ODOMETRY_DATA,
        assume_airborne: bool,
    ) -> Result<VehicleState, OdometryError> {
        if m.frame_id != MavFrame::MAV_FRAME_LOCAL_NED {
            return Err(OdometryError::PoseFrame(m.frame_id));
        }
        let q_ned_frd = unit_quaternion(m.q[0], m.q[1], m.q[2], m.q[3])?;
        let vel_child = Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64);
        let vel_ned_mps = match m.child_frame_id {
            // v_ned = R(q_ned_frd) v_frd: the quaternion is the FRD -> NED rotation.
            MavFrame::MAV_FRAME_BODY_FRD => q_ned_frd.transform_vector(&vel_child),
            MavFrame::MAV_FRAME_LOCAL_NED => vel_child,
            other => return Err(OdometryError::VelocityFrame(other)),
        };
        let specific_force_frd_mps2 = self.specific_force_at(m.time_usec);
        Ok(VehicleState {
            time_us: m.time_usec,
            pos_ned_m: Vector3::new(m.x as f64, m.y as f64, m.z as f64),
            vel_ned_mps,
            q_ned_frd,
            omega_frd_radps: Vector3::new(
                m.rollspeed as f64,
                m.pitchspeed as f64,
                m.yawspeed as f64,
            ),
            specific_force_frd_mps2,
            airborne: self.airborne(assume_airborne),
        })
    }

    /// The IMU sample for a state at `time_us`, if one is recent enough.
    fn specific_force_at(&self, time_us: u64) -> Option<Vector3<f64>> {
        self.imu
            .and_then(|(t, f)| (t.abs_diff(time_us) <= IMU_MAX_AGE_US).then_some(f))
    }

    /// A LOCAL_POSITION_NED; the state when its ATTITUDE_QUATERNION (same
    /// `time_boot_ms`) is already here.
    pub fn on_local_position_ned(
        &mut self,
        m: &LOCAL_POSITION_NED_DATA,
        assume_airborne: bool,
    ) -> Option<VehicleState> {
        let p = Vector3::new(m.x as f64, m.y as f64, m.z as f64);
        let v = Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64);
        self.position = Some((m.time_boot_ms, p, v));
        self.join(assume_airborne)
    }

    /// An ATTITUDE_QUATERNION; the state when its LOCAL_POSITION_NED (same
    /// `time_boot_ms`) is already here. An attitude that is not a unit
    /// quaternion is refused.
    pub fn on_attitude_quaternion(
        &mut self,
        m: &ATTITUDE_QUATERNION_DATA,
        assume_airborne: bool,
    ) -> Result<Option<VehicleState>, OdometryError> {
        let q = unit_quaternion(m.q1, m.q2, m.q3, m.q4)?;
        let w = Vector3::new(m.rollspeed as f64, m.pitchspeed as f64, m.yawspeed as f64);
        self.attitude = Some((m.time_boot_ms, q, w));
        Ok(self.join(assume_airborne))
    }

    /// One state per matching pair; each half is used once.
    fn join(&mut self, assume_airborne: bool) -> Option<VehicleState> {
        let ((tp, p, v), (ta, q, w)) = (self.position?, self.attitude?);
        if tp != ta {
            return None;
        }
        self.position = None;
        self.attitude = None;
        let time_us = tp as u64 * 1000;
        Some(VehicleState {
            time_us,
            pos_ned_m: p,
            vel_ned_mps: v,
            q_ned_frd: q,
            omega_frd_radps: w,
            specific_force_frd_mps2: self.specific_force_at(time_us),
            airborne: self.airborne(assume_airborne),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavEstimatorType, MavVtolState};

    fn odom(q: [f32; 4], v: [f32; 3], child: MavFrame) -> ODOMETRY_DATA {
        ODOMETRY_DATA {
            time_usec: 1_000_000,
            x: 1.0,
            y: 2.0,
            z: -3.0,
            q,
            vx: v[0],
            vy: v[1],
            vz: v[2],
            rollspeed: 0.1,
            pitchspeed: 0.2,
            yawspeed: 0.3,
            pose_covariance: [f32::NAN; 21],
            velocity_covariance: [f32::NAN; 21],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: child,
            reset_counter: 0,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_UNKNOWN,
            quality: 100,
        }
    }

    #[test]
    fn body_velocity_of_an_east_facing_vehicle_points_east() {
        // Yaw +90 deg (nose east): q = (cos 45, 0, 0, sin 45). Flying forward
        // at 2 m/s in FRD is 2 m/s east in NED. A sign flip anywhere fails this.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let a = StateAssembler::new();
        let s = a
            .on_odometry(
                &odom(
                    [h, 0.0, 0.0, h],
                    [2.0, 0.0, 0.0],
                    MavFrame::MAV_FRAME_BODY_FRD,
                ),
                true,
            )
            .unwrap();
        assert!(
            (s.vel_ned_mps - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-6,
            "{}",
            s.vel_ned_mps
        );
        // Body right (FRD +y) of an east-facing vehicle is south.
        let s = a
            .on_odometry(
                &odom(
                    [h, 0.0, 0.0, h],
                    [0.0, 1.0, 0.0],
                    MavFrame::MAV_FRAME_BODY_FRD,
                ),
                true,
            )
            .unwrap();
        assert!(
            (s.vel_ned_mps - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-6,
            "{}",
            s.vel_ned_mps
        );
        assert_eq!(s.pos_ned_m, Vector3::new(1.0, 2.0, -3.0));
        assert_eq!(s.time_us, 1_000_000);
    }

    #[test]
    fn nose_down_body_down_velocity_has_a_north_component() {
        // Pitch -30 deg (nose down): body z (down) tilts backwards, to -north.
        let q = UnitQuaternion::from_euler_angles(0.0, -30f64.to_radians(), 0.0);
        let qa = [q.w as f32, q.i as f32, q.j as f32, q.k as f32];
        let s = StateAssembler::new()
            .on_odometry(
                &odom(qa, [0.0, 0.0, 1.0], MavFrame::MAV_FRAME_BODY_FRD),
                true,
            )
            .unwrap();
        assert!((s.vel_ned_mps.x - (-0.5)).abs() < 1e-6, "{}", s.vel_ned_mps);
        assert!((s.vel_ned_mps.z - 30f64.to_radians().cos()).abs() < 1e-6);
    }

    #[test]
    fn ned_velocity_is_taken_as_is_and_bad_frames_refused() {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let a = StateAssembler::new();
        let s = a
            .on_odometry(
                &odom(
                    [h, 0.0, 0.0, h],
                    [2.0, 0.0, 0.0],
                    MavFrame::MAV_FRAME_LOCAL_NED,
                ),
                true,
            )
            .unwrap();
        assert_eq!(s.vel_ned_mps, Vector3::new(2.0, 0.0, 0.0));
        let mut m = odom([1.0, 0.0, 0.0, 0.0], [0.0; 3], MavFrame::MAV_FRAME_BODY_FRD);
        m.frame_id = MavFrame::MAV_FRAME_LOCAL_ENU;
        assert!(matches!(
            a.on_odometry(&m, true),
            Err(OdometryError::PoseFrame(_))
        ));
        let m = odom(
            [f32::NAN, 0.0, 0.0, 0.0],
            [0.0; 3],
            MavFrame::MAV_FRAME_BODY_FRD,
        );
        assert!(matches!(
            a.on_odometry(&m, true),
            Err(OdometryError::Quaternion(_))
        ));
    }

    #[test]
    fn imu_and_landed_state_join_the_odometry() {
        let mut a = StateAssembler::new();
        let o = odom([1.0, 0.0, 0.0, 0.0], [0.0; 3], MavFrame::MAV_FRAME_BODY_FRD);
        assert!(a
            .on_odometry(&o, false)
            .unwrap()
            .specific_force_frd_mps2
            .is_none());
        assert!(!a.on_odometry(&o, false).unwrap().airborne);
        a.on_highres_imu(&HIGHRES_IMU_DATA {
            time_usec: 990_000,
            zacc: -9.81,
            ..Default::default()
        });
        a.on_extended_sys_state(&EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
        });
        let s = a.on_odometry(&o, false).unwrap();
        assert_eq!(s.specific_force_frd_mps2.unwrap().z as f32, -9.81);
        assert!(s.airborne);
        // An IMU sample 200 ms older than the pose is not used.
        let mut late = o.clone();
        late.time_usec = 1_200_000;
        assert!(a
            .on_odometry(&late, false)
            .unwrap()
            .specific_force_frd_mps2
            .is_none());
    }

    fn position(t_ms: u32) -> LOCAL_POSITION_NED_DATA {
        LOCAL_POSITION_NED_DATA {
            time_boot_ms: t_ms,
            x: 1.0,
            y: -2.0,
            z: -3.0,
            vx: 0.5,
            vy: 0.25,
            vz: -0.125,
        }
    }

    fn attitude(t_ms: u32, q: [f32; 4]) -> ATTITUDE_QUATERNION_DATA {
        ATTITUDE_QUATERNION_DATA {
            time_boot_ms: t_ms,
            q1: q[0],
            q2: q[1],
            q3: q[2],
            q4: q[3],
            rollspeed: 0.1,
            pitchspeed: -0.2,
            yawspeed: 0.3,
            repr_offset_q: [0.0; 4],
        }
    }

    #[test]
    fn local_position_and_attitude_join_on_their_stamp_once() {
        let mut a = StateAssembler::new();
        // 90 degrees yaw: nose east. LOCAL_POSITION_NED's velocity is NED
        // already and must not be rotated (ODOMETRY's body FRD one is).
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let yaw90 = [h, 0.0, 0.0, h];
        assert!(a.on_local_position_ned(&position(1000), true).is_none());
        // An attitude of another cycle does not join.
        assert!(a
            .on_attitude_quaternion(&attitude(990, yaw90), true)
            .unwrap()
            .is_none());
        let s = a
            .on_attitude_quaternion(&attitude(1000, yaw90), true)
            .unwrap()
            .expect("joined");
        assert_eq!(s.time_us, 1_000_000);
        assert_eq!(s.pos_ned_m, Vector3::new(1.0, -2.0, -3.0));
        assert_eq!(s.vel_ned_mps, Vector3::new(0.5, 0.25, -0.125));
        assert!((s.q_ned_frd.euler_angles().2 - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(
            s.omega_frd_radps,
            Vector3::new(0.1, -0.2, 0.3).map(|x: f64| x as f32 as f64)
        );
        // Each half is used once: the same attitude again gives nothing.
        assert!(a
            .on_attitude_quaternion(&attitude(1000, yaw90), true)
            .unwrap()
            .is_none());
        // Attitude first, then position, works too.
        assert!(a
            .on_attitude_quaternion(&attitude(1010, yaw90), true)
            .unwrap()
            .is_none());
        assert_eq!(
            a.on_local_position_ned(&position(1010), true)
                .map(|s| s.time_us),
            Some(1_010_000)
        );
        // A non-unit quaternion is refused.
        assert!(a
            .on_attitude_quaternion(&attitude(1020, [2.0, 0.0, 0.0, 0.0]), true)
            .is_err());
    }
}
