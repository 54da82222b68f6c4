//! Integral reinforcement learning (Algorithm 1) on the paper's bases.
//!
//! - [`bases`]: the critic basis (54) and the actor bases (55)-(57).
//! - [`cost`]: the saturating control cost U(u) of (15) in closed form.
//! - [`policy`]: the actor policy (40) and the weight layout.
//! - [`buffer`]: raw samples of the flight (error state, applied control, time).
//! - [`regression`]: Phi and Y of (36)-(37) rebuilt from samples for a policy
//!   u^j, per axis; batch least squares by SVD; policy iteration.
//! - [`gradient`]: the paper's normalised gradient law (39) on the joint vector.

pub mod bases;
pub mod buffer;
pub mod cost;
pub mod gradient;
pub mod policy;
pub mod regression;
pub mod smoother;

pub use buffer::{Sample, SampleBuffer};
pub use policy::{ActorWeights, Weights};
pub use regression::{Iterate, LearnError, LearnParams, Solution};
