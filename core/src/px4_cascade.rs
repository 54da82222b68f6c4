//! A PX4-default-gains position controller (mc_pos_control): position P to
//! a velocity setpoint, velocity PID to an acceleration setpoint, used by
//! `compare` as the baseline a PX4 user flies today. The acceleration
//! setpoint becomes the virtual control u_c = m a_sp, and the same
//! (12)-(13) turn it into thrust and attitude (PX4 normalises the same
//! vector by the hover thrust).

use nalgebra::Vector3;

use crate::reference::RefSample;

/// Gains in PX4 parameter names (defaults of PX4 v1.14+).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Px4Gains {
    /// MPC_XY_P, 1/s.
    pub xy_p: f64,
    /// MPC_XY_VEL_P_ACC, 1/s.
    pub xy_vel_p: f64,
    /// MPC_XY_VEL_I_ACC, 1/s^2.
    pub xy_vel_i: f64,
    /// MPC_XY_VEL_D_ACC, dimensionless.
    pub xy_vel_d: f64,
    /// MPC_Z_P, 1/s.
    pub z_p: f64,
    /// MPC_Z_VEL_P_ACC, 1/s.
    pub z_vel_p: f64,
    /// MPC_Z_VEL_I_ACC, 1/s^2.
    pub z_vel_i: f64,
    /// MPC_Z_VEL_D_ACC, dimensionless.
    pub z_vel_d: f64,
}

impl Default for Px4Gains {
    fn default() -> Self {
        Self {
            xy_p: 0.95,
            xy_vel_p: 1.8,
            xy_vel_i: 0.4,
            xy_vel_d: 0.2,
            z_p: 1.0,
            z_vel_p: 4.0,
            z_vel_i: 2.0,
            z_vel_d: 0.0,
        }
    }
}

/// The cascade's state: velocity-error integral and the filtered velocity
/// derivative (PX4 differentiates the velocity estimate, not the error).
#[derive(Debug, Clone, Default)]
pub struct Px4Cascade {
    gains: Px4Gains,
    integral: Vector3<f64>,
    prev_vel: Option<Vector3<f64>>,
    vel_dot: Vector3<f64>,
}

impl Px4Cascade {
    /// A cascade with the given gains.
    pub fn new(gains: Px4Gains) -> Self {
        Self {
            gains,
            ..Default::default()
        }
    }

    /// Acceleration setpoint (ENU, m/s^2) for error state xi and reference r.
    pub fn accel_setpoint(&mut self, xi: &[f64; 6], r: &RefSample, dt_s: f64) -> Vector3<f64> {
        let g = &self.gains;
        let kp = Vector3::new(g.xy_p, g.xy_p, g.z_p);
        let kvp = Vector3::new(g.xy_vel_p, g.xy_vel_p, g.z_vel_p);
        let kvi = Vector3::new(g.xy_vel_i, g.xy_vel_i, g.z_vel_i);
        let kvd = Vector3::new(g.xy_vel_d, g.xy_vel_d, g.z_vel_d);
        let p_err = -Vector3::new(xi[0], xi[1], xi[2]);
        let vel = r.vel_enu_mps + Vector3::new(xi[3], xi[4], xi[5]);
        let vel_sp = r.vel_enu_mps + kp.component_mul(&p_err);
        let v_err = vel_sp - vel;
        if dt_s > 0.0 {
            if let Some(pv) = self.prev_vel {
                // First-order low-pass (tau 20 ms) on the velocity difference.
                let raw = (vel - pv) / dt_s;
                let a = dt_s / (dt_s + 0.02);
                self.vel_dot += (raw - self.vel_dot) * a;
            }
            self.integral += v_err * dt_s;
        }
        self.prev_vel = Some(vel);
        r.acc_enu_mps2 + kvp.component_mul(&v_err) + kvi.component_mul(&self.integral)
            - kvd.component_mul(&self.vel_dot)
    }

    /// The virtual control u_c = m (a_sp - p_d''), N: (12) adds m p_d'' back.
    pub fn control(
        &mut self,
        xi: &[f64; 6],
        r: &RefSample,
        dt_s: f64,
        mass_kg: f64,
    ) -> Vector3<f64> {
        (self.accel_setpoint(xi, r, dt_s) - r.acc_enu_mps2) * mass_kg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cascade_hand_values() {
        let mut c = Px4Cascade::new(Px4Gains::default());
        let r = RefSample {
            pos_enu_m: Vector3::zeros(),
            vel_enu_mps: Vector3::zeros(),
            acc_enu_mps2: Vector3::zeros(),
        };
        // 1 m east of the setpoint, at rest: vel_sp = -0.95, a = 1.8 * -0.95.
        let a = c.accel_setpoint(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &r, 0.0);
        assert!((a.x + 1.71).abs() < 1e-12 && a.y == 0.0);
        // 1 m above: z uses MPC_Z_P 1.0 and MPC_Z_VEL_P_ACC 4.0.
        let a = c.accel_setpoint(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], &r, 0.0);
        assert!((a.z + 4.0).abs() < 1e-12);
        // The integral acts: after 1 s of constant velocity error 1 m/s on z, +2.
        let mut c = Px4Cascade::new(Px4Gains::default());
        for _ in 0..50 {
            c.accel_setpoint(&[0.0, 0.0, 0.0, 0.0, 0.0, -1.0], &r, 0.02);
        }
        let a = c.accel_setpoint(&[0.0, 0.0, 0.0, 0.0, 0.0, -1.0], &r, 0.0);
        assert!((a.z - (4.0 + 2.0 * 1.0)).abs() < 1e-9, "{}", a.z);
    }
}
