//! The actor (40) u_i = -kappa tanh(W_2i^T phi_2i(xi)) and the weight layout
//! of (35): critic (54) nine weights, then the actor of x, y and z, five each.

use serde::{Deserialize, Serialize};

use super::bases;

/// Actor weights per ENU axis, on [p, v, p^2, p v, v^2].
pub type ActorWeights = [[f64; 5]; 3];

/// All 24 weights of (35).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Weights {
    /// Critic (54): [p11 x3, p22 x3, 2 p12 x3] at the optimum.
    pub critic: [f64; 9],
    /// Actor (55)-(57), axis x, y, z.
    pub actor: ActorWeights,
}

impl Weights {
    /// The 24 weights in the paper's order (critic 9, actor x, y, z).
    pub fn to_vec24(&self) -> [f64; 24] {
        let mut w = [0.0; 24];
        w[..9].copy_from_slice(&self.critic);
        for i in 0..3 {
            w[9 + 5 * i..14 + 5 * i].copy_from_slice(&self.actor[i]);
        }
        w
    }

    /// Inverse of [`Weights::to_vec24`].
    pub fn from_vec24(w: &[f64; 24]) -> Self {
        let mut critic = [0.0; 9];
        critic.copy_from_slice(&w[..9]);
        let mut actor = [[0.0; 5]; 3];
        for i in 0..3 {
            actor[i].copy_from_slice(&w[9 + 5 * i..14 + 5 * i]);
        }
        Weights { critic, actor }
    }

    /// The eight weights of axis `i`: [w_pp, w_vv, w_pv, actor 5].
    pub fn axis(&self, i: usize) -> [f64; 8] {
        let c = bases::critic_indices(i);
        let a = self.actor[i];
        [
            self.critic[c[0]],
            self.critic[c[1]],
            self.critic[c[2]],
            a[0],
            a[1],
            a[2],
            a[3],
            a[4],
        ]
    }

    /// Set the eight weights of axis `i` (layout of [`Weights::axis`]).
    pub fn set_axis(&mut self, i: usize, w: &[f64; 8]) {
        let c = bases::critic_indices(i);
        self.critic[c[0]] = w[0];
        self.critic[c[1]] = w[1];
        self.critic[c[2]] = w[2];
        self.actor[i].copy_from_slice(&w[3..8]);
    }

    /// True when every weight is finite.
    pub fn is_finite(&self) -> bool {
        self.to_vec24().iter().all(|x| x.is_finite())
    }
}

/// D_i = W_2i^T phi_2i for one axis.
#[inline]
pub fn actor_argument(w: &[f64; 5], p: f64, v: f64) -> f64 {
    let f = bases::actor_axis(p, v);
    w[0] * f[0] + w[1] * f[1] + w[2] * f[2] + w[3] * f[3] + w[4] * f[4]
}

/// The actor (40) on one axis: u = -kappa tanh(W^T phi(p, v)), N.
#[inline]
pub fn actor_axis(w: &[f64; 5], p: f64, v: f64, kappa: f64) -> f64 {
    -kappa * actor_argument(w, p, v).tanh()
}

/// The actor (40) on all three axes.
pub fn actor(w: &ActorWeights, xi: &[f64; 6], kappa: f64) -> [f64; 3] {
    [
        actor_axis(&w[0], xi[0], xi[3], kappa),
        actor_axis(&w[1], xi[1], xi[4], kappa),
        actor_axis(&w[2], xi[2], xi[5], kappa),
    ]
}

/// Actor weights whose small-signal gains equal a linear policy
/// u = -k_p p - k_v v: [k_p / kappa, k_v / kappa, 0, 0, 0] on each axis.
pub fn actor_from_gains(k_p: f64, k_v: f64, kappa: f64) -> ActorWeights {
    let a = [k_p / kappa, k_v / kappa, 0.0, 0.0, 0.0];
    [a, a, a]
}

/// The value V(xi) = W1^T phi1(xi) of the critic (32).
pub fn critic_value(critic: &[f64; 9], xi: &[f64; 6]) -> f64 {
    let f = bases::phi1(xi);
    critic.iter().zip(f.iter()).map(|(a, b)| a * b).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actor_hand_values_and_layout() {
        let w = actor_from_gains(1.0, 1.8, 10.0);
        // Small error: u ~ -(p + 1.8 v).
        let u = actor_axis(&w[0], 0.01, 0.02, 10.0);
        assert!((u + 10.0 * (0.001f64 + 0.0036).tanh()).abs() < 1e-15);
        assert!((u + 0.046).abs() < 1e-5);
        // Saturates at kappa.
        assert!((actor_axis(&w[0], 1e3, 0.0, 10.0) + 10.0).abs() < 1e-9);
        let mut ws = Weights {
            critic: [1., 2., 3., 4., 5., 6., 7., 8., 9.],
            actor: [
                [10., 11., 12., 13., 14.],
                [15., 16., 17., 18., 19.],
                [20., 21., 22., 23., 24.],
            ],
        };
        let v = ws.to_vec24();
        for (k, x) in v.iter().enumerate() {
            assert_eq!(*x, (k + 1) as f64);
        }
        assert_eq!(Weights::from_vec24(&v), ws);
        assert_eq!(ws.axis(1), [2., 5., 8., 15., 16., 17., 18., 19.]);
        ws.set_axis(2, &[0.; 8]);
        assert_eq!(ws.critic[2], 0.0);
        assert_eq!(ws.critic[8], 0.0);
        assert_eq!(ws.actor[2], [0.; 5]);
        assert_eq!(ws.critic[1], 2.0);
    }
}
