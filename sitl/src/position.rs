//! The SITL's own simple position controller, used by the hold, take-off and
//! land modes and by the offboard-loss failsafe. A cascaded P (position) ->
//! PI (velocity) loop producing an attitude + thrust target for the inner
//! loop, with the thrust anchored at MPC_THR_HOVER as PX4 does.

use crate::scenario::PositionControlConfig;
use crate::sim::{AttitudeTarget, Measurement};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// What to track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSetpoint {
    /// Target position, NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// When `Some(v)`, track vertical speed `v` (m/s, + down) instead of the
    /// vertical position (landing).
    pub descend_mps: Option<f64>,
    /// Per NED axis: track `pos_ned_m` (else only the velocity feed-forward).
    pub track_pos: [bool; 3],
    /// Velocity feed-forward (offboard velocity setpoints), NED, m/s.
    pub vel_ff_ned_mps: [f64; 3],
    /// Heading rate, rad/s (offboard yaw-rate setpoints; integrated into `yaw_rad`).
    pub yaw_rate_radps: f64,
}

impl PositionSetpoint {
    /// Hold `pos_ned_m` at heading `yaw_rad`.
    pub fn hold(pos_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        PositionSetpoint {
            pos_ned_m,
            yaw_rad,
            descend_mps: None,
            track_pos: [true; 3],
            vel_ff_ned_mps: [0.0; 3],
            yaw_rate_radps: 0.0,
        }
    }
}

/// Controller memory (the velocity integrators).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PositionController {
    vel_z_integral_mps: f64,
    vel_xy_integral_mps: [f64; 2],
}

impl PositionController {
    /// Forget the integrator (on disarm).
    pub fn reset(&mut self) {
        self.vel_z_integral_mps = 0.0;
        self.vel_xy_integral_mps = [0.0; 2];
    }

    /// One control update over `dt_s`, from the vehicle's own (true) state.
    /// `thrust_norm_of(r)` is the normalised command for `r` times hover thrust.
    pub fn update(
        &mut self,
        cfg: &PositionControlConfig,
        thrust_norm_of: &dyn Fn(f64) -> f64,
        gravity_mps2: f64,
        state: &Measurement,
        sp: &PositionSetpoint,
        dt_s: f64,
    ) -> AttitudeTarget {
        let p = Vector3::from(state.pos_ned_m);
        let v = Vector3::from(state.vel_ned_mps);
        let e = sp.pos_ned_m - p;
        let mut v_sp = e * cfg.pos_gain_per_s;
        for i in 0..3 {
            if !sp.track_pos[i] {
                v_sp[i] = 0.0;
            }
            v_sp[i] += sp.vel_ff_ned_mps[i];
        }
        let xy = v_sp.xy().norm();
        if xy > cfg.max_speed_xy_mps {
            let s = cfg.max_speed_xy_mps / xy;
            v_sp.x *= s;
            v_sp.y *= s;
        }
        v_sp.z = match sp.descend_mps {
            Some(rate) => rate,
            None => v_sp.z.clamp(-cfg.max_climb_mps, cfg.max_descent_mps),
        };
        let e_v = v_sp - v;
        let limit = 0.5 * gravity_mps2 / cfg.vel_z_integral_per_s2.max(1e-9);
        self.vel_z_integral_mps = (self.vel_z_integral_mps + e_v.z * dt_s).clamp(-limit, limit);
        let mut a = e_v * cfg.vel_gain_per_s;
        a.z += self.vel_z_integral_mps * cfg.vel_z_integral_per_s2;
        if cfg.vel_xy_integral_per_s2 > 0.0 {
            let lim = 0.3 * gravity_mps2 / cfg.vel_xy_integral_per_s2;
            for i in 0..2 {
                let v = &mut self.vel_xy_integral_mps[i];
                *v = (*v + e_v[i] * dt_s).clamp(-lim, lim);
                a[i] += *v * cfg.vel_xy_integral_per_s2;
            }
        }
        // Specific thrust wanted (NED, pointing up): a - g e3. Keep it upward and
        // within the tilt limit.
        let mut f = a - Vector3::new(0.0, 0.0, gravity_mps2);
        f.z = f.z.min(-0.1 * gravity_mps2);
        let max_xy = -f.z * cfg.max_tilt_rad.tan();
        let fxy = f.xy().norm();
        if fxy > max_xy {
            f.x *= max_xy / fxy;
            f.y *= max_xy / fxy;
        }
        let thrust_norm = thrust_norm_of(f.norm() / gravity_mps2).clamp(0.0, 1.0);
        let q = attitude_for_thrust(&f, sp.yaw_rad);
        AttitudeTarget {
            q_ned_frd: [q.w, q.i, q.j, q.k],
            body_rates_frd_radps: None,
            thrust_norm,
        }
    }
}

/// The attitude whose body -z axis points along `f_ned` with heading `yaw_rad`.
pub fn attitude_for_thrust(f_ned: &Vector3<f64>, yaw_rad: f64) -> UnitQuaternion<f64> {
    let b3 = -f_ned.normalize();
    let heading = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
    let b2 = b3.cross(&heading).normalize();
    let b1 = b2.cross(&b3);
    let r = Matrix3::from_columns(&[b1, b2, b3]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attitude_for_thrust_tilts_toward_the_force() {
        // force up and north: nose down (negative pitch)
        let q = attitude_for_thrust(&Vector3::new(1.0, 0.0, -9.8), 0.0);
        let (r, p, y) = q.euler_angles();
        assert!(r.abs() < 1e-12 && y.abs() < 1e-12);
        assert!((p + (1.0f64 / 9.8).atan()).abs() < 1e-12, "pitch {p}");
        // force up and east: right roll
        let q = attitude_for_thrust(&Vector3::new(0.0, 1.0, -9.8), 0.5);
        let thrust_dir = q * Vector3::new(0.0, 0.0, -1.0);
        assert!((thrust_dir - Vector3::new(0.0, 1.0, -9.8).normalize()).norm() < 1e-12);
        assert!((q.euler_angles().2 - 0.5).abs() < 1e-2);
    }
}
