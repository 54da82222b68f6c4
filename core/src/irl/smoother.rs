//! Offline (non-causal) smoothing of the stored error state before the
//! regression. White sensor noise of a centimetre on p~ is as large as the
//! motion the probing excites, and products of noisy samples bias a least-
//! squares fit. A Rauch-Tung-Striebel smoother per axis on [p~, v~, b] with
//! the credited control as input (v~' = u/m + b, b a random-walk residual
//! acceleration) recovers the trajectory; it runs inside the solve, off the
//! control path, on a copy of the samples.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::buffer::Sample;

/// Smoother noise model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SmootherParams {
    /// Position measurement noise (1 sigma), m.
    pub position_noise_m: f64,
    /// Velocity measurement noise (1 sigma), m/s.
    pub velocity_noise_mps: f64,
    /// Spectral density of the residual acceleration's rate, (m/s^3)^2 s.
    pub residual_accel_psd: f64,
}

/// Smooth p~ and v~ of every axis in place. Segments split at
/// non-contiguous samples are smoothed independently.
pub fn smooth(samples: &mut [Sample], prm: &SmootherParams) {
    let mut start = 0;
    for k in 1..=samples.len() {
        if k == samples.len() || !samples[k].contiguous {
            if k - start >= 3 {
                for axis in 0..3 {
                    smooth_axis(&mut samples[start..k], axis, prm);
                }
            }
            start = k;
        }
    }
}

fn smooth_axis(s: &mut [Sample], axis: usize, prm: &SmootherParams) {
    let n = s.len();
    let h_obs = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    let r = Matrix2::new(
        prm.position_noise_m.powi(2),
        0.0,
        0.0,
        prm.velocity_noise_mps.powi(2),
    );
    let q = prm.residual_accel_psd;
    let mut xf = Vec::with_capacity(n);
    let mut pf = Vec::with_capacity(n);
    let mut xp = Vec::with_capacity(n);
    let mut pp = Vec::with_capacity(n);
    let mut fs = Vec::with_capacity(n);
    let z0 = Vector2::new(s[0].xi[axis], s[0].xi[3 + axis]);
    let mut x = Vector3::new(z0[0], z0[1], 0.0);
    let mut p = Matrix3::from_diagonal(&Vector3::new(r[(0, 0)], r[(1, 1)], 1.0));
    xp.push(x);
    pp.push(p);
    fs.push(Matrix3::identity());
    for k in 0..n {
        if k > 0 {
            let h = s[k].t_s - s[k - 1].t_s;
            let f = Matrix3::new(1.0, h, 0.5 * h * h, 0.0, 1.0, h, 0.0, 0.0, 1.0);
            // Input: the credited control over the step (trapezoid of the
            // one-sided values), as an acceleration.
            let a = 0.5
                * (s[k - 1].u_right_n[axis] / s[k - 1].mass_kg
                    + s[k].u_left_n[axis] / s[k].mass_kg);
            let g = Vector3::new(0.5 * h * h, h, 0.0);
            let (h2, h3, h4, h5) = (h * h, h * h * h, h.powi(4), h.powi(5));
            let qd = Matrix3::new(
                h5 / 20.0,
                h4 / 8.0,
                h3 / 6.0,
                h4 / 8.0,
                h3 / 3.0,
                h2 / 2.0,
                h3 / 6.0,
                h2 / 2.0,
                h,
            ) * q;
            x = f * x + g * a;
            p = f * p * f.transpose() + qd;
            xp.push(x);
            pp.push(p);
            fs.push(f);
        }
        let z = Vector2::new(s[k].xi[axis], s[k].xi[3 + axis]);
        let sm = h_obs * p * h_obs.transpose() + r;
        let gain = p * h_obs.transpose() * sm.try_inverse().unwrap_or_else(Matrix2::zeros);
        x += gain * (z - h_obs * x);
        p = (Matrix3::identity() - gain * h_obs) * p;
        xf.push(x);
        pf.push(p);
    }
    // Rauch-Tung-Striebel backward pass.
    let mut xs = xf[n - 1];
    s[n - 1].xi[axis] = xs[0];
    s[n - 1].xi[3 + axis] = xs[1];
    for k in (0..n - 1).rev() {
        let f = fs[k + 1];
        let c = pf[k] * f.transpose() * pp[k + 1].try_inverse().unwrap_or_else(Matrix3::zeros);
        xs = xf[k] + c * (xs - xp[k + 1]);
        s[k].xi[axis] = xs[0];
        s[k].xi[3 + axis] = xs[1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn smoothing_removes_most_white_noise_from_a_known_input_trajectory() {
        let (m, h) = (1.0, 0.02);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut gauss = move |s: f64| -> f64 {
            // Box-Muller
            let u1: f64 = rng.random::<f64>().max(1e-300);
            let u2: f64 = rng.random();
            s * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        };
        let (mut p, mut v) = (0.0, 0.0);
        let mut truth = Vec::new();
        let mut samples = Vec::new();
        for k in 0..500 {
            let t = k as f64 * h;
            let u = 0.3 * (3.0 * t).sin() + 0.1;
            truth.push((p, v));
            let mut xi = [0.0; 6];
            xi[0] = p + gauss(0.01);
            xi[3] = v + gauss(0.02);
            samples.push(Sample {
                t_s: t,
                xi,
                u_left_n: [u, 0.0, 0.0],
                u_right_n: [u, 0.0, 0.0],
                du_left_nps: [0.0; 3],
                du_right_nps: [0.0; 3],
                mass_kg: m,
                contiguous: k > 0,
            });
            // Constant unmodelled force 0.05 N: the residual state absorbs it.
            let a = (u + 0.05) / m;
            p += v * h + 0.5 * a * h * h;
            v += a * h;
        }
        let raw: f64 = samples
            .iter()
            .zip(&truth)
            .map(|(s, t)| (s.xi[0] - t.0).powi(2))
            .sum::<f64>()
            / 500.0;
        smooth(
            &mut samples,
            &SmootherParams {
                position_noise_m: 0.01,
                velocity_noise_mps: 0.02,
                residual_accel_psd: 0.1,
            },
        );
        let sm: f64 = samples
            .iter()
            .zip(&truth)
            .map(|(s, t)| (s.xi[0] - t.0).powi(2))
            .sum::<f64>()
            / 500.0;
        let smv: f64 = samples
            .iter()
            .zip(&truth)
            .map(|(s, t)| (s.xi[3] - t.1).powi(2))
            .sum::<f64>()
            / 500.0;
        assert!(
            sm.sqrt() < 0.3 * raw.sqrt(),
            "{} vs {}",
            sm.sqrt(),
            raw.sqrt()
        );
        assert!(smv.sqrt() < 0.005, "{}", smv.sqrt());
    }
}
