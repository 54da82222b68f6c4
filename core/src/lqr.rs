//! The closed-form optimum per axis (the test oracle of the learner, whose
//! weights must match it: docs/learning.md, "Measured"): the
//! double integrator p' = v, m v' = u with cost q_p p^2 + q_v v^2 + r u^2
//! (the small-signal form of (14)-(15)). The paper's "optimal control law
//! without considering input saturation".

use nalgebra::{Matrix2, Matrix4, Vector4};
use serde::{Deserialize, Serialize};

use crate::irl::policy::Weights;

/// Riccati solution and gain of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisOptimum {
    /// P11, P12, P22 of the Riccati solution.
    pub p11: f64,
    /// Off-diagonal Riccati entry.
    pub p12: f64,
    /// Velocity Riccati entry.
    pub p22: f64,
    /// Position gain K1 = sqrt(q_p / r), N/m.
    pub k_position: f64,
    /// Velocity gain K2 = sqrt((2 p12 + q_v) / r), N/(m/s).
    pub k_velocity: f64,
}

/// Closed-form Riccati solution for mass `m`, weights q_p, q_v, r.
pub fn axis_optimum(m: f64, qp: f64, qv: f64, r: f64) -> AxisOptimum {
    let p12 = m * (qp * r).sqrt();
    let p22 = m * (r * (2.0 * p12 + qv)).sqrt();
    let p11 = p12 * p22 / (m * m * r);
    AxisOptimum {
        p11,
        p12,
        p22,
        k_position: (qp / r).sqrt(),
        k_velocity: ((2.0 * p12 + qv) / r).sqrt(),
    }
}

/// The ideal weights on the paper's bases: critic (54) = [p11 x3, p22 x3,
/// 2 p12 x3]; actor per axis [K1/kappa, K2/kappa, 0, 0, 0].
pub fn ideal_weights(m: f64, qp: f64, qv: f64, r: f64, kappa: f64) -> Weights {
    let o = axis_optimum(m, qp, qv, r);
    let a = [o.k_position / kappa, o.k_velocity / kappa, 0.0, 0.0, 0.0];
    Weights {
        critic: [
            o.p11,
            o.p11,
            o.p11,
            o.p22,
            o.p22,
            o.p22,
            2.0 * o.p12,
            2.0 * o.p12,
            2.0 * o.p12,
        ],
        actor: [a, a, a],
    }
}

/// Largest relative error of the linear actor weights (position and
/// velocity gain of each axis) against `optimal`: the one number that says
/// how far the policy flying is from the closed-form optimum. The quadratic
/// actor weights are zero at the optimum and are left out (no scale).
pub fn actor_gain_error(weights: &Weights, optimal: &Weights) -> f64 {
    let mut e: f64 = 0.0;
    for (a, o) in weights.actor.iter().zip(&optimal.actor) {
        for k in 0..2 {
            e = e.max((a[k] - o[k]).abs() / o[k].abs().max(1e-12));
        }
    }
    e
}

/// Solve A^T P + P A + M = 0 for a 2x2 Hurwitz A (Kronecker form).
pub fn lyapunov_2x2(a: &Matrix2<f64>, m: &Matrix2<f64>) -> Matrix2<f64> {
    // vec(A^T P + P A) = (I (x) A^T + A^T (x) I) vec(P), column-major vec.
    let at = a.transpose();
    let mut k = Matrix4::<f64>::zeros();
    for i in 0..2 {
        for j in 0..2 {
            for r in 0..2 {
                for c in 0..2 {
                    // (I (x) A^T)[(2i+r),(2j+c)] = I[i,j] A^T[r,c]
                    let mut v = 0.0;
                    if i == j {
                        v += at[(r, c)];
                    }
                    if r == c {
                        v += at[(i, j)];
                    }
                    k[(2 * i + r, 2 * j + c)] += v;
                }
            }
        }
    }
    let rhs = -Vector4::new(m[(0, 0)], m[(1, 0)], m[(0, 1)], m[(1, 1)]);
    let x = k
        .lu()
        .solve(&rhs)
        .expect("Lyapunov equation of a Hurwitz matrix is solvable");
    Matrix2::new(x[0], x[2], x[1], x[3])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_values() {
        let o = axis_optimum(1.121, 1.0, 1.0, 1.0);
        assert!((o.k_position - 1.0).abs() < 1e-12);
        assert!((o.k_velocity - 1.800_555).abs() < 1e-6);
        assert!((o.p11 - 1.800_555).abs() < 1e-6);
        assert!((o.p22 - 2.018_423).abs() < 1e-6);
        assert!((2.0 * o.p12 - 2.242).abs() < 1e-12);
        let w = ideal_weights(1.121, 1.0, 1.0, 1.0, 10.0);
        assert!((w.actor[1][1] - 0.180_056).abs() < 1e-6);
        // A 30 % heavier vehicle (a payload, docs/payload.md): with Q = I,
        // R = I, K2 = sqrt(2 m + 1).
        assert!((axis_optimum(1.457, 1.0, 1.0, 1.0).k_velocity - 1.978_383).abs() < 1e-6);
    }

    #[test]
    fn closed_form_satisfies_the_riccati_equation() {
        for &(m, qp, qv, r) in &[
            (1.121, 1.0, 1.0, 1.0),
            (2.5, 3.0, 0.5, 0.2),
            (0.6, 0.1, 2.0, 4.0),
        ] {
            let o = axis_optimum(m, qp, qv, r);
            let a = Matrix2::new(0.0, 1.0, 0.0, 0.0);
            let p = Matrix2::new(o.p11, o.p12, o.p12, o.p22);
            let b = nalgebra::Vector2::new(0.0, 1.0 / m);
            let q = Matrix2::new(qp, 0.0, 0.0, qv);
            let res = a.transpose() * p + p * a + q - p * b * b.transpose() * p / r;
            assert!(res.norm() < 1e-12 * (1.0 + p.norm()), "{res}");
            let k = b.transpose() * p / r;
            assert!((k[0] - o.k_position).abs() < 1e-12 && (k[1] - o.k_velocity).abs() < 1e-12);
            // The Riccati P is also the Lyapunov solution of its own gain.
            let acl = a - b * k;
            let lp = lyapunov_2x2(&acl, &(q + k.transpose() * k * r));
            assert!((lp - p).norm() < 1e-10);
        }
    }
}
