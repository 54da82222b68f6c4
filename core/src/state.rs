//! The two values that cross the core's boundary: the vehicle state coming in
//! (NED/FRD, as MAVLink delivers it) and the attitude + thrust setpoint going
//! out (NED/FRD, as SET_ATTITUDE_TARGET carries it). The core converts to the
//! paper's z-up frame in `frames.rs`; nothing here is ENU.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// One decoded vehicle state sample. Time is part of the state: the core
/// never reads a clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Vehicle time since boot, microseconds (ODOMETRY.time_usec).
    pub time_us: u64,
    /// Position in the local NED frame, metres.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity in the local NED frame, m/s (the shell rotates ODOMETRY's
    /// body-frame velocity into NED).
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude: rotation FRD body -> NED.
    pub q_ned_frd: UnitQuaternion<f64>,
    /// Body angular rate in FRD, rad/s.
    pub omega_frd_radps: Vector3<f64>,
    /// Measured specific force (accelerometer) in FRD, m/s^2, if available.
    pub specific_force_frd_mps2: Option<Vector3<f64>>,
    /// True while the vehicle is in the air (EXTENDED_SYS_STATE landed_state
    /// IN_AIR). Learning data is recorded only while airborne.
    pub airborne: bool,
}

impl VehicleState {
    /// True when every number in the state is finite (a NaN must never reach
    /// the learner or the setpoint).
    pub fn is_finite(&self) -> bool {
        self.pos_ned_m.iter().all(|x| x.is_finite())
            && self.vel_ned_mps.iter().all(|x| x.is_finite())
            && self.q_ned_frd.coords.iter().all(|x| x.is_finite())
            && self.omega_frd_radps.iter().all(|x| x.is_finite())
            && self
                .specific_force_frd_mps2
                .map(|f| f.iter().all(|x| x.is_finite()))
                .unwrap_or(true)
    }
}

/// The command for the flight controller's attitude loop
/// (SET_ATTITUDE_TARGET with attitude, body rates and thrust all given).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AttitudeSetpoint {
    /// Vehicle time of the state this setpoint answers, milliseconds since
    /// boot (SET_ATTITUDE_TARGET.time_boot_ms; the lockstep SITL waits for it).
    pub time_boot_ms: u32,
    /// Desired attitude: rotation FRD body -> NED.
    pub q_ned_frd: UnitQuaternion<f64>,
    /// Body-rate feed-forward in FRD, rad/s.
    pub body_rates_frd_radps: Vector3<f64>,
    /// Normalised collective thrust, 0..1 (along body -z FRD).
    pub thrust_norm: f64,
}
