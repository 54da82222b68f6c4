//! Dryden turbulence, MIL-F-8785C low-altitude form (as MATLAB's Dryden Wind
//! Turbulence Model block has it for "MIL-F-8785C", and MIL-HDBK-1797 with
//! its `2 L_v = L_u`, `2 L_w = h` written out).
//!
//! Three independent components of the air velocity in the wind axes:
//! `u` along the mean wind (horizontal), `v` across it (horizontal, to its
//! right), `w` vertical (positive down). Spectra in the temporal frequency
//! `omega` (rad/s) for a vehicle moving at `V` through a frozen field:
//!
//! ```text
//! H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
//! H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2
//! H_w(s) = sigma_w sqrt(L_w / (pi V)) (1 + sqrt(3) (L_w / V) s) / (1 + (L_w / V) s)^2
//! ```
//!
//! so that `Phi_u = sigma_u^2 (2 L_u / pi V) / (1 + x^2)` and
//! `Phi_{v,w} = sigma^2 (L / pi V) (1 + 3 x^2) / (1 + x^2)^2`, `x = L omega / V`,
//! each integrating to `sigma^2` over `omega` in 0..inf; autocorrelations
//! `R_u(tau) = sigma_u^2 e^{-V tau / L_u}` and
//! `R_{v,w}(tau) = sigma^2 (1 - V tau / (2 L)) e^{-V tau / L}`.
//!
//! Intensities and scale lengths from the height above ground `h` and the
//! wind speed at 20 ft (6.096 m) `W20`, in feet as the standard writes them
//! (h in ft, L in ft, sigma in any speed unit):
//!
//! ```text
//! sigma_w = 0.1 W20
//! sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
//! L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2
//! ```
//!
//! with `h` clamped to `[floor, 1000 ft]` (the low-altitude form holds from
//! 10 ft to 1000 ft; near the ground a hovering drone would otherwise have
//! scale lengths going to zero, above 1000 ft the medium-altitude model
//! would take over and is not built: the 1000 ft values are held).
//!
//! Discretisation: each shaping filter is realised with a unit-variance
//! state and sampled exactly (the zero-order-hold-free exact discretisation
//! of a linear SDE: `x_{k+1} = Phi x_k + q_k`, `q_k ~ N(0, Q)`,
//! `Q = P - Phi P Phi^T` with `P` the stationary covariance), so the
//! sequence has the continuous process's statistics at the sample times for
//! any step; the state starts drawn from `P` (no warm-up transient). A
//! change of `V` or `L` changes the time scale, never the variance.

use rand::Rng;
use rand_distr::StandardNormal;

/// One foot, m.
pub const FOOT_M: f64 = 0.3048;
/// The standard's reference height for the wind speed, 20 ft in m.
pub const REFERENCE_HEIGHT_M: f64 = 20.0 * FOOT_M;
/// Lowest height the low-altitude form is written for, 10 ft in m (the
/// default floor).
pub const LOW_ALTITUDE_MIN_M: f64 = 10.0 * FOOT_M;
/// Highest height of the low-altitude form, 1000 ft in m.
pub const LOW_ALTITUDE_MAX_M: f64 = 1000.0 * FOOT_M;
/// One knot, m/s.
pub const KNOT_MPS: f64 = 1852.0 / 3600.0;

/// Intensities and scale lengths at one height, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrydenParams {
    /// Standard deviations of u, v, w, m/s.
    pub sigma_mps: [f64; 3],
    /// Scale lengths of u, v, w, m.
    pub length_m: [f64; 3],
}

/// MIL-F-8785C low-altitude intensities and scale lengths for a wind of
/// `wind_at_6m_mps` at 20 ft and a height `height_m` above ground (clamped
/// to `[floor_m, 1000 ft]`).
pub fn low_altitude(wind_at_6m_mps: f64, height_m: f64, floor_m: f64) -> DrydenParams {
    let h_ft = height_m.clamp(floor_m, LOW_ALTITUDE_MAX_M.max(floor_m)) / FOOT_M;
    let k = 0.177 + 0.000823 * h_ft;
    let sigma_w = 0.1 * wind_at_6m_mps;
    let sigma_uv = sigma_w / k.powf(0.4);
    let l_uv_m = h_ft / k.powf(1.2) * FOOT_M;
    let l_w_m = h_ft * FOOT_M;
    DrydenParams {
        sigma_mps: [sigma_uv, sigma_uv, sigma_w],
        length_m: [l_uv_m, l_uv_m, l_w_m],
    }
}

/// The second-order filter's stationary covariance of its unit-variance
/// state (below): `[[1/2, 1/4], [1/4, 1/4]]`.
const P2: [[f64; 2]; 2] = [[0.5, 0.25], [0.25, 0.25]];
/// Its output `y = C z`, of variance `C P2 C^T = 1`.
const C2: [f64; 2] = [1.732_050_807_568_877_2, 1.0 - 1.732_050_807_568_877_2];

/// The filter states (unit variance) of the three components.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DrydenState {
    /// u: first order, `T du/dt = -u + sqrt(2T) n`.
    u: f64,
    /// v and w: `(1 + sqrt3 T s) / (1 + T s)^2` as two cascaded lags,
    /// `T z1' = -z1 + sqrt(T) n`, `T z2' = -z2 + z1`, `y = sqrt3 z1 + (1 - sqrt3) z2`
    /// (the state scaled by `sqrt(T)` so its covariance does not depend on `T`).
    v: [f64; 2],
    w: [f64; 2],
    primed: bool,
}

impl DrydenState {
    /// Forget the field (turbulence off): the next [`DrydenState::step`]
    /// draws a fresh state from the stationary distribution.
    pub fn reset(&mut self) {
        *self = DrydenState::default();
    }

    /// Advance by `dt_s` at airspeed `airspeed_mps` (> 0) through the field
    /// of `p`; the new (u, v, w), m/s.
    pub fn step<R: Rng + ?Sized>(
        &mut self,
        p: &DrydenParams,
        airspeed_mps: f64,
        dt_s: f64,
        rng: &mut R,
    ) -> [f64; 3] {
        let mut n = || -> f64 { rng.sample(StandardNormal) };
        if !self.primed {
            self.u = n();
            self.v = stationary2(n(), n());
            self.w = stationary2(n(), n());
            self.primed = true;
        } else {
            let a = (-dt_s * airspeed_mps / p.length_m[0]).exp();
            self.u = a * self.u + (1.0 - a * a).sqrt() * n();
            let r_v = dt_s * airspeed_mps / p.length_m[1];
            self.v = step2(self.v, r_v, n(), n());
            let r_w = dt_s * airspeed_mps / p.length_m[2];
            self.w = step2(self.w, r_w, n(), n());
        }
        [
            p.sigma_mps[0] * self.u,
            p.sigma_mps[1] * (C2[0] * self.v[0] + C2[1] * self.v[1]),
            p.sigma_mps[2] * (C2[0] * self.w[0] + C2[1] * self.w[1]),
        ]
    }
}

/// A draw from `N(0, P2)` from two standard normals.
fn stationary2(n1: f64, n2: f64) -> [f64; 2] {
    // Cholesky of P2: [[sqrt(1/2), 0], [sqrt(1/8), sqrt(1/8)]].
    let l11 = P2[0][0].sqrt();
    let l21 = P2[1][0] / l11;
    let l22 = (P2[1][1] - l21 * l21).sqrt();
    [l11 * n1, l21 * n1 + l22 * n2]
}

/// The exact step of the second-order filter's state over `r = dt V / L`
/// time constants: `Phi = e^{-r} [[1, 0], [r, 1]]`, and the noise
/// covariance `Q = integral_0^r e^{-2s} [[1, s], [s, s^2]] ds`
/// (`= P2 - Phi P2 Phi^T`).
fn step2(z: [f64; 2], r: f64, n1: f64, n2: f64) -> [f64; 2] {
    let e = (-r).exp();
    let e2 = e * e;
    let (q11, q12, q22) = if r < 0.5 {
        // The power series of the integrals, free of the closed form's
        // cancellation at small r: sum_n (-2)^n r^(n+j+1) / (n! (n+j+1)).
        let mut q = [0.0; 3];
        let mut term = r; // (-2 r)^n / n! * r
        for n in 0..40 {
            for (j, qj) in q.iter_mut().enumerate() {
                *qj += term * r.powi(j as i32) / (n + j + 1) as f64;
            }
            term *= -2.0 * r / (n + 1) as f64;
            if term.abs() < 1e-18 * r {
                break;
            }
        }
        (q[0], q[1], q[2])
    } else {
        let em = -(-2.0 * r).exp_m1(); // 1 - e^{-2r}
        (
            em / 2.0,
            em / 4.0 - e2 * r / 2.0,
            em / 4.0 - e2 * (r / 2.0 + r * r / 2.0),
        )
    };
    let l11 = q11.sqrt();
    let l21 = q12 / l11;
    let l22 = (q22 - l21 * l21).max(0.0).sqrt();
    [
        e * z[0] + l11 * n1,
        e * (r * z[0] + z[1]) + l21 * n1 + l22 * n2,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_second_order_noise_covariance_is_the_integral() {
        for r in [1e-5f64, 5e-4, 2e-3, 0.1, 0.49, 0.51, 1.0, 10.0] {
            // Q by Simpson's rule on integral_0^r e^{-2s} (1, s, s^2) ds.
            let m = 2000;
            let h = r / m as f64;
            let mut q = [0.0; 3];
            for i in 0..=m {
                let s = i as f64 * h;
                let wgt = if i == 0 || i == m {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                let f = (-2.0 * s).exp() * wgt * h / 3.0;
                q[0] += f;
                q[1] += f * s;
                q[2] += f * s * s;
            }
            // The step's implied Q from unit draws: L L^T.
            let a = step2([0.0, 0.0], r, 1.0, 0.0);
            let b = step2([0.0, 0.0], r, 0.0, 1.0);
            let got = [
                a[0] * a[0] + b[0] * b[0],
                a[0] * a[1] + b[0] * b[1],
                a[1] * a[1] + b[1] * b[1],
            ];
            for k in 0..3 {
                assert!(
                    (got[k] - q[k]).abs() <= 1e-8 * q[k].abs(),
                    "r {r}: Q[{k}] {} vs {}",
                    got[k],
                    q[k]
                );
            }
        }
        let c =
            C2[0] * C2[0] * P2[0][0] + 2.0 * C2[0] * C2[1] * P2[0][1] + C2[1] * C2[1] * P2[1][1];
        assert!((c - 1.0).abs() < 1e-15);
    }

    #[test]
    fn low_altitude_values_at_the_floor_and_at_1000_ft() {
        // 10 ft: k = 0.18523, sigma_u / sigma_w = k^-0.4, L_u = 10 ft k^-1.2.
        let p = low_altitude(10.0, 0.0, LOW_ALTITUDE_MIN_M);
        assert!((p.sigma_mps[2] - 1.0).abs() < 1e-12);
        assert!((p.sigma_mps[0] - 1.963).abs() < 1e-3, "{p:?}");
        assert!((p.length_m[0] / FOOT_M - 75.64).abs() < 0.01, "{p:?}");
        assert!((p.length_m[2] - 3.048).abs() < 1e-12);
        // 1000 ft and above: k = 1, L_u = L_w = 1000 ft, sigma_u = sigma_w.
        let p = low_altitude(10.0, 2000.0, LOW_ALTITUDE_MIN_M);
        assert!((p.sigma_mps[0] - 1.0).abs() < 1e-12, "{p:?}");
        assert!((p.length_m[0] - 304.8).abs() < 1e-9 && (p.length_m[2] - 304.8).abs() < 1e-9);
    }
}
