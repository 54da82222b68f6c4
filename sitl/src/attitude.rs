//! The vehicle's inner loop: the paper's quaternion attitude controller
//! (46)-(51), after Naldi et al. (2017). On a real vehicle this is the flight
//! controller's job; here it tracks the SET_ATTITUDE_TARGET attitude.
//!
//! ```text
//! q~   = q_d^-1 ⊗ q                          (46)
//! ω̄_d  = Ω(q~)^T ω_d,   ω~ = ω - ω̄_d         (47)
//! u_τ  = -kp ε~ - kd ω~ - S(J ω̄_d) ω̄_d - J Ω(q~)^T dω_d/dt   (51)
//! ```
//!
//! `ω_d` is the body-rate feed-forward of the target (zero when the type mask
//! ignores it); MAVLink carries no `dω_d/dt`, so that term is zero. The error
//! quaternion is taken on the short way round (η~ >= 0), so the vehicle never
//! turns the long way to an equivalent attitude.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Gains and inertia of the controller.
#[derive(Debug, Clone)]
pub struct AttitudeController {
    pub kp: f64,
    pub kd: f64,
    pub inertia_kgm2: Matrix3<f64>,
}

impl AttitudeController {
    /// Body torque, FRD, N m, that drives attitude `q` (FRD -> NED) with body
    /// rates `omega` toward `q_d` with body-rate feed-forward `omega_d`.
    pub fn torque_frd_nm(
        &self,
        q: &UnitQuaternion<f64>,
        omega_frd_radps: &Vector3<f64>,
        q_d: &UnitQuaternion<f64>,
        omega_d_frd_radps: &Vector3<f64>,
    ) -> Vector3<f64> {
        // (46)
        let mut q_err = q_d.inverse() * q;
        if q_err.w < 0.0 {
            q_err = UnitQuaternion::new_unchecked(-q_err.into_inner());
        }
        let eps = q_err.imag();
        // (47): desired rate expressed in the current body frame
        let omega_bar_d = q_err.inverse() * omega_d_frd_radps;
        let omega_err = omega_frd_radps - omega_bar_d;
        // (51) with dω_d/dt = 0; -S(Jω̄)ω̄ = -(Jω̄) × ω̄ cancels the gyroscopic term
        let j_omega_bar = self.inertia_kgm2 * omega_bar_d;
        -eps * self.kp - omega_err * self.kd - j_omega_bar.cross(&omega_bar_d)
    }

    /// Small-angle closed-loop poles of one axis with inertia `j`:
    /// `j θ'' = -kp θ/2 - kd θ'` (ε ≈ θ/2), roots of `s^2 + (kd/j) s + kp/(2j)`.
    /// Returns the slowest decay rate, 1/s (real part magnitude).
    pub fn slowest_decay_rate(&self, j: f64) -> f64 {
        let a = self.kd / j;
        let b = self.kp / (2.0 * j);
        let disc = a * a - 4.0 * b;
        if disc >= 0.0 {
            (a - disc.sqrt()) / 2.0
        } else {
            a / 2.0
        }
    }
}
