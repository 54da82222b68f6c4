//! The saturating control cost (15) in closed form and the state cost of (14).
//!
//! U(u) = 2 int_0^u kappa atanh(chi/kappa) r dchi
//!      = 2 kappa r [u atanh(u/kappa) + (kappa/2) ln(1 - u^2/kappa^2)]
//! per component (R = r I3 diagonal).

/// U of one control component u (N) with bound kappa (N) and weight r.
/// |u| is clipped just inside kappa so the cost stays finite.
#[inline]
pub fn u_cost_axis(u: f64, kappa: f64, r: f64) -> f64 {
    let lim = kappa * (1.0 - 1e-12);
    let u = u.clamp(-lim, lim);
    let s = u / kappa;
    2.0 * kappa * r * (u * s.atanh() + 0.5 * kappa * (1.0 - s * s).ln())
}

/// U(u_c) of (15) for a 3-vector control with R = r I3.
#[inline]
pub fn u_cost(u: &[f64; 3], kappa: f64, r: f64) -> f64 {
    u.iter().map(|&x| u_cost_axis(x, kappa, r)).sum()
}

/// The integrand of (14) for one axis: q_p p^2 + q_v v^2 + U(u).
#[inline]
pub fn stage_cost_axis(p: f64, v: f64, u: f64, qp: f64, qv: f64, kappa: f64, r: f64) -> f64 {
    qp * p * p + qv * v * v + u_cost_axis(u, kappa, r)
}

/// The integrand of (14): xi^T Q xi + U(u_c).
pub fn stage_cost(xi: &[f64; 6], u: &[f64; 3], qp: f64, qv: f64, kappa: f64, r: f64) -> f64 {
    (0..3)
        .map(|i| stage_cost_axis(xi[i], xi[3 + i], u[i], qp, qv, kappa, r))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_value_kappa10_u1() {
        // 20 [0.1 atanh(0.1)*10/10 ... ] computed by hand:
        // atanh(0.1) = 0.100335347731; 1 * 0.1003353477 + 5 ln(0.99) = 0.1003353477 - 0.0502516793
        // = 0.0500836684; x 2 kappa r = 20 -> 1.001673368.
        let u = u_cost_axis(1.0, 10.0, 1.0);
        assert!((u - 1.001_673_368).abs() < 1e-8, "{u}");
        assert_eq!(u_cost_axis(0.0, 10.0, 1.0), 0.0);
        // Even, and r scales linearly.
        assert!((u_cost_axis(-3.0, 10.0, 2.0) - 2.0 * u_cost_axis(3.0, 10.0, 1.0)).abs() < 1e-12);
    }

    #[test]
    fn closed_form_equals_the_integral_15() {
        // Midpoint rule on 2 int_0^u kappa atanh(x/kappa) r dx.
        let (kappa, r, u) = (4.0, 0.7, 3.5);
        let n = 200_000;
        let h = u / n as f64;
        let num: f64 = (0..n)
            .map(|k| {
                let x = (k as f64 + 0.5) * h;
                2.0 * kappa * (x / kappa).atanh() * r * h
            })
            .sum();
        assert!((u_cost_axis(u, kappa, r) - num).abs() < 1e-6);
    }

    #[test]
    fn small_signal_is_quadratic_and_stage_cost_sums() {
        let u = 1e-3;
        assert!((u_cost_axis(u, 10.0, 1.5) / (1.5 * u * u) - 1.0).abs() < 1e-6);
        let xi = [1.0, 0.0, 0.0, 0.0, 2.0, 0.0];
        let c = stage_cost(&xi, &[0.0; 3], 3.0, 0.5, 10.0, 1.0);
        assert!((c - (3.0 + 0.5 * 4.0)).abs() < 1e-12);
    }
}
