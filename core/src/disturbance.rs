//! External-force observer: estimates the force on the vehicle that the
//! thrust model does not explain (drag, wind, a mass error) so that (12) can
//! cancel it and the outer loop keeps the paper's error dynamics (10),
//! m v~' = u_c. Not in the paper; off by default (`config/paper.yaml`), on in
//! `config/realistic.yaml`.
//!
//! Per ENU axis, a second-order observer on the measured velocity:
//!   v^' = (F_known + d^) / m + 2 w (v - v^),   d^' = m w^2 (v - v^)
//! (double pole at -w), advanced one sample step at a time with the known
//! net force F_known = u_f Omega(q) e3 - m g e3 averaged over the step.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Observer state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DisturbanceObserver {
    /// Per ENU axis (east, north, up), rad/s.
    bandwidth_radps: Vector3<f64>,
    max_force_n: f64,
    v_hat_mps: Vector3<f64>,
    d_hat_n: Vector3<f64>,
    initialised: bool,
}

impl DisturbanceObserver {
    /// An observer with bandwidth `bandwidth_radps` and |d^| clamped at `max_force_n`.
    pub fn new(bandwidth_radps: f64, max_force_n: f64) -> Self {
        Self::per_axis(Vector3::repeat(bandwidth_radps), max_force_n)
    }

    /// An observer with a bandwidth per ENU axis.
    pub fn per_axis(bandwidth_radps: Vector3<f64>, max_force_n: f64) -> Self {
        Self {
            bandwidth_radps,
            max_force_n,
            v_hat_mps: Vector3::zeros(),
            d_hat_n: Vector3::zeros(),
            initialised: false,
        }
    }

    /// The current estimate d^, ENU, N.
    pub fn estimate_n(&self) -> Vector3<f64> {
        self.d_hat_n
    }

    /// Advance over a step of `dt_s` during which the known net force
    /// `f_known_n` (ENU, N, gravity included) acted, then correct with the
    /// velocity `v_meas_mps` measured at the end of the step.
    pub fn step(
        &mut self,
        v_meas_mps: &Vector3<f64>,
        f_known_n: &Vector3<f64>,
        mass_kg: f64,
        dt_s: f64,
    ) {
        if !self.initialised || dt_s.is_nan() || dt_s <= 0.0 || dt_s > 0.25 {
            self.v_hat_mps = *v_meas_mps;
            self.initialised = true;
            return;
        }
        // Keep the discrete loop stable at low sample rates.
        let wd = self.bandwidth_radps.map(|w| w.min(0.5 / dt_s));
        let pred = self.v_hat_mps + (f_known_n + self.d_hat_n) * (dt_s / mass_kg);
        let e = v_meas_mps - pred;
        self.v_hat_mps = pred + e.component_mul(&(2.0 * dt_s * wd));
        self.d_hat_n += e.component_mul(&wd.map(|w| mass_kg * w * w * dt_s));
        let n = self.d_hat_n.norm();
        if n > self.max_force_n {
            self.d_hat_n *= self.max_force_n / n;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_to_a_constant_force_and_rejects_noise_free_drift() {
        // Point mass with an unknown constant force (0.6, -0.3, 0.2) N.
        let (m, dt) = (1.121, 0.02);
        let d = Vector3::new(0.6, -0.3, 0.2);
        let f_known = Vector3::new(0.1, 0.0, -0.05);
        let mut v = Vector3::zeros();
        let mut o = DisturbanceObserver::new(5.0, 3.0);
        o.step(&v, &f_known, m, dt);
        for _ in 0..300 {
            v += (f_known + d) * (dt / m);
            o.step(&v, &f_known, m, dt);
        }
        assert!((o.estimate_n() - d).norm() < 1e-6, "{}", o.estimate_n());
    }

    #[test]
    fn a_faster_vertical_axis_takes_a_downdraft_in_a_tenth_of_the_time() {
        // A step of 1 N on every axis; bandwidth 2 rad/s horizontally and
        // 16 rad/s vertically. A double pole at -w reaches 1 - (1 + w t)
        // e^(-w t) of a step: after 0.3 s 95 % at 16 rad/s, 12 % at 2.
        let (m, dt) = (1.121, 0.01);
        let d = Vector3::new(1.0, 1.0, 1.0);
        let mut v = Vector3::zeros();
        let mut o = DisturbanceObserver::per_axis(Vector3::new(2.0, 2.0, 16.0), 8.0);
        o.step(&v, &Vector3::zeros(), m, dt);
        for _ in 0..30 {
            v += d * (dt / m);
            o.step(&v, &Vector3::zeros(), m, dt);
        }
        let e = o.estimate_n();
        assert!(
            (0.08..0.18).contains(&e.x) && (e.x - e.y).abs() < 1e-12,
            "{e}"
        );
        assert!((0.9..1.0).contains(&e.z), "{e}");
    }

    #[test]
    fn follows_linear_drag_and_clamps() {
        // Cruise at 1 m/s against linear drag 1.1 N/(m/s), the thrust
        // balancing it: the observer must report the drag force -1.1 N.
        let (m, dt, drag) = (1.0, 0.02, 1.1);
        let mut v = Vector3::new(1.0, 0.0, 0.0);
        let thrust = Vector3::new(1.1, 0.0, 0.0);
        let mut o = DisturbanceObserver::new(8.0, 3.0);
        o.step(&v, &thrust, m, dt);
        for _ in 0..200 {
            let d = -v * drag;
            v += (thrust + d) * (dt / m);
            o.step(&v, &thrust, m, dt);
        }
        assert!(
            (o.estimate_n() - Vector3::new(-1.1, 0.0, 0.0)).norm() < 1e-6,
            "{}",
            o.estimate_n()
        );
        let mut c = DisturbanceObserver::new(5.0, 0.5);
        let mut v = Vector3::zeros();
        c.step(&v, &Vector3::zeros(), 1.0, dt);
        for _ in 0..300 {
            v += Vector3::new(2.0, 0.0, 0.0) * dt;
            c.step(&v, &Vector3::zeros(), 1.0, dt);
        }
        assert!((c.estimate_n().norm() - 0.5).abs() < 1e-12);
    }
}
