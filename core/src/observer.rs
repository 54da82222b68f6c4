//! The high-gain observer (42) of the desired Euler angles, discretised
//! exactly (it is linear and gamma_d is held over a sample step):
//!
//!   delta pi1' = pi2,   delta pi2' = -lambda1 pi2 - pi1 + gamma_d
//!
//! with the estimates (45): gamma_d^ = pi1, omega_d^ = pi2 / delta (Euler
//! angle rates), omega_d^' = pi2' / delta. delta is a time scale in seconds.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Observer state for the three Euler angles (phi, theta, psi).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HighGainObserver {
    delta_s: f64,
    lambda1: f64,
    pi1: Vector3<f64>,
    pi2: Vector3<f64>,
    initialised: bool,
    /// Cached exact discretisation for one step length: (dt, [[a11,a12],[a21,a22]], [b1,b2]).
    #[serde(skip)]
    cache: Option<(f64, [[f64; 2]; 2], [f64; 2])>,
}

impl HighGainObserver {
    /// A new observer; `delta_s` > 0, `lambda1` > 0.
    pub fn new(delta_s: f64, lambda1: f64) -> Self {
        Self {
            delta_s,
            lambda1,
            pi1: Vector3::zeros(),
            pi2: Vector3::zeros(),
            initialised: false,
            cache: None,
        }
    }

    /// Exact discretisation of x' = A x + B u, A = [[0, 1], [-1, -lambda1]] / delta,
    /// B = [0, 1] / delta, over `dt` (zero-order hold on u), via the matrix
    /// exponential of the augmented matrix [[A, B], [0, 0]].
    pub fn discretise(delta_s: f64, lambda1: f64, dt: f64) -> ([[f64; 2]; 2], [f64; 2]) {
        let d = 1.0 / delta_s;
        let m = Matrix3::new(0.0, d, 0.0, -d, -lambda1 * d, d, 0.0, 0.0, 0.0) * dt;
        let e = m.exp();
        (
            [[e[(0, 0)], e[(0, 1)]], [e[(1, 0)], e[(1, 1)]]],
            [e[(0, 2)], e[(1, 2)]],
        )
    }

    /// Advance by `dt` seconds with the input gamma_d (rad) held over the step.
    /// The first call initialises pi1 = gamma_d, pi2 = 0 (no start transient).
    pub fn step(&mut self, gamma_d: &Vector3<f64>, dt: f64) {
        if !self.initialised || dt <= 0.0 {
            if !self.initialised {
                self.pi1 = *gamma_d;
                self.pi2 = Vector3::zeros();
                self.initialised = true;
            }
            return;
        }
        let (a, b) = match self.cache {
            Some((cdt, a, b)) if (cdt - dt).abs() <= 1e-12 * dt => (a, b),
            _ => {
                let (a, b) = Self::discretise(self.delta_s, self.lambda1, dt);
                self.cache = Some((dt, a, b));
                (a, b)
            }
        };
        for k in 0..3 {
            let (x1, x2) = (self.pi1[k], self.pi2[k]);
            self.pi1[k] = a[0][0] * x1 + a[0][1] * x2 + b[0] * gamma_d[k];
            self.pi2[k] = a[1][0] * x1 + a[1][1] * x2 + b[1] * gamma_d[k];
        }
    }

    /// gamma_d^ = pi1, rad.
    pub fn angles_rad(&self) -> Vector3<f64> {
        self.pi1
    }

    /// omega_d^ = pi2 / delta: Euler-angle rates, rad/s.
    pub fn euler_rates_radps(&self) -> Vector3<f64> {
        self.pi2 / self.delta_s
    }

    /// omega_d^' = pi2' / delta for the current input gamma_d, rad/s^2.
    pub fn euler_accel_radps2(&self, gamma_d: &Vector3<f64>) -> Vector3<f64> {
        (-self.lambda1 * self.pi2 - self.pi1 + gamma_d) / (self.delta_s * self.delta_s)
    }
}

/// Body angular rate (FLU) from the paper's x-y-z Euler angles and their
/// rates, for Omega = Rx(phi) Ry(theta) Rz(psi) and Omega' = Omega S(omega):
/// omega = (Ry Rz)^T [phi', 0, 0] + Rz^T [0, theta', 0] + [0, 0, psi'].
pub fn body_rates_from_euler_xyz(angles: &Vector3<f64>, rates: &Vector3<f64>) -> Vector3<f64> {
    let (sth, cth) = angles[1].sin_cos();
    let (sps, cps) = angles[2].sin_cos();
    let (dphi, dth, dpsi) = (rates[0], rates[1], rates[2]);
    // (Ry Rz)^T e1 = Rz^T Ry^T e1 = Rz^T [cth, 0, sth]
    //   Rz^T = [[cps, sps, 0], [-sps, cps, 0], [0, 0, 1]]
    Vector3::new(
        cps * cth * dphi + sps * dth,
        -sps * cth * dphi + cps * dth,
        sth * dphi + dpsi,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::q_from_euler_xyz;

    #[test]
    fn exact_discretisation_matches_fine_integration() {
        let (delta, l1, dt) = (0.05, 2.0, 0.02);
        let (a, b) = HighGainObserver::discretise(delta, l1, dt);
        // RK4 with 10000 sub-steps of the continuous system, u = 1, x0 = (0.3, -0.2).
        let f = |x: [f64; 2]| [x[1] / delta, (-l1 * x[1] - x[0] + 1.0) / delta];
        let mut x = [0.3, -0.2];
        let n = 10_000;
        let h = dt / n as f64;
        for _ in 0..n {
            let k1 = f(x);
            let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
            let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
            let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]]);
            for i in 0..2 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        let xd = [
            a[0][0] * 0.3 + a[0][1] * -0.2 + b[0],
            a[1][0] * 0.3 + a[1][1] * -0.2 + b[1],
        ];
        assert!((xd[0] - x[0]).abs() < 1e-12 && (xd[1] - x[1]).abs() < 1e-12);
        // Hand value for lambda1 = 2 (double pole at -1/delta = -20):
        // a11 = e^{-dt/d} (1 + dt/d) = e^{-0.4} 1.4.
        assert!((a[0][0] - (-0.4f64).exp() * 1.4).abs() < 1e-12);
    }

    #[test]
    fn ramp_rate_is_recovered() {
        // gamma_d = 0.5 t: after the transient, pi2/delta -> 0.5 (up to the
        // ripple of the zero-order-held staircase input, ~1%) and pi1 lags
        // by lambda1 delta 0.5 = 0.05 rad.
        let mut o = HighGainObserver::new(0.05, 2.0);
        let dt = 0.02;
        for k in 0..200 {
            let t = k as f64 * dt;
            o.step(&Vector3::new(0.5 * t, 0.0, -0.2 * t), dt);
        }
        let rates = o.euler_rates_radps();
        assert!((rates[0] - 0.5).abs() < 0.01, "{rates}");
        assert!((rates[2] + 0.2).abs() < 0.004);
        assert!(
            (rates[0] / rates[2] + 2.5).abs() < 1e-9,
            "linear in the input"
        );
        let t_last = 199.0 * dt;
        // Input held over the last step: the lag includes one step's hold.
        assert!((o.angles_rad()[0] - (0.5 * t_last - 0.05)).abs() < 0.02);
    }

    #[test]
    fn euler_rates_to_body_rates_matches_differentiated_rotation() {
        let ang = Vector3::new(0.2, -0.3, 0.7);
        let rates = Vector3::new(0.4, 0.1, -0.5);
        let h = 1e-6;
        let q0 = q_from_euler_xyz(ang[0], ang[1], ang[2]);
        let a1 = ang + rates * h;
        let q1 = q_from_euler_xyz(a1[0], a1[1], a1[2]);
        // Omega' = Omega S(w) -> w = log(q0^-1 q1) / h (body rates).
        let dq = q0.inverse() * q1;
        let w_num = dq.scaled_axis() / h;
        let w = body_rates_from_euler_xyz(&ang, &rates);
        assert!((w - w_num).norm() < 1e-5, "{w} vs {w_num}");
    }
}
