//! The regression (36)-(37) of Algorithm 1, rebuilt from raw samples for a
//! given policy u^j, per axis, and the batch least-squares policy iteration.
//!
//! Per axis i with xi_i = (p, v) and critic weights (w_pp, w_vv, w_pv), each
//! interval [t, t+T] gives one row
//!
//!   Phi = [ phi_c(t) - phi_c(t+T),  2 kappa r int phi_2i (u_i - u_i^j) dtau ]
//!   Y   = int (q_p p^2 + q_v v^2 + U(u_i^j)) dtau
//!
//! (the per-axis split of (36)-(37); the joint 24-weight system is
//! rank-deficient when the probing waveform is common to all axes). The
//! integrals use Simpson's rule per sample step, with the one-sided applied
//! controls of [`Sample`] at the ends and cubic Hermite midpoints (the
//! trapezoid rule at 50 Hz leaves about 1% bias on the weights).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::bases;
use super::buffer::Sample;
use super::policy::{ActorWeights, Weights};

/// Parameters of the regression and of policy iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnParams {
    /// Saturation bound kappa, N.
    pub kappa_n: f64,
    /// Q weight on position error.
    pub q_position: f64,
    /// Q weight on velocity error.
    pub q_velocity: f64,
    /// R = r I3.
    pub r: f64,
    /// Interval T, s.
    pub interval_s: f64,
    /// Largest acceptable condition number of the column-scaled matrix.
    pub max_condition: f64,
    /// Policy iterations per solve, at most.
    pub max_policy_iterations: usize,
    /// Relative weight change that ends policy iteration.
    pub policy_tolerance: f64,
    /// Fewest rows (intervals) accepted per axis.
    pub min_rows: usize,
    /// Gradient law (39): learning rate on critic weights.
    pub gamma_critic: f64,
    /// Gradient law (39): learning rate on actor weights.
    pub gamma_actor: f64,
    /// Regress on the total force m v~' (integration by parts from the
    /// measured velocity) instead of the reconstructed control.
    pub total_force: bool,
    /// Add an intercept column to each per-axis regression.
    pub intercept: bool,
}

/// Why a solve produced no weights.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize, Deserialize)]
pub enum LearnError {
    /// Too few intervals.
    #[error("not enough data: {rows} intervals, need {needed}")]
    NotEnoughData {
        /// Intervals available.
        rows: usize,
        /// Intervals required.
        needed: usize,
    },
    /// The regression of one axis is (nearly) rank-deficient: not enough
    /// excitation.
    #[error("axis {axis}: regression condition number {condition:.3e} exceeds {max:.1e} (insufficient excitation)")]
    IllConditioned {
        /// 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// Condition number found.
        condition: f64,
        /// Limit.
        max: f64,
    },
    /// NaN or infinity in the data or the solution.
    #[error("axis {axis}: non-finite numbers in the regression")]
    NonFinite {
        /// 0 = x, 1 = y, 2 = z.
        axis: usize,
    },
}

/// The outcome of a learning solve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Solution {
    /// The learned critic and actor weights.
    pub weights: Weights,
    /// Policy iterations j performed (largest over the axes).
    pub iterations: usize,
    /// True when policy iteration met its tolerance on every axis.
    pub policy_converged: bool,
    /// RMS(Phi W - Y) / RMS(Y) per axis for the final weights.
    #[serde(deserialize_with = "f64x3_or_null")]
    pub residual_rel: [f64; 3],
    /// Condition number of the column-scaled regression per axis (NaN for
    /// the gradient law).
    #[serde(deserialize_with = "f64x3_or_null")]
    pub condition: [f64; 3],
    /// Intervals (rows) per axis.
    pub rows: usize,
}

/// serde_json writes a non-finite number as `null`: read it back as NaN, so
/// that a checkpoint holding a gradient solve (no condition number) loads.
fn f64x3_or_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    let v: [Option<f64>; 3] = Deserialize::deserialize(d)?;
    Ok(v.map(|x| x.unwrap_or(f64::NAN)))
}

/// Split the samples into intervals of length T: (first, last) sample
/// indices, never spanning a non-contiguous sample.
pub fn intervals(samples: &[Sample], interval_s: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    if samples.len() < 2 {
        return out;
    }
    let mut a = 0;
    let mut k = 1;
    while k < samples.len() {
        if !samples[k].contiguous {
            a = k;
            k += 1;
            continue;
        }
        let step = samples[k].t_s - samples[k - 1].t_s;
        if samples[k].t_s - samples[a].t_s >= interval_s - 0.25 * step {
            out.push((a, k));
            a = k;
        }
        k += 1;
    }
    out
}

/// Values of one axis at a quadrature node: basis phi_2, u^j and the stage
/// cost q_p p^2 + q_v v^2 + U(u^j).
#[inline]
pub(crate) fn node(p: f64, v: f64, w_j: &[f64; 5], prm: &LearnParams) -> ([f64; 5], f64, f64) {
    let f = bases::actor_axis(p, v);
    let d = w_j[0] * f[0] + w_j[1] * f[1] + w_j[2] * f[2] + w_j[3] * f[3] + w_j[4] * f[4];
    let k = prm.kappa_n;
    let th = d.tanh();
    let uj = -k * th;
    // U(-kappa tanh d) = 2 kappa^2 r (d tanh d - ln cosh d), cheaper than atanh.
    let ad = d.abs();
    let ln_cosh = ad + (-2.0 * ad).exp().ln_1p() - std::f64::consts::LN_2;
    let u_cost = 2.0 * k * k * prm.r * (d * th - ln_cosh);
    (
        f,
        uj,
        prm.q_position * p * p + prm.q_velocity * v * v + u_cost,
    )
}

/// Midpoint of the step (sl -> sr) on one axis by cubic Hermite
/// interpolation: (p, v, u) at t + h/2.
#[inline]
pub fn step_midpoint(sl: &Sample, sr: &Sample, axis: usize) -> (f64, f64, f64) {
    let h = sr.t_s - sl.t_s;
    let (p0, v0) = (sl.xi[axis], sl.xi[3 + axis]);
    let (p1, v1) = (sr.xi[axis], sr.xi[3 + axis]);
    let (u0, u1) = (sl.u_right_n[axis], sr.u_left_n[axis]);
    let (a0, a1) = (u0 / sl.mass_kg, u1 / sr.mass_kg);
    let pm = 0.5 * (p0 + p1) + 0.125 * h * (v0 - v1);
    let vm = 0.5 * (v0 + v1) + 0.125 * h * (a0 - a1);
    let um = 0.5 * (u0 + u1) + 0.125 * h * (sl.du_right_nps[axis] - sr.du_left_nps[axis]);
    (pm, vm, um)
}

/// int_a^b phi_2(xi) u dtau on one axis over samples a..b: the part of the
/// actor columns that does not depend on the policy u^j.
///
/// With `total_force` the applied control is the total force m v~' (drag,
/// wind and actuator lag included), integrated by parts from the measured
/// p~, v~ only (p~' = v~):
///   int p m v' = m [p v] - m int v^2,       int v m v' = m/2 [v^2],
///   int p^2 m v' = m [p^2 v] - 2 m int p v^2,
///   int p v m v' = m/2 [p v^2] - m/2 int v^3,   int v^2 m v' = m/3 [v^3].
/// Otherwise it is the reconstructed control stored in the samples.
pub fn applied_integral(
    samples: &[Sample],
    a: usize,
    b: usize,
    axis: usize,
    total_force: bool,
) -> [f64; 5] {
    let mut acc = [0.0; 5];
    if total_force {
        let (mut iv2, mut ipv2, mut iv3) = (0.0, 0.0, 0.0);
        for k in a..b {
            let (sl, sr) = (&samples[k], &samples[k + 1]);
            let h6 = (sr.t_s - sl.t_s) / 6.0;
            let (pl, vl) = (sl.xi[axis], sl.xi[3 + axis]);
            let (pr, vr) = (sr.xi[axis], sr.xi[3 + axis]);
            let (pm, vm, _) = step_midpoint(sl, sr, axis);
            iv2 += h6 * (vl * vl + 4.0 * vm * vm + vr * vr);
            ipv2 += h6 * (pl * vl * vl + 4.0 * pm * vm * vm + pr * vr * vr);
            iv3 += h6 * (vl * vl * vl + 4.0 * vm * vm * vm + vr * vr * vr);
        }
        let m = samples[a].mass_kg;
        let (pa, va) = (samples[a].xi[axis], samples[a].xi[3 + axis]);
        let (pb, vb) = (samples[b].xi[axis], samples[b].xi[3 + axis]);
        acc[0] = m * (pb * vb - pa * va) - m * iv2;
        acc[1] = 0.5 * m * (vb * vb - va * va);
        acc[2] = m * (pb * pb * vb - pa * pa * va) - 2.0 * m * ipv2;
        acc[3] = 0.5 * m * (pb * vb * vb - pa * va * va) - 0.5 * m * iv3;
        acc[4] = m / 3.0 * (vb * vb * vb - va * va * va);
    } else {
        for k in a..b {
            let (sl, sr) = (&samples[k], &samples[k + 1]);
            let h6 = (sr.t_s - sl.t_s) / 6.0;
            let fl = bases::actor_axis(sl.xi[axis], sl.xi[3 + axis]);
            let fr = bases::actor_axis(sr.xi[axis], sr.xi[3 + axis]);
            let (pm, vm, um) = step_midpoint(sl, sr, axis);
            let fm = bases::actor_axis(pm, vm);
            let (ul, ur) = (sl.u_right_n[axis], sr.u_left_n[axis]);
            for c in 0..5 {
                acc[c] += h6 * (fl[c] * ul + 4.0 * fm[c] * um + fr[c] * ur);
            }
        }
    }
    acc
}

/// Columns of the regression: 3 critic + 5 actor weights, then (optionally)
/// an intercept that absorbs constant per-interval offsets (sensor-noise
/// variance terms).
pub fn columns(prm: &LearnParams) -> usize {
    if prm.intercept {
        9
    } else {
        8
    }
}

/// One axis's regression (Phi rows x 8 or 9, Y) for policy `w_j` (actor
/// weights of this axis). Columns: [w_pp, w_vv, w_pv, actor 5, (intercept)].
/// `applied` holds [`applied_integral`] per interval.
pub fn axis_regression(
    samples: &[Sample],
    ivals: &[(usize, usize)],
    axis: usize,
    w_j: &[f64; 5],
    prm: &LearnParams,
    applied: &[[f64; 5]],
) -> (DMatrix<f64>, DVector<f64>) {
    let (kappa, r) = (prm.kappa_n, prm.r);
    // Basis, u^j and stage cost at every sample, once per iteration.
    let nodes: Vec<([f64; 5], f64, f64)> = samples
        .iter()
        .map(|s| node(s.xi[axis], s.xi[3 + axis], w_j, prm))
        .collect();
    let ncol = columns(prm);
    let mut a = DMatrix::<f64>::zeros(ivals.len(), ncol);
    let mut y = DVector::<f64>::zeros(ivals.len());
    let scale = 2.0 * kappa * r;
    for (row, &(i0, i1)) in ivals.iter().enumerate() {
        let s0 = &samples[i0];
        let s1 = &samples[i1];
        let c0 = bases::critic_axis(s0.xi[axis], s0.xi[3 + axis]);
        let c1 = bases::critic_axis(s1.xi[axis], s1.xi[3 + axis]);
        for c in 0..3 {
            a[(row, c)] = c0[c] - c1[c];
        }
        let mut acc = [0.0; 5];
        let mut yy = 0.0;
        for k in i0..i1 {
            let (sl, sr) = (&samples[k], &samples[k + 1]);
            let h6 = (sr.t_s - sl.t_s) / 6.0;
            let (fl, ujl, cl) = nodes[k];
            let (fr, ujr, cr) = nodes[k + 1];
            let (pm, vm, _) = step_midpoint(sl, sr, axis);
            let (fm, ujm, cm) = node(pm, vm, w_j, prm);
            for c in 0..5 {
                acc[c] += h6 * (fl[c] * ujl + 4.0 * fm[c] * ujm + fr[c] * ujr);
            }
            yy += h6 * (cl + 4.0 * cm + cr);
        }
        for c in 0..5 {
            a[(row, 3 + c)] = scale * (applied[row][c] - acc[c]);
        }
        if prm.intercept {
            a[(row, 8)] = s1.t_s - s0.t_s;
        }
        y[row] = yy;
    }
    (a, y)
}

/// Least squares by SVD on the column-scaled matrix, with a condition check.
/// Returns (solution, condition number, relative RMS residual).
pub fn solve_least_squares(
    a: &DMatrix<f64>,
    y: &DVector<f64>,
    axis: usize,
    max_condition: f64,
) -> Result<(DVector<f64>, f64, f64), LearnError> {
    if !a.iter().all(|x| x.is_finite()) || !y.iter().all(|x| x.is_finite()) {
        return Err(LearnError::NonFinite { axis });
    }
    let n = a.ncols();
    let mut scaled = a.clone();
    let mut s = DVector::<f64>::zeros(n);
    for c in 0..n {
        let norm = a.column(c).norm();
        if norm <= 0.0 {
            return Err(LearnError::IllConditioned {
                axis,
                condition: f64::INFINITY,
                max: max_condition,
            });
        }
        s[c] = norm;
        scaled.column_mut(c).scale_mut(1.0 / norm);
    }
    let svd = scaled.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    let condition = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    // NaN condition numbers are refused too.
    if condition.is_nan() || condition > max_condition {
        return Err(LearnError::IllConditioned {
            axis,
            condition,
            max: max_condition,
        });
    }
    let xs = svd
        .solve(y, 0.0)
        .map_err(|_| LearnError::NonFinite { axis })?;
    let x = xs.component_div(&s);
    if !x.iter().all(|v| v.is_finite()) {
        return Err(LearnError::NonFinite { axis });
    }
    let e = a * &x - y;
    let ynorm = y.norm();
    let rel = if ynorm > 0.0 {
        e.norm() / ynorm
    } else {
        e.norm()
    };
    Ok((x, condition, rel))
}

fn rel_change(new: &[f64], old: &[f64]) -> f64 {
    let d: f64 = new.iter().zip(old).map(|(a, b)| (a - b) * (a - b)).sum();
    let n: f64 = new.iter().map(|a| a * a).sum();
    (d / n.max(1e-300)).sqrt()
}

/// Off-policy policy iteration with batch least squares: starting from the
/// admissible policy `initial_actor`, rebuild the regression for u^j from
/// the stored samples, solve for (V^{j+1}, u^{j+1}), repeat until the
/// weights stop changing. Each axis is solved independently.
pub fn policy_iteration(
    samples: &[Sample],
    initial_actor: &ActorWeights,
    prm: &LearnParams,
) -> Result<Solution, LearnError> {
    policy_iteration_traced(samples, initial_actor, prm).map(|(sol, _)| sol)
}

/// One iterate of a batch solve's policy iteration (the paper's Fig. 4 is
/// drawn from these). Iterate 0 is the actor the solve started from (no
/// critic: none has been evaluated yet); iterate j >= 1 is what the j-th
/// least-squares solve returned: the critic of the policy u^(j-1) it
/// evaluated and the improved actor u^j. The last iterate is the
/// solution's weights. An axis that met its tolerance earlier holds its
/// last weights in the later iterates (the axes are solved independently).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Iterate {
    /// Actor (55)-(57), axis x, y, z.
    pub actor: ActorWeights,
    /// Critic (54), or None for iterate 0.
    pub critic: Option<[f64; 9]>,
}

/// [`policy_iteration`] and its iterates ([`Iterate`]), from the initial
/// actor to the solution: a handful per solve (3-5 at the paper's
/// settings), at most `max_policy_iterations + 1`.
pub fn policy_iteration_traced(
    samples: &[Sample],
    initial_actor: &ActorWeights,
    prm: &LearnParams,
) -> Result<(Solution, Vec<Iterate>), LearnError> {
    let ivals = intervals(samples, prm.interval_s);
    let needed = prm.min_rows.max(8);
    if ivals.len() < needed {
        return Err(LearnError::NotEnoughData {
            rows: ivals.len(),
            needed,
        });
    }
    let mut weights = Weights {
        critic: [0.0; 9],
        actor: *initial_actor,
    };
    let mut iterations = 0;
    let mut all_converged = true;
    let mut residual_rel = [0.0; 3];
    let mut condition = [0.0; 3];
    // Per axis, the weights of each least-squares solve.
    let mut per_axis: [Vec<[f64; 8]>; 3] = Default::default();
    for axis in 0..3 {
        let mut w_j = initial_actor[axis];
        let mut prev: Option<[f64; 8]> = None;
        let mut converged = false;
        let mut it = 0;
        let mut last = [0.0; 8];
        let applied: Vec<[f64; 5]> = ivals
            .iter()
            .map(|&(i0, i1)| applied_integral(samples, i0, i1, axis, prm.total_force))
            .collect();
        while it < prm.max_policy_iterations {
            let (a, y) = axis_regression(samples, &ivals, axis, &w_j, prm, &applied);
            let (x, cond, rel) = solve_least_squares(&a, &y, axis, prm.max_condition)?;
            it += 1;
            let mut w = [0.0; 8];
            w.copy_from_slice(&x.as_slice()[..8]);
            residual_rel[axis] = rel;
            condition[axis] = cond;
            last = w;
            per_axis[axis].push(w);
            let change = match prev {
                Some(p) => rel_change(&w, &p),
                None => rel_change(&w[3..], &w_j),
            };
            w_j.copy_from_slice(&w[3..]);
            prev = Some(w);
            if change < prm.policy_tolerance {
                converged = true;
                break;
            }
        }
        all_converged &= converged;
        iterations = iterations.max(it);
        weights.set_axis(axis, &last);
    }
    let solution = Solution {
        weights,
        iterations,
        policy_converged: all_converged,
        residual_rel,
        condition,
        rows: ivals.len(),
    };
    Ok((solution, iterates(initial_actor, &per_axis, iterations)))
}

/// The [`Iterate`]s of one solve from each axis' least-squares weights.
fn iterates(
    initial_actor: &ActorWeights,
    per_axis: &[Vec<[f64; 8]>; 3],
    iterations: usize,
) -> Vec<Iterate> {
    let mut out = vec![Iterate {
        actor: *initial_actor,
        critic: None,
    }];
    for j in 0..iterations {
        let mut w = Weights {
            critic: [0.0; 9],
            actor: *initial_actor,
        };
        for (axis, ws) in per_axis.iter().enumerate() {
            // An axis done earlier holds its last weights.
            if let Some(a) = ws.get(j).or(ws.last()) {
                w.set_axis(axis, a);
            }
        }
        out.push(Iterate {
            actor: w.actor,
            critic: Some(w.critic),
        });
    }
    out
}

/// RMS(Phi W - Y) / RMS(Y) per axis of given weights on the samples, with
/// the regression built for the weights' own actor (the Bellman residual of
/// the final policy-iteration step).
pub fn bellman_residual(samples: &[Sample], weights: &Weights, prm: &LearnParams) -> [f64; 3] {
    let ivals = intervals(samples, prm.interval_s);
    let mut out = [f64::NAN; 3];
    if ivals.is_empty() {
        return out;
    }
    for (axis, o) in out.iter_mut().enumerate() {
        let applied: Vec<[f64; 5]> = ivals
            .iter()
            .map(|&(i0, i1)| applied_integral(samples, i0, i1, axis, prm.total_force))
            .collect();
        let no_intercept = LearnParams {
            intercept: false,
            ..*prm
        };
        let (a, y) = axis_regression(
            samples,
            &ivals,
            axis,
            &weights.actor[axis],
            &no_intercept,
            &applied,
        );
        let w = DVector::from_row_slice(&weights.axis(axis));
        let e = &a * w - &y;
        let yn = y.norm();
        *o = if yn > 0.0 { e.norm() / yn } else { e.norm() };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::policy::actor_from_gains;
    use crate::lqr;
    use nalgebra::{Matrix2, Matrix3, Vector2};

    /// Exact ZOH discretisation of p' = v, m v' = u over h.
    fn step(x: Vector2<f64>, u: f64, m: f64, h: f64) -> Vector2<f64> {
        Vector2::new(x[0] + h * x[1] + 0.5 * h * h * u / m, x[1] + h * u / m)
    }

    fn probe(t: f64) -> f64 {
        (8.0 * t).sin().powi(2) * (2.0 * t).cos() + (20.0 * t).sin().powi(4) * (7.0 * t).cos()
    }

    /// Simulate all three axes with u = -kp p - kv v + a n(t) held over each
    /// sample step of `h`, sampled every step.
    fn fly(m: f64, kp: f64, kv: f64, amp: f64, h: f64, dur: f64, x0: [f64; 6]) -> Vec<Sample> {
        let mut x = [
            Vector2::new(x0[0], x0[3]),
            Vector2::new(x0[1], x0[4]),
            Vector2::new(x0[2], x0[5]),
        ];
        let n = (dur / h).round() as usize;
        let mut out = Vec::with_capacity(n + 1);
        let mut u_prev = [0.0; 3];
        for k in 0..=n {
            let t = k as f64 * h;
            let mut u = [0.0; 3];
            for i in 0..3 {
                u[i] = -kp * x[i][0] - kv * x[i][1] + amp * probe(t + i as f64 * 1.3);
            }
            out.push(Sample {
                t_s: t,
                xi: [x[0][0], x[1][0], x[2][0], x[0][1], x[1][1], x[2][1]],
                u_left_n: if k == 0 { u } else { u_prev },
                u_right_n: u,
                du_left_nps: [0.0; 3],
                du_right_nps: [0.0; 3],
                mass_kg: m,
                contiguous: k > 0,
            });
            for i in 0..3 {
                x[i] = step(x[i], u[i], m, h);
            }
            u_prev = u;
        }
        out
    }

    fn params(kappa: f64, qp: f64, qv: f64, r: f64) -> LearnParams {
        LearnParams {
            kappa_n: kappa,
            q_position: qp,
            q_velocity: qv,
            r,
            interval_s: 0.1,
            max_condition: 1e8,
            max_policy_iterations: 30,
            policy_tolerance: 1e-9,
            min_rows: 20,
            gamma_critic: 50.0,
            gamma_actor: 5.0,
            total_force: false,
            intercept: false,
        }
    }

    #[test]
    fn intervals_cover_t_and_skip_gaps() {
        let mut s = fly(1.0, 1.0, 1.0, 0.0, 0.02, 1.0, [0.0; 6]);
        s[26].contiguous = false; // t = 0.52
        let iv = intervals(&s, 0.1);
        for &(a, b) in &iv {
            assert_eq!(b - a, 5);
            assert!((a..=b).skip(1).all(|k| s[k].contiguous));
        }
        assert_eq!(iv.len(), 9);
    }

    /// The Bellman identity V(x(t)) - V(x(t+T)) = int_t^{t+T} x^T M x for the
    /// exact value x^T P x of a linear policy, with the integral computed by
    /// Van Loan's matrix exponential: holds to round-off.
    #[test]
    fn bellman_identity_exact_for_linear_policy_value() {
        let (m, kp, kv, qp, qv, r) = (1.121, 1.0, 1.0, 1.0, 1.0, 1.0);
        let acl = Matrix2::new(0.0, 1.0, -kp / m, -kv / m);
        let mq = Matrix2::new(qp + r * kp * kp, r * kp * kv, r * kp * kv, qv + r * kv * kv);
        let p = lqr::lyapunov_2x2(&acl, &mq);
        // Critic weights on [p^2, v^2, p v].
        let w = [p[(0, 0)], p[(1, 1)], 2.0 * p[(0, 1)]];
        let x0 = Vector2::new(0.4, -0.3);
        let t = 0.1;
        let phi = (acl * t).exp();
        let x1 = phi * x0;
        let v = |x: &Vector2<f64>| {
            let c = bases::critic_axis(x[0], x[1]);
            w[0] * c[0] + w[1] * c[1] + w[2] * c[2]
        };
        // Van Loan: exp([[-A^T, M],[0, A]] t) gives the Gramian int e^{A^T s} M e^{A s}.
        let mut big = nalgebra::Matrix4::<f64>::zeros();
        big.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&(-acl.transpose()));
        big.fixed_view_mut::<2, 2>(0, 2).copy_from(&mq);
        big.fixed_view_mut::<2, 2>(2, 2).copy_from(&acl);
        let e = (big * t).exp();
        let f22 = e.fixed_view::<2, 2>(2, 2).into_owned();
        let f12 = e.fixed_view::<2, 2>(0, 2).into_owned();
        let gram = f22.transpose() * f12;
        let integral = (x0.transpose() * gram * x0)[0];
        let lhs = v(&x0) - v(&x1);
        assert!(
            (lhs - integral).abs() < 1e-14 * integral.abs().max(1.0),
            "{lhs} vs {integral}"
        );
        let _ = Matrix3::<f64>::zeros();
    }

    /// One policy-evaluation step on clean off-policy data recovers the value
    /// of the evaluated policy u^0 (Lyapunov) and the improved actor, with a
    /// near-linear cost (kappa large).
    #[test]
    fn one_iteration_evaluates_policy_zero() {
        let m = 1.121;
        let kappa = 1e4;
        let s = fly(
            m,
            1.0,
            1.0,
            0.3,
            1e-3,
            10.0,
            [0.3, -0.2, 0.1, 0.0, 0.1, 0.0],
        );
        let mut prm = params(kappa, 1.0, 1.0, 1.0);
        prm.max_policy_iterations = 1;
        let k0 = (2.0, 1.5);
        let u0 = actor_from_gains(k0.0, k0.1, kappa);
        let sol = policy_iteration(&s, &u0, &prm).unwrap();
        let acl = Matrix2::new(0.0, 1.0, -k0.0 / m, -k0.1 / m);
        let mq = Matrix2::new(
            1.0 + k0.0 * k0.0,
            k0.0 * k0.1,
            k0.0 * k0.1,
            1.0 + k0.1 * k0.1,
        );
        let p = lqr::lyapunov_2x2(&acl, &mq);
        for axis in 0..3 {
            let w = sol.weights.axis(axis);
            let expect = [p[(0, 0)], p[(1, 1)], 2.0 * p[(0, 1)]];
            for c in 0..3 {
                assert!(
                    (w[c] / expect[c] - 1.0).abs() < 1e-4,
                    "axis {axis} c {c}: {} vs {}",
                    w[c],
                    expect[c]
                );
            }
            // Improved policy K1 = B^T P / r = [p12, p22] / m, actor = K1 / kappa.
            assert!((w[3] * kappa / (p[(0, 1)] / m) - 1.0).abs() < 1e-4);
            assert!((w[4] * kappa / (p[(1, 1)] / m) - 1.0).abs() < 1e-4);
        }
    }

    /// The trace runs from the initial actor (no critic) to the solution,
    /// one iterate per policy iteration, and its last iterate is the
    /// solution's weights (the weights figure starts and ends there).
    #[test]
    fn the_trace_runs_from_the_initial_actor_to_the_solution() {
        let m = 1.121;
        let s = fly(m, 1.0, 1.0, 0.3, 0.02, 10.0, [0.0; 6]);
        let prm = params(10.0, 1.0, 1.0, 1.0);
        let u0 = actor_from_gains(1.0, 1.0, 10.0);
        let (sol, trace) = policy_iteration_traced(&s, &u0, &prm).unwrap();
        assert_eq!(sol, policy_iteration(&s, &u0, &prm).unwrap());
        assert_eq!(trace.len(), sol.iterations + 1);
        assert!(sol.iterations >= 2, "{} iterations", sol.iterations);
        assert_eq!(trace[0].actor, u0);
        assert!(trace[0].critic.is_none());
        let last = trace.last().unwrap();
        assert_eq!(last.actor, sol.weights.actor);
        assert_eq!(last.critic, Some(sol.weights.critic));
        // The first iterate already moves K2 most of the way from 1 to 1.8.
        let k2 = |it: &Iterate| it.actor[0][1] * 10.0;
        assert!(k2(&trace[1]) > 1.5 && (k2(last) / 1.800555 - 1.0).abs() < 5e-3);
    }

    #[test]
    fn policy_iteration_reaches_the_riccati_optimum() {
        let m = 1.121;
        let s = fly(m, 1.0, 1.0, 0.3, 0.02, 10.0, [0.0; 6]);
        let prm = params(10.0, 1.0, 1.0, 1.0);
        let sol = policy_iteration(&s, &actor_from_gains(1.0, 1.0, 10.0), &prm).unwrap();
        let ideal = lqr::ideal_weights(m, 1.0, 1.0, 1.0, 10.0);
        for axis in 0..3 {
            let w = sol.weights.axis(axis);
            let e = ideal.axis(axis);
            for c in [0, 1, 2, 3, 4] {
                assert!(
                    (w[c] / e[c] - 1.0).abs() < 5e-3,
                    "axis {axis} c {c}: {} vs {}",
                    w[c],
                    e[c]
                );
            }
            for (c, wc) in w.iter().enumerate().skip(5) {
                assert!(wc.abs() < 5e-3, "quadratic actor term {c}: {wc}");
            }
        }
        assert!(sol.iterations <= 10, "{}", sol.iterations);
        assert!(
            sol.condition.iter().all(|c| *c < 1e4),
            "{:?}",
            sol.condition
        );
    }

    #[test]
    fn total_force_by_parts_equals_the_direct_integral() {
        // On exact double-integrator data the applied control is m v~', so
        // the integration by parts must reproduce int phi_2 u.
        let m = 1.3;
        let s = fly(
            m,
            1.0,
            1.0,
            0.3,
            0.002,
            2.0,
            [0.2, -0.1, 0.05, 0.1, 0.0, -0.2],
        );
        for (a, b) in intervals(&s, 0.1) {
            for axis in 0..3 {
                let direct = applied_integral(&s, a, b, axis, false);
                let parts = applied_integral(&s, a, b, axis, true);
                for c in 0..5 {
                    let scale = direct.iter().map(|x| x.abs()).fold(1e-9, f64::max);
                    assert!(
                        (direct[c] - parts[c]).abs() < 1e-6 * scale,
                        "axis {axis} col {c}: {} vs {}",
                        direct[c],
                        parts[c]
                    );
                }
            }
        }
    }

    #[test]
    fn no_excitation_is_refused_as_ill_conditioned() {
        let s = fly(1.121, 1.0, 1.0, 0.0, 0.02, 10.0, [0.0; 6]);
        let prm = params(10.0, 1.0, 1.0, 1.0);
        let err = policy_iteration(&s, &actor_from_gains(1.0, 1.0, 10.0), &prm).unwrap_err();
        assert!(matches!(err, LearnError::IllConditioned { .. }), "{err:?}");
        let short = &s[..50];
        let err = policy_iteration(short, &actor_from_gains(1.0, 1.0, 10.0), &prm).unwrap_err();
        assert!(matches!(err, LearnError::NotEnoughData { .. }), "{err:?}");
    }
}
