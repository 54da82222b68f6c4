//! The paper's normalised gradient law (39) on the joint 24-weight vector:
//!
//!   W' = -Gamma Phi(t) (W^T Phi(t) - Y(t)) / (1 + Phi^T Phi)^2
//!
//! integrated (explicit Euler, one step per state sample) along the stored
//! flight, with Phi(t), Y(t) of (36)-(37) over the sliding window [t, t+T].
//! The policy u^j inside Phi and Y is refreshed from the current actor
//! weights every T (iteration j = number of refreshes). Initial weights:
//! critic zero, actor = the initial admissible policy. This is the paper's
//! learner, offered for comparison; least squares is the default.

use super::bases;
use super::buffer::Sample;
use super::policy::{ActorWeights, Weights};
use super::regression::{
    applied_integral, bellman_residual, intervals, node, step_midpoint, LearnError, LearnParams,
    Solution,
};

/// Run (39) through the samples. Returns the final weights; `iterations`
/// counts policy refreshes.
pub fn gradient_law(
    samples: &[Sample],
    initial_actor: &ActorWeights,
    prm: &LearnParams,
) -> Result<Solution, LearnError> {
    let rows = intervals(samples, prm.interval_s).len();
    let needed = prm.min_rows.max(8);
    if rows < needed {
        return Err(LearnError::NotEnoughData { rows, needed });
    }
    let mut w = Weights {
        critic: [0.0; 9],
        actor: *initial_actor,
    }
    .to_vec24();
    let mut policy = *initial_actor;
    let mut last_refresh = samples[0].t_s;
    let mut iterations = 0;
    let mut gamma = [prm.gamma_critic; 24];
    for g in gamma.iter_mut().skip(9) {
        *g = prm.gamma_actor;
    }
    let n = samples.len();
    let mut k = 0;
    while k + 1 < n {
        let b = match window_end(samples, k, prm.interval_s) {
            Ok(b) => b,
            Err(next) => {
                k = next;
                continue;
            }
        };
        if samples[k].t_s - last_refresh >= prm.interval_s - 1e-9 {
            let cur = Weights::from_vec24(&w);
            policy = cur.actor;
            last_refresh = samples[k].t_s;
            iterations += 1;
        }
        let (phi, y) = regressor(samples, k, b, &policy, prm);
        let e: f64 = w.iter().zip(phi.iter()).map(|(a, b)| a * b).sum::<f64>() - y;
        let pp: f64 = phi.iter().map(|x| x * x).sum();
        let norm = (1.0 + pp) * (1.0 + pp);
        let dt = samples[k + 1].t_s - samples[k].t_s;
        for c in 0..24 {
            w[c] -= dt * gamma[c] * phi[c] * e / norm;
        }
        if !w.iter().all(|x| x.is_finite()) {
            return Err(LearnError::NonFinite { axis: 0 });
        }
        k += 1;
    }
    let weights = Weights::from_vec24(&w);
    Ok(Solution {
        weights,
        iterations,
        policy_converged: false,
        residual_rel: bellman_residual(samples, &weights, prm),
        condition: [f64::NAN; 3],
        rows,
    })
}

/// The end `b` of the window [k, b] of length T (`interval_s`) without a
/// gap; else where to look next (`Err`: past the gap, or the end).
fn window_end(samples: &[Sample], k: usize, interval_s: f64) -> Result<usize, usize> {
    let n = samples.len();
    let mut b = k + 1;
    while b < n {
        if !samples[b].contiguous {
            return Err(b);
        }
        let step = samples[b].t_s - samples[b - 1].t_s;
        if samples[b].t_s - samples[k].t_s >= interval_s - 0.25 * step {
            return Ok(b);
        }
        b += 1;
    }
    Err(n)
}

/// Phi and Y of (36)-(37) over the window [k, b] for the actor `policy`
/// (Simpson's rule on each sample step).
fn regressor(
    samples: &[Sample],
    k: usize,
    b: usize,
    policy: &ActorWeights,
    prm: &LearnParams,
) -> ([f64; 24], f64) {
    let (kappa, r) = (prm.kappa_n, prm.r);
    let mut phi = [0.0; 24];
    let f0 = bases::phi1(&samples[k].xi);
    let f1 = bases::phi1(&samples[b].xi);
    for c in 0..9 {
        phi[c] = f0[c] - f1[c];
    }
    let mut y = 0.0;
    for axis in 0..3 {
        let applied = applied_integral(samples, k, b, axis, prm.total_force);
        let w = &policy[axis];
        let mut acc = [0.0; 5];
        for j in k..b {
            let (sl, sr) = (&samples[j], &samples[j + 1]);
            let h6 = (sr.t_s - sl.t_s) / 6.0;
            let (fl, ujl, cl) = node(sl.xi[axis], sl.xi[3 + axis], w, prm);
            let (fr, ujr, cr) = node(sr.xi[axis], sr.xi[3 + axis], w, prm);
            let (pm, vm, _) = step_midpoint(sl, sr, axis);
            let (fm, ujm, cm) = node(pm, vm, w, prm);
            for c in 0..5 {
                acc[c] += h6 * (fl[c] * ujl + 4.0 * fm[c] * ujm + fr[c] * ujr);
            }
            y += h6 * (cl + 4.0 * cm + cr);
        }
        for c in 0..5 {
            phi[9 + 5 * axis + c] = 2.0 * kappa * r * (applied[c] - acc[c]);
        }
    }
    (phi, y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::policy::actor_from_gains;

    #[test]
    fn gradient_step_reduces_the_residual_on_one_window() {
        // A single synthetic window: the update must move W^T Phi toward Y.
        let mut s = Vec::new();
        for k in 0..=50 {
            let t = k as f64 * 0.02;
            let x = 0.5 * (-t).exp();
            s.push(Sample {
                t_s: t,
                xi: [x, x, x, -x, -x, -x],
                u_left_n: [0.1, 0.1, 0.1],
                u_right_n: [0.1, 0.1, 0.1],
                du_left_nps: [0.0; 3],
                du_right_nps: [0.0; 3],
                mass_kg: 1.0,
                contiguous: k > 0,
            });
        }
        let prm = LearnParams {
            kappa_n: 10.0,
            q_position: 1.0,
            q_velocity: 1.0,
            r: 1.0,
            interval_s: 0.1,
            max_condition: 1e8,
            max_policy_iterations: 10,
            policy_tolerance: 1e-9,
            min_rows: 1,
            gamma_critic: 50.0,
            gamma_actor: 5.0,
            total_force: false,
            intercept: false,
        };
        let a0 = actor_from_gains(1.0, 1.0, 10.0);
        let sol = gradient_law(&s, &a0, &prm).unwrap();
        let w0 = Weights {
            critic: [0.0; 9],
            actor: a0,
        };
        let r0 = bellman_residual(&s, &w0, &prm);
        let r1 = sol.residual_rel;
        for i in 0..3 {
            assert!(r1[i] < r0[i], "axis {i}: {} !< {}", r1[i], r0[i]);
        }
        // Gradient direction: critic weights rise when the cost exceeds the
        // predicted value decrease (Y > W^T Phi with W = 0).
        assert!(sol.weights.critic[0] > 0.0);
    }
}
